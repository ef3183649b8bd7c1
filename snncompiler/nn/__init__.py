"""Torch modules for training what the chip runs: the CUBA neuron and time-major synapse layers."""

from snncompiler.nn.layers import AvgPool2d, Conv2d, Flatten, Linear, SumPool2d, delayed
from snncompiler.nn.neuron import CubaLIF, SpikeEscape, delay_one_step

__all__ = ["AvgPool2d", "Conv2d", "CubaLIF", "Flatten", "Linear", "SpikeEscape", "SumPool2d", "delay_one_step",
           "delayed"]

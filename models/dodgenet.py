"""DodgeNet: the dodging network of the paper's Table 2, every layer spiking.

    input 2 x 128 x 128 (ON/OFF polarity channels)
    AvgPool 4            -> 2 x 32 x 32
    Conv 3x3 2->16 pad 1 -> 16 x 32 x 32
    AvgPool 2            -> 16 x 16 x 16
    Conv 3x3 16->32 pad 1 -> 32 x 16 x 16
    AvgPool 2            -> 32 x 8 x 8
    FC 2048 -> 512
    FC 512 -> 2           (left / right approach)

Each synapse layer is followed by a CUBA LIF neuron (Table 3: current decay 0.75, voltage
decay 0.96875, threshold 0.8): 33,282 neurons in all. Tensors are time-major ``[T, B, ...]``.
The first convolution has per-synapse delays (a ``conv1.delay`` buffer, 0 unless trained
weights set it): the shipped motion pathway delays its detectors' inhibition
(``snnc train --detector-lags``). A state_dict without ``conv1.delay`` loads with delays 0.
"""

from __future__ import annotations

from collections import OrderedDict

import torch
from torch import nn

import snncompiler.nn as snn

INPUT_SHAPE = (2, 128, 128)
N_CLASSES = 2


#: The synapse layers in order; each is followed by its neuron ``<name>_lif``. The compiler
#: names a layer after its synapse module, so reports and tables say ``conv1``, ``fc2``.
LAYER_NAMES = ("pool1", "conv1", "pool2", "conv2", "pool3", "fc1", "fc2")


def build() -> nn.Sequential:
    """A freshly initialised DodgeNet (seed torch for reproducible weights).

    Children, in order: ``pool1, pool1_lif, conv1, conv1_lif, pool2, pool2_lif, conv2,
    conv2_lif, pool3, pool3_lif, flatten, fc1, fc1_lif, fc2, fc2_lif``. A state_dict saved
    before the layers had names (keys ``"2.weight"``, ...) loads by position, with a note.
    ``conv1`` holds synaptic delays (all 0 here).
    """
    return nn.Sequential(OrderedDict([
        ("pool1", snn.AvgPool2d(4)), ("pool1_lif", snn.CubaLIF()),
        ("conv1", snn.Conv2d(2, 16, 3, padding=1, delays=True)), ("conv1_lif", snn.CubaLIF()),
        ("pool2", snn.AvgPool2d(2)), ("pool2_lif", snn.CubaLIF()),
        ("conv2", snn.Conv2d(16, 32, 3, padding=1)), ("conv2_lif", snn.CubaLIF()),
        ("pool3", snn.AvgPool2d(2)), ("pool3_lif", snn.CubaLIF()),
        ("flatten", snn.Flatten()),
        ("fc1", snn.Linear(32 * 8 * 8, 512)), ("fc1_lif", snn.CubaLIF()),
        ("fc2", snn.Linear(512, N_CLASSES)), ("fc2_lif", snn.CubaLIF()),
    ]))


def example_input(steps: int = 10, batch: int = 1, rate: float = 0.02, seed: int = 0) -> torch.Tensor:
    """Random sparse input spikes ``[steps, batch, 2, 128, 128]`` with the given firing rate."""
    gen = torch.Generator().manual_seed(seed)
    return (torch.rand((steps, batch, *INPUT_SHAPE), generator=gen) < rate).float()

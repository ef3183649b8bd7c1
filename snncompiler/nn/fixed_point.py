"""The chip's network as a torch model: parameters snapped to the quantization grid, states in
fixed point.

Given the quantized graph, :func:`chip_equivalent` returns a float64 copy of the module in which

.. math::
    W = W_{int} / S, \\quad \\theta = \\mathrm{vthMant} / (S 2^{e}), \\quad
    b = \\mathrm{biasMant}\\, 2^{\\mathrm{biasExp}} / (S 2^{6+e})

    d_c = (4096 - \\mathrm{decayU} - 1) / 4096, \\quad d_v = (4096 - \\mathrm{decayV}) / 4096

and every neuron runs in fixed-point mode with quantum :math:`1 / (S 2^{6+e})` (its states are
truncated toward zero after each decay, as the chip's integer states are). Such a model spikes
exactly as the quantized graph does, step for step and neuron for neuron, as long as no state
reaches the chip's wrap or clip limits (the float model has none).

Pooling modules have fixed weights; their scale is chosen so ``1/k^2`` is exact, and a pool
whose weights (``1/k^2`` average, 1 sum) are not reproduced exactly is a ValueError (an
internal bug).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from snncompiler.nn.neuron import CubaLIF
from snncompiler.ir.qgraph import QuantizedGraph
from snncompiler.target import Registers


def _snap_synapse(module: nn.Module, weight_float: torch.Tensor, name: str) -> None:
    if isinstance(module, (nn.Conv2d, nn.Linear)):
        with torch.no_grad():
            module.weight.copy_(weight_float.reshape(module.weight.shape))
        return
    # A pool's weights are implicit: the quantizer must have represented them exactly.
    uniform = weight_float.flatten()
    if not torch.allclose(uniform, uniform[0].expand_as(uniform), rtol=0, atol=0):
        raise ValueError(f"{name}: pool weights are not uniform after quantization")
    kernel = module.kernel_size if isinstance(module.kernel_size, tuple) else (module.kernel_size,) * 2
    implied = 1.0 if isinstance(module, nn.LPPool2d) else 1.0 / (kernel[0] * kernel[1])
    if float(uniform[0]) != implied:
        raise ValueError(f"{name}: pool weight {float(uniform[0])} is not exactly {implied}")


def _unbroadcast(values: torch.Tensor, shape: torch.Size) -> torch.Tensor:
    """The parameter of ``shape`` that broadcasts to ``values`` (its first element on every
    broadcast dimension)."""
    aligned = (1,) * (values.dim() - len(shape)) + tuple(shape)
    index = tuple(slice(0, 1) if size == 1 else slice(None) for size in aligned)
    return values[index].reshape(shape)


def _configure_neuron(neuron: CubaLIF, layer, regs: Registers) -> None:
    params = layer.compartment
    full = 1 << regs.decay_bits
    gain = layer.scale * 2.0**layer.wgt_exp
    neuron.current_decay = (full - params.decay_u - 1) / full
    neuron.voltage_decay = (full - params.decay_v) / full
    neuron.threshold = params.vth_mant / gain
    neuron.refractory_steps = params.refract_delay
    neuron.state_quantum = 1.0 / layer.state_scale
    if neuron.bias is not None:
        bias = torch.as_tensor(params.bias_for(layer.n_neurons) * 2.0**params.bias_exp, dtype=torch.float64)
        with torch.no_grad():
            neuron.bias.copy_(_unbroadcast(bias.reshape(layer.out_shape), neuron.bias.shape) / layer.state_scale)


def chip_equivalent(module: nn.Module, qgraph: QuantizedGraph, regs: Registers) -> nn.Module:
    """A float64 copy of ``module`` that computes what the chip computes (module docstring)."""
    model = copy.deepcopy(module).double()
    for layer in qgraph.layers:
        weight = torch.as_tensor(layer.weight, dtype=torch.float64) / layer.scale
        _snap_synapse(model.get_submodule(layer.name), weight, layer.name)
        neuron = model.get_submodule(layer.neuron_name)
        if not isinstance(neuron, CubaLIF):
            raise TypeError(f"{layer.neuron_name} is {type(neuron).__name__}, not CubaLIF")
        _configure_neuron(neuron, layer, regs)
    return model

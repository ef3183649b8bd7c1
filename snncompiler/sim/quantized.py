"""The quantized-graph simulator: runs a :class:`~snncompiler.ir.qgraph.QuantizedGraph` on integer
input spikes with exactly Loihi 1's arithmetic, vectorized over batch and neurons.

It works layer by layer over the whole run (the graph is a feed-forward chain): the synaptic
input of every step is one batched convolution or matrix product (one per distinct synaptic
delay), computed in float64 on integer values below 2^53 and therefore exact, then shifted one
step later (a spike emitted, or an input event injected, at step ``t`` is integrated at
``t + 1``, and ``d`` steps later still through a synapse of delay ``d``) and wrapped to the
chip's ``input_bits``; the compartments then advance step by step with
:func:`~snncompiler.sim.compartment.compartment_step`.

This simulator reads the quantized graph, not the emitted tables: it is the oracle the
reference simulator (which executes the tables) must match bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from snncompiler.errors import SimulationInputError
from snncompiler.ir.qgraph import QuantizedGraph, QuantizedLayer
from snncompiler.quant import synaptic_weight, wrap_signed
from snncompiler.sim.compartment import CompartmentConstants, compartment_step
from snncompiler.target import Target


@dataclass(frozen=True, eq=False)
class QuantizedRun:
    """Spikes of every layer, ``uint8 [T, B, n_neurons]``, keyed by layer name, in layer order."""

    spikes: dict[str, np.ndarray]

    @property
    def output_name(self) -> str:
        return list(self.spikes)[-1]

    def output_counts(self) -> np.ndarray:
        """Output spike counts over the whole run, ``[B, n_outputs]``."""
        return self.spikes[self.output_name].sum(axis=0, dtype=np.int64)


def check_input_spikes(qgraph: QuantizedGraph, input_spikes: np.ndarray) -> np.ndarray:
    """Validate and flatten input spikes to ``int64 [T, B, n_inputs]``.

    Accepts ``[T, B, n_inputs]`` or ``[T, B, *input_shape]`` non-negative integer counts.
    """
    spikes = np.asarray(input_spikes)
    if spikes.ndim < 3 or spikes.shape[0] == 0:
        raise SimulationInputError(
            f"input spikes must be [T, B, {qgraph.n_inputs}] or [T, B, {', '.join(map(str, qgraph.input_shape))}], "
            f"got shape {spikes.shape}")
    flat = spikes.reshape(spikes.shape[0], spikes.shape[1], -1)
    if flat.shape[2] != qgraph.n_inputs:
        raise SimulationInputError(
            f"input has {flat.shape[2]} values per step and sample, the network's input "
            f"{qgraph.input_name} has {qgraph.n_inputs} {tuple(qgraph.input_shape)}")
    if not np.issubdtype(flat.dtype, np.integer) and not np.all(np.mod(flat, 1) == 0):
        raise SimulationInputError("input spikes must be whole numbers of spikes per step")
    if np.any(flat < 0):
        raise SimulationInputError("input spikes must not be negative")
    return flat.astype(np.int64)


def with_drain(input_spikes: np.ndarray, n_drain_steps: int) -> np.ndarray:
    """Append ``n_drain_steps`` silent steps (DESIGN section 4: one per layer, plus each
    layer's longest synaptic delay)."""
    pad = np.zeros((n_drain_steps, *input_spikes.shape[1:]), dtype=input_spikes.dtype)
    return np.concatenate([input_spikes, pad], axis=0)


def synaptic_input(layer: QuantizedLayer, source_spikes: np.ndarray, weight_shift: int,
                   input_bits: int) -> np.ndarray:
    r"""The chip's ``q`` for every step: sources' spikes through the synapses, one step late
    plus each synapse's delay :math:`D_{ij}` (0 without delays).

    .. math:: q[t] = \mathrm{wrap}\Big(\sum_j W_{ij} 2^{6+e} s_j[t-1-D_{ij}]\Big), \quad s[t < 0] = 0

    ``source_spikes`` is ``[T, B, n_source]``; returns int64 ``[T, B, n_neurons]``. The sum
    is formed per distinct delay (wrapping is modular, so wrapping the total is the chip's
    wrap of its per-delay accumulators' sum).
    """
    steps, batch = source_spikes.shape[:2]
    weight = synaptic_weight(layer.weight, layer.wgt_exp, weight_shift).astype(np.float64)
    q = np.zeros((steps, batch, layer.n_neurons), np.int64)
    for d in ([0] if layer.delay is None else np.unique(layer.delay).tolist()):
        n = steps - 1 - d  # the steps whose spikes arrive within the run
        if n <= 0:
            continue
        w = weight if layer.delay is None else weight * (layer.delay == d)
        x = source_spikes[:n].astype(np.float64)
        if layer.kind == "conv":
            y = conv2d(x.reshape(n * batch, *layer.in_shape), w, layer.stride, layer.padding, layer.groups)
        else:
            y = x.reshape(n * batch, -1) @ w.T
        q[1 + d:] += np.rint(y.reshape(n, batch, layer.n_neurons)).astype(np.int64)
    return wrap_signed(q, input_bits)


def conv2d(x: np.ndarray, weight: np.ndarray, stride: tuple[int, int], padding: tuple[int, int],
           groups: int, chunk: int = 64) -> np.ndarray:
    r"""Grouped 2-d cross-correlation in float64 (torch's ``conv2d`` without a bias).

    .. math:: y[n, o, i, j] = \sum_{c, a, b} W[o, c, a, b]\,
              x_{pad}[n, g c_g + c, i s_0 + a, j s_1 + b], \quad g = o // (C_o / G)

    ``x`` is ``[N, C, H, W]``, ``weight`` ``[C_o, C / G, k_h, k_w]``; zero padding ``padding``
    on both sides. Integer-valued inputs whose sums stay below 2^53 give exact results. Works
    on ``chunk`` samples at a time to bound the memory of the unfolded windows.
    """
    c_out, ci_g, kh, kw = weight.shape
    co_g = c_out // groups
    xp = np.pad(x, ((0, 0), (0, 0), (padding[0],) * 2, (padding[1],) * 2))
    windows = sliding_window_view(xp, (kh, kw), axis=(2, 3))[:, :, ::stride[0], ::stride[1]]
    out = np.empty((x.shape[0], c_out, *windows.shape[2:4]))
    for lo in range(0, x.shape[0], chunk):
        for g in range(groups):
            part = windows[lo:lo + chunk, g * ci_g:(g + 1) * ci_g]
            out[lo:lo + chunk, g * co_g:(g + 1) * co_g] = np.einsum(
                "nchwab,ocab->nohw", part, weight[g * co_g:(g + 1) * co_g], optimize=True)
    return out


def run_compartments(q: np.ndarray, constants: CompartmentConstants) -> np.ndarray:
    """Advance one layer's compartments through all steps of ``q``; spikes ``uint8 [T, ...]``."""
    u = np.zeros(q.shape[1:], np.int64)
    v = np.zeros_like(u)
    refractory = np.zeros_like(u)
    spikes = np.zeros(q.shape, np.uint8)
    for t in range(q.shape[0]):
        u, v, refractory, spiked = compartment_step(u, v, refractory, q[t], constants)
        spikes[t] = spiked
    return spikes


def simulate_quantized(qgraph: QuantizedGraph, target: Target, input_spikes: np.ndarray) -> QuantizedRun:
    """Run ``qgraph`` on ``input_spikes`` (``[T, B, ...]``, see :func:`check_input_spikes`).

    Exactly ``T`` steps are run: append drain steps with :func:`with_drain` to let the last
    layer see the last input.
    """
    regs = target.chip.registers
    spikes = {qgraph.input_name: check_input_spikes(qgraph, input_spikes)}
    for layer in qgraph.layers:
        q = synaptic_input(layer, spikes[layer.source], regs.weight_shift, regs.input_bits)
        constants = CompartmentConstants.from_params(layer.compartment, layer.n_neurons, regs,
                                                     qgraph.vmin, qgraph.vmax)
        spikes[layer.name] = run_compartments(q, constants)
    del spikes[qgraph.input_name]
    return QuantizedRun(spikes=spikes)

"""The quantized graph: every layer's synapses and compartments as Loihi integers.

The quantize stage (:mod:`snncompiler.passes.quantize`) turns a :class:`~snncompiler.ir.graph.Graph`
into a :class:`QuantizedGraph`; every later stage (partition, place, emit, the quantized-graph
simulator) reads only this. Pooling is expressed as a grouped (per-channel) convolution with
uniform weights, so there are two layer kinds: ``conv`` and ``dense``.

Neuron indices are C-order flat indices of a layer's output shape; a dense layer after a
Flatten reads its source's flat index directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True, eq=False)
class CompartmentParams:
    """Register values shared by a layer's compartments (bias is per compartment).

    One compartment per neuron; ``bias_mant`` is a flat int64 array of length ``n_neurons``
    (or empty for no bias).
    """

    decay_u: int
    decay_v: int
    vth_mant: int
    refract_delay: int
    bias_mant: np.ndarray
    bias_exp: int

    def bias_for(self, n_neurons: int) -> np.ndarray:
        """Per-compartment bias mantissas, zeros when the layer has none."""
        if self.bias_mant.size == 0:
            return np.zeros(n_neurons, dtype=np.int64)
        return self.bias_mant


@dataclass(frozen=True, eq=False)
class QuantizedLayer:
    """One population of compartments and the synapses into it.

    Attributes
    ----------
    name
        The synapse layer's torch qualified name (e.g. ``"3"`` or ``"conv1"``).
    neuron_name
        The torch name of the neuron module that follows it.
    op
        The torch-side operation: ``Conv2d``, ``Linear``, ``AvgPool2d`` or ``SumPool2d``.
    kind
        ``conv`` (weight ``(co, ci/groups, kh, kw)``) or ``dense`` (weight ``(out, in)``).
    source
        Name of the layer feeding this one, or the graph's input name.
    weight
        int64 weight mantissas, each legal for the target's mixed-sign mode.
    wgt_exp
        The weight exponent: a spike adds ``W * 2^(6 + wgt_exp)``.
    scale
        The float-to-integer scale S: ``W_int = 2 round(W S / 2)``; states scale by
        ``S 2^(6 + wgt_exp)``.
    delay
        int64 synaptic delays in steps, the weight's shape, or None (every delay 0): a spike
        through ``W[k]`` emitted at ``t`` is integrated at ``t + 1 + delay[k]``.
    """

    name: str
    neuron_name: str
    op: str
    kind: Literal["conv", "dense"]
    source: str
    in_shape: tuple[int, ...]
    out_shape: tuple[int, ...]
    weight: np.ndarray
    wgt_exp: int
    compartment: CompartmentParams
    scale: float
    stride: tuple[int, int] = (1, 1)
    padding: tuple[int, int] = (0, 0)
    groups: int = 1
    delay: np.ndarray | None = None

    @property
    def max_delay(self) -> int:
        return 0 if self.delay is None else int(self.delay.max())

    @property
    def delay_bits(self) -> int:
        """Bits a stored synapse of this layer needs for its delay (0 without delays)."""
        return self.max_delay.bit_length()

    def delays_of(self, index: tuple[np.ndarray, ...]) -> np.ndarray:
        """int64 delays of the weights at ``index`` (``layer.weight[index]``): zeros without delays."""
        if self.delay is None:
            return np.zeros(np.broadcast_shapes(*(np.shape(i) for i in index)), np.int64)
        return self.delay[index].astype(np.int64)

    @property
    def n_neurons(self) -> int:
        return int(np.prod(self.out_shape))

    @property
    def n_inputs(self) -> int:
        return int(np.prod(self.in_shape))

    @property
    def state_scale(self) -> float:
        """Integer state units per float unit: ``S * 2^(6 + wgt_exp)`` (Loihi 1 shift 6)."""
        return self.scale * 2.0 ** (6 + self.wgt_exp)


@dataclass(frozen=True, eq=False)
class QuantizedGraph:
    """The input population and a chain of quantized layers, in order."""

    input_name: str
    input_shape: tuple[int, ...]
    layers: tuple[QuantizedLayer, ...]
    vmin: int
    vmax: int

    @property
    def n_inputs(self) -> int:
        return int(np.prod(self.input_shape))

    def layer(self, name: str) -> QuantizedLayer:
        for layer in self.layers:
            if layer.name == name:
                return layer
        raise KeyError(name)

    def source_size(self, layer: QuantizedLayer) -> int:
        """Number of neurons (or input channels x pixels) feeding ``layer``."""
        return self.n_inputs if layer.source == self.input_name else self.layer(layer.source).n_neurons


def conv_synapse_index(layer: QuantizedLayer) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every synapse of a conv layer as flat ``(pre, post, weight index)`` arrays, the index
    flat into ``layer.weight``.

    Output ``(o, i, j)`` reads input ``(g * ci_g + c, i s0 + a - p0, j s1 + b - p1)`` through
    ``W[o, c, a, b]``, with ``g = o // (co / groups)``; taps falling in the padding are absent.
    """
    c_out, ci_g, kh, kw = layer.weight.shape
    c_in, h_in, w_in = layer.in_shape
    _, h_out, w_out = layer.out_shape
    co_g = c_out // layer.groups
    o, c, a, b, i, j = np.meshgrid(np.arange(c_out), np.arange(ci_g), np.arange(kh), np.arange(kw),
                                   np.arange(h_out), np.arange(w_out), indexing="ij")
    y = i * layer.stride[0] + a - layer.padding[0]
    x = j * layer.stride[1] + b - layer.padding[1]
    inside = (y >= 0) & (y < h_in) & (x >= 0) & (x < w_in)
    ch = (o // co_g) * ci_g + c
    pre = (ch * h_in + y) * w_in + x
    post = (o * h_out + i) * w_out + j
    index = np.ravel_multi_index((o, c, a, b), layer.weight.shape)
    return pre[inside].ravel(), post[inside].ravel(), index[inside].ravel()


def connections(layer: QuantizedLayer, with_delay: bool = False) -> tuple[np.ndarray, ...]:
    """Every synapse of a layer as flat int64 ``(pre, post, weight)`` arrays, zeros kept out,
    and with ``with_delay`` its delay as a fourth array.

    Sorted by ``(pre, post)`` so the order is deterministic.
    """
    if layer.kind == "conv":
        pre, post, index = conv_synapse_index(layer)
    else:
        post, pre = np.meshgrid(np.arange(layer.weight.shape[0]), np.arange(layer.weight.shape[1]),
                                indexing="ij")
        pre, post = pre.ravel(), post.ravel()
        index = post * layer.weight.shape[1] + pre
    keep = layer.weight.ravel()[index] != 0
    pre, post, index = pre[keep], post[keep], index[keep]
    order = np.lexsort((post, pre))
    pre, post, index = pre[order].astype(np.int64), post[order].astype(np.int64), index[order]
    weight = layer.weight.ravel()[index].astype(np.int64)
    if not with_delay:
        return pre, post, weight
    return pre, post, weight, layer.delays_of(np.unravel_index(index, layer.weight.shape))


def dense_matrix(layer: QuantizedLayer) -> np.ndarray:
    """The layer's full ``(n_neurons, n_inputs)`` integer weight matrix (for tests and checks)."""
    pre, post, weight = connections(layer)
    matrix = np.zeros((layer.n_neurons, layer.n_inputs), dtype=np.int64)
    np.add.at(matrix, (post, pre), weight)
    return matrix

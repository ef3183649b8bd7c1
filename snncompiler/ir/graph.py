"""The graph a frontend produces: small node dataclasses plus an edge list (NIR's shape).

Shapes are per sample, channels first (``(C, H, W)`` or ``(N,)``); time and batch are not
part of the graph. Node names are the torch qualified names from tracing and stay with the
layer all the way into the tables and reports.

A *spiking layer* is a synapse node (Conv2d, Linear, AvgPool2d, SumPool2d) followed by a
CubaLIF neuron node, with Flatten nodes in between folded away: that is what one population
of compartments on Loihi is. :meth:`Graph.spiking_layers` returns them in order.
"""

from __future__ import annotations

import graphlib
import heapq
from dataclasses import dataclass, field

import numpy as np

from snncompiler.errors import GraphError


@dataclass(frozen=True, eq=False)
class Input:
    """Where input spikes enter; ``shape`` is per sample, e.g. ``(2, 128, 128)``."""

    shape: tuple[int, ...]

    def output_shape(self, in_shape: tuple[int, ...] | None) -> tuple[int, ...]:
        return tuple(self.shape)


def _conv_out(size: int, kernel: int, stride: int, padding: int) -> int:
    return (size + 2 * padding - kernel) // stride + 1


@dataclass(frozen=True, eq=False)
class Conv2d:
    r"""2-D convolution, no bias (Loihi adds bias at the neuron: see :class:`CubaLIF`).

    .. math:: y[o, i, j] = \sum_{c, a, b} W[o, c, a, b]\, x[g(o) + c, s_0 i + a - p_0, s_1 j + b - p_1]

    ``weight`` has shape ``(out_channels, in_channels / groups, kh, kw)``; ``delay`` (None: all
    0) holds each weight's synaptic delay in steps, of the same shape: the term of ``W[o, c, a, b]``
    reaches the neuron ``delay[o, c, a, b]`` steps late (:func:`snncompiler.nn.delayed`).
    """

    weight: np.ndarray
    stride: tuple[int, int] = (1, 1)
    padding: tuple[int, int] = (0, 0)
    groups: int = 1
    delay: np.ndarray | None = None

    def output_shape(self, in_shape: tuple[int, ...]) -> tuple[int, ...]:
        c_out, c_in_g, kh, kw = self.weight.shape
        if len(in_shape) != 3 or in_shape[0] != c_in_g * self.groups:
            raise ValueError(f"expects (C={c_in_g * self.groups}, H, W) input, got {in_shape}")
        h = _conv_out(in_shape[1], kh, self.stride[0], self.padding[0])
        w = _conv_out(in_shape[2], kw, self.stride[1], self.padding[1])
        if h <= 0 or w <= 0:
            raise ValueError(f"kernel {kh}x{kw} does not fit input {in_shape}")
        return (c_out, h, w)


@dataclass(frozen=True, eq=False)
class Linear:
    r"""Dense synapses, no bias: :math:`y = W x` with ``weight`` of shape ``(out, in)``;
    ``delay`` (None: all 0) each synapse's delay in steps, of the same shape (see :class:`Conv2d`)."""

    weight: np.ndarray
    delay: np.ndarray | None = None

    def output_shape(self, in_shape: tuple[int, ...]) -> tuple[int, ...]:
        if len(in_shape) != 1 or in_shape[0] != self.weight.shape[1]:
            raise ValueError(f"expects ({self.weight.shape[1]},) input, got {in_shape}")
        return (self.weight.shape[0],)


@dataclass(frozen=True, eq=False)
class _Pool2d:
    kernel: tuple[int, int]
    stride: tuple[int, int]

    def output_shape(self, in_shape: tuple[int, ...]) -> tuple[int, ...]:
        if len(in_shape) != 3:
            raise ValueError(f"expects (C, H, W) input, got {in_shape}")
        h = _conv_out(in_shape[1], self.kernel[0], self.stride[0], 0)
        w = _conv_out(in_shape[2], self.kernel[1], self.stride[1], 0)
        if h <= 0 or w <= 0:
            raise ValueError(f"kernel {self.kernel} does not fit input {in_shape}")
        return (in_shape[0], h, w)


@dataclass(frozen=True, eq=False)
class AvgPool2d(_Pool2d):
    r"""Average pooling per channel: synapses of uniform weight :math:`1 / (k_h k_w)`."""


@dataclass(frozen=True, eq=False)
class SumPool2d(_Pool2d):
    """Sum pooling per channel: synapses of weight 1."""


@dataclass(frozen=True, eq=False)
class Flatten:
    """Reshape ``(C, H, W)`` to ``(C * H * W,)`` in C-order; no compartments."""

    def output_shape(self, in_shape: tuple[int, ...]) -> tuple[int, ...]:
        return (int(np.prod(in_shape)),)


@dataclass(frozen=True, eq=False)
class CubaLIF:
    r"""The paper's dual-state LIF neuron (Eq. 8) with Loihi's bias and refractory period.

    .. math::
        C[t] = d_c C[t-1] + I[t] \\
        V[t] = d_v V[t-1] + C[t] + b \quad (V = 0 \text{ while refractory}) \\
        O[t] = V[t] > \theta, \text{ then } V[t] = 0

    ``I[t]`` is the synapse output of the step before (one step of delay per layer).
    ``bias`` is a scalar or an array of the layer's output shape.
    """

    current_decay: float
    voltage_decay: float
    threshold: float
    bias: np.ndarray | float = 0.0
    refractory_steps: int = 1

    def output_shape(self, in_shape: tuple[int, ...]) -> tuple[int, ...]:
        return tuple(in_shape)


Node = Input | Conv2d | Linear | AvgPool2d | SumPool2d | Flatten | CubaLIF
SYNAPSE_TYPES = (Conv2d, Linear, AvgPool2d, SumPool2d)


@dataclass(frozen=True)
class SpikingLayer:
    """A synapse node and the neuron node after it: one population of compartments."""

    synapse_name: str
    synapse: Conv2d | Linear | AvgPool2d | SumPool2d
    neuron_name: str
    neuron: CubaLIF
    source: str
    """Neuron name of the layer feeding this one, or the Input node's name."""
    in_shape: tuple[int, ...]
    out_shape: tuple[int, ...]

    @property
    def n_neurons(self) -> int:
        return int(np.prod(self.out_shape))


@dataclass
class Graph:
    """Nodes by name plus directed edges; node names are torch qualified names."""

    nodes: dict[str, Node]
    edges: list[tuple[str, str]] = field(default_factory=list)

    def _sorter(self) -> graphlib.TopologicalSorter:
        """The edges as a prepared :class:`graphlib.TopologicalSorter`; a cycle raises
        :class:`GraphError` naming it."""
        sorter = graphlib.TopologicalSorter({name: () for name in self.nodes})
        for a, b in self.edges:
            sorter.add(b, a)
        try:
            sorter.prepare()
        except graphlib.CycleError as err:
            raise GraphError("the graph has a cycle", [" -> ".join(map(str, err.args[1]))]) from None
        return sorter

    def validate(self) -> None:
        """Raise :class:`GraphError` listing every dangling edge, cycle and shape mismatch."""
        problems = [f"edge {a!r} -> {b!r}: no node named {n!r}"
                    for a, b in self.edges for n in (a, b) if n not in self.nodes]
        if problems:
            raise GraphError("the graph has dangling edges", problems)
        self._sorter()
        in_degree = dict.fromkeys(self.nodes, 0)
        for _, b in set(self.edges):
            in_degree[b] += 1
        for name, node in self.nodes.items():
            n_in = in_degree[name]
            if isinstance(node, Input) and n_in:
                problems.append(f"{name} (Input) has {n_in} incoming edges")
            elif not isinstance(node, Input) and n_in != 1:
                problems.append(f"{name} ({type(node).__name__}) has {n_in} inputs; "
                                "only chains of single-input nodes map onto Loihi populations here")
        if problems:
            raise GraphError("the graph cannot be compiled", problems)
        self.infer_shapes()

    def order(self) -> list[str]:
        """Node names in a deterministic topological order: of the nodes whose inputs are all
        placed, the one added to ``nodes`` first comes next (the lexicographic order by
        insertion)."""
        sorter, index = self._sorter(), {name: i for i, name in enumerate(self.nodes)}
        ready = [(index[name], name) for name in sorter.get_ready()]
        heapq.heapify(ready)
        order = []
        while ready:
            _, name = heapq.heappop(ready)
            order.append(name)
            sorter.done(name)
            for successor in sorter.get_ready():
                heapq.heappush(ready, (index[successor], successor))
        return order

    def predecessor(self, name: str) -> str | None:
        preds = [a for a, b in self.edges if b == name]
        return preds[0] if preds else None

    def infer_shapes(self) -> dict[str, tuple[int, ...]]:
        """Per-sample output shape of every node; :class:`GraphError` names each mismatch."""
        shapes: dict[str, tuple[int, ...]] = {}
        problems = []
        for name in self.order():
            node = self.nodes[name]
            pred = self.predecessor(name)
            if pred is not None and pred not in shapes:
                continue
            try:
                shapes[name] = tuple(int(s) for s in node.output_shape(shapes.get(pred)))
            except ValueError as exc:
                problems.append(f"{name} ({type(node).__name__}) after {pred}: {exc}")
        if problems:
            raise GraphError("shapes do not agree", problems)
        return shapes

    def spiking_layers(self) -> list[SpikingLayer]:
        """The graph as a chain of :class:`SpikingLayer` (see module docstring)."""
        self.validate()
        shapes = self.infer_shapes()
        layers: list[SpikingLayer] = []
        problems = []
        source: str | None = None
        pending: tuple[str, Node, tuple[int, ...]] | None = None
        for name in self.order():
            node = self.nodes[name]
            in_shape = shapes[self.predecessor(name)] if self.predecessor(name) else None
            if isinstance(node, Input):
                source = name
            elif isinstance(node, Flatten):
                continue
            elif isinstance(node, SYNAPSE_TYPES):
                if pending is not None:
                    problems.append(f"{pending[0]} ({type(pending[1]).__name__}) is followed by "
                                    f"{name} without a neuron in between; every layer must spike")
                pending = (name, node, in_shape)
            elif isinstance(node, CubaLIF):
                if pending is None:
                    problems.append(f"{name} (CubaLIF) has no synapse layer before it")
                    continue
                syn_name, syn, syn_in = pending
                layers.append(SpikingLayer(syn_name, syn, name, node, source, syn_in, shapes[name]))
                source, pending = name, None
        if pending is not None:
            problems.append(f"{pending[0]} ({type(pending[1]).__name__}) is not followed by a neuron")
        if sum(isinstance(n, Input) for n in self.nodes.values()) != 1:
            problems.append("the graph must have exactly one Input node")
        if problems:
            raise GraphError("the graph is not a chain of spiking layers", problems)
        return layers

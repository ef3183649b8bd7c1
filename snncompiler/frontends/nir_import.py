r"""Read a NIR graph (``.nir``, package ``nir``) into our :class:`~snncompiler.ir.graph.Graph`.

NIR describes neurons in continuous time; our graph (and Loihi) steps in discrete time with one
step of ``dt`` seconds. Each neuron state :math:`x` with time constant :math:`\tau` becomes

.. math::
    x[t] = d\,x[t-1] + (1 - d)\,\text{(input)}, \qquad
    d = 1 - \frac{dt}{\tau} \ \text{(forward Euler, default)} \quad\text{or}\quad
    d = e^{-dt/\tau} \ \text{(``discretization="exp"``)}

Forward Euler is the default because it is what the exporters we know write: snnTorch maps
its ``alpha``/``beta`` to ``tau = dt / (1 - beta)`` (with ``dt = 1e-4`` s fixed in its exporter,
``r = tau_mem / dt`` and ``w_in = tau_syn / dt``), Norse integrates with forward Euler
(``dt = 1e-3`` s by default), and lava-dl's netx-to-NIR bridge writes ``tau = 1 / register``,
i.e. Euler on a grid of ``dt = 2^-12``. Rockpool and other exact-exponential simulators need
``discretization="exp"``. How each exporter's file differs from NIR's equations (gain,
refractory period, what its time constants mean) is a *flavor*
(:data:`~snncompiler.frontends.nir_options.FLAVORS`, ``NirOptions.flavor``).

The time step: NIR files from snnTorch and Norse carry none, and the decays depend on it, so
there is no default. It comes from the graph's ``metadata["dt"]`` (our exporter writes it), from
``NirOptions.dt_s`` (``--dt-s``) or from a flavor whose exporter fixes it (snnTorch 1e-4 s,
lava-dl 2^-12 s); where none gives it the file is refused, and where two disagree as well.

Mapping per node (``g`` is the per-step gain from the synapse output to the voltage; weights
are kept as they are and the threshold and bias are divided by ``g``, which is exact because
the neuron is linear below threshold):

==========  =========================================================  ======================
NIR node    our nodes                                                  exact?
==========  =========================================================  ======================
Input       Input(shape)                                               exact
Output      dropped (the last neuron is the output)                    exact
Linear      Linear(weight)                                             exact
Affine      Linear(weight); bias -> the next neuron's bias             exact only when that
                                                                       neuron's current decay
                                                                       is 0 (LIF, IF, or
                                                                       CubaLIF with
                                                                       tau_syn = dt); refused
                                                                       otherwise (see below)
Conv2d      Conv2d(weight, stride, padding, groups); bias as Affine    dilation 1 only
AvgPool2d   AvgPool2d(kernel, stride); without a neuron after it,      padding 0 only
            folded into the next synapse layer (:mod:`.fold`)
SumPool2d   SumPool2d(kernel, stride); folded as AvgPool2d             padding 0 only
Flatten     Flatten (a full flatten to 1-D)                            exact
CubaLIF     CubaLIF: d_c, d_v from tau_syn, tau_mem;                   decays snapped to the
            g = (1-d_c) w_in (1-d_v) r (spec flavor);                  chip's 2^-b grid (error
            threshold = v_threshold / g; bias = (1-d_v) v_leak / g     <= 2^-(b+1)); the rest
                                                                       exact
LIF         CubaLIF with d_c = 0; g = (1-d_v) r                        as CubaLIF
IF          CubaLIF with d_c = 0, d_v = 1; g = dt r                    exact
Delay       dropped when every delay is 0; refused otherwise           exact / refused
==========  =========================================================  ======================

Why an Affine bias is refused before a decaying current: NIR adds the bias to the neuron's
*input*, so it accumulates in the synaptic current, :math:`C_b[t] = b \sum_{k \le t} d_c^k`,
while Loihi adds its bias to the *voltage* every step. The two agree only in steady state
(:math:`b / (1 - d_c)`), not during the first :math:`\sim 1/(1-d_c)` steps, so rather than
approximate we refuse and say so. Loihi also resets to 0, so ``v_reset`` must be 0; and a layer
is one compartment profile, so ``tau_*``, ``r``, ``w_in`` and ``v_threshold`` must be equal
across a layer (``v_leak`` may vary: it becomes a per-neuron bias). Equal arrays collapse to
scalars.

Timing: our layers add one step of delay each (a spike hop on Loihi); NIR has no such delay,
so spike trains from a delay-free simulator (snnTorch, Norse) are shifted by one step per layer.
The NIR reference Euler integrator updates the voltage from the *previous* step's current,
snnTorch, Norse and Loihi from the current step's; we follow Loihi. Refractory periods are not
part of NIR: a neuron node's ``metadata["refractory_steps"]`` (written by our exporter) is
honoured, else the flavor's. An ``Input`` whose shape has a leading batch axis of 1 that its
successor does not expect (nirtorch writes ``[1, N]`` for Norse) loses that axis.

Every node that does not map is reported, by name and with the reason, in one
:class:`~snncompiler.errors.UnsupportedLayerError`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import networkx as nx
import nir
import numpy as np

from snncompiler.ir import graph as ir
from snncompiler.errors import ModelFormatError, UnsupportedLayerError
from snncompiler.frontends.fold import fold_bare_pools
from snncompiler.frontends.nir_neurons import (ApproximationWarning, Context, Unsupported, as_float_array,
                                               collapse, neuron_node, step_seconds)
from snncompiler.frontends.nir_options import DEFAULT_TARGET, FLAVORS, NirOptions
from snncompiler.safe_files import check_hdf5_sizes
from snncompiler.target import load_target

@dataclass(frozen=True)
class _Converted:
    """A converted node (None: dropped, edges rewired around it) and its pending input bias."""

    node: ir.Node | None
    bias: np.ndarray | None = None


_CONVERTERS: dict[type, Callable[[str, nir.NIRNode, Context], _Converted]] = {}
_REFUSED: dict[type, str] = {
    nir.LI: "a non-spiking leaky integrator: every layer on Loihi here spikes; use LIF or CubaLIF",
    nir.CubaLI: "a non-spiking leaky integrator: every layer on Loihi here spikes; use CubaLIF",
    nir.I: "a non-spiking integrator: every layer on Loihi here spikes; use IF",
    nir.Scale: "an elementwise scale has no synapse of its own: fold it into the weights before export",
    nir.Threshold: "a bare threshold without a membrane has no Loihi compartment: use IF or LIF",
    nir.Conv1d: "1-D convolutions are not supported: reshape to a Conv2d with a 1-pixel axis",
    nir.NIRGraph: "a subgraph (e.g. a recurrent RLeaky/RSynaptic layer): recurrent connections do "
                  "not map onto the feed-forward chain of layers this compiler places",
}


def _converts(*types: type):
    def register(fn):
        for t in types:
            _CONVERTERS[t] = fn
        return fn
    return register


def _pair(value, what: str) -> tuple[int, int]:
    arr = np.broadcast_to(np.asarray(value), (2,))
    if not np.all(arr == np.round(arr)):
        raise Unsupported(f"{what} {value} is not an integer pair")
    return int(arr[0]), int(arr[1])


@_converts(nir.CubaLIF)
def _convert_cuba_lif(name: str, node: nir.CubaLIF, ctx: Context) -> _Converted:
    return _Converted(neuron_node(name, node, ctx, tau_syn=node.tau_syn, tau_mem=node.tau_mem, w_in=node.w_in))


@_converts(nir.LIF)
def _convert_lif(name: str, node: nir.LIF, ctx: Context) -> _Converted:
    return _Converted(neuron_node(name, node, ctx, tau_syn=None, tau_mem=node.tau, w_in=1.0))


@_converts(nir.IF)
def _convert_if(name: str, node: nir.IF, ctx: Context) -> _Converted:
    return _Converted(neuron_node(name, node, ctx, tau_syn=None, tau_mem=None, w_in=1.0))


@_converts(nir.Input)
def _convert_input(name: str, node: nir.Input, ctx: Context) -> _Converted:
    shape = tuple(int(s) for s in np.atleast_1d(node.input_type["input"]))
    return _Converted(ir.Input(shape=shape))


@_converts(nir.Output)
def _convert_output(name: str, node: nir.Output, ctx: Context) -> _Converted:
    return _Converted(None)


def _weight(node, ndim: int) -> np.ndarray:
    weight = as_float_array(node.weight)
    if weight.ndim != ndim:
        raise Unsupported(f"weight has shape {weight.shape}, expected {ndim} dimensions")
    return weight


def _bias(value) -> np.ndarray | None:
    """A synapse bias, None when absent or all zero."""
    if value is None:
        return None
    arr = as_float_array(value)
    return arr if np.any(arr != 0) else None


@_converts(nir.Linear)
def _convert_linear(name: str, node: nir.Linear, ctx: Context) -> _Converted:
    return _Converted(ir.Linear(weight=_weight(node, 2)))


@_converts(nir.Affine)
def _convert_affine(name: str, node: nir.Affine, ctx: Context) -> _Converted:
    return _Converted(ir.Linear(weight=_weight(node, 2)), _bias(node.bias))


def _conv_padding(padding, kernel: tuple[int, int], stride: tuple[int, int]) -> tuple[int, int]:
    """Integer padding; NIR's ``"valid"`` is 0 and ``"same"`` is exact for odd kernels, stride 1."""
    if not isinstance(padding, str):
        return _pair(padding, "padding")
    if padding == "valid":
        return (0, 0)
    if padding == "same" and stride == (1, 1) and all(k % 2 for k in kernel):
        return ((kernel[0] - 1) // 2, (kernel[1] - 1) // 2)
    raise Unsupported(f"padding {padding!r} with kernel {kernel} and stride {stride} has no "
                       "symmetric integer padding; give the padding as integers")


@_converts(nir.Conv2d)
def _convert_conv2d(name: str, node: nir.Conv2d, ctx: Context) -> _Converted:
    weight = _weight(node, 4)
    if _pair(node.dilation, "dilation") != (1, 1):
        raise Unsupported(f"dilation {node.dilation} is not supported (only 1)")
    stride = _pair(node.stride, "stride")
    padding = _conv_padding(node.padding, weight.shape[2:], stride)
    bias = _bias(node.bias)
    conv = ir.Conv2d(weight=weight, stride=stride, padding=padding, groups=int(np.asarray(node.groups)))
    return _Converted(conv, None if bias is None else bias.reshape(-1, 1, 1))


@_converts(nir.AvgPool2d, nir.SumPool2d)
def _convert_pool(name: str, node, ctx: Context) -> _Converted:
    if _pair(node.padding, "padding") != (0, 0):
        raise Unsupported(f"padding {node.padding} is not supported for pooling (only 0)")
    cls = ir.AvgPool2d if isinstance(node, nir.AvgPool2d) else ir.SumPool2d
    return _Converted(cls(kernel=_pair(node.kernel_size, "kernel_size"), stride=_pair(node.stride, "stride")))


@_converts(nir.Flatten)
def _convert_flatten(name: str, node: nir.Flatten, ctx: Context) -> _Converted:
    out = node.output_type.get("output") if node.output_type else None
    if out is not None and len(np.atleast_1d(out)) == 1:
        return _Converted(ir.Flatten())
    if out is None and int(node.start_dim) == 0 and int(node.end_dim) == -1:
        return _Converted(ir.Flatten())
    raise Unsupported(f"start_dim={node.start_dim}, end_dim={node.end_dim} keeps more than one axis "
                       "(NIR shapes exclude the batch axis); only a full flatten to 1-D is supported: "
                       "re-export with start_dim=0")


@_converts(nir.Delay)
def _convert_delay(name: str, node: nir.Delay, ctx: Context) -> _Converted:
    if np.all(as_float_array(node.delay) == 0):
        return _Converted(None)
    raise Unsupported("non-zero delays are not supported: the graph has no synaptic delays "
                       "(each layer already adds one step); remove the Delay or make it 0")


def _convert_node(name: str, node: nir.NIRNode, ctx: Context) -> _Converted:
    converter = _CONVERTERS.get(type(node))
    if converter is None:
        reason = _REFUSED.get(type(node), "no Loihi mapping for this node type")
        raise Unsupported(reason)
    return converter(name, node, ctx)


def _rewire(nir_graph: nir.NIRGraph, converted: dict[str, _Converted]) -> list[tuple[str, str]]:
    """Our edges: NIR's, with every dropped node (Output, zero Delay) bypassed."""
    g = nx.DiGraph()
    g.add_nodes_from(nir_graph.nodes)
    g.add_edges_from((str(a), str(b)) for a, b in nir_graph.edges)
    for name, conv in converted.items():
        if conv.node is None:
            g.add_edges_from((p, s) for p in g.predecessors(name) for s in g.successors(name))
            g.remove_node(name)
    return [(a, b) for a, b in g.edges if a in converted and b in converted]


def _attach_biases(nir_graph: nir.NIRGraph, nodes: dict[str, ir.Node], converted: dict[str, _Converted],
                   edges: list[tuple[str, str]], problems: list[str]) -> None:
    """Move each synapse bias onto the neuron after it, where that is exact (module docstring)."""
    for name, conv in converted.items():
        if conv.bias is None:
            continue
        label = f"{name} ({type(nir_graph.nodes[name]).__name__})"
        succs = [b for a, b in edges if a == name]
        target = nodes.get(succs[0]) if len(succs) == 1 else None
        if not isinstance(target, ir.CubaLIF):
            problems.append(f"{label}: its bias needs a neuron directly after it")
        elif target.current_decay != 0:
            problems.append(f"{label}: a bias on the synapse feeds the decaying synaptic current of "
                            f"{succs[0]} (current decay {target.current_decay:.6g}), while Loihi adds "
                            "bias to the voltage; they agree only in steady state. Fix: export the "
                            "bias as the neuron's v_leak (Linear + CubaLIF), use a LIF neuron, or "
                            "train without a bias")
        else:
            nodes[succs[0]] = replace(target, bias=collapse(as_float_array(target.bias) + conv.bias))


def _drop_batch_axis(nir_graph: nir.NIRGraph, nodes: dict[str, ir.Node], edges: list[tuple[str, str]]) -> None:
    """An Input of shape ``(1, *s)`` feeding a node that expects ``s`` takes shape ``s``."""
    for name, node in list(nodes.items()):
        if not isinstance(node, ir.Input) or len(node.shape) < 2 or node.shape[0] != 1:
            continue
        expected = [getattr(nir_graph.nodes[b], "input_type", None) or {} for a, b in edges if a == name]
        shapes = [tuple(int(v) for v in np.atleast_1d(t.get("input", ()))) for t in expected]
        if shapes and all(shape == tuple(node.shape[1:]) for shape in shapes):
            nodes[name] = ir.Input(shape=tuple(node.shape[1:]))


def graph_from_nir(nir_graph: nir.NIRGraph, options: NirOptions | None = None, *,
                   target: str = DEFAULT_TARGET) -> ir.Graph:
    """Convert a NIR graph to our graph (mapping and its exactness: module docstring).

    Parameters
    ----------
    nir_graph
        The NIR graph, e.g. from ``nir.read``.
    options
        Time step, exporter flavor and discretization (:class:`NirOptions`).
    target
        The target whose decay registers define the grid the decays are snapped to.

    Raises
    ------
    UnsupportedLayerError
        Every node without an exact mapping, each with its name and the reason.
    ConfigError
        No time step, or time steps that disagree.

    Warns
    -----
    ApproximationWarning
        Decays moved onto the chip's grid, each with the error.
    """
    options = options or NirOptions()
    ctx = Context(step_seconds(nir_graph.metadata, options.dt_s, options.flavor), options.discretization,
                  load_target(target).chip.registers, FLAVORS[options.flavor])
    converted: dict[str, _Converted] = {}
    problems: list[str] = []
    for name, node in nir_graph.nodes.items():
        try:
            converted[str(name)] = _convert_node(str(name), node, ctx)
        except Unsupported as exc:
            problems.append(f"{name} ({type(node).__name__}): {exc}")
    edges = _rewire(nir_graph, converted)
    nodes = {name: conv.node for name, conv in converted.items() if conv.node is not None}
    _drop_batch_axis(nir_graph, nodes, edges)
    _attach_biases(nir_graph, nodes, converted, edges, problems)
    if problems:
        raise UnsupportedLayerError("the NIR graph has nodes that do not map onto Loihi", problems)
    if ctx.snapped:
        warnings.warn("NIR decays moved onto Loihi's decay grid:\n  " + "\n  ".join(ctx.snapped),
                      ApproximationWarning, stacklevel=2)
    graph = fold_bare_pools(ir.Graph(nodes=nodes, edges=edges))
    graph.validate()
    return graph


def read_nir(path, options: NirOptions | None = None, *, target: str = DEFAULT_TARGET) -> ir.Graph:
    """Read a ``.nir`` file into our graph (see :func:`graph_from_nir` for the options).

    NIR's own type check is off: Norse's files (nirtorch) give the Input a batch axis its
    successor lacks, which it rejects; our graph's shape check names every real mismatch.

    Raises
    ------
    ModelFormatError
        The file is missing, not a regular file, declares datasets over
        :data:`~snncompiler.safe_files.MAX_ARRAY_BYTES` or is not a NIR file ``nir.read`` can load.
    """
    path = Path(path)
    check_hdf5_sizes(path, "NIR file", ModelFormatError)  # declared sizes, before nir.read reads them
    try:
        nir_graph = nir.read(path, type_check=False)  # our Graph.validate checks shapes, naming each
    except Exception as exc:  # nir.read raises assorted errors (OSError, KeyError, AssertionError)
        raise ModelFormatError(f"{path} is not a NIR file nir.read can load: {type(exc).__name__}: {exc}",
                               ["write it with nir.write(path, graph)"]) from exc
    return graph_from_nir(nir_graph, options, target=target)

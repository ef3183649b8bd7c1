r"""Write our :class:`~snncompiler.ir.graph.Graph` as a NIR graph that ``nir.read`` and our own
:func:`~snncompiler.frontends.nir_import.read_nir` load back to the same graph.

Each neuron is written in the forward-Euler convention our importer reads by default, with the
time step in the graph's ``metadata["dt"]``. For a neuron with decays :math:`d_c, d_v`,
threshold :math:`\theta` and bias :math:`b`:

.. math::
    \tau_{syn} = \frac{dt}{1 - d_c}, \quad \tau_{mem} = \frac{dt}{1 - d_v}, \quad
    w_{in} = \frac{1}{1 - d_c}, \quad r = \frac{1}{1 - d_v}, \quad
    v_{threshold} = \theta, \quad v_{leak} = \frac{b}{1 - d_v}

so that the per-step gain :math:`(1-d_c) w_{in} (1-d_v) r` is 1 (the same choice snnTorch's
exporter makes, ``r = tau_mem / dt``, ``w_in = tau_syn / dt``). A neuron without voltage leak
(:math:`d_v = 1`) and without current (:math:`d_c = 0`) is an ``IF`` with :math:`r = 1/dt`;
with :math:`d_v = 1` but a current decay NIR has no node (CubaLIF's :math:`\tau_{mem}` would be
infinite) and the export is refused, as is an IF with a bias. Synapses are written bias-free
(``Linear``; ``Conv2d`` with a zero bias): our bias lives on the neuron, as ``v_leak``.

Loihi's refractory period has no NIR field: it goes in the neuron node's
``metadata["refractory_steps"]`` when it is not 1; our importer honours it, other NIR consumers
ignore it (and then run the neuron without refractory period).
"""

from __future__ import annotations

from pathlib import Path

import nir
import numpy as np

from snncompiler.ir import graph as ir
from snncompiler.errors import UnsupportedLayerError
from snncompiler.frontends.nir_options import DEFAULT_DT_S
from snncompiler.frontends.nir_neurons import REFRACTORY_KEY
from snncompiler.safe_files import write_file_atomically


def _full(value, shape: tuple[int, ...]) -> np.ndarray:
    """A per-neuron parameter array of the layer's shape (NIR infers shapes from them)."""
    return np.broadcast_to(np.asarray(value, dtype=np.float64), shape).copy()


def _neuron_to_nir(name: str, neuron: ir.CubaLIF, shape: tuple[int, ...], dt_s: float) -> nir.NIRNode:
    """The NIR neuron node for one of ours (equations: module docstring)."""
    dc, dv = float(neuron.current_decay), float(neuron.voltage_decay)
    metadata = {} if neuron.refractory_steps == 1 else {REFRACTORY_KEY: int(neuron.refractory_steps)}
    has_bias = np.any(np.asarray(neuron.bias) != 0)
    if not (0 <= dc < 1 and 0 < dv <= 1):
        raise ValueError(f"decays d_c = {dc}, d_v = {dv} must lie in [0, 1) and (0, 1]")
    if dv == 1:
        if dc != 0 or has_bias:
            raise ValueError("a neuron without voltage leak (d_v = 1) has a NIR node (IF) only without "
                             "current decay and without bias; NIR's CubaLIF would need tau_mem = inf")
        return nir.IF(r=_full(1.0 / dt_s, shape), v_threshold=_full(neuron.threshold, shape),
                      v_reset=_full(0.0, shape), metadata=metadata)
    return nir.CubaLIF(tau_syn=_full(dt_s / (1 - dc), shape), tau_mem=_full(dt_s / (1 - dv), shape),
                       r=_full(1 / (1 - dv), shape), v_leak=_full(np.asarray(neuron.bias) / (1 - dv), shape),
                       v_threshold=_full(neuron.threshold, shape), v_reset=_full(0.0, shape),
                       w_in=_full(1 / (1 - dc), shape), metadata=metadata)


def _node_to_nir(name: str, node: ir.Node, in_shape, out_shape, dt_s: float) -> nir.NIRNode:
    if isinstance(node, ir.Input):
        return nir.Input(input_type=np.array(node.shape))
    if getattr(node, "delay", None) is not None and np.any(node.delay):
        raise ValueError("per-synapse delays have no NIR node (nir.Delay delays a whole signal, one "
                         "delay per neuron); export the network without delays or run it with snnc simulate")
    if isinstance(node, ir.Linear):
        return nir.Linear(weight=np.asarray(node.weight, np.float64))
    if isinstance(node, ir.Conv2d):
        weight = np.asarray(node.weight, np.float64)
        return nir.Conv2d(input_shape=tuple(in_shape[1:]), weight=weight, stride=node.stride,
                          padding=node.padding, dilation=(1, 1), groups=node.groups,
                          bias=np.zeros(weight.shape[0]))
    if isinstance(node, (ir.AvgPool2d, ir.SumPool2d)):
        cls = nir.AvgPool2d if isinstance(node, ir.AvgPool2d) else nir.SumPool2d
        return cls(kernel_size=np.array(node.kernel), stride=np.array(node.stride), padding=np.array([0, 0]))
    if isinstance(node, ir.Flatten):
        return nir.Flatten(input_type={"input": np.array(in_shape)}, start_dim=0, end_dim=-1)
    if isinstance(node, ir.CubaLIF):
        return _neuron_to_nir(name, node, out_shape, dt_s)
    raise ValueError(f"no NIR node for {type(node).__name__}")


def graph_to_nir(graph: ir.Graph, *, dt_s: float = DEFAULT_DT_S) -> nir.NIRGraph:
    """Our graph as a NIR graph (one ``Output`` after every leaf), ``metadata["dt"] = dt_s``.

    Raises
    ------
    UnsupportedLayerError
        Every node NIR cannot express exactly (see the module docstring), all at once.
    """
    graph.validate()
    shapes = graph.infer_shapes()
    nodes: dict[str, nir.NIRNode] = {}
    problems = []
    for name in graph.order():
        pred = graph.predecessor(name)
        try:
            nodes[name] = _node_to_nir(name, graph.nodes[name], shapes.get(pred), shapes[name], dt_s)
        except ValueError as exc:
            problems.append(f"{name} ({type(graph.nodes[name]).__name__}): {exc}")
    if problems:
        raise UnsupportedLayerError("the graph has nodes NIR cannot express exactly", problems)
    edges = list(graph.edges)
    sources = {a for a, _ in edges}
    for leaf in [n for n in graph.order() if n not in sources and not isinstance(graph.nodes[n], ir.Input)]:
        out_name = "output" if "output" not in nodes else f"output_{leaf}"
        nodes[out_name] = nir.Output(output_type=np.array(shapes[leaf]))
        edges.append((leaf, out_name))
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata={"dt": float(dt_s)})


def write_nir(graph: ir.Graph, path, *, dt_s: float = DEFAULT_DT_S) -> Path:
    """Write ``graph`` to ``path`` with ``nir.write`` (see :func:`graph_to_nir`), atomically and
    exactly at ``path``; returns the path."""
    nir_graph = graph_to_nir(graph, dt_s=dt_s)
    return write_file_atomically(path, "the NIR file", lambda handle: nir.write(handle, nir_graph))

r"""Fold pooling layers that have no neuron after them into the next synapse layer.

snnTorch and Norse conv nets usually read ``Conv -> LIF -> AvgPool -> Flatten -> Linear -> LIF``:
the pool is a linear map on the spikes, not a layer of neurons. On Loihi every synapse layer
ends in compartments, and a pool followed by a synapse layer is one linear map, so the pool is
folded into that layer's weights exactly (a composition of linear maps, no rounding). With
pool kernel :math:`k`, stride :math:`s` and uniform weight :math:`w_0` (:math:`1/(k_0 k_1)`
average, 1 sum):

Pool then Linear (through a Flatten), over the pool's ``(C, H, W)`` input:

.. math:: W'[o, c, s_0 i + a, s_1 j + b] \mathrel{+}= w_0\, W[o, c, i, j], \quad a < k_0,\ b < k_1

Pool then Conv2d (kernel :math:`K`, stride :math:`S`, padding :math:`P`, per axis): since
:math:`y[o] = \sum_b W[b] \sum_a w_0\, x[s (S o + b - P) + a]`,

.. math:: W'[s b + a] \mathrel{+}= w_0\, W[b]: \ \text{kernel } s (K - 1) + k,
          \ \text{stride } s S, \ \text{padding } s P

exact when :math:`P = 0` or when the pool tiles the axis (:math:`s H_{pooled} = H`), so that the
conv's padded rows of the pooled map are padded rows of the input; otherwise the pool is left
in place and the graph is refused as before (a pool needs a neuron after it). Pools in a row
fold one after the other, from the last.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from snncompiler.ir import graph as ir

_POOLS = (ir.AvgPool2d, ir.SumPool2d)


def _pool_weight(pool: ir.AvgPool2d | ir.SumPool2d) -> float:
    return 1.0 / (pool.kernel[0] * pool.kernel[1]) if isinstance(pool, ir.AvgPool2d) else 1.0


def _spread(weight: np.ndarray, pool, out_hw: tuple[int, int]) -> np.ndarray:
    r"""``W'`` with ``W'[..., s_0 i + a, s_1 j + b] += w_0 W[..., i, j]`` on a grid of ``out_hw``."""
    (kh, kw), (sh, sw) = pool.kernel, pool.stride
    hp, wp = weight.shape[-2:]
    out = np.zeros((*weight.shape[:-2], *out_hw))
    for a in range(kh):
        for b in range(kw):
            out[..., a:a + sh * (hp - 1) + 1:sh, b:b + sw * (wp - 1) + 1:sw] += _pool_weight(pool) * weight
    return out


def _into_linear(pool, in_shape: tuple[int, ...], linear: ir.Linear) -> ir.Linear:
    channels, h, w = in_shape
    _, hp, wp = pool.output_shape(in_shape)
    weight = np.asarray(linear.weight, np.float64).reshape(-1, channels, hp, wp)
    return ir.Linear(weight=_spread(weight, pool, (h, w)).reshape(weight.shape[0], -1))


def _into_conv(pool, in_shape: tuple[int, ...], conv: ir.Conv2d) -> ir.Conv2d | None:
    """The composed conv, or None where the conv's padding would read rows the pool dropped."""
    pooled = pool.output_shape(in_shape)
    for axis in (0, 1):
        if conv.padding[axis] and pool.stride[axis] * pooled[axis + 1] != in_shape[axis + 1]:
            return None
    weight = np.asarray(conv.weight, np.float64)
    (kh, kw), (sh, sw) = weight.shape[2:], pool.stride
    size = (sh * (kh - 1) + pool.kernel[0], sw * (kw - 1) + pool.kernel[1])
    return ir.Conv2d(weight=_spread(weight, pool, size), stride=(sh * conv.stride[0], sw * conv.stride[1]),
                     padding=(sh * conv.padding[0], sw * conv.padding[1]), groups=conv.groups)


def _next_synapse(graph: ir.Graph, name: str) -> str | None:
    """The node after ``name`` past any Flatten, when it is a Linear or Conv2d."""
    successors = [b for a, b in graph.edges if a == name]
    while len(successors) == 1 and isinstance(graph.nodes[successors[0]], ir.Flatten):
        successors = [b for a, b in graph.edges if a == successors[0]]
    if len(successors) == 1 and isinstance(graph.nodes[successors[0]], (ir.Linear, ir.Conv2d)):
        return successors[0]
    return None


def fold_bare_pools(graph: ir.Graph) -> ir.Graph:
    """``graph`` with every pool that feeds a synapse layer directly folded into it (module docstring).

    The synapse keeps its name; the pool's edges are rewired around it. Pools that cannot be
    folded stay (``Graph.spiking_layers`` then names them).
    """
    graph.validate()
    for name in reversed(graph.order()):
        pool = graph.nodes[name]
        target = _next_synapse(graph, name) if isinstance(pool, _POOLS) else None
        if target is None:
            continue
        in_shape = graph.infer_shapes()[graph.predecessor(name)]
        synapse = graph.nodes[target]
        folded = (_into_linear(pool, in_shape, synapse) if isinstance(synapse, ir.Linear)
                  else _into_conv(pool, in_shape, synapse))
        if folded is None:
            continue
        pred = graph.predecessor(name)
        succ = next(b for a, b in graph.edges if a == name)
        nodes = {n: (folded if n == target else node) for n, node in graph.nodes.items() if n != name}
        edges = [(a, b) for a, b in graph.edges if name not in (a, b)] + [(pred, succ)]
        graph = replace(graph, nodes=nodes, edges=edges)
    return graph

r"""How one layer's synapses are laid out on the cores its tiles occupy.

A layer is cut by a :class:`Tiling` into tiles (a grid of channel x row x column blocks of
its output; a dense layer is a ``(N, 1, 1)`` grid of neuron blocks). Inside a tile of
``tc`` channels, ``th`` rows and ``tw`` columns, output neuron ``(o, i, j)`` is compartment

.. math:: k = ((i - r_0)\, t_w + (j - q_0))\, t_c + (o - c_0).

Every source neuron with a synapse into a tile enters it through one input axon carrying
``(list, base)``; a synapse list is stored once per core and shared by every axon whose
synapses match it up to the base (weight sharing). For a convolution the list of input
pixel ``(c, y, x)`` depends only on ``c``'s weights and on which kernel rows and columns
land inside the tile ("signatures"), and its base is
``((i_min - r_0) t_w + (j_min - q_0)) t_c + (o_{lo} - c_0)``. A base must not exceed
``axon_compartment_base_max = B``: the axons of one list are grouped into windows
``(base - base_min) // (B + 1)`` and one copy of the list, shifted by the window start, is
stored per window. Axons with the same ``(list, base)`` are merged into one axon (the
inputs of a pooling window). A dense layer's lists are private (one per source neuron and
tile, base 0).

Memory per list (run-of-``R`` formula, :func:`snncompiler.costs.list_words`): dense
storage splits the list's offsets at every gap, each consecutive segment costing
``list_words(n, b)``; sparse storage costs ``list_words(n, b + index_bits)``; the cheaper is
used. A dense layer's list is either its span from first to last non-zero weight (zeros
stored, dense) or its non-zero weights (sparse).
"""

from __future__ import annotations

import numpy as np

from snncompiler.ir.partitioning import AxonLayout
from snncompiler.ir.qgraph import QuantizedLayer


def grid_shape(layer: QuantizedLayer) -> tuple[int, int, int]:
    """The ``(C, H, W)`` grid a layer is tiled over (``(N, 1, 1)`` for dense)."""
    if layer.kind == "dense":
        return (layer.n_neurons, 1, 1)
    return tuple(layer.out_shape)  # type: ignore[return-value]


def _count_groups(combined: np.ndarray, span: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lex_groups` of one key below ``span`` by counting, :math:`O(n + span)`: a
    key's group id is the number of smaller keys present."""
    present = np.zeros(span, dtype=bool)
    present[combined] = True
    rank = np.cumsum(present, dtype=np.int64) - 1
    ids = rank[combined]
    first = np.full(int(rank[-1]) + 1, combined.size, dtype=np.int64)
    np.minimum.at(first, ids, np.arange(combined.size, dtype=np.int64))
    return ids, first


def _combined(keys: tuple[np.ndarray, ...]) -> tuple[np.ndarray, int] | None:
    """Non-negative keys as one int64 key in lexicographic order (first key most
    significant) and its span, or ``None`` when the spans multiply to :math:`2^{62}` or more."""
    spans = [int(k.max()) + 1 if k.size else 1 for k in keys]
    if np.prod([float(x) for x in spans]) >= 2.0**62:
        return None
    combined = np.zeros(keys[0].size, dtype=np.int64)
    for k, span in zip(keys, spans):
        combined = combined * span + k
    return combined, int(np.prod([float(x) for x in spans]))


def lex_groups(*keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group ids of rows of equal non-negative keys (ids in lexicographic order) and the
    first index of each group."""
    if keys[0].size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    one = _combined(keys)
    if one is not None:
        combined, span = one
        if span <= 4 * combined.size:
            return _count_groups(combined, span)
        order = np.argsort(combined, kind="stable")
        ks = combined[order]
        diff = np.concatenate(([True], ks[1:] != ks[:-1]))
    else:
        order = np.lexsort(keys[::-1])
        diff = np.zeros(order.size, dtype=bool)
        diff[0] = True
        for k in keys:
            ks = k[order]
            diff[1:] |= ks[1:] != ks[:-1]
    ids = np.empty(order.size, dtype=np.int64)
    ids[order] = np.cumsum(diff) - 1
    return ids, order[diff]


def lex_order(*keys: np.ndarray) -> np.ndarray:
    """``np.lexsort(keys[::-1])`` of non-negative integer keys (the first key most
    significant), as one stable argsort of their combined key where it fits int64."""
    one = _combined(keys)
    return np.lexsort(keys[::-1]) if one is None else np.argsort(one[0], kind="stable")


def unique_pairs(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(stack([a, b], 1), axis=0, return_inverse=True)`` of integer columns, by
    one combined 1-d key (much faster than sorting rows)."""
    a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
    if a.size == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    a_lo, b_lo = int(a.min()), int(b.min())
    span = int(b.max()) - b_lo + 1
    keys, inverse = np.unique((a - a_lo) * span + (b - b_lo), return_inverse=True)
    return np.stack([keys // span + a_lo, keys % span + b_lo], axis=1), inverse.ravel()


def build_layout(entry_pre: np.ndarray, entry_tile: np.ndarray, entry_pattern: np.ndarray,
                 entry_base: np.ndarray, pattern_words: np.ndarray, n_tiles: int,
                 base_max: int, patterns: object) -> AxonLayout:
    """Merge entries into axons, group axons into windowed list copies (module docstring)."""
    group, first = lex_groups(entry_tile, entry_pattern)
    base_min = np.full(first.size, np.iinfo(np.int64).max)
    np.minimum.at(base_min, group, entry_base)
    window = (entry_base - base_min[group]) // (base_max + 1)
    shift = base_min[group] + window * (base_max + 1)
    list_id, list_first = lex_groups(entry_tile, entry_pattern, window)
    axon_id, axon_first = lex_groups(entry_tile, entry_pattern, entry_base)
    return AxonLayout(
        n_tiles=n_tiles, entry_pre=entry_pre, entry_axon=axon_id,
        axon_tile=entry_tile[axon_first], axon_list=list_id[axon_first],
        axon_base=(entry_base - shift)[axon_first],
        list_tile=entry_tile[list_first], list_pattern=entry_pattern[list_first],
        list_shift=shift[list_first], list_words=pattern_words[entry_pattern[list_first]],
        patterns=patterns)

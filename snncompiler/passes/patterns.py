r"""Synapse patterns of conv and dense layers: which list each source uses in each tile.

See :mod:`snncompiler.passes.layout` for the compartment layout and the list sharing.

Convolution (stride ``s``, padding ``p``, kernel ``k``), per dimension: input row ``y``
reaches the output rows ``i`` of a row block ``[r_0, r_1)`` with tap
``a = y + p - i s \in [0, k)``, i.e. ``n_r`` consecutive rows from ``i_{lo}`` with taps
``a_0, a_0 - s, ...``. The row signature is ``(n_r, a_0)`` (just ``n_r`` when the weights do
not depend on the kernel row, as in pooling); likewise for columns. The channel signature of
input channel ``c`` in a channel block is the content of the weights it reaches
``W[o_{lo}:o_{hi}, c - g c_g]`` and of their delays (one signature for all channels of a
pool). A pattern is
``(channel sig, row sig, col sig, t_w, t_c)`` and holds the synapses

.. math:: \text{offset} = (d_i t_w + d_j) t_c + d_o, \qquad
          W[o_{lo} + d_o,\ c_l,\ a_0 - d_i s_0,\ b_0 - d_j s_1]

for ``d_i < n_r, d_j < n_c, d_o < n_o`` (zero weights included, so every tile shares them).

Dense: the list of source ``x`` in neuron block ``[n_0, n_1)`` is the column
``W[n_0:n_1, x]``, stored as its span of non-zeros (dense) or its non-zeros (sparse).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.costs import SynapseFormat
from snncompiler.errors import GraphError
from snncompiler.ir.partitioning import AxonLayout, Tiling
from snncompiler.ir.qgraph import QuantizedLayer
from snncompiler.ir.tables import FORMAT_DENSE, FORMAT_SPARSE, expand_ranges
from snncompiler.passes.layout import build_layout, lex_groups


def _dim_signatures(size_in: int, lo: int, hi: int, kernel: int, stride: int, pad: int,
                    uniform: bool) -> tuple[np.ndarray, ...]:
    """Per input index reaching output block ``[lo, hi)``: ``(index, sig, base, n, tap0)``."""
    y = np.arange(size_in, dtype=np.int64)
    i_lo = np.maximum(lo, -((kernel - 1 - y - pad) // stride))
    i_hi = np.minimum(hi - 1, (y + pad) // stride)
    n = i_hi - i_lo + 1
    tap0 = y + pad - i_lo * stride
    keep = n > 0
    sig = n * (kernel + 1) + np.where(uniform, 0, tap0)
    return y[keep], sig[keep], (i_lo - lo)[keep], n[keep], tap0[keep]


@dataclass(frozen=True, eq=False)
class ConvPatterns:
    """Per pattern, the geometry needed to write its synapses (module docstring)."""

    o_lo: np.ndarray
    n_o: np.ndarray
    c_local: np.ndarray
    n_r: np.ndarray
    a0: np.ndarray
    n_c: np.ndarray
    b0: np.ndarray
    t_w: np.ndarray
    t_c: np.ndarray


def _channel_entries(layer: QuantizedLayer, c0: int, c1: int, sig_ids: dict) -> tuple[np.ndarray, ...]:
    """Per input channel reaching channel block ``[c0, c1)``: ``(c, sig, o_lo, n_o, c_local)``."""
    c_out, ci_g = layer.weight.shape[:2]
    co_g = c_out // layer.groups
    rows = []
    for c in range(layer.in_shape[0]):
        g = c // ci_g
        lo, hi = max(c0, g * co_g), min(c1, (g + 1) * co_g)
        if hi <= lo:
            continue
        c_local = c - g * ci_g
        key = (hi - lo, layer.weight[lo:hi, c_local].tobytes(),
               None if layer.delay is None else layer.delay[lo:hi, c_local].tobytes())
        rows.append((c, sig_ids.setdefault(key, len(sig_ids)), lo, hi - lo, c_local))
    return tuple(np.array(col, dtype=np.int64) for col in zip(*rows))


def _stack(blocks: list[tuple[np.ndarray, ...]]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate per-block entry tables; return them and each block's first row."""
    starts = np.cumsum([0] + [b[0].size for b in blocks])
    return np.stack([np.concatenate(col) for col in zip(*blocks)]), starts


@dataclass(frozen=True, eq=False)
class TileCosts:
    """What a tiling costs, without its layout: per tile its input axons and synapse words,
    per source neuron the output axons it needs (one per tile it feeds), and the
    ``(source, tile)`` entries in all (input axons before merging)."""

    tile_axons: np.ndarray
    tile_words: np.ndarray
    source_fanout: np.ndarray
    n_entries: int

    @classmethod
    def of_layout(cls, layout: AxonLayout, n_sources: int) -> TileCosts:
        return cls(layout.tile_axons(), layout.tile_words(), layout.fanout(n_sources),
                   int(layout.entry_pre.size))


@dataclass(frozen=True, eq=False)
class _ConvBlocks:
    """Per dimension of a conv tiling, the entry table of every block, stacked
    (:func:`_channel_entries`, :func:`_dim_signatures`), and each block's first row."""

    chans: np.ndarray
    c_start: np.ndarray
    rows: np.ndarray
    r_start: np.ndarray
    cols: np.ndarray
    q_start: np.ndarray

    @classmethod
    def of(cls, layer: QuantizedLayer, tiling: Tiling) -> _ConvBlocks:
        _, h_in, w_in = layer.in_shape
        kh, kw = layer.weight.shape[2:]
        uniform_rows = uniform_cols = True
        for w in (layer.weight,) if layer.delay is None else (layer.weight, layer.delay):
            uniform_rows &= bool(np.all(w == w[:, :, :1, :]))
            uniform_cols &= bool(np.all(w == w[:, :, :, :1]))
        ce, re, qe = tiling.channel_edges, tiling.row_edges, tiling.col_edges
        sig_ids: dict = {}
        chans, c_start = _stack([_channel_entries(layer, ce[b], ce[b + 1], sig_ids) for b in range(len(ce) - 1)])
        rows, r_start = _stack([_dim_signatures(h_in, re[b], re[b + 1], kh, layer.stride[0],
                                                layer.padding[0], uniform_rows) for b in range(len(re) - 1)])
        cols, q_start = _stack([_dim_signatures(w_in, qe[b], qe[b + 1], kw, layer.stride[1],
                                                layer.padding[1], uniform_cols) for b in range(len(qe) - 1)])
        return cls(chans, c_start, rows, r_start, cols, q_start)

    def classes(self, tiling: Tiling) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Per dimension ``(class of every block, first block of every class)``: blocks of one
        class give their tiles the same axons and lists. A block's class is the content of
        what its entries contribute to a tile's patterns and bases: channel blocks
        ``(t_c, sig, o_lo - c_0)``, row blocks ``(sig, base)``, column blocks ``(t_w, sig, base)``."""
        def group(keys: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
            ids: dict[bytes, int] = {}
            of = np.array([ids.setdefault(k, len(ids)) for k in keys], dtype=np.int64)
            return of, np.unique(of, return_index=True)[1]

        ce = np.asarray(tiling.channel_edges)
        chans = [(np.array([ce[b + 1] - ce[b]]), self.chans[1, lo:hi], self.chans[2, lo:hi] - ce[b])
                 for b, (lo, hi) in enumerate(zip(self.c_start[:-1], self.c_start[1:]))]
        rows = [(self.rows[1, lo:hi], self.rows[2, lo:hi]) for lo, hi in zip(self.r_start[:-1], self.r_start[1:])]
        qe = np.asarray(tiling.col_edges)
        cols = [(np.array([qe[b + 1] - qe[b]]), self.cols[1, lo:hi], self.cols[2, lo:hi])
                for b, (lo, hi) in enumerate(zip(self.q_start[:-1], self.q_start[1:]))]
        return tuple(group([b"|".join(np.asarray(a, np.int64).tobytes() for a in key) for key in dim])
                     for dim in (chans, rows, cols))


def _tile_entries(blocks: _ConvBlocks, cb: np.ndarray, rb: np.ndarray,
                  qb: np.ndarray) -> tuple[np.ndarray, ...]:
    """Every (tile, channel entry, row entry, column entry) of the tiles whose blocks are
    ``(cb, rb, qb)``, tile by tile and in ``(channel, row, column)`` order inside a tile:
    a tile takes the product of its blocks' entry ranges ``[start[b], start[b + 1])``."""
    n_c, n_r, n_q = (np.diff(start) for start in (blocks.c_start, blocks.r_start, blocks.q_start))
    per_rq = n_r[rb] * n_q[qb]
    count = n_c[cb] * per_rq
    tile_of = np.repeat(np.arange(count.size, dtype=np.int64), count)
    f = np.arange(tile_of.size, dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    f_rq, width = f % per_rq[tile_of], n_q[qb][tile_of]
    return (tile_of, blocks.c_start[cb][tile_of] + f // per_rq[tile_of],
            blocks.r_start[rb][tile_of] + f_rq // width, blocks.q_start[qb][tile_of] + f_rq % width)


def _conv_tiles_layout(layer: QuantizedLayer, tiling: Tiling, blocks: _ConvBlocks, cb: np.ndarray,
                       rb: np.ndarray, qb: np.ndarray, fmt: SynapseFormat, base_max: int) -> AxonLayout:
    """The :class:`AxonLayout` of the tiles whose blocks are ``(cb, rb, qb)`` (tile ``t`` of
    the layout is the ``t``-th of them)."""
    _, h_in, w_in = layer.in_shape
    kh, kw = layer.weight.shape[2:]
    chans, rows, cols = blocks.chans, blocks.rows, blocks.cols
    tile_of, kc, kr, kq = _tile_entries(blocks, cb, rb, qb)
    if tile_of.size == 0:
        raise GraphError(f"layer {layer.name} ({layer.op}): every kernel tap falls in the padding "
                         f"(input {tuple(layer.in_shape)}, kernel {kh}x{kw}, stride "
                         f"{tuple(layer.stride)}, padding {tuple(layer.padding)}), so no input reaches it",
                         ["make the padding smaller than the kernel, or the input larger"])
    c0 = np.asarray(tiling.channel_edges)[cb][tile_of]
    t_w = np.diff(tiling.col_edges)[qb][tile_of]
    t_c = np.diff(tiling.channel_edges)[cb][tile_of]
    pre = (chans[0, kc] * h_in + rows[0, kr]) * w_in + cols[0, kq]
    base = (rows[2, kr] * t_w + cols[2, kq]) * t_c + chans[2, kc] - c0
    tshape = t_w * (layer.out_shape[0] + 1) + t_c
    pattern, first = lex_groups(chans[1, kc], rows[1, kr], cols[1, kq], tshape)
    t_w, t_c = tshape[first] // (layer.out_shape[0] + 1), tshape[first] % (layer.out_shape[0] + 1)
    c, r, q = kc[first], kr[first], kq[first]
    patterns = ConvPatterns(o_lo=chans[2, c], n_o=chans[3, c], c_local=chans[4, c], n_r=rows[3, r],
                            a0=rows[4, r], n_c=cols[3, q], b0=cols[4, q], t_w=t_w, t_c=t_c)
    ptr, offset, _, _ = conv_synapses(layer, patterns, np.arange(first.size))
    _, words = fmt.best_storage(ptr, offset)
    return build_layout(pre, tile_of, pattern, base, words, cb.size, base_max, patterns)


def conv_layout(layer: QuantizedLayer, tiling: Tiling, fmt: SynapseFormat, base_max: int) -> AxonLayout:
    """The :class:`AxonLayout` of a conv layer under ``tiling`` (weight-shared lists)."""
    cb, rb, qb = (axis.ravel() for axis in np.indices(tiling.grid))
    return _conv_tiles_layout(layer, tiling, _ConvBlocks.of(layer, tiling), cb, rb, qb, fmt, base_max)


def conv_tile_costs(layer: QuantizedLayer, tiling: Tiling, fmt: SynapseFormat, base_max: int) -> TileCosts:
    r""":class:`TileCosts` of a conv layer under ``tiling``, equal to those of
    :func:`conv_layout` but from one tile per combination of block classes
    (:meth:`_ConvBlocks.classes`; a regular grid has a handful per dimension). Every tile feeds
    on the product of its blocks' entries, so a source pixel ``(c, y, x)`` feeds
    :math:`f_c(c) f_r(y) f_q(x)` tiles (``f``: how many blocks of that dimension it enters),
    and the entries number :math:`E_c E_r E_q`."""
    blocks = _ConvBlocks.of(layer, tiling)
    (c_of, c_rep), (r_of, r_rep), (q_of, q_rep) = blocks.classes(tiling)
    c_cls, r_cls, q_cls = np.indices((c_rep.size, r_rep.size, q_rep.size)).reshape(3, -1)
    reps = _conv_tiles_layout(layer, tiling, blocks, c_rep[c_cls], r_rep[r_cls], q_rep[q_cls], fmt, base_max)
    cb, rb, qb = (axis.ravel() for axis in np.indices(tiling.grid))
    rep_of_tile = (c_of[cb] * r_rep.size + r_of[rb]) * q_rep.size + q_of[qb]
    c_in, h_in, w_in = layer.in_shape
    f_c, f_r, f_q = (np.bincount(table[0], minlength=size).astype(np.int64)
                     for table, size in ((blocks.chans, c_in), (blocks.rows, h_in), (blocks.cols, w_in)))
    return TileCosts(tile_axons=reps.tile_axons()[rep_of_tile], tile_words=reps.tile_words()[rep_of_tile],
                     source_fanout=(f_c[:, None, None] * f_r[None, :, None] * f_q[None, None, :]).ravel(),
                     n_entries=blocks.chans.shape[1] * blocks.rows.shape[1] * blocks.cols.shape[1])


def conv_synapses(layer: QuantizedLayer, patterns: ConvPatterns,
                  ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(ptr, offset, weight, delay)`` of the given conv patterns (module docstring)."""
    g = {k: getattr(patterns, k)[ids] for k in ConvPatterns.__dataclass_fields__}
    sizes = g["n_r"] * g["n_c"] * g["n_o"]
    ptr = np.concatenate(([0], np.cumsum(sizes))).astype(np.int64)
    owner = np.repeat(np.arange(ids.size), sizes)
    f = np.arange(ptr[-1], dtype=np.int64) - ptr[owner]
    rep = {k: v[owner] for k, v in g.items()}
    d_o = f % rep["n_o"]
    d_j = (f // rep["n_o"]) % rep["n_c"]
    d_i = f // (rep["n_o"] * rep["n_c"])
    offset = (d_i * rep["t_w"] + d_j) * rep["t_c"] + d_o
    index = (rep["o_lo"] + d_o, rep["c_local"], rep["a0"] - d_i * layer.stride[0],
             rep["b0"] - d_j * layer.stride[1])
    return ptr, offset, layer.weight[index].astype(np.int64), layer.delays_of(index)


@dataclass(frozen=True, eq=False)
class DensePatterns:
    """Per pattern (= per entry): tile, source neuron, first offset, span, storage."""

    tile: np.ndarray
    pre: np.ndarray
    first: np.ndarray
    span: np.ndarray
    storage: np.ndarray


def dense_layout(layer: QuantizedLayer, tiling: Tiling, fmt: SynapseFormat, base_max: int) -> AxonLayout:
    """The :class:`AxonLayout` of a dense layer under ``tiling`` (private lists)."""
    edges = tiling.channel_edges
    parts = []
    for tile in range(tiling.n_tiles):
        nonzero = layer.weight[edges[tile]:edges[tile + 1]] != 0
        m = nonzero.shape[0]
        pre = np.flatnonzero(nonzero.any(axis=0))
        nz = nonzero[:, pre]
        first = np.argmax(nz, axis=0)
        span = m - np.argmax(nz[::-1], axis=0) - first
        dense = fmt.words(span, FORMAT_DENSE)
        sparse = fmt.words(nz.sum(axis=0), FORMAT_SPARSE)
        storage = np.where(sparse < dense, FORMAT_SPARSE, FORMAT_DENSE)
        parts.append((np.full(pre.size, tile), pre, first, span, storage, np.minimum(dense, sparse)))
    tile_of, pre, first, span, storage, words = (np.concatenate(col).astype(np.int64) for col in zip(*parts))
    patterns = DensePatterns(tile_of, pre, first, span, storage)
    ids = np.arange(pre.size, dtype=np.int64)
    return build_layout(pre, tile_of, ids, np.zeros(pre.size, np.int64), words, tiling.n_tiles,
                        base_max, patterns)


def dense_synapses(layer: QuantizedLayer, tiling: Tiling, patterns: DensePatterns,
                   ids: np.ndarray) -> tuple[np.ndarray, ...]:
    """CSR ``(ptr, offset, weight, delay, storage)`` of the given dense patterns."""
    edges = np.asarray(tiling.channel_edges, np.int64)
    first, span, storage = patterns.first[ids], patterns.span[ids], patterns.storage[ids]
    owner = np.repeat(np.arange(ids.size), span)
    offset = expand_ranges(first, span)
    row = edges[patterns.tile[ids]][owner] + offset
    index = (row, patterns.pre[ids][owner])
    weight, delay = layer.weight[index].astype(np.int64), layer.delays_of(index)
    keep = (storage[owner] == FORMAT_DENSE) | (weight != 0)
    counts = np.bincount(owner[keep], minlength=ids.size)
    ptr = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    return ptr, offset[keep], weight[keep], delay[keep], storage

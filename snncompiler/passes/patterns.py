r"""Synapse patterns of conv and dense layers: which list each source uses in each tile.

See :mod:`snncompiler.passes.layout` for the compartment layout and the list sharing.

Convolution (stride ``s``, padding ``p``, kernel ``k``), per dimension: input row ``y``
reaches the output rows ``i`` of a row block ``[r_0, r_1)`` with tap
``a = y + p - i s \in [0, k)``, i.e. ``n_r`` consecutive rows from ``i_{lo}`` with taps
``a_0, a_0 - s, ...``. The row signature is ``(n_r, a_0)`` (just ``n_r`` when the weights do
not depend on the kernel row, as in pooling); likewise for columns. The channel signature of
input channel ``c`` in a channel block is the content of the weights it reaches
``W[o_{lo}:o_{hi}, c - g c_g]`` (one signature for all channels of a pool). A pattern is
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
        key = (hi - lo, layer.weight[lo:hi, c_local].tobytes())
        rows.append((c, sig_ids.setdefault(key, len(sig_ids)), lo, hi - lo, c_local))
    return tuple(np.array(col, dtype=np.int64) for col in zip(*rows))


def _stack(blocks: list[tuple[np.ndarray, ...]]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate per-block entry tables; return them and each block's first row."""
    starts = np.cumsum([0] + [b[0].size for b in blocks])
    return np.stack([np.concatenate(col) for col in zip(*blocks)]), starts


def conv_layout(layer: QuantizedLayer, tiling: Tiling, fmt: SynapseFormat, base_max: int) -> AxonLayout:
    """The :class:`AxonLayout` of a conv layer under ``tiling`` (weight-shared lists)."""
    c_in, h_in, w_in = layer.in_shape
    kh, kw = layer.weight.shape[2:]
    w = layer.weight
    uniform_rows = bool(np.all(w == w[:, :, :1, :]))
    uniform_cols = bool(np.all(w == w[:, :, :, :1]))
    n_cb, n_rb, n_qb = tiling.grid
    ce, re, qe = tiling.channel_edges, tiling.row_edges, tiling.col_edges
    sig_ids: dict = {}
    chans, c_start = _stack([_channel_entries(layer, ce[b], ce[b + 1], sig_ids) for b in range(n_cb)])
    rows, r_start = _stack([_dim_signatures(h_in, re[b], re[b + 1], kh, layer.stride[0],
                                            layer.padding[0], uniform_rows) for b in range(n_rb)])
    cols, q_start = _stack([_dim_signatures(w_in, qe[b], qe[b + 1], kw, layer.stride[1],
                                            layer.padding[1], uniform_cols) for b in range(n_qb)])
    parts = []
    for tile in range(tiling.n_tiles):
        cb, rb, qb = tile // (n_rb * n_qb), (tile // n_qb) % n_rb, tile % n_qb
        kc = np.arange(c_start[cb], c_start[cb + 1])
        kr = np.arange(r_start[rb], r_start[rb + 1])
        kq = np.arange(q_start[qb], q_start[qb + 1])
        if not (kc.size and kr.size and kq.size):
            continue
        t_w, t_c = qe[qb + 1] - qe[qb], ce[cb + 1] - ce[cb]
        shape = (kc.size, kr.size, kq.size)
        pre = (chans[0, kc][:, None, None] * h_in + rows[0, kr][None, :, None]) * w_in + cols[0, kq]
        base = ((rows[2, kr][None, :, None] * t_w + cols[2, kq]) * t_c
                + (chans[2, kc] - ce[cb])[:, None, None])
        parts.append((pre.ravel(), np.full(pre.size, tile),
                      np.broadcast_to(kc[:, None, None], shape).ravel(),
                      np.broadcast_to(kr[None, :, None], shape).ravel(),
                      np.broadcast_to(kq[None, None, :], shape).ravel(),
                      np.full(pre.size, t_w * (layer.out_shape[0] + 1) + t_c), base.ravel()))
    if not parts:
        raise GraphError(f"layer {layer.name} ({layer.op}): every kernel tap falls in the padding "
                         f"(input {tuple(layer.in_shape)}, kernel {kh}x{kw}, stride "
                         f"{tuple(layer.stride)}, padding {tuple(layer.padding)}), so no input reaches it",
                         ["make the padding smaller than the kernel, or the input larger"])
    pre, tile_of, kc, kr, kq, tshape, base = (np.concatenate(col) for col in zip(*parts))
    pattern, first = lex_groups(chans[1, kc], rows[1, kr], cols[1, kq], tshape)
    t_w, t_c = tshape[first] // (layer.out_shape[0] + 1), tshape[first] % (layer.out_shape[0] + 1)
    c, r, q = kc[first], kr[first], kq[first]
    patterns = ConvPatterns(o_lo=chans[2, c], n_o=chans[3, c], c_local=chans[4, c], n_r=rows[3, r],
                            a0=rows[4, r], n_c=cols[3, q], b0=cols[4, q], t_w=t_w, t_c=t_c)
    ptr, offset, _ = conv_synapses(layer, patterns, np.arange(first.size))
    _, words = fmt.best_storage(ptr, offset)
    return build_layout(pre, tile_of, pattern, base, words, tiling.n_tiles, base_max, patterns)


def conv_synapses(layer: QuantizedLayer, patterns: ConvPatterns,
                  ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(ptr, offset, weight)`` of the given conv patterns (module docstring)."""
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
    weight = layer.weight[rep["o_lo"] + d_o, rep["c_local"],
                          rep["a0"] - d_i * layer.stride[0], rep["b0"] - d_j * layer.stride[1]]
    return ptr, offset, weight.astype(np.int64)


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
                   ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(ptr, offset, weight, storage)`` of the given dense patterns."""
    edges = np.asarray(tiling.channel_edges, np.int64)
    first, span, storage = patterns.first[ids], patterns.span[ids], patterns.storage[ids]
    owner = np.repeat(np.arange(ids.size), span)
    offset = expand_ranges(first, span)
    row = edges[patterns.tile[ids]][owner] + offset
    weight = layer.weight[row, patterns.pre[ids][owner]].astype(np.int64)
    keep = (storage[owner] == FORMAT_DENSE) | (weight != 0)
    counts = np.bincount(owner[keep], minlength=ids.size)
    ptr = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    return ptr, offset[keep], weight[keep], storage

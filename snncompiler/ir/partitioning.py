r"""The partition stage's product: layers cut into tiles ("pieces") packed onto virtual cores.

A layer is cut by a :class:`Tiling` into tiles (a grid of channel x row x column blocks of
its output; a dense layer is a ``(N, 1, 1)`` grid of neuron blocks). Its synapses on those
tiles are laid out as an :class:`AxonLayout` (input axons, synapse lists and their costs;
see :mod:`snncompiler.passes.layout` for how it is made). Each tile is one :class:`Piece`,
placed whole on one virtual core; :class:`CoreUsage` records per core its pieces and
``(used, limit)`` of every resource in :data:`RESOURCES`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Additive per-core resources, in this order in usage arrays.
ADDITIVE = ("compartments", "input_axons", "output_axons", "synapse_words")
#: Every per-core resource checked.
RESOURCES = ADDITIVE + ("compartment_profiles", "threshold_profiles")


@dataclass(frozen=True)
class Tiling:
    """A grid over a layer's output ``(C, H, W)``: block edges per dimension.

    ``channel_edges = (0, c_1, ..., C)`` and likewise rows and columns; tile ``t`` is
    ``(cb, rb, qb)`` in C order over the blocks. A dense layer of ``N`` neurons is the grid
    ``(N, 1, 1)``.
    """

    channel_edges: tuple[int, ...]
    row_edges: tuple[int, ...]
    col_edges: tuple[int, ...]

    @property
    def grid(self) -> tuple[int, int, int]:
        return (len(self.channel_edges) - 1, len(self.row_edges) - 1, len(self.col_edges) - 1)

    @property
    def n_tiles(self) -> int:
        a, b, c = self.grid
        return a * b * c

    def block(self, tile: int) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
        """``((c0, c1), (r0, r1), (q0, q1))`` of a tile."""
        _, n_r, n_q = self.grid
        cb, rb, qb = tile // (n_r * n_q), (tile // n_q) % n_r, tile % n_q
        ce, re, qe = self.channel_edges, self.row_edges, self.col_edges
        return (ce[cb], ce[cb + 1]), (re[rb], re[rb + 1]), (qe[qb], qe[qb + 1])

    def tile_sizes(self) -> np.ndarray:
        """Compartments of every tile."""
        c, r, q = (np.diff(e) for e in (self.channel_edges, self.row_edges, self.col_edges))
        return (c[:, None, None] * r[None, :, None] * q[None, None, :]).ravel().astype(np.int64)

    def tile_of_neurons(self) -> np.ndarray:
        """Tile of every flat neuron of the grid ``(C, H, W)``."""
        c, r, q = (np.searchsorted(np.asarray(e), np.arange(e[-1]), side="right") - 1
                   for e in (self.channel_edges, self.row_edges, self.col_edges))
        n_r, n_q = len(self.row_edges) - 1, len(self.col_edges) - 1
        return ((c[:, None, None] * n_r + r[None, :, None]) * n_q + q[None, None, :]).ravel()

    def refinements(self, shape: tuple[int, int, int]) -> list[Tiling]:
        """The grids with one dimension's block count doubled (capped at its size)."""
        out = []
        for dim, edges in enumerate((self.channel_edges, self.row_edges, self.col_edges)):
            n = len(edges) - 1
            if n < shape[dim]:
                new = [self.channel_edges, self.row_edges, self.col_edges]
                new[dim] = even_edges(shape[dim], min(2 * n, shape[dim]))
                out.append(Tiling(*new))
        return out

    def compartment_of_neurons(self) -> np.ndarray:
        """Compartment of every flat neuron of the grid in its tile, ``k`` of
        :mod:`snncompiler.passes.layout`: ``((i - r_0) t_w + (j - q_0)) t_c + (o - c_0)``."""
        local, size = [], []
        for edges in (self.channel_edges, self.row_edges, self.col_edges):
            e = np.asarray(edges, np.int64)
            block = np.searchsorted(e, np.arange(e[-1]), side="right") - 1
            local.append(np.arange(e[-1]) - e[block])
            size.append(np.diff(e)[block])
        (o, t_c), (i, _), (j, t_w) = zip(local, size)
        k = (i[None, :, None] * t_w[None, None, :] + j[None, None, :]) * t_c[:, None, None] + o[:, None, None]
        return k.ravel().astype(np.int64)

    def neurons_by_compartment(self) -> tuple[np.ndarray, np.ndarray]:
        """``(neurons, start)``: flat neuron indices tile by tile in compartment order; tile
        ``t``'s are ``neurons[start[t]:start[t + 1]]``."""
        start = np.concatenate(([0], np.cumsum(self.tile_sizes()))).astype(np.int64)
        neurons = np.empty(int(start[-1]), dtype=np.int64)
        neurons[start[self.tile_of_neurons()] + self.compartment_of_neurons()] = np.arange(neurons.size)
        return neurons, start


def even_edges(size: int, n_blocks: int) -> tuple[int, ...]:
    """Block edges cutting ``size`` into ``n_blocks`` blocks of near-equal size."""
    return tuple(int(e) for e in np.linspace(0, size, n_blocks + 1).round().astype(np.int64))


@dataclass(frozen=True, eq=False)
class AxonLayout:
    """One layer's input axons and synapse lists on its tiles (see module docstring).

    Entries are ``(pre, tile)`` pairs: one per source neuron and tile it has synapses in.

    Attributes
    ----------
    entry_pre, entry_axon
        Per entry: the source neuron and the layer-wide axon id it enters through.
    axon_tile, axon_list, axon_base
        Per axon (sorted by tile): its tile, layer-wide list id and (window-relative) base.
    list_tile, list_pattern, list_shift, list_words
        Per list (sorted by tile): its tile, pattern, the offset shift of its window copy
        and its cost in words.
    patterns
        What the layer kind needs to write a pattern's synapses
        (:class:`~snncompiler.passes.patterns.ConvPatterns` or ``DensePatterns``).
    """

    n_tiles: int
    entry_pre: np.ndarray
    entry_axon: np.ndarray
    axon_tile: np.ndarray
    axon_list: np.ndarray
    axon_base: np.ndarray
    list_tile: np.ndarray
    list_pattern: np.ndarray
    list_shift: np.ndarray
    list_words: np.ndarray
    patterns: object

    def tile_axons(self) -> np.ndarray:
        return np.bincount(self.axon_tile, minlength=self.n_tiles).astype(np.int64)

    def axons_of(self, tile: int) -> np.ndarray:
        """Ids of a tile's axons (``axon_tile`` is sorted: a binary search, not a scan)."""
        return np.arange(*np.searchsorted(self.axon_tile, [tile, tile + 1]), dtype=np.int64)

    def lists_of(self, tile: int) -> np.ndarray:
        """Ids of a tile's lists (``list_tile`` is sorted)."""
        return np.arange(*np.searchsorted(self.list_tile, [tile, tile + 1]), dtype=np.int64)

    def tile_words(self) -> np.ndarray:
        return np.bincount(self.list_tile, self.list_words, self.n_tiles).astype(np.int64)

    def fanout(self, n_sources: int) -> np.ndarray:
        """Output axons each source neuron needs into this layer (one per tile it feeds)."""
        return np.bincount(self.entry_pre, minlength=n_sources).astype(np.int64)


@dataclass(frozen=True)
class Piece:
    """One tile of one layer, placed whole on one core.

    ``channels``/``rows``/``cols`` are half-open ranges of the layer's output grid (a dense
    layer: ``channels`` is the neuron range, rows and cols ``(0, 1)``). ``usage`` holds the
    :data:`ADDITIVE` resources it takes; ``binding`` the resource it fills most.
    """

    piece_id: int
    layer: str
    layer_index: int
    tile: int
    channels: tuple[int, int]
    rows: tuple[int, int]
    cols: tuple[int, int]
    usage: tuple[int, ...]
    compartment_profile: int
    """The layer's compartment profile id (layers with equal registers share one)."""
    threshold_profile: int
    """The layer's threshold profile id (layers with equal ``vthMant`` share one)."""
    binding: str

    @property
    def n_compartments(self) -> int:
        return self.usage[0]

    def describe(self, kind: str) -> str:
        """Human-readable tile, e.g. ``ch 0:16 rows 0:8 cols 0:32`` or ``neurons 0:52``."""
        if kind == "dense":
            return f"neurons {self.channels[0]}:{self.channels[1]}"
        (c0, c1), (r0, r1), (q0, q1) = self.channels, self.rows, self.cols
        return f"ch {c0}:{c1} rows {r0}:{r1} cols {q0}:{q1}"


@dataclass(frozen=True, eq=False)
class LayerPartition:
    """How one layer is cut: its tiling, axon layout, pieces and binding constraint."""

    name: str
    kind: str
    source: str
    tiling: Tiling
    layout: AxonLayout
    pieces: tuple[int, ...]
    binding: str
    fanout: np.ndarray
    """Output axons each of the layer's neurons needs (into all its consumers)."""


@dataclass(frozen=True)
class CoreUsage:
    """One (virtual) core: its pieces, in compartment order, and ``(used, limit)`` per resource."""

    index: int
    pieces: tuple[int, ...]
    usage: dict[str, tuple[int, int]]


@dataclass(frozen=True)
class LowerBound:
    """Per resource: ``(total, per-core limit, cores needed)``; ``cores`` is their max."""

    per_resource: dict[str, tuple[int, int, int]]
    cores: int
    binding: str


@dataclass(frozen=True, eq=False)
class Partitioning:
    """The partition stage's result: layer pieces packed onto virtual cores ``0..n-1``."""

    target_name: str
    limits: dict[str, int]
    layers: tuple[LayerPartition, ...]
    pieces: tuple[Piece, ...]
    cores: tuple[CoreUsage, ...]
    lower_bound: LowerBound

    @property
    def n_cores(self) -> int:
        return len(self.cores)

    def piece_core(self) -> np.ndarray:
        """Virtual core of every piece."""
        out = np.full(len(self.pieces), -1, dtype=np.int64)
        for core in self.cores:
            out[list(core.pieces)] = core.index
        return out

    def layer(self, name: str) -> LayerPartition:
        return next(lp for lp in self.layers if lp.name == name)

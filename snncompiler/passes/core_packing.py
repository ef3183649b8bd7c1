"""Packing layer pieces onto cores: multi-resource first-fit decreasing, traffic-aware.

Also the piece-level traffic graph (routes between pieces) that packing and placement use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from snncompiler.ir.partitioning import ADDITIVE
from snncompiler.passes.layout import unique_pairs

if TYPE_CHECKING:
    from snncompiler.ir.partitioning import LayerPartition, Piece


def pack_pieces(usage: np.ndarray, profile: np.ndarray, threshold: np.ndarray,
                limits: dict[str, int], traffic: np.ndarray | None = None) -> list[list[int]]:
    """First-fit decreasing of pieces onto cores on every resource at once.

    ``usage`` is ``(n_pieces, 4)`` of the :data:`ADDITIVE` resources; ``profile`` and
    ``threshold`` the profile ids of each piece. Pieces are taken in decreasing order of
    their largest fraction of a limit and go to the first core where all of them fit; given
    ``traffic`` (rows ``(piece_a, piece_b, routes)``), to the fitting core holding the most
    routes to the piece instead (first fit when none has any), so connected pieces share
    cores and chips.
    """
    limit = np.array([limits[r] for r in ADDITIVE], dtype=np.int64)
    n = usage.shape[0]
    order = np.lexsort((np.arange(n), -(usage / limit).sum(axis=1), -(usage / limit).max(axis=1)))
    neighbours = _neighbours(n, traffic)
    used = np.zeros((n, len(ADDITIVE)), dtype=np.int64)
    has_profile = np.zeros((n, int(profile.max(initial=0)) + 1), dtype=bool)
    has_threshold = np.zeros((n, int(threshold.max(initial=0)) + 1), dtype=bool)
    n_profiles = np.zeros(n, dtype=np.int64)
    n_thresholds = np.zeros(n, dtype=np.int64)
    core_of = np.full(n, -1, dtype=np.int64)
    # A core with less room on some resource than every piece needs there can take no piece:
    # it is dropped from the search, which then scans only the cores still open (ascending).
    least = usage.min(axis=0) if n else np.zeros(len(ADDITIVE), dtype=np.int64)

    def _fits(candidates: np.ndarray, piece: int) -> np.ndarray:
        """Which ``candidates`` have room for ``piece`` on every resource and profile table."""
        return (np.all(used[candidates] <= limit - usage[piece], axis=1)
                & (has_profile[candidates, profile[piece]]
                   | (n_profiles[candidates] < limits["compartment_profiles"]))
                & (has_threshold[candidates, threshold[piece]]
                   | (n_thresholds[candidates] < limits["threshold_profiles"])))

    open_cores = np.zeros(0, dtype=np.int64)
    cores: list[list[int]] = []
    # Consecutive pieces alike in usage and profiles (a layer's equal tiles) fit the same
    # cores, except the one that just took a piece: that one is re-checked, not all.
    alike, fitting = None, open_cores
    for piece in order:
        key = (usage[piece].tobytes(), profile[piece], threshold[piece])
        if key != alike:
            alike = key
            fitting = open_cores[_fits(open_cores, piece)]
        core = _pick_core(fitting, piece, neighbours, core_of, len(cores))
        if core == len(cores):
            cores.append([])
            open_cores = np.append(open_cores, core)
        cores[core].append(int(piece))
        core_of[piece] = core
        used[core] += usage[piece]
        n_profiles[core] += not has_profile[core, profile[piece]]
        n_thresholds[core] += not has_threshold[core, threshold[piece]]
        has_profile[core, profile[piece]] = True
        has_threshold[core, threshold[piece]] = True
        if np.any(limit - used[core] < least):
            open_cores = open_cores[open_cores != core]
            fitting = fitting[fitting != core]
        elif not _fits(np.array([core]), piece)[0]:
            fitting = fitting[fitting != core]
        elif fitting.size == 0 or fitting[-1] < core:
            fitting = np.append(fitting, core)
    return cores


def _neighbours(n: int, traffic: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """CSR over pieces of ``(other piece, routes)`` in both directions."""
    if traffic is None or traffic.size == 0:
        return None
    a = np.concatenate([traffic[:, 0], traffic[:, 1]])
    b = np.concatenate([traffic[:, 1], traffic[:, 0]])
    w = np.concatenate([traffic[:, 2], traffic[:, 2]])
    order = np.argsort(a, kind="stable")
    ptr = np.concatenate(([0], np.cumsum(np.bincount(a, minlength=n))))
    return ptr, b[order], w[order]


def _pick_core(fitting: np.ndarray, piece: int, neighbours, core_of: np.ndarray, n_cores: int) -> int:
    """Of the ``fitting`` cores (ascending), the one with most routes to ``piece``, the lowest
    on a tie; the first when none has any; a new core (``n_cores``) when none fits."""
    if fitting.size == 0:
        return n_cores
    if neighbours is not None:
        ptr, other, weight = neighbours
        cores = core_of[other[ptr[piece]:ptr[piece + 1]]]
        where = np.searchsorted(fitting, cores)
        mine = (cores >= 0) & (fitting[np.minimum(where, fitting.size - 1)] == cores)
        if np.any(mine):
            score = np.bincount(where[mine], weight[ptr[piece]:ptr[piece + 1]][mine], fitting.size)
            if score.max() > 0:
                return int(fitting[np.argmax(score)])
    return int(fitting[0])


def piece_traffic(pieces: list[Piece] | tuple[Piece, ...],
                  layer_parts: list[LayerPartition] | tuple[LayerPartition, ...],
                  activity: dict[str, np.ndarray] | None = None) -> np.ndarray:
    r"""Traffic between pieces as rows ``(src_piece, dst_piece, weight)``: one route per
    (source neuron, consumer tile) entry whose source neuron sits on a core.

    Without ``activity`` a route weighs 1 (``weight`` counts routes); with it, a route of
    source neuron :math:`i` of layer :math:`l` weighs ``activity[l][i]`` (its spike count:
    every spike travels every route once), so ``weight`` counts spikes sent.
    """
    tile_piece = []
    for lp in layer_parts:
        table = np.full(lp.tiling.n_tiles, -1, dtype=np.int64)
        for p in lp.pieces:
            table[pieces[p].tile] = p
        tile_piece.append(table)
    index = {lp.name: i for i, lp in enumerate(layer_parts)}
    rows, weights = [], []
    for i, lp in enumerate(layer_parts):
        if lp.source not in index:
            continue
        s = index[lp.source]
        src = tile_piece[s][layer_parts[s].tiling.tile_of_neurons()[lp.layout.entry_pre]]
        dst = tile_piece[i][lp.layout.axon_tile[lp.layout.entry_axon]]
        rows.append(np.stack([src, dst], axis=1))
        weights.append(np.ones(src.size, np.int64) if activity is None
                       else np.asarray(activity[lp.source], np.int64)[lp.layout.entry_pre])
    if not rows:
        return np.zeros((0, 3), dtype=np.int64)
    rows = np.concatenate(rows)
    pairs, inverse = unique_pairs(rows[:, 0], rows[:, 1])
    weight = np.bincount(inverse, np.concatenate(weights), pairs.shape[0])
    return np.concatenate([pairs, weight.astype(np.int64)[:, None]], axis=1).astype(np.int64)

"""Core packing (passes/core_packing.py) against a plain first-fit that scans every core."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.ir.partitioning import ADDITIVE
from snncompiler.passes.core_packing import _neighbours, pack_pieces

LIMITS = {"compartments": 1024, "input_axons": 4096, "output_axons": 4096, "synapse_words": 16384,
          "compartment_profiles": 3, "threshold_profiles": 2}


def _most_routes(fits, piece, neighbours, core_of):
    """The fitting core with most routes to ``piece``, the lowest on a tie (first fit on
    none, a new core when none fits), by a score over every core."""
    if not fits.any():
        return fits.size
    if neighbours is not None:
        ptr, other, weight = neighbours
        cores = core_of[other[ptr[piece]:ptr[piece + 1]]]
        placed = cores >= 0
        score = np.where(fits, np.bincount(cores[placed], weight[ptr[piece]:ptr[piece + 1]][placed], fits.size), -1)
        if score.max() > 0:
            return int(np.argmax(score))
    return int(np.flatnonzero(fits)[0])


def _scan_every_core(usage, profile, threshold, limits, traffic):
    """The packing without the open-core shortcut: every core is tested for every piece."""
    limit = np.array([limits[r] for r in ADDITIVE], dtype=np.int64)
    n = usage.shape[0]
    order = np.lexsort((np.arange(n), -(usage / limit).sum(axis=1), -(usage / limit).max(axis=1)))
    neighbours = _neighbours(n, traffic)
    used = np.zeros((n, len(ADDITIVE)), dtype=np.int64)
    has_profile = np.zeros((n, int(profile.max()) + 1), dtype=bool)
    has_threshold = np.zeros((n, int(threshold.max()) + 1), dtype=bool)
    core_of = np.full(n, -1, dtype=np.int64)
    cores = []
    for piece in order:
        k = len(cores)
        fits = np.all(used[:k] + usage[piece] <= limit, axis=1)
        fits &= has_profile[:k, profile[piece]] | (has_profile[:k].sum(axis=1) < limits["compartment_profiles"])
        fits &= has_threshold[:k, threshold[piece]] | (has_threshold[:k].sum(axis=1) < limits["threshold_profiles"])
        core = _most_routes(fits, piece, neighbours, core_of)
        if core == k:
            cores.append([])
        cores[core].append(int(piece))
        core_of[piece] = core
        used[core] += usage[piece]
        has_profile[core, profile[piece]] = True
        has_threshold[core, threshold[piece]] = True
    return cores


@pytest.mark.parametrize("seed", range(6))
def test_packing_equals_the_scan_of_every_core(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 300))
    limit = np.array([LIMITS[r] for r in ADDITIVE])
    # Mixed sizes: big tiles that nearly fill a core and small ones that fill the gaps.
    share = np.where(rng.random((n, 1)) < 0.5, rng.uniform(0.5, 0.95, (n, 1)), rng.uniform(0.01, 0.3, (n, 1)))
    usage = (share * rng.uniform(0.3, 1.0, (n, len(ADDITIVE))) * limit).astype(np.int64)
    usage[rng.random(n) < 0.2, 2] = 0  # some pieces send nothing
    profile, threshold = rng.integers(0, 5, n), rng.integers(0, 3, n)
    _check_against_the_scan(usage, profile, threshold, _random_traffic(rng, n, 3))


def _random_traffic(rng: np.random.Generator, n: int, per_piece: int) -> np.ndarray:
    """About ``per_piece * n`` random rows ``(piece_a, piece_b, routes)`` between pieces."""
    pairs = rng.integers(0, n, (per_piece * n, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    return np.column_stack([pairs, rng.integers(1, 50, len(pairs))])


def _check_against_the_scan(usage, profile, threshold, traffic) -> None:
    """Packing with and without ``traffic`` equals the scan of every core and packs each piece once."""
    for given in (None, traffic):
        packed = pack_pieces(usage, profile, threshold, LIMITS, given)
        assert packed == _scan_every_core(usage, profile, threshold, LIMITS, given)
        assert sorted(p for core in packed for p in core) == list(range(usage.shape[0]))


@pytest.mark.parametrize("seed", range(6))
def test_packing_of_equal_tiles_equals_the_scan_of_every_core(seed):
    """Runs of equal pieces (a layer's tiles), where the packer re-checks only the core that
    took the last piece: big tiles that leave room for halves, and halves that fill it."""
    rng = np.random.default_rng(100 + seed)
    limit = np.array([LIMITS[r] for r in ADDITIVE])
    kinds = (rng.uniform(0.05, 0.6, (4, 1)) * rng.uniform(0.5, 1.0, (4, len(ADDITIVE))) * limit).astype(np.int64)
    kinds = np.concatenate([kinds, kinds // 2])
    kind = np.repeat(np.arange(len(kinds)), rng.integers(5, 60, len(kinds)))
    n = kind.size
    usage = kinds[kind]
    profile = rng.integers(0, 5, len(kinds))[kind]
    threshold = np.where(rng.random(n) < 0.1, rng.integers(0, 3, n), rng.integers(0, 3, len(kinds))[kind])
    _check_against_the_scan(usage, profile, threshold, _random_traffic(rng, n, 2))

r"""Choosing how to cut one layer into tiles: candidate grids, their exact usage, a score.

Candidate tilings are grids of near-equal blocks (powers-of-two splits per dimension for
conv, ``k`` neuron blocks for dense) whose tiles fit one core on every resource. Each is
evaluated exactly (:mod:`snncompiler.passes.patterns`); the one taking the fewest
core-equivalents wins:

.. math:: \text{score} = \sum_{\text{tiles}} \max_r \frac{u_r}{\ell_r}
          + \frac{\sum_{\text{sources}} \text{axons into the layer}}{\ell_{out}}
          + 10^{-3} n_{\text{tiles}}

(the second term charges a layer for the output axons it makes its sources spend when they
sit on cores; the last breaks ties towards fewer, fuller tiles). All limits come from
``target.chip.core``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.costs import SynapseFormat
from snncompiler.errors import ResourceLimitError
from snncompiler.ir.partitioning import ADDITIVE, AxonLayout, Tiling, even_edges
from snncompiler.ir.qgraph import QuantizedGraph, QuantizedLayer
from snncompiler.passes.layout import grid_shape
from snncompiler.passes.patterns import TileCosts, conv_layout, conv_tile_costs, dense_layout
from snncompiler.target import Target

#: Score charged per tile, so that of two equally full tilings the one with fewer, fuller
#: tiles wins.
_TILE_COST = 1e-3


def core_limits(target: Target) -> dict[str, int]:
    """Per-core limit of every resource in :data:`RESOURCES`, from the target."""
    core = target.chip.core
    return {"compartments": core.compartments, "input_axons": core.input_axons,
            "output_axons": core.output_axons, "synapse_words": core.synapse_memory_words,
            "compartment_profiles": core.compartment_profiles_max,
            "threshold_profiles": core.threshold_profiles_max}


def layer_layout(layer: QuantizedLayer, tiling: Tiling, target: Target) -> AxonLayout:
    """The axon layout of ``layer`` cut by ``tiling`` on ``target``."""
    fmt, base_max = SynapseFormat.of(target, layer.delay_bits), target.chip.core.axon_compartment_base_max
    build = dense_layout if layer.kind == "dense" else conv_layout
    return build(layer, tiling, fmt, base_max)


def _splits(size: int) -> list[int]:
    """Block counts tried for one dimension: powers of two up to ``size``, and ``size``."""
    counts, k = [], 1
    while k < size:
        counts.append(k)
        k *= 2
    return counts + [size]


def _entries_proxy(layer: QuantizedLayer, tiling: Tiling) -> int:
    """Source-tile pairs of a conv tiling, :math:`(\\sum n_c)(\\sum n_r)(\\sum n_q)`: the
    halo cost (input axons before merging, output axons the sources spend)."""
    c_out, ci_g, kh, kw = layer.weight.shape
    co_g = c_out // layer.groups
    ce = tiling.channel_edges
    n_c = sum(((ce[b + 1] - 1) // co_g - ce[b] // co_g + 1) * ci_g for b in range(len(ce) - 1))
    total = n_c
    for dim, (edges, k) in enumerate(((tiling.row_edges, kh), (tiling.col_edges, kw))):
        size, stride, pad = layer.in_shape[1 + dim], layer.stride[dim], layer.padding[dim]
        y = np.arange(size)
        lo_out = np.maximum(-((k - 1 - y - pad) // stride), 0)
        hi_out = np.minimum((y + pad) // stride, edges[-1] - 1)
        reach = lo_out <= hi_out  # input y feeds the blocks holding outputs lo_out..hi_out
        block = np.searchsorted(np.asarray(edges), np.stack([lo_out[reach], hi_out[reach]]), side="right")
        total *= int((block[1] - block[0] + 1).sum())
    return total


def candidate_tilings(layer: QuantizedLayer, cap: int, keep: int = 4) -> list[Tiling]:
    """Conv grids whose largest tile holds at most ``cap`` and more than ``cap / 2``
    compartments (or the largest such grids when none is that full): the ``keep`` with the
    least halo (:func:`_entries_proxy`) and the ``keep / 2`` with the fewest tiles."""
    c, h, w = grid_shape(layer)
    grids = []
    for kc in _splits(c):
        for kr in _splits(h):
            for kq in _splits(w):
                volume = -(-c // kc) * -(-h // kr) * -(-w // kq)
                if volume <= cap:
                    grids.append((volume, (kc, kr, kq)))
    floor = min(max(v for v, _ in grids), cap // 2 + 1)
    tilings = [Tiling(even_edges(c, kc), even_edges(h, kr), even_edges(w, kq))
               for v, (kc, kr, kq) in grids if v >= floor]
    least_halo = sorted(tilings, key=lambda t: (_entries_proxy(layer, t), t.n_tiles))[:keep]
    fullest = sorted(tilings, key=lambda t: (t.n_tiles, _entries_proxy(layer, t)))[:max(1, keep // 2)]
    return least_halo + [t for t in fullest if t not in least_halo]


@dataclass(frozen=True, eq=False)
class Fanout:
    """Output axons each neuron of a layer needs (one per consumer tile it feeds), and what
    fixes them: the ``(layer index, tiling)`` of every consumer."""

    counts: np.ndarray
    key: tuple[tuple[int, Tiling], ...]


@dataclass(frozen=True, eq=False)
class TilingChoice:
    tiling: Tiling
    costs: TileCosts
    usage: np.ndarray
    score: float


class TilingEvaluator:
    """Fanout-independent costs per ``(layer, tiling)``, cached; the layout itself is built
    only for the tilings asked for (:meth:`layout`): for conv layers the costs come without
    it (:func:`~snncompiler.passes.patterns.conv_tile_costs`)."""

    def __init__(self, qgraph: QuantizedGraph, target: Target) -> None:
        self.qgraph, self.target = qgraph, target
        self.limits = core_limits(target)
        self.limit = np.array([self.limits[r] for r in ADDITIVE], dtype=np.int64)
        self.cache: dict[tuple[int, Tiling], tuple[TileCosts, np.ndarray, np.ndarray, int]] = {}
        self._layouts: dict[tuple[int, Tiling], AxonLayout] = {}
        self._choices: dict[tuple, TilingChoice] = {}

    def layout(self, index: int, tiling: Tiling) -> AxonLayout:
        key = (index, tiling)
        if key not in self._layouts:
            self._layouts[key] = layer_layout(self.qgraph.layers[index], tiling, self.target)
        return self._layouts[key]

    def _costs(self, index: int, tiling: Tiling) -> TileCosts:
        layer = self.qgraph.layers[index]
        if layer.kind == "dense":
            return TileCosts.of_layout(self.layout(index, tiling), self.qgraph.source_size(layer))
        core = self.target.chip.core
        return conv_tile_costs(layer, tiling, SynapseFormat.of(self.target, layer.delay_bits),
                               core.axon_compartment_base_max)

    def choice(self, index: int, tiling: Tiling, fanout: Fanout) -> TilingChoice:
        """The tiling's usage and score given the layer's fanout, cached by what fixes both."""
        memo = (index, tiling, fanout.key)
        if memo not in self._choices:
            self._choices[memo] = self._choice(index, tiling, fanout.counts)
        return self._choices[memo]

    def _choice(self, index: int, tiling: Tiling, fanout: np.ndarray) -> TilingChoice:
        key = (index, tiling)
        if key not in self.cache:
            costs = self._costs(index, tiling)
            usage = np.stack([tiling.tile_sizes(), costs.tile_axons, np.zeros(tiling.n_tiles, np.int64),
                              costs.tile_words], axis=1)
            on_cores = self.qgraph.layers[index].source != self.qgraph.input_name
            self.cache[key] = (costs, usage, tiling.tile_of_neurons(), costs.n_entries if on_cores else 0)
        costs, usage, tile_of, src_axons = self.cache[key]
        usage = usage.copy()
        usage[:, ADDITIVE.index("output_axons")] = np.bincount(tile_of, fanout, tiling.n_tiles).astype(np.int64)
        score = float((usage / self.limit).max(axis=1).sum() + src_axons / self.limits["output_axons"]
                      + _TILE_COST * tiling.n_tiles)
        return TilingChoice(tiling, costs, usage, score)

    def best(self, index: int, tilings: list[Tiling], fanout: Fanout, limit: np.ndarray):
        """The best-scoring tiling whose tiles all fit ``limit``, and the worst misfit seen."""
        best, misfit = None, None
        for tiling in tilings:
            choice = self.choice(index, tiling, fanout)
            if np.any(choice.usage > limit):
                tile = int(np.argmax((choice.usage / limit).max(axis=1)))
                misfit = (tiling, tile, choice.usage[tile])
            elif best is None or choice.score < best.score:
                best = choice
        return best, misfit


def _dense_search(evaluator: TilingEvaluator, index: int, fanout: Fanout, limit: np.ndarray):
    """The fewest neuron blocks ``k`` whose tiles fit ``limit`` (exponential then binary
    search; usage per tile shrinks as ``k`` grows), and the better of ``k`` and ``k + 1``."""
    n = evaluator.qgraph.layers[index].n_neurons

    def attempt(k: int):
        return evaluator.best(index, [Tiling(even_edges(n, k), (0, 1), (0, 1))], fanout, limit)

    lo, misfit = -(-n // evaluator.limits["compartments"]), None
    hi = lo
    best, misfit = attempt(hi)
    while best is None and hi < n:
        lo, hi = hi, min(2 * hi, n)
        best, misfit = attempt(hi)
    if best is None:
        return None, misfit
    while hi - lo > 1:
        mid = (lo + hi) // 2
        found, _ = attempt(mid)
        if found is None:
            lo = mid
        else:
            hi, best = mid, found
    if hi < n:
        nxt, _ = attempt(hi + 1)
        best = nxt if nxt is not None and nxt.score < best.score else best
    return best, misfit


def _search(evaluator: TilingEvaluator, index: int, fanout: Fanout, limit: np.ndarray):
    """The best tiling fitting ``limit`` at the largest tile size that has one."""
    layer = evaluator.qgraph.layers[index]
    if layer.kind == "dense":
        return _dense_search(evaluator, index, fanout, limit)
    cap, misfit = evaluator.limits["compartments"], None
    while cap >= 1:
        best, misfit = evaluator.best(index, candidate_tilings(layer, cap), fanout, limit)
        if best is not None:
            return best, misfit
        cap //= 2
    return None, misfit


def choose_tiling(evaluator: TilingEvaluator, index: int, fanout: Fanout, headroom: float,
                  granularity: int, tolerance: float) -> TilingChoice:
    """A layer's tiling (module docstring): the best grid whose tiles fit ``headroom`` of the
    non-compartment limits (else the full limits) at the largest tile size that has one,
    then refined up to ``granularity`` times.

    Raises :class:`ResourceLimitError` when not even one neuron per tile fits a core.
    """
    layer = evaluator.qgraph.layers[index]
    full = evaluator.limit
    roomy = np.where(np.arange(full.size) == 0, full, np.floor(full * headroom)).astype(np.int64)
    best, misfit = _search(evaluator, index, fanout, roomy)
    if best is None:
        best, misfit = _search(evaluator, index, fanout, full)
    if best is None:
        tiling, tile, usage = misfit
        (c0, c1), (r0, r1), (q0, q1) = tiling.block(tile)
        where = (f"neurons {c0}:{c1}" if layer.kind == "dense" else
                 f"channels {c0}:{c1} rows {r0}:{r1} cols {q0}:{q1}")
        over = [f"{r}: {int(u)} used, limit {int(lim)} (piece {where})"
                for r, u, lim in zip(ADDITIVE, usage, full) if u > lim]
        raise ResourceLimitError(
            f"layer {layer.name} ({layer.op}) does not fit one core even with one neuron per piece",
            over + ["reduce the layer's fan-in (fewer input channels, a smaller kernel or fewer "
                    "inputs) or choose a target with larger cores"])
    for _ in range(granularity):
        finer, _ = evaluator.best(index, best.tiling.refinements(grid_shape(layer)), fanout, roomy)
        if finer is None or finer.score > best.score * (1 + tolerance):
            break
        best = finer
    return best

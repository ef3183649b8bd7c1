r"""The partition stage: :class:`~snncompiler.ir.qgraph.QuantizedGraph` -> :class:`Partitioning`.

1. Tile every layer (:mod:`snncompiler.passes.tiling`), last layer first, so each layer knows
   how its consumers are cut and hence the output axons each of its neurons needs (one per
   consumer tile it feeds): splitting a layer changes its sources' costs.
2. Pack the tiles ("pieces") onto cores (:mod:`snncompiler.passes.core_packing`), first-fit
   decreasing on every resource at once (compartments, input axons, output axons, synapse
   words, compartment and threshold profiles), so small pieces of different layers share a
   core.

Both are repeated over a small grid of settings (:class:`PartitionOptions`: how full a tile
may make a core's non-compartment resources, how much finer than the largest fitting tiles
pieces may be) and the packing with the fewest cores is kept.

The lower bound is :math:`\max_r \lceil T_r / \ell_r \rceil` with totals ``T_r`` taken
without duplication (each layer on one imaginary core of unlimited size: its input axons
after merging, its distinct synapse lists, one output axon per neuron with a consumer).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from snncompiler.errors import ResourceLimitError
from snncompiler.ir.partitioning import (ADDITIVE, RESOURCES, CoreUsage, LayerPartition, LowerBound,
                                         Partitioning, Piece, Tiling)
from snncompiler.ir.qgraph import QuantizedGraph, QuantizedLayer
from snncompiler.passes.layout import grid_shape
from snncompiler.passes.core_packing import pack_pieces, piece_traffic
from snncompiler.passes.tiling import Fanout, TilingChoice, TilingEvaluator, choose_tiling, core_limits, layer_layout
from snncompiler.schema import StrictOptions
from snncompiler.target import Target

#: A network whose lower bound exceeds this many times the board's cores is refused before
#: partitioning: no tiling can fit it, and the search over so many pieces takes minutes.
HOPELESS_FACTOR = 4


class PartitionOptions(StrictOptions):
    """Search settings of the partition stage.

    ``headroom``: fractions of the non-compartment limits a layer's tiles may fill (leaving
    room lets small pieces of other layers share their cores); ``granularity``: how many
    times a layer's tiles may be halved to make pieces that fill gaps; a refinement is kept
    when its score is within ``tolerance`` of the layer's best. Every combination is packed
    and the one with the fewest cores wins.
    """

    headroom: tuple[Annotated[float, Field(gt=0, le=1)], ...] = Field(
        default=(1.0, 0.9, 0.8), min_length=1, max_length=16, strict=False)
    granularity: tuple[Annotated[int, Field(ge=0, le=8)], ...] = Field(
        default=(0, 1, 2, 3), min_length=1, max_length=16, strict=False)
    tolerance: float = Field(default=0.02, ge=0, le=1)


def _profile_ids(layers: list[QuantizedLayer]) -> tuple[np.ndarray, np.ndarray]:
    """Per layer: its compartment profile id and threshold profile id (shared by equal values)."""
    comp, thr = {}, {}
    cp, tp = [], []
    for layer in layers:
        c = layer.compartment
        tp.append(thr.setdefault(c.vth_mant, len(thr)))
        cp.append(comp.setdefault((c.decay_u, c.decay_v, c.refract_delay, c.vth_mant), len(comp)))
    return np.array(cp, np.int64), np.array(tp, np.int64)


def lower_bound(qgraph: QuantizedGraph, target: Target) -> LowerBound:
    """Cores needed at the least: per resource ``ceil(total / limit)`` (module docstring)."""
    limits = core_limits(target)
    totals = dict.fromkeys(RESOURCES, 0)
    for layer in qgraph.layers:
        c, h, w = grid_shape(layer)
        layout = layer_layout(layer, Tiling((0, c), (0, h), (0, w)), target)
        totals["compartments"] += layer.n_neurons
        totals["input_axons"] += int(layout.tile_axons().sum())
        if layer.source != qgraph.input_name:
            totals["output_axons"] += int(np.count_nonzero(layout.fanout(qgraph.source_size(layer))))
        _, first = np.unique(layout.list_pattern, return_index=True)
        totals["synapse_words"] += int(layout.list_words[first].sum())
    cp, tp = _profile_ids(list(qgraph.layers))
    totals["compartment_profiles"] = int(np.unique(cp).size)
    totals["threshold_profiles"] = int(np.unique(tp).size)
    per = {r: (totals[r], limits[r], -(-totals[r] // limits[r])) for r in RESOURCES}
    binding = max(RESOURCES, key=lambda r: (per[r][2], -RESOURCES.index(r)))
    return LowerBound(per, per[binding][2], binding)


def _consumers(qgraph: QuantizedGraph, name: str) -> list[int]:
    return [i for i, layer in enumerate(qgraph.layers) if layer.source == name]


def _choose_all(evaluator: TilingEvaluator, headroom: float, granularity: int,
                tolerance: float) -> tuple[dict[int, TilingChoice], dict[int, np.ndarray]]:
    """Tilings of every layer, last layer first (each layer's fanout needs its consumers)."""
    qgraph = evaluator.qgraph
    choices: dict[int, TilingChoice] = {}
    fanouts: dict[int, np.ndarray] = {}
    for index in reversed(range(len(qgraph.layers))):
        layer = qgraph.layers[index]
        consumers = _consumers(qgraph, layer.name)
        fanout = np.zeros(layer.n_neurons, dtype=np.int64)
        for consumer in consumers:
            fanout += choices[consumer].costs.source_fanout
        fanouts[index] = fanout
        choices[index] = choose_tiling(evaluator, index, Fanout(fanout, tuple((c, choices[c].tiling) for c in consumers)),
                                       headroom, granularity, tolerance)
    return choices, fanouts


def _pieces(qgraph: QuantizedGraph, choices: dict[int, TilingChoice],
            limits: dict[str, int]) -> tuple[list[Piece], list[tuple[int, ...]]]:
    """Every used tile of every layer as a :class:`Piece`, and each layer's piece ids."""
    limit = np.array([limits[r] for r in ADDITIVE], dtype=np.int64)
    cp, tp = _profile_ids(list(qgraph.layers))
    pieces, layer_pieces = [], []
    for index, layer in enumerate(qgraph.layers):
        choice, ids = choices[index], []
        for tile in np.flatnonzero(choice.usage[:, 0]):
            ch, rows, cols = choice.tiling.block(int(tile))
            frac = choice.usage[tile] / limit
            pieces.append(Piece(len(pieces), layer.name, index, int(tile), ch, rows, cols,
                                tuple(int(u) for u in choice.usage[tile]),
                                compartment_profile=int(cp[index]), threshold_profile=int(tp[index]),
                                binding=ADDITIVE[int(np.argmax(frac))]))
            ids.append(pieces[-1].piece_id)
        layer_pieces.append(tuple(ids))
    return pieces, layer_pieces


def _layer_parts(evaluator: TilingEvaluator, choices: dict[int, TilingChoice], fanouts: dict[int, np.ndarray],
                 layer_pieces: list[tuple[int, ...]]) -> list[LayerPartition]:
    """The winning tilings with their layouts (built here, once per layer)."""
    parts = []
    for index, layer in enumerate(evaluator.qgraph.layers):
        choice = choices[index]
        total = (choice.usage / evaluator.limit).sum(axis=0)
        parts.append(LayerPartition(layer.name, layer.kind, layer.source, choice.tiling,
                                    evaluator.layout(index, choice.tiling), layer_pieces[index],
                                    ADDITIVE[int(np.argmax(total))], fanouts[index]))
    return parts


def _core_usage(pieces: list[Piece], packed: list[list[int]], limits: dict[str, int]) -> tuple[CoreUsage, ...]:
    cores = []
    for index, members in enumerate(packed):
        members = sorted(members, key=lambda p: (pieces[p].layer_index, pieces[p].tile))
        used = np.sum([pieces[p].usage for p in members], axis=0)
        report = {r: (int(u), limits[r]) for r, u in zip(ADDITIVE, used)}
        report["compartment_profiles"] = (len({pieces[p].compartment_profile for p in members}),
                                          limits["compartment_profiles"])
        report["threshold_profiles"] = (len({pieces[p].threshold_profile for p in members}),
                                        limits["threshold_profiles"])
        cores.append(CoreUsage(index, tuple(members), report))
    return tuple(cores)


def partition(qgraph: QuantizedGraph, target: Target, options: PartitionOptions | None = None) -> Partitioning:
    """Cut every layer into pieces that fit one core and pack them onto cores (module docstring).

    A network whose lower bound exceeds :data:`HOPELESS_FACTOR` times the board's cores is
    refused at once (:class:`~snncompiler.errors.ResourceLimitError`); one merely over the
    board is partitioned, so that the place stage can report what was tried. Tries every ``(headroom, granularity)``
    of ``options`` in order (packing each distinct set of tilings once), stopping early once
    a packing reaches the lower bound; keeps the fewest cores (then the fewest pieces). The
    winner is packed again with traffic affinity (:func:`pack_pieces`), kept when it needs
    no more cores.
    """
    options = options or PartitionOptions()
    evaluator = TilingEvaluator(qgraph, target)
    limits = evaluator.limits
    bound = lower_bound(qgraph, target)
    if bound.cores > HOPELESS_FACTOR * target.n_cores:  # refused before the (long) tiling search
        raise ResourceLimitError(
            f"the network cannot fit {target.name}: it needs at least {bound.cores} cores, the "
            f"board has {target.n_cores}",
            [f"{name}: {total} in all, {limit} per core: at least {cores} cores"
             for name, (total, limit, cores) in bound.per_resource.items() if cores > target.n_cores]
            + ["choose a bigger target (see `snnc targets`) or make the network smaller"])
    best, packed_grids = None, set()
    settings = [(h, g) for h in options.headroom for g in options.granularity]
    for headroom, granularity in settings:
        if best is not None and best[0][0] <= bound.cores:
            break
        choices, fanouts = _choose_all(evaluator, headroom, granularity, options.tolerance)
        grids = tuple(choices[index].tiling for index in sorted(choices))
        if grids in packed_grids:  # the same pieces as a setting already packed
            continue
        packed_grids.add(grids)
        pieces, layer_pieces = _pieces(qgraph, choices, limits)
        usage = np.array([p.usage for p in pieces], dtype=np.int64)
        profile = np.array([p.compartment_profile for p in pieces])
        threshold = np.array([p.threshold_profile for p in pieces])
        packed = pack_pieces(usage, profile, threshold, limits)
        key = (len(packed), len(pieces))
        if best is None or key < best[0]:
            best = (key, pieces, (choices, fanouts, layer_pieces), packed)
    _, pieces, winner, packed = best
    layer_parts = _layer_parts(evaluator, *winner)
    usage = np.array([p.usage for p in pieces], dtype=np.int64)
    local = pack_pieces(usage, np.array([p.compartment_profile for p in pieces]),
                        np.array([p.threshold_profile for p in pieces]), limits,
                        piece_traffic(pieces, layer_parts))
    if len(local) <= len(packed):
        packed = local
    return Partitioning(target.name, limits, tuple(layer_parts), tuple(pieces),
                        _core_usage(pieces, packed, limits), bound)

"""The place stage: distinct (chip, core) slots, inter-chip traffic no worse than filling
chips in order (and equal to what the tables route across chips), and a clear error with a
partial placement when the network does not fit the board."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from compile_helpers import random_qgraph, tiny_target

from snncompiler.errors import ResourceLimitError
from snncompiler.passes.partition import partition
from snncompiler.passes.place import (_incident_edges, _inter_chip, _merged_edges, _refine_pair,
                                      metis_chips, place)
from snncompiler.passes.tables_build import build_tables
from synthetic_nets import ConvSpec, build_qgraph
from snncompiler.target import load_target


def _cut(traffic: np.ndarray, chip: np.ndarray) -> int:
    return int(traffic[chip[traffic[:, 0]] != chip[traffic[:, 1]], 2].sum())


@pytest.mark.parametrize("seed", [4, 6, 11, 13, 20])
def test_multi_chip_placement(tmp_path, seed):
    target = tiny_target(tmp_path, "small")
    qgraph = random_qgraph(seed)
    parts = partition(qgraph, target)
    placement = place(parts, target)
    slots = set(zip(placement.chip.tolist(), placement.core.tolist()))
    assert len(slots) == parts.n_cores
    assert all(0 <= c < target.n_chips and 0 <= k < target.chip.cores_per_chip for c, k in slots)
    per_chip = target.chip.cores_per_chip
    in_order = np.arange(parts.n_cores) // per_chip
    assert placement.inter_chip_routes <= _cut(placement.traffic, in_order)
    metis = metis_chips(placement.traffic, parts.n_cores, -(-parts.n_cores // per_chip), per_chip, 0)
    assert np.bincount(metis).max() <= per_chip
    assert placement.inter_chip_routes <= _cut(placement.traffic, metis)
    tables = build_tables(qgraph, placement, target)
    crossing = sum(int(np.count_nonzero(c.output_axons.chip != c.chip_id)) for c in tables.cores)
    assert crossing == placement.inter_chip_routes
    total = sum(c.output_axons.n_entries for c in tables.cores)
    assert total == int(placement.traffic[:, 2].sum())


def test_metis_over_a_chip_moves_the_core_that_loses_least():
    """Cores 0-3 in a chain, 4-5 a pair; core 3 talks mostly to 4: with 3 cores per chip,
    whatever METIS splits, the cut must end {0, 1, 2} | {3, 4, 5} (cut 1, the chain's 2-3)."""
    traffic = np.array([[0, 1, 9], [1, 2, 9], [2, 3, 1], [3, 4, 9], [4, 5, 9]])
    chip = metis_chips(traffic, 6, 2, 3, 0)
    assert np.bincount(chip).tolist() == [3, 3]
    assert _cut(traffic, chip) == 1


def test_some_network_spans_chips(tmp_path):
    target = tiny_target(tmp_path, "small")
    placement = place(partition(random_qgraph(6), target), target)
    assert placement.n_chips_used >= 2


def test_too_big_for_wolf_mountain():
    target = load_target("wolf-mountain")
    qgraph = build_qgraph((2, 32, 32), [ConvSpec(144, 3, padding=1)])   # 147,456 neurons
    parts = partition(qgraph, target)
    with pytest.raises(ResourceLimitError, match="does not fit wolf-mountain") as info:
        place(parts, target)
    message = str(info.value)
    over = 144 * 32 * 32 - 128 * target.chip.core.compartments
    assert f"compartments: {144 * 32 * 32} needed" in message and f"over by {over}" in message
    assert f"over by {parts.n_cores - 128}" in message
    assert "targets that would fit: kapoho-bay" in message
    partial = info.value.placement
    assert not partial.complete
    assert np.count_nonzero(partial.chip >= 0) == 128 and np.all(partial.chip[partial.chip >= 0] == 0)
    report = partial.report()
    assert report["complete"] is False and len(report["cores"]) == parts.n_cores
    assert info.value.partitioning is parts


def test_the_spatial_order_keeps_an_image_region_of_every_layer_on_one_chip():
    """A conv -> pool chain over several chips: filling chips along the Z-order of where each
    core's neurons are cuts far fewer routes than filling them layer by layer (which cuts
    every route between the layers), and the placement is at most as cut as that fill."""
    from synthetic_nets import PoolSpec

    from snncompiler.passes.place import _inter_chip, _orders, _spatial_order, traffic_graph

    target = load_target("pohoiki-springs")
    qgraph = build_qgraph((2, 300, 300), [ConvSpec(3, 3, padding=1), PoolSpec(2)])
    parts = partition(qgraph, target)
    per_chip = target.chip.cores_per_chip
    assert parts.n_cores > 2 * per_chip
    traffic = traffic_graph(parts)

    def fill_cut(order):
        slot = np.empty(parts.n_cores, np.int64)
        slot[order] = np.arange(parts.n_cores)
        return _inter_chip(traffic, slot // per_chip)

    spatial = _spatial_order(parts)
    assert sorted(spatial) == list(range(parts.n_cores))
    by_layer = _orders(parts, traffic, -(-parts.n_cores // per_chip))[0]
    assert fill_cut(spatial) < 0.5 * fill_cut(by_layer)
    assert place(parts, target).inter_chip_routes <= fill_cut(spatial)


def test_merged_edges_build_the_graph_that_adding_rows_one_by_one_builds():
    """Same edges, weights and adjacency order, so Kernighan-Lin sees the same graph."""
    rng = np.random.default_rng(3)
    rows = np.column_stack([rng.integers(0, 12, (200, 2)), rng.integers(1, 9, 200)])
    rows = rows[rows[:, 0] != rows[:, 1]]
    one_by_one = nx.Graph()
    for u, v, w in rows.tolist():
        prev = one_by_one.get_edge_data(u, v, {"weight": 0})["weight"]
        one_by_one.add_edge(u, v, weight=prev + w)
    merged = nx.Graph()
    merged.add_weighted_edges_from(_merged_edges(rows))
    assert list(merged.edges(data="weight")) == list(one_by_one.edges(data="weight"))
    assert {u: list(merged[u]) for u in merged} == {u: list(one_by_one[u]) for u in one_by_one}


def test_refine_pair_swaps_a_misplaced_pair_and_skips_a_placement_no_swap_can_improve():
    # Two cliques of four cores, {0..3} and {4..7}, heavy inside, one light link between.
    rows = [(u, v, 10) for group in (range(4), range(4, 8)) for u in group for v in group if u < v]
    traffic = np.array(rows + [(3, 4, 1)], dtype=np.int64)
    incident = _incident_edges(traffic, 8)
    good = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    assert _refine_pair(traffic, incident, good, 0, 1, 0) is good  # max D_a + max D_b <= 0
    swapped = good.copy()
    swapped[[0, 4]] = 1, 0
    refined = _refine_pair(traffic, incident, swapped, 0, 1, 0)
    assert _inter_chip(traffic, refined) == 1 < _inter_chip(traffic, swapped)
    assert np.bincount(refined).tolist() == [4, 4]

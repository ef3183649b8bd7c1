r"""The place stage: :class:`~snncompiler.passes.partition.Partitioning` -> :class:`Placement`.

Virtual cores go to physical ``(chip, core)`` slots. Spikes between chips cost the most, so
the stage minimises the estimated inter-chip traffic: the traffic graph has one node per
virtual core and, between two cores, the number of routes (source neuron -> input axon)
from one to the other; every spike of a source is sent once per route. Candidate chip
assignments: cores laid out in one order, filling chip after chip (layer order: a
feed-forward chain then cuts only between consecutive layers; the reverse Cuthill-McKee
order of the traffic graph; a barycentre order, each core pulled towards the cores it
exchanges routes with; a spatial order, along a Z-order curve of where in the image each
core's neurons are, so that a chip holds one region of every layer), and METIS's k-way
partition of the traffic graph into the fewest chips that hold the cores (pymetis, seeded;
cores over a chip's capacity then move to the chip with room they exchange most routes
with). The candidate cutting the fewest routes wins; then each pair of chips that exchanges
routes is improved by Kernighan-Lin bisection (networkx), which swaps cores while keeping
both chips' core counts. Within a chip, cores follow the best fill order's sequence.

A network that needs more cores than the target has raises
:class:`~snncompiler.errors.PlacementError` naming the binding resource, how far over it
is and which shipped targets would fit; the error carries ``placement`` (the partial
placement: cores beyond the board get chip ``-1``) and ``partitioning`` so a placement report
can be written on failure.
"""

from __future__ import annotations

import numpy as np
import pymetis

from snncompiler.errors import PlacementError
from snncompiler.ir.partitioning import ADDITIVE, Partitioning
from snncompiler.ir.placement import Placement
from snncompiler.ir.tables import expand_ranges
from snncompiler.passes.layout import unique_pairs
from snncompiler.passes.core_packing import piece_traffic
from snncompiler.target import Target, list_target_names, load_target

#: Above this many cores per chip pair the Kernighan-Lin refinement is skipped (time).
_KL_MAX_NODES = 512


def traffic_graph(partitioning: Partitioning, activity: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """Edges ``(src_core, dst_core, routes)`` between virtual cores (module docstring); with
    ``activity`` (spike counts per source neuron, by layer) the weight counts spikes sent
    (:func:`~snncompiler.passes.core_packing.piece_traffic`)."""
    pieces = piece_traffic(partitioning.pieces, partitioning.layers, activity)
    if pieces.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    piece_core = partitioning.piece_core()
    pairs, inverse = unique_pairs(piece_core[pieces[:, 0]], piece_core[pieces[:, 1]])
    routes = np.bincount(inverse.ravel(), pieces[:, 2], pairs.shape[0]).astype(np.int64)
    return np.concatenate([pairs, routes[:, None]], axis=1)


def tile_pieces(partitioning: Partitioning, layer_index: int) -> np.ndarray:
    """Piece id of every tile of a layer (``-1`` for empty tiles)."""
    lp = partitioning.layers[layer_index]
    out = np.full(lp.tiling.n_tiles, -1, dtype=np.int64)
    for p in lp.pieces:
        out[partitioning.pieces[p].tile] = p
    return out


def _inter_chip(traffic: np.ndarray, chip: np.ndarray) -> int:
    if traffic.size == 0:
        return 0
    cross = chip[traffic[:, 0]] != chip[traffic[:, 1]]
    return int(traffic[cross, 2].sum())


def _incident_edges(traffic: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR ``(ptr, edge)`` over cores of the traffic rows between two different cores that
    touch each core."""
    edge = np.flatnonzero(traffic[:, 0] != traffic[:, 1]) if traffic.size else np.zeros(0, np.int64)
    ends = np.concatenate([traffic[edge, 0], traffic[edge, 1]]) if edge.size else np.zeros(0, np.int64)
    order = np.argsort(ends, kind="stable")
    ptr = np.concatenate(([0], np.cumsum(np.bincount(ends, minlength=n))))
    return ptr, np.concatenate([edge, edge])[order]


def _refine_pair(traffic: np.ndarray, incident: tuple[np.ndarray, np.ndarray], chip: np.ndarray,
                 a: int, b: int, seed: int) -> np.ndarray:
    r"""Kernighan-Lin between chips ``a`` and ``b`` (sizes kept); returns the new chip array,
    kept when it cuts fewer routes (only routes touching the two chips can change).

    Skipped when no single swap can gain: with :math:`D_v` = routes from core ``v`` to the
    other chip minus routes to its own, swapping ``u`` on ``a`` with ``v`` on ``b`` gains
    :math:`D_u + D_v - 2 w_{uv} \le D_u + D_v`, so :math:`\max_a D + \max_b D \le 0` rules out
    every first swap. Kernighan-Lin can still gain through a losing first swap, rarely: at
    :math:`10^7` neurons this skips 1590 of 2594 pairs, of which 13 would have gained (0.8% of
    the refinement's gain); at :math:`10^6`, 22 of 26, none of which gains.
    """
    nodes = np.flatnonzero((chip == a) | (chip == b))
    if nodes.size < 2 or nodes.size > _KL_MAX_NODES:
        return chip
    ptr, edge = incident
    touching = np.unique(edge[expand_ranges(ptr[nodes], ptr[nodes + 1] - ptr[nodes])])
    rows = traffic[touching]
    ends = chip[rows[:, :2]]
    inside = np.all((ends == a) | (ends == b), axis=1)
    within, within_ends = rows[inside], ends[inside]
    on_a = chip[nodes] == a
    if not (on_a.any() and (~on_a).any()):
        return chip
    signed = np.where(within_ends[:, 0] != within_ends[:, 1], within[:, 2], -within[:, 2])
    gain = np.bincount(np.searchsorted(nodes, within[:, :2].ravel()), np.repeat(signed, 2), nodes.size)
    if gain[on_a].max() + gain[~on_a].max() <= 0:
        return chip
    import networkx as nx  # only where cores span chips: a one-chip compile skips its import (0.13 s)

    graph = nx.Graph()
    graph.add_nodes_from(nodes.tolist())
    graph.add_weighted_edges_from(_merged_edges(within))
    start = (set(nodes[on_a].tolist()), set(nodes[~on_a].tolist()))
    side_a, side_b = nx.algorithms.community.kernighan_lin_bisection(
        graph, partition=start, weight="weight", seed=seed)
    new = chip.copy()
    new[list(side_a)], new[list(side_b)] = a, b
    return new if _inter_chip(rows, new) < _inter_chip(rows, chip) else chip


def _merged_edges(rows: np.ndarray) -> list[tuple[int, int, int]]:
    """The rows ``(u, v, routes)`` as undirected edges: the routes of both directions of a
    pair summed, each pair once, oriented and ordered as it first appears (so a graph built
    from them is the one built by adding the rows one by one)."""
    if rows.size == 0:
        return []
    pairs, inverse = unique_pairs(np.minimum(rows[:, 0], rows[:, 1]), np.maximum(rows[:, 0], rows[:, 1]))
    first = np.full(pairs.shape[0], rows.shape[0], dtype=np.int64)
    np.minimum.at(first, inverse, np.arange(rows.shape[0]))
    weight = np.bincount(inverse, rows[:, 2], pairs.shape[0]).astype(np.int64)
    order = np.argsort(first, kind="stable")
    return list(zip(rows[first[order], 0].tolist(), rows[first[order], 1].tolist(),
                    weight[order].tolist()))


def _fitting_targets(n_cores: int, target: Target) -> list[str]:
    fits = []
    for name in list_target_names():
        other = load_target(name)
        if other.chip.core == target.chip.core and other.n_cores >= n_cores:
            fits.append((other.n_cores, name))
    return [name for _, name in sorted(fits)]


def _too_big(partitioning: Partitioning, target: Target, placement: Placement) -> PlacementError:
    """The error for a network over the board: the resource fullest after splitting (its
    duplicated totals over the cores) against the board's capacity, and targets that fit."""
    n, have = partitioning.n_cores, target.n_cores
    used = {r: sum(c.usage[r][0] for c in partitioning.cores) for r in ADDITIVE}
    board = {r: partitioning.limits[r] * have for r in used}
    binding = max(used, key=lambda r: used[r] / board[r])
    lb_total = partitioning.lower_bound.per_resource[binding][0]
    over = used[binding] - board[binding]
    problems = [f"{binding}: {used[binding]} needed once the layers are split ({lb_total} without "
                f"duplication), the board holds {board[binding]} ({have} cores x "
                f"{partitioning.limits[binding]})" + (f": over by {over}" if over > 0 else ""),
                f"cores: {n} needed after packing, {have} available: over by {n - have}"]
    fits = _fitting_targets(n, target)
    problems.append(f"targets that would fit: {', '.join(fits)}" if fits else
                    "no shipped target is big enough: make the network smaller")
    return PlacementError(f"the network does not fit {target.name}", problems, placement=placement,
                          partitioning=partitioning)


def _orders(partitioning: Partitioning, traffic: np.ndarray, n_chips: int) -> list[np.ndarray]:
    """Candidate core orders to fill ``n_chips`` chips with: by layer, reverse Cuthill-McKee
    over the traffic graph (keeps heavily connected cores close in the order), barycentre and
    spatial. On one chip no order cuts a route, so the first, by layer, is the only one."""
    n = partitioning.n_cores
    by_layer = np.argsort([min(partitioning.pieces[p].layer_index for p in c.pieces)
                           for c in partitioning.cores], kind="stable")
    if n_chips == 1:
        return [by_layer]
    import networkx as nx  # only where cores span chips: a one-chip compile skips its import (0.13 s)

    graph = nx.Graph()
    graph.add_nodes_from(range(n))
    graph.add_edges_from((int(u), int(v)) for u, v, _ in traffic if u != v)
    rcm = np.fromiter(nx.utils.reverse_cuthill_mckee_ordering(graph), dtype=np.int64, count=n)
    return [by_layer, rcm, _barycentre_order(n, traffic, by_layer), _spatial_order(partitioning)]


def _spatial_order(partitioning: Partitioning, bits: int = 10) -> np.ndarray:
    r"""Order by where in the image a core's neurons are: the compartment-weighted centre of
    its pieces, each in its layer's grid scaled to :math:`[0, 1)^2`, along a Z-order (Morton)
    curve of :math:`2^{bits}` cells a side. A chip filled in this order holds one region of
    every layer, so a conv layer's routes to the next layer mostly stay on it."""
    centre = np.zeros((partitioning.n_cores, 2))
    for core in partitioning.cores:
        weight = 0
        for p in core.pieces:
            piece = partitioning.pieces[p]
            tiling = partitioning.layers[piece.layer_index].tiling
            size = np.array([tiling.row_edges[-1], tiling.col_edges[-1]], np.float64)
            middle = np.array([sum(piece.rows), sum(piece.cols)], np.float64) / (2 * size)
            centre[core.index] += piece.n_compartments * middle
            weight += piece.n_compartments
        centre[core.index] /= max(weight, 1)
    cell = np.minimum((centre * 2**bits).astype(np.int64), 2**bits - 1)
    code = np.zeros(partitioning.n_cores, dtype=np.int64)
    for bit in range(bits):
        code |= ((cell[:, 1] >> bit) & 1) << (2 * bit) | ((cell[:, 0] >> bit) & 1) << (2 * bit + 1)
    return np.argsort(code, kind="stable")


def _barycentre_order(n: int, traffic: np.ndarray, start: np.ndarray, rounds: int = 30) -> np.ndarray:
    r"""Order by repeated barycentres: each core moves halfway to the route-weighted mean
    rank of its neighbours, :math:`x \leftarrow (x + \sum_j w_{ij} x_j / \sum_j w_{ij}) / 2`,
    then ranks are renormalised; sources end up next to their consumers."""
    rank = np.empty(n, dtype=np.float64)
    rank[start] = np.arange(n)
    if traffic.size == 0:
        return start
    a = np.concatenate([traffic[:, 0], traffic[:, 1]])
    b = np.concatenate([traffic[:, 1], traffic[:, 0]])
    w = np.concatenate([traffic[:, 2], traffic[:, 2]]).astype(np.float64)
    degree = np.bincount(a, w, n)
    for _ in range(rounds):
        mean = np.bincount(a, w * rank[b], n) / np.maximum(degree, 1e-12)
        target = np.where(degree > 0, (rank + mean) / 2, rank)
        order = np.argsort(target, kind="stable")
        rank[order] = np.arange(n)
    return np.argsort(rank, kind="stable")


def _undirected(traffic: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR ``(ptr, other, routes)`` of the traffic graph without direction or self-loops,
    the routes of both directions of a pair summed."""
    a = np.concatenate([traffic[:, 0], traffic[:, 1]])
    b = np.concatenate([traffic[:, 1], traffic[:, 0]])
    w = np.concatenate([traffic[:, 2], traffic[:, 2]])
    keep = a != b
    pairs, inverse = unique_pairs(a[keep], b[keep])
    weight = np.bincount(inverse.ravel(), w[keep], pairs.shape[0]).astype(np.int64)
    ptr = np.concatenate(([0], np.cumsum(np.bincount(pairs[:, 0], minlength=n))))
    return ptr, pairs[:, 1], weight


def metis_chips(traffic: np.ndarray, n: int, n_chips: int, per_chip: int, seed: int) -> np.ndarray:
    """METIS k-way partition of the cores into ``n_chips`` chips (module docstring), capped
    at ``per_chip`` cores per chip."""
    ptr, other, weight = _undirected(traffic, n)
    if n_chips == 1 or other.size == 0:
        return np.arange(n, dtype=np.int64) // per_chip
    # METIS's imbalance tolerance, in thousandths over an even split: what the chips leave.
    ufactor = int(np.clip(1000 * (per_chip * n_chips / n - 1), 1, 1000))
    _, parts = pymetis.part_graph(n_chips, pymetis.CSRAdjacency(ptr, other), eweights=weight,
                                  options=pymetis.Options(ufactor=ufactor, seed=seed))
    return _cap_chips(np.asarray(parts, np.int64), (ptr, other, weight), n_chips, per_chip)


def _cap_chips(chip: np.ndarray, graph: tuple[np.ndarray, np.ndarray, np.ndarray], n_chips: int,
               per_chip: int) -> np.ndarray:
    """Move cores off chips holding more than ``per_chip``: each time the core and chip with
    room that lose the fewest routes (routes to the new chip minus routes to the old)."""
    ptr, other, weight = graph
    chip = chip.copy()
    routes_to = np.zeros((chip.size, n_chips), np.int64)
    np.add.at(routes_to, (np.repeat(np.arange(chip.size), np.diff(ptr)), chip[other]), weight)
    counts = np.bincount(chip, minlength=n_chips)
    while counts.max() > per_chip:
        full = int(np.argmax(counts))
        members = np.flatnonzero(chip == full)
        gain = routes_to[members] - routes_to[members, full][:, None]
        gain[:, counts >= per_chip] = np.iinfo(np.int64).min
        v_at, dest = np.unravel_index(int(np.argmax(gain)), gain.shape)
        v = int(members[v_at])
        nbrs = slice(ptr[v], ptr[v + 1])
        np.add.at(routes_to[:, full], other[nbrs], -weight[nbrs])
        np.add.at(routes_to[:, dest], other[nbrs], weight[nbrs])
        chip[v] = dest
        counts[full] -= 1
        counts[dest] += 1
    return chip


def _exchanging_pairs(traffic: np.ndarray, chip: np.ndarray) -> list[tuple[int, int]]:
    """Chip pairs ``a < b`` with routes between them, in order."""
    if traffic.size == 0:
        return []
    ends = np.sort(np.stack([chip[traffic[:, 0]], chip[traffic[:, 1]]], axis=1), axis=1)
    pairs = np.unique(ends[ends[:, 0] != ends[:, 1]], axis=0)
    return [(int(a), int(b)) for a, b in pairs]


def place(partitioning: Partitioning, target: Target, seed: int = 0) -> Placement:
    """Place every virtual core on a ``(chip, core)`` of the target (module docstring)."""
    n, per_chip = partitioning.n_cores, target.chip.cores_per_chip
    traffic = traffic_graph(partitioning)
    n_chips = -(-n // per_chip)
    slot, chip = None, None
    for order in _orders(partitioning, traffic, n_chips):
        s = np.empty(n, dtype=np.int64)
        s[order] = np.arange(n)
        if chip is None or _inter_chip(traffic, s // per_chip) < _inter_chip(traffic, chip):
            slot, chip = s, s // per_chip
    if 1 < n_chips <= target.n_chips:
        metis = metis_chips(traffic, n, n_chips, per_chip, seed)
        if _inter_chip(traffic, metis) < _inter_chip(traffic, chip):
            chip = metis
    pairs = _exchanging_pairs(traffic, chip)
    incident = _incident_edges(traffic, n) if pairs else None
    for a, b in pairs:
        chip = _refine_pair(traffic, incident, chip, a, b, seed)
    core = np.zeros(n, dtype=np.int64)
    for c in np.unique(chip):
        members = np.flatnonzero(chip == c)
        core[members[np.argsort(slot[members], kind="stable")]] = np.arange(members.size)
    fits = chip < target.n_chips
    chip, core = np.where(fits, chip, -1), np.where(fits, core, -1)
    placement = Placement(partitioning, target.name, chip, core, traffic,
                          _inter_chip(traffic, np.where(fits, chip, -1)))
    if not placement.complete:
        raise _too_big(partitioning, target, placement)
    return placement

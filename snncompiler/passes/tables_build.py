"""The table-building stage: :class:`~snncompiler.passes.place.Placement` -> :class:`~snncompiler.ir.tables.Tables`.

Per placed core, its pieces are stacked in order: piece ``k``'s compartments, input axons
and synapse lists follow those of pieces ``0..k-1``. A list copy's offsets are its pattern's
offsets plus the window shift plus the piece's first compartment, so an axon's
``base + offset`` is a compartment index of the core. Output axons point, for every
``(source neuron, consumer tile)`` entry of a layer's layout, at the consumer core's axon.

Semantics of the result: :mod:`snncompiler.ir.tables`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.costs import SynapseFormat
from snncompiler.ir.partitioning import LayerPartition
from snncompiler.ir.placement import Placement
from snncompiler.ir.qgraph import QuantizedGraph, QuantizedLayer
from snncompiler.ir.tables import (CompartmentTable, CoreTables, InputAxonTable, LayerInfo,
                                   NeuronAddresses, Routes, SynapseTable, Tables, core_key,
                                   event_map_of)
from snncompiler.passes.layout import lex_order
from snncompiler.passes.patterns import conv_synapses, dense_synapses
from snncompiler.passes.place import tile_pieces
from snncompiler.target import Target


@dataclass(frozen=True, eq=False)
class _PieceSlots:
    """Where each piece's compartments, axons and lists start on its core."""

    core: np.ndarray
    compartment: np.ndarray
    axon: np.ndarray
    list: np.ndarray


def _slots(placement: Placement) -> _PieceSlots:
    parts = placement.partitioning
    n = len(parts.pieces)
    out = {k: np.zeros(n, dtype=np.int64) for k in ("core", "compartment", "axon", "list")}
    for c in parts.cores:
        comp = axon = lst = 0
        for p in c.pieces:
            piece = parts.pieces[p]
            layout = parts.layers[piece.layer_index].layout
            out["core"][p], out["compartment"][p], out["axon"][p], out["list"][p] = c.index, comp, axon, lst
            comp += piece.n_compartments
            axon += layout.axons_of(piece.tile).size
            lst += layout.lists_of(piece.tile).size
    return _PieceSlots(**out)


#: Per ``(layer index, pattern ids)``, a conv piece's lists before their shifts: tiles of one
#: class (:meth:`~snncompiler.passes.patterns._ConvBlocks.classes`) share them.
_ListCache = dict[tuple[int, bytes], tuple[np.ndarray, ...]]


def _piece_lists(layer: QuantizedLayer, index: int, lp: LayerPartition, tile: int, shift0: int,
                 fmt: SynapseFormat, cache: _ListCache) -> tuple[np.ndarray, ...]:
    layout = lp.layout
    mine = layout.lists_of(tile)
    ids = layout.list_pattern[mine]
    if layer.kind == "dense":
        ptr, offset, weight, delay, storage = dense_synapses(layer, lp.tiling, layout.patterns, ids)
        lengths, words = np.diff(ptr), fmt.csr_words(ptr, offset, storage)
    else:
        key = (index, ids.tobytes())
        if key not in cache:
            ptr, offset, weight, delay = conv_synapses(layer, layout.patterns, ids)
            cache[key] = (np.diff(ptr), offset, weight, delay, *fmt.best_storage(ptr, offset))
        lengths, offset, weight, delay, storage, words = cache[key]
    offset = offset + np.repeat(layout.list_shift[mine] + shift0, lengths)
    return lengths, offset, weight, delay, storage, words


def _routes(placement: Placement, slots: _PieceSlots, source: str) -> tuple[np.ndarray, ...]:
    """Every route leaving ``source``: ``(pre, chip, core, axon)`` over all its consumers."""
    parts = placement.partitioning
    cols = []
    for index, lp in enumerate(parts.layers):
        if lp.source != source:
            continue
        layout = lp.layout
        axon_piece = tile_pieces(parts, index)[layout.axon_tile]
        tile_first = np.searchsorted(layout.axon_tile, layout.axon_tile)
        local = slots.axon[axon_piece] + np.arange(layout.axon_tile.size) - tile_first
        vcore = slots.core[axon_piece]
        a = layout.entry_axon
        cols.append((layout.entry_pre, placement.chip[vcore[a]], placement.core[vcore[a]], local[a]))
    if not cols:
        return tuple(np.zeros(0, np.int64) for _ in range(4))
    pre, chip, core, axon = (np.concatenate(c) for c in zip(*cols))
    order = lex_order(pre, chip, core, axon)
    return pre[order], chip[order], core[order], axon[order]


def _csr(n_sources: int, source: np.ndarray, chip, core, axon) -> Routes:
    order = np.argsort(source, kind="stable")
    ptr = np.concatenate(([0], np.cumsum(np.bincount(source, minlength=n_sources)))).astype(np.int64)
    return Routes(ptr, chip[order], core[order], axon[order])


def _compartments(qgraph: QuantizedGraph, placement: Placement, members: tuple[int, ...],
                  by_compartment: list[tuple[np.ndarray, np.ndarray]],
                  biases: list[np.ndarray]) -> CompartmentTable:
    parts = placement.partitioning
    cols = {k: [] for k in ("layer", "neuron", "bias_mant", "bias_exp", "key")}
    for p in members:
        piece = parts.pieces[p]
        layer = qgraph.layers[piece.layer_index]
        order, start = by_compartment[piece.layer_index]
        neurons = order[start[piece.tile]:start[piece.tile + 1]]
        c = layer.compartment
        cols["layer"].append(np.full(neurons.size, piece.layer_index))
        cols["neuron"].append(neurons)
        cols["bias_mant"].append(biases[piece.layer_index][neurons])
        cols["bias_exp"].append(np.full(neurons.size, c.bias_exp))
        cols["key"].append((c.decay_u, c.decay_v, c.refract_delay, c.vth_mant))
    keys = cols.pop("key")
    arrays = {k: np.concatenate(v).astype(np.int64) for k, v in cols.items()}
    profiles, piece_profile = np.unique(np.array(keys, np.int64), axis=0, return_inverse=True)
    profile = np.repeat(piece_profile.ravel(), [n.size for n in cols["neuron"]])
    thresholds, threshold = np.unique(profiles[:, 3], return_inverse=True)
    return CompartmentTable(
        layer=arrays["layer"], neuron=arrays["neuron"], profile=profile.astype(np.int64),
        bias_mant=arrays["bias_mant"], bias_exp=arrays["bias_exp"],
        profile_decay_u=profiles[:, 0].copy(), profile_decay_v=profiles[:, 1].copy(),
        profile_refract_delay=profiles[:, 2].copy(), profile_threshold=threshold.astype(np.int64),
        threshold_vth_mant=thresholds.astype(np.int64), vmin=qgraph.vmin, vmax=qgraph.vmax)


def _synapses_and_axons(qgraph, placement, members, slots, target: Target,
                        cache: _ListCache) -> tuple[SynapseTable, InputAxonTable]:
    """A core's synapse table and input axons; a list's format (its delay bits) is its layer's."""
    parts = placement.partitioning
    lists, axon_list, axon_base = [], [], []
    for p in members:
        piece = parts.pieces[p]
        lp = parts.layers[piece.layer_index]
        layer = qgraph.layers[piece.layer_index]
        fmt = SynapseFormat.of(target, layer.delay_bits)
        lists.append(_piece_lists(layer, piece.layer_index, lp, piece.tile, int(slots.compartment[p]),
                                  fmt, cache))
        mine = lp.layout.axons_of(piece.tile)
        first_list = np.searchsorted(lp.layout.list_tile, piece.tile)
        axon_list.append(lp.layout.axon_list[mine] - first_list + slots.list[p])
        axon_base.append(lp.layout.axon_base[mine])
        n_lists = lists[-1][0].size
        lists[-1] = lists[-1] + (np.full(n_lists, layer.wgt_exp), np.full(n_lists, fmt.delay_bits))
    lengths, offset, weight, delay, storage, words, wgt_exp, delay_bits = (
        np.concatenate(c).astype(np.int64) for c in zip(*lists))
    ptr = np.concatenate(([0], np.cumsum(lengths))).astype(np.int64)
    table = SynapseTable(ptr=ptr, offset=offset, weight=weight, delay=delay, wgt_exp=wgt_exp,
                         storage=storage, delay_bits=delay_bits, words=words)
    return table, InputAxonTable(np.concatenate(axon_list).astype(np.int64),
                                 np.concatenate(axon_base).astype(np.int64))


def build_tables(qgraph: QuantizedGraph, placement: Placement, target: Target) -> Tables:
    """The tables of every placed core plus the global address tables (module docstring)."""
    parts = placement.partitioning
    slots = _slots(placement)
    addresses = []
    for index, layer in enumerate(qgraph.layers):
        lp = parts.layers[index]
        piece = tile_pieces(parts, index)[lp.tiling.tile_of_neurons()]
        compartment = lp.tiling.compartment_of_neurons() + slots.compartment[piece]
        vcore = slots.core[piece]
        addresses.append(NeuronAddresses(layer.name, placement.chip[vcore], placement.core[vcore], compartment))
    cores, lists = [], {}
    by_compartment = [lp.tiling.neurons_by_compartment() for lp in parts.layers]
    biases = [layer.compartment.bias_for(layer.n_neurons) for layer in qgraph.layers]
    for c in parts.cores:
        comps = _compartments(qgraph, placement, c.pieces, by_compartment, biases)
        synapses, axons = _synapses_and_axons(qgraph, placement, c.pieces, slots, target, lists)
        cores.append((int(placement.chip[c.index]), int(placement.core[c.index]), comps, synapses, axons))
    tables = _with_output_axons(qgraph, placement, slots, addresses, cores)
    pre, chip, core, axon = _routes(placement, slots, qgraph.input_name)
    input_routes = _csr(qgraph.n_inputs, pre, chip, core, axon)
    layers = tuple(LayerInfo(l.name, l.neuron_name, l.source, l.n_neurons, l.n_inputs, tuple(l.out_shape))
                   for l in qgraph.layers)
    regs = target.chip.registers
    return Tables(target.name, regs.weight_shift, regs.threshold_shift, qgraph.input_name,
                  tuple(qgraph.input_shape), layers, tuple(tables), tuple(addresses), input_routes,
                  event_map_of(tuple(qgraph.input_shape), input_routes))


def _with_output_axons(qgraph, placement, slots, addresses, cores) -> list[CoreTables]:
    """Attach every core's output axons: the routes leaving its compartments, CSR by compartment."""
    cols = []
    for index, layer in enumerate(qgraph.layers):
        pre, chip, core, axon = _routes(placement, slots, layer.name)
        addr = addresses[index]
        cols.append((addr.chip[pre], addr.core[pre], addr.compartment[pre], chip, core, axon))
    src_chip, src_core, src_comp, chip, core, axon = (np.concatenate(c).astype(np.int64) for c in zip(*cols))
    cores = sorted(cores, key=lambda x: (x[0], x[1]))
    keys = core_key(np.array([c[0] for c in cores], np.int64), np.array([c[1] for c in cores], np.int64))
    pos = np.searchsorted(keys, core_key(src_chip, src_core))
    order = lex_order(pos, src_comp)
    pos, src_comp, chip, core, axon = pos[order], src_comp[order], chip[order], core[order], axon[order]
    bounds = np.searchsorted(pos, np.arange(len(cores) + 1))
    tables = []
    for k, (chip_id, core_id, comps, synapses, axons) in enumerate(cores):
        lo, hi = bounds[k], bounds[k + 1]
        routes = _csr(comps.n_compartments, src_comp[lo:hi], chip[lo:hi], core[lo:hi], axon[lo:hi])
        tables.append(CoreTables(chip_id, core_id, comps, synapses, axons, routes))
    return tables

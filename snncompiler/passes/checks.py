"""Checkers: the partitioning and the emitted tables keep their meaning and every limit.

Each checker recomputes what it checks from the data itself (words from the stored lists,
axon counts from the axon tables), never trusting a stored total, and reports every problem
found at once in one :class:`~snncompiler.errors.TableCheckError` naming the layer or core,
the resource, used and limit.
"""

from __future__ import annotations

import numpy as np

from snncompiler.costs import SynapseFormat
from snncompiler.errors import TableCheckError
from snncompiler.ir.partitioning import ADDITIVE, Partitioning
from snncompiler.ir.qgraph import QuantizedGraph
from snncompiler.ir.tables import CoreTables, Tables
from snncompiler.target import Target


def _raise(summary: str, problems: list[str]) -> None:
    if problems:
        raise TableCheckError(summary, problems)


def check_partitioning(partitioning: Partitioning) -> None:
    """Every piece on exactly one core; no core over any limit (sums recomputed from pieces)."""
    problems = []
    count = np.zeros(len(partitioning.pieces), dtype=np.int64)
    for core in partitioning.cores:
        np.add.at(count, list(core.pieces), 1)
        used = np.sum([partitioning.pieces[p].usage for p in core.pieces], axis=0)
        for r, u in zip(ADDITIVE, used):
            if u > partitioning.limits[r]:
                problems.append(f"core {core.index}: {r} {int(u)} used, limit {partitioning.limits[r]}")
        layers = {partitioning.pieces[p].layer for p in core.pieces}
        for r, k in (("compartment_profiles", 0), ("threshold_profiles", 1)):
            n = len({partitioning.pieces[p].profile[k] for p in core.pieces})
            if n > partitioning.limits[r]:
                problems.append(f"core {core.index} ({', '.join(sorted(layers))}): {r} {n} used, "
                                f"limit {partitioning.limits[r]}")
    for p in np.flatnonzero(count != 1):
        piece = partitioning.pieces[p]
        problems.append(f"layer {piece.layer} piece {piece.tile}: on {count[p]} cores, must be on 1")
    _raise("the partitioning breaks an invariant", problems)


def check_neurons_placed(qgraph: QuantizedGraph, tables: Tables) -> None:
    """Every neuron of every layer is exactly one compartment, and the address table agrees."""
    problems = []
    seen = [np.zeros(layer.n_neurons, dtype=np.int64) for layer in qgraph.layers]
    for core in tables.cores:
        comp = core.compartments
        for index in np.unique(comp.layer):
            np.add.at(seen[index], comp.neuron[comp.layer == index], 1)
    sizes = np.array([c.compartments.n_compartments for c in tables.cores], dtype=np.int64)
    first = np.concatenate(([0], np.cumsum(sizes)[:-1])).astype(np.int64)
    all_layer = np.concatenate([c.compartments.layer for c in tables.cores])
    all_neuron = np.concatenate([c.compartments.neuron for c in tables.cores])
    for index, layer in enumerate(qgraph.layers):
        bad = np.flatnonzero(seen[index] != 1)
        if bad.size:
            problems.append(f"layer {layer.name}: {bad.size} neurons placed 0 or several times "
                            f"(first: neuron {bad[0]} placed {seen[index][bad[0]]} times)")
            continue
        addr = tables.neuron_addresses[index]
        pos = tables.core_positions(addr.chip, addr.core)
        ok = (pos < sizes.size) & (addr.compartment >= 0)
        ok &= addr.compartment < sizes[np.minimum(pos, sizes.size - 1)]
        flat = first[np.minimum(pos, sizes.size - 1)] + np.where(ok, addr.compartment, 0)
        ok &= (all_layer[flat] == index) & (all_neuron[flat] == np.arange(layer.n_neurons))
        if not np.all(ok):
            problems.append(f"layer {layer.name}: the address table disagrees with the cores' "
                            f"compartments for {int((~ok).sum())} neurons")
    _raise("neurons are not placed exactly once", problems)


def core_problems(core: CoreTables, tables: Tables, target: Target) -> list[str]:
    """Every limit and index range of one core's tables, recomputed from its contents."""
    limits, regs = target.chip.core, target.chip.registers
    fmt = SynapseFormat.of(target)
    name = f"core ({core.chip_id}, {core.core_id})"
    comp, syn, axons, out = core.compartments, core.synapses, core.input_axons, core.output_axons
    words = fmt.csr_words(syn.ptr, syn.offset, syn.storage)
    used = {"compartments": (comp.n_compartments, limits.compartments),
            "input_axons": (axons.n_axons, limits.input_axons),
            "output_axons": (out.n_entries, limits.output_axons),
            "synapse_words": (int(words.sum()), limits.synapse_memory_words),
            "compartment_profiles": (comp.profile_decay_u.size, limits.compartment_profiles_max),
            "threshold_profiles": (comp.threshold_vth_mant.size, limits.threshold_profiles_max)}
    layers = ", ".join(tables.layers[i].name for i in np.unique(comp.layer))
    problems = [f"{name} ({layers}): {r} {u} used, limit {lim}" for r, (u, lim) in used.items() if u > lim]
    if not np.array_equal(words, syn.words):
        problems.append(f"{name}: stored list words differ from the run formula "
                        f"({int(syn.words.sum())} stored, {int(words.sum())} recomputed)")
    if axons.n_axons and int(axons.base.max()) > limits.axon_compartment_base_max:
        problems.append(f"{name}: axon compartment base {int(axons.base.max())}, limit "
                        f"{limits.axon_compartment_base_max}")
    if axons.n_axons and (axons.list.min() < 0 or axons.list.max() >= syn.n_lists):
        problems.append(f"{name}: an input axon names a synapse list that does not exist")
    elif axons.n_axons:
        nonempty = np.flatnonzero(np.diff(syn.ptr) > 0)
        list_max = np.full(syn.n_lists, -1, dtype=np.int64)
        if nonempty.size:
            list_max[nonempty] = np.maximum.reduceat(syn.offset, syn.ptr[nonempty])
        reach = np.where(list_max[axons.list] >= 0, axons.base + list_max[axons.list], -1)
        if np.any(reach >= comp.n_compartments) or (syn.offset.size and syn.offset.min() < 0):
            problems.append(f"{name}: a synapse targets a compartment outside 0..{comp.n_compartments - 1}")
    mixed = regs.weight_mixed_sign
    illegal = (syn.weight < mixed.min) | (syn.weight > mixed.max) | ((syn.weight - mixed.min) % mixed.step != 0)
    if np.any(illegal):
        problems.append(f"{name}: {int(illegal.sum())} weights outside the legal mixed-sign range")
    if np.any(syn.delay_bits > limits.synapse_delay_bits_max):
        problems.append(f"{name}: delay bits above {limits.synapse_delay_bits_max}")
    return problems


def check_tables(tables: Tables, target: Target, qgraph: QuantizedGraph | None = None) -> None:
    """All of :func:`core_problems` for every core, routes to existing axons, and (given the
    quantized graph) :func:`check_neurons_placed`."""
    problems = []
    n_axons = {(c.chip_id, c.core_id): c.input_axons.n_axons for c in tables.cores}
    for core in tables.cores:
        problems += core_problems(core, tables, target)
    keys = [(c.chip_id, c.core_id) for c in tables.cores]
    counts = np.array([n_axons[k] for k in keys], dtype=np.int64)
    key_chip = np.array([k[0] for k in keys], dtype=np.int64)
    key_core = np.array([k[1] for k in keys], dtype=np.int64)
    routes = [(f"core {k} output axons", c.output_axons) for k, c in zip(keys, tables.cores)]
    for what, r in routes + [("input routes", tables.input_routes)]:
        if r.n_entries == 0:
            continue
        pos = np.minimum(tables.core_positions(r.chip, r.core), len(keys) - 1)
        exists = (key_chip[pos] == r.chip) & (key_core[pos] == r.core)
        if not np.all(exists):
            problems.append(f"{what}: {int((~exists).sum())} routes to cores that hold nothing")
        elif np.any((r.axon < 0) | (r.axon >= counts[pos])):
            problems.append(f"{what}: routes to axons beyond the destination core's axon table")
    _raise("the tables break a core limit or index range", problems)
    if qgraph is not None:
        check_neurons_placed(qgraph, tables)


"""The one checker of emitted tables against a target: run after compiling and on every load.

Tables fresh from the compiler and tables read from a build (which may have been written by
a buggy or foreign tool) go through the same checks, which recompute what they check from
the tables' contents and never trust a stored total. Per core: ``chip_id < n_chips``,
``core_id < cores_per_chip``; compartment layer/neuron/profile indices in range; synapse list
``ptr`` a valid CSR over the synapses; each input axon's list id valid and ``base + offset <
n_compartments`` for its synapses, ``base <= axon_compartment_base_max``; then every resource
of the hardware model within its limit (:data:`~snncompiler.ir.partitioning.RESOURCES`, with
``synapse_words`` recomputed by the run formula of :mod:`snncompiler.costs` and compared with
the stored per-list words, each list at its own delay bits), weights legal for the mixed-sign
mode, delay bits within range and every synapse's delay held by its list's delay bits.
Every route (output axons, input routes, event map) must point at an existing core and one
of its input axons, and the neuron address table must agree with the compartment tables both
ways. Every register value (biases, decays, refractory delays, thresholds, voltage range,
weights, weight exponents, storage formats, delay bits, synaptic delays) must lie in the target's register range,
in the tables (:func:`register_problems`) and in the quantized graph
(:func:`qgraph_register_problems`) alike. All problems are collected, each naming the core (and
its layers) or the table.
"""

from __future__ import annotations

import numpy as np

from snncompiler.costs import SynapseFormat
from snncompiler.ir.qgraph import QuantizedGraph
from snncompiler.ir.tables import FORMAT_DENSE, FORMAT_SPARSE, CoreTables, Routes, Tables, core_key
from snncompiler.target import IntRange, Target


def _out_of(values: np.ndarray, lo: int, hi: int) -> int:
    """How many ``values`` fall outside ``lo <= v < hi``."""
    return int(np.count_nonzero((values < lo) | (values >= hi)))


def _csr_problems(ptr: np.ndarray, n_entries: int, what: str) -> list[str]:
    if ptr.size == 0 or ptr[0] != 0 or ptr[-1] != n_entries or np.any(np.diff(ptr) < 0):
        return [f"{what}: ptr is not a valid CSR index over {n_entries} entries"]
    return []


def _limit_problems(core: CoreTables, target: Target, where: str) -> list[str]:
    """Every resource within its limit, synapse words recomputed (valid CSR lists assumed)."""
    limits, regs = target.chip.core, target.chip.registers
    syn, comp = core.synapses, core.compartments
    words = np.zeros(syn.n_lists, np.int64)
    for bits in np.unique(syn.delay_bits).tolist():  # each list costs its own delay bits
        mine = syn.delay_bits == bits
        words[mine] = SynapseFormat.of(target, bits).csr_words(syn.ptr, syn.offset, syn.storage)[mine]
    used = {"compartments": (comp.n_compartments, limits.compartments),
            "input_axons": (core.input_axons.n_axons, limits.input_axons),
            "output_axons": (core.output_axons.n_entries, limits.output_axons),
            "synapse_words": (int(words.sum()), limits.synapse_memory_words),
            "compartment_profiles": (int(comp.profile_decay_u.size), limits.compartment_profiles_max),
            "threshold_profiles": (int(comp.threshold_vth_mant.size), limits.threshold_profiles_max)}
    problems = [f"{where}: {name} {n} used, limit {limit}"
                for name, (n, limit) in used.items() if n > limit]
    if not np.array_equal(words, syn.words):
        problems.append(f"{where}: stored list words differ from the run formula "
                        f"({int(syn.words.sum())} stored, {int(words.sum())} recomputed)")
    mixed = regs.weight_mixed_sign
    illegal = (syn.weight < mixed.min) | (syn.weight > mixed.max) | ((syn.weight - mixed.min) % mixed.step != 0)
    if np.any(illegal):
        problems.append(f"{where}: {int(illegal.sum())} weights outside the legal mixed-sign range")
    if np.any(syn.delay_bits > limits.synapse_delay_bits_max):
        problems.append(f"{where}: delay bits above {limits.synapse_delay_bits_max}")
    held = syn.delay >> np.repeat(np.clip(syn.delay_bits, 0, 62), np.diff(syn.ptr))
    if np.any(held != 0):
        problems.append(f"{where}: {int(np.count_nonzero(held))} synapse delays do not fit "
                        "their list's delay bits")
    return problems


def _location_problems(core: CoreTables, target: Target, where: str) -> list[str]:
    if core.chip_id < target.n_chips and core.core_id < target.chip.cores_per_chip:
        return []
    return [f"{where}: no such core on {target.name} ({target.n_chips} chips x "
            f"{target.chip.cores_per_chip} cores)"]


def _compartment_problems(core: CoreTables, tables: Tables, where: str) -> list[str]:
    comp = core.compartments
    n_layers, n_profiles = len(tables.layers), comp.profile_decay_u.size
    problems = []
    if _out_of(comp.layer, 0, n_layers):
        return [f"{where}: compartment layer index outside 0..{n_layers - 1}"]
    sizes = np.array([layer.n_neurons for layer in tables.layers], np.int64)
    if np.any((comp.neuron < 0) | (comp.neuron >= sizes[comp.layer])):
        problems.append(f"{where}: compartment neuron index beyond its layer's size")
    if _out_of(comp.profile, 0, n_profiles):
        problems.append(f"{where}: compartment profile index outside 0..{n_profiles - 1}")
    if _out_of(comp.profile_threshold, 0, comp.threshold_vth_mant.size):
        problems.append(f"{where}: threshold profile index out of range")
    return problems


def _synapse_problems(core: CoreTables, target: Target, where: str) -> list[str]:
    syn, axons = core.synapses, core.input_axons
    problems = _csr_problems(syn.ptr, syn.offset.size, f"{where} synapse lists")
    if syn.weight.size != syn.offset.size or syn.delay.size != syn.offset.size:
        problems.append(f"{where}: synapse offset, weight and delay arrays differ in length")
    if problems:
        return problems
    if _out_of(axons.list, 0, syn.n_lists):
        return [f"{where}: input axon list id outside 0..{syn.n_lists - 1}"]
    if _out_of(axons.base, 0, target.chip.core.axon_compartment_base_max + 1):
        problems.append(f"{where}: input axon compartment base outside "
                        f"0..{target.chip.core.axon_compartment_base_max}")
    if np.any(syn.offset < 0):
        problems.append(f"{where}: negative synapse offset")
    list_of = np.repeat(np.arange(syn.n_lists), np.diff(syn.ptr))
    reach = np.full(syn.n_lists, -1, np.int64)
    np.maximum.at(reach, list_of, syn.offset)
    if np.any(axons.base + reach[axons.list] >= core.compartments.n_compartments):
        problems.append(f"{where}: an input axon's synapses reach past compartment "
                        f"{core.compartments.n_compartments - 1}")
    return problems


def _route_problems(routes: Routes, n_sources: int, axons_of: dict[tuple[int, int], int],
                    what: str) -> list[str]:
    problems = _csr_problems(routes.ptr, routes.chip.size, what)
    if routes.n_sources != n_sources:
        problems.append(f"{what}: {routes.n_sources} sources, expected {n_sources}")
    if not (routes.chip.size == routes.core.size == routes.axon.size):
        return problems + [f"{what}: chip, core and axon arrays differ in length"]
    keys = np.array(sorted(axons_of), np.int64).reshape(-1, 2)
    limit = np.array([axons_of[tuple(k)] for k in keys.tolist()], np.int64)
    flat = core_key(keys[:, 0], keys[:, 1])
    want = core_key(routes.chip, routes.core)
    pos = np.clip(np.searchsorted(flat, want), 0, max(len(flat) - 1, 0))
    exists = (flat[pos] == want) if len(flat) else np.zeros(want.size, bool)
    if not np.all(exists):
        problems.append(f"{what}: {int(np.count_nonzero(~exists))} routes lead to cores the "
                        "build does not hold")
    elif np.any((routes.axon < 0) | (routes.axon >= limit[pos])):
        problems.append(f"{what}: routes name input axons the destination core lacks")
    return problems


def _address_problems(tables: Tables) -> list[str]:
    """The address table and the compartment tables must describe one bijection."""
    comp_layer = np.concatenate([c.compartments.layer for c in tables.cores] or [np.zeros(0, np.int64)])
    comp_neuron = np.concatenate([c.compartments.neuron for c in tables.cores] or [np.zeros(0, np.int64)])
    n_comp = np.array([c.compartments.n_compartments for c in tables.cores], np.int64)
    start = np.concatenate([[0], np.cumsum(n_comp)[:-1]]).astype(np.int64)
    keys = tables.core_keys()
    problems = []
    for index, (layer, addr) in enumerate(zip(tables.layers, tables.neuron_addresses)):
        where = f"addresses/ (layer {layer.name})"
        want = core_key(addr.chip, addr.core)
        pos = np.clip(np.searchsorted(keys, want), 0, max(len(keys) - 1, 0))
        if addr.layer != layer.name or addr.compartment.size != layer.n_neurons or \
                not len(keys) or np.any(keys[pos] != want):
            problems.append(f"{where}: names cores the build does not hold or the wrong layer")
            continue
        if np.any((addr.compartment < 0) | (addr.compartment >= n_comp[pos])):
            problems.append(f"{where}: compartment index beyond its core's compartments")
            continue
        slot = start[pos] + addr.compartment
        if np.any(comp_layer[slot] != index) or np.any(comp_neuron[slot] != np.arange(layer.n_neurons)) \
                or np.count_nonzero(comp_layer == index) != layer.n_neurons:
            problems.append(f"{where}: disagrees with the compartment tables (a neuron placed "
                            "twice, not at all, or at another compartment)")
    return problems


def _core_name(core: CoreTables, tables: Tables) -> str:
    """``core (chip, core) (its layers)``, the layers when the compartment table names them."""
    index = np.unique(core.compartments.layer)
    names = [tables.layers[i].name for i in index if 0 <= i < len(tables.layers)]
    return f"core ({core.chip_id}, {core.core_id})" + (f" ({', '.join(names)})" if names else "")


def table_problems(tables: Tables, target: Target) -> list[str]:
    """Every index-range problem of ``tables`` on ``target`` (empty when all is in range)."""
    problems = []
    keys = [(c.chip_id, c.core_id) for c in tables.cores]
    if keys != sorted(set(keys)):
        problems.append("tables.json: cores are not unique and sorted by (chip, core)")
    axons_of = {(c.chip_id, c.core_id): c.input_axons.n_axons for c in tables.cores}
    for core in tables.cores:
        where = _core_name(core, tables)
        problems += _location_problems(core, target, where)
        problems += _compartment_problems(core, tables, where)
        structure = _synapse_problems(core, target, where)
        problems += structure or _limit_problems(core, target, where)
        problems += _route_problems(core.output_axons, core.compartments.n_compartments,
                                    axons_of, f"{where} output axons")
    n_inputs = int(np.prod(tables.input_shape))
    problems += _route_problems(tables.input_routes, n_inputs, axons_of, "input_routes/")
    if tables.event_map is not None:
        em = tables.event_map
        problems += _route_problems(Routes(em.offsets, em.chip, em.core, em.axon),
                                    em.n_addresses, axons_of, "event_map/")
    if not problems:
        problems += _address_problems(tables)
    return problems


def _ranges_problems(where: str, checks: dict[str, tuple[np.ndarray, IntRange]]) -> list[str]:
    """One problem per register whose values leave ``lo..hi`` of its range."""
    problems = []
    for name, (values, legal) in checks.items():
        values = np.asarray(values, np.int64)
        bad = np.count_nonzero((values < legal.min) | (values > legal.max))
        if bad:
            problems.append(f"{where}: {bad} {name} values outside the register range "
                            f"{legal.min}..{legal.max}")
    return problems


def _weight_range(target: Target) -> IntRange:
    regs = target.chip.registers
    return IntRange(min=min(regs.weight_mixed_sign.min, regs.weight_excitatory.min),
                    max=max(regs.weight_mixed_sign.max, regs.weight_excitatory.max))


def register_problems(tables: Tables, target: Target) -> list[str]:
    """Every core's register values against the target's register ranges."""
    regs, limits = target.chip.registers, target.chip.core
    delay_bits = IntRange(min=0, max=limits.synapse_delay_bits_max)
    storage = IntRange(min=min(FORMAT_DENSE, FORMAT_SPARSE), max=max(FORMAT_DENSE, FORMAT_SPARSE))
    problems = []
    for core in tables.cores:
        comp, syn = core.compartments, core.synapses
        where = f"cores/ (chip {core.chip_id} core {core.core_id})"
        problems += _ranges_problems(where, {
            "bias_mant": (comp.bias_mant, regs.bias_mant), "bias_exp": (comp.bias_exp, regs.bias_exp),
            "decay_u": (comp.profile_decay_u, regs.decay_u),
            "decay_v": (comp.profile_decay_v, regs.decay_v),
            "refract_delay": (comp.profile_refract_delay, regs.refract_delay),
            "vth_mant": (comp.threshold_vth_mant, regs.vth_mant),
            "vmin/vmax": (np.array([comp.vmin, comp.vmax]), regs.voltage),
            "synapse weight": (syn.weight, _weight_range(target)),
            "wgt_exp": (syn.wgt_exp, regs.weight_exponent),
            "storage format": (syn.storage, storage), "delay_bits": (syn.delay_bits, delay_bits),
            "synaptic delay": (syn.delay, regs.synaptic_delay)})
        if comp.vmin > 0 or comp.vmax < 0:
            problems.append(f"{where}: voltage range {comp.vmin}..{comp.vmax} does not hold 0")
    return problems


def qgraph_register_problems(qgraph: QuantizedGraph, target: Target) -> list[str]:
    """Every quantized layer's registers and weights against the target's ranges."""
    regs = target.chip.registers
    problems = _ranges_problems("qgraph.json", {"vmin/vmax": (np.array([qgraph.vmin, qgraph.vmax]),
                                                              regs.voltage)})
    for layer in qgraph.layers:
        comp = layer.compartment
        problems += _ranges_problems(f"qgraph/ (layer {layer.name})", {
            "weight": (layer.weight, _weight_range(target)),
            "wgt_exp": (np.array([layer.wgt_exp]), regs.weight_exponent),
            "bias_mant": (comp.bias_mant, regs.bias_mant), "bias_exp": (np.array([comp.bias_exp]), regs.bias_exp),
            "decay_u": (np.array([comp.decay_u]), regs.decay_u),
            "decay_v": (np.array([comp.decay_v]), regs.decay_v),
            "refract_delay": (np.array([comp.refract_delay]), regs.refract_delay),
            "vth_mant": (np.array([comp.vth_mant]), regs.vth_mant),
            "synaptic delay": (np.zeros(0) if layer.delay is None else layer.delay, regs.synaptic_delay)})
    return problems

r"""Flattening the tables for the reference-simulator kernel (:mod:`.reference_kernel`).

All cores are laid out in global index spaces once, at load: compartment ``k`` of core
position ``c`` is ``comp_offset[c] + k``, input axon ``a`` is ``axon_offset[c] + a``; routes
become global axon ids. Every table is checked to stay inside the tables (a wrong index is an
:class:`~snncompiler.errors.ArtifactError`, never a wrong memory access in the kernel).

Synapse values are the products :math:`w_s = W_s 2^{6 + e_L}` (with the chip's floor for
negative exponents: :func:`snncompiler.quant.synaptic_weight`), divided by the largest power
of two common to their list and stored in the narrowest integer type that holds them (int8
for DodgeNet). Each axon's entries are packed into one 32-byte row of ``axon_table``
(columns ``AXON_*``), its list into runs of consecutive targets (:func:`_axon_arrays`).
The output axons of a compartment that are one run each become one *joined* axon, so that
its spike is one message (:func:`_join_routes`); joined axons are numbered after the
tables' axons. Profiles become constants of *segments*, runs of compartments within a
kernel block that share them (:mod:`snncompiler.quant`, :func:`_segments`). The kernel is
memory-bound, so every array is as narrow as its values allow.

Synaptic delays: lists are split by delay and axons into one *row* per delay
(:mod:`.delay_rows`); ``axon_table`` has one row per such row, and routes name rows.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from snncompiler.errors import ArtifactError
from snncompiler.quant import bias_value, current_multiplier, synaptic_weight, voltage_multiplier
from snncompiler.sim.delay_rows import ring_geometry, split_by_delay, split_routes
from snncompiler.sim.energy import mesh_hops
from snncompiler.sim.reference_kernel import (AXON_BASE, AXON_FIRST_HI, AXON_RUN_HI,
                                              AXON_RUN_LO, AXON_SHIFT, AXON_SYN_HI,
                                              AXON_SYN_LO, AXON_TARGET, BLOCK_BITS, RUN_OFFSET,
                                              RUN_SYNAPSE, KIND_BOARD, KIND_CHIP, KIND_CORE, SEG_ALWAYS,
                                              SEG_BIAS, SEG_CORE, SEG_FIRST, SEG_MULT_U,
                                              SEG_MULT_V, SEG_REFRACT, SEG_SIZE, SEG_THRESHOLD,
                                              SEG_VMAX, SEG_VMIN)
from snncompiler.ir.tables import Tables, offsets
from snncompiler.target import Target

#: The flat arrays the kernel reads: ``axon_table`` (columns ``AXON_*`` of
#: :mod:`.reference_kernel`), the lists' runs (``run``) and the scaled synapse values
#: (:func:`_axon_arrays`). Per compartment: its output axons
#: ``out_axon[out_ptr[c]:out_ptr[c + 1]]``, the counters one of its spikes adds
#: (``spike_cost``: messages within a core, between cores, between chips, east-west and
#: north-south hops), its refractory delay (the type of the kernel's refractory counts),
#: whether it is always active, its core and flat neuron index (``comp_neuron``: the
#: layers' neurons numbered one after the other, -1 for a compartment no neuron names). Its
#: other constants are per *segment* (:func:`_segments`). A *joined* axon's parts are
#: ``part_*[part_ptr[a]:part_ptr[a + 1]]`` (:func:`_join_routes`; empty for the others).
#: ``axon_delay``: per row of ``axon_table``, the delay of its synapses; ``axon_split``: the
#: rows of each tables axon; ``ring_slots``, ``ring_stride``: the accumulator ring
#: (:mod:`.delay_rows`).
FlatNetwork = namedtuple("FlatNetwork", (
    "axon_table", "run", "syn_weight", "out_ptr", "out_axon", "spike_cost",
    "refract", "always_active", "comp_core", "comp_neuron", "segment", "block_segments",
    "part_ptr", "part_target", "part_size", "part_core", "axon_delay", "axon_split",
    "ring_slots", "ring_stride"))


def global_axons(tables: Tables, axon_offset: np.ndarray, chip: np.ndarray, core: np.ndarray,
                  axon: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """Global axon ids and core positions of ``(chip, core, axon)`` route entries."""
    index = tables.core_index()
    pos = tables.core_positions(chip, core).clip(0, len(tables.cores) - 1)
    keys = np.array([[c.chip_id, c.core_id] for c in tables.cores], np.int64).reshape(-1, 2)
    n_axons = np.diff(axon_offset)
    bad = (keys[pos, 0] != chip) | (keys[pos, 1] != core) | (axon < 0) | (axon >= n_axons[pos])
    if index and bad.any():
        e = int(np.flatnonzero(bad)[0])
        raise ArtifactError(f"{where}: {int(bad.sum())} route entries lead nowhere",
                            [f"first: entry {e} -> chip {chip[e]} core {core[e]} axon {axon[e]}",
                             "the tables are corrupt; rebuild them with snnc compile"])
    return axon_offset[pos] + axon, pos


def _synapse_arrays(tables: Tables, comp_offset: np.ndarray) -> dict[str, np.ndarray]:
    """Global axon/list/synapse arrays with targets checked to stay inside their core."""
    shift = tables.weight_shift
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (
        "axon_list", "axon_base", "list_ptr", "offset", "weight", "delay")}
    n_syn = n_lists_before = 0
    for pos, core in enumerate(tables.cores):
        syn, ax = core.synapses, core.input_axons
        n_lists = syn.n_lists
        if ax.n_axons and (ax.list.min() < 0 or ax.list.max() >= n_lists):
            raise ArtifactError(f"chip {core.chip_id} core {core.core_id}: an input axon names "
                                f"a synapse list outside 0..{n_lists - 1}")
        lengths = np.diff(syn.ptr)
        last = np.full(n_lists, -1, np.int64)
        np.maximum.at(last, np.repeat(np.arange(n_lists), lengths), syn.offset)
        reach = ax.base + last[ax.list]
        if ax.n_axons and (reach.max() >= core.compartments.n_compartments or
                           (ax.base < 0).any() or (syn.offset.size and syn.offset.min() < 0)):
            raise ArtifactError(f"chip {core.chip_id} core {core.core_id}: a synapse targets a "
                                f"compartment outside 0..{core.compartments.n_compartments - 1}")
        owner_exp = np.repeat(syn.wgt_exp, lengths)
        scaled = np.empty(syn.weight.size, np.int64)
        for e in np.unique(syn.wgt_exp):
            mine = owner_exp == e
            scaled[mine] = synaptic_weight(syn.weight[mine], int(e), shift)
        parts["weight"].append(scaled)
        parts["axon_list"].append(ax.list + n_lists_before)
        parts["axon_base"].append(comp_offset[pos] + ax.base)
        parts["list_ptr"].append(syn.ptr[:-1] + n_syn)
        parts["offset"].append(syn.offset)
        parts["delay"].append(syn.delay)
        n_syn += syn.weight.size
        n_lists_before += n_lists
    parts["list_ptr"].append(np.array([n_syn], np.int64))
    return {k: np.concatenate(v).astype(np.int64) if v else np.zeros(0, np.int64)
            for k, v in parts.items()}


def _compartment_arrays(tables: Tables, target: Target) -> dict[str, np.ndarray]:
    """Per global compartment: the constants of its profile, bias and core (module docstring)."""
    regs = target.chip.registers
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (
        "mult_u", "mult_v", "bias", "threshold", "refract", "vmin", "vmax", "comp_core")}
    for pos, core in enumerate(tables.cores):
        comp = core.compartments
        n, prof = comp.n_compartments, comp.profile
        threshold = comp.threshold_vth_mant[comp.profile_threshold] << tables.threshold_shift
        parts["mult_u"].append(current_multiplier(comp.profile_decay_u, regs.decay_bits)[prof])
        parts["mult_v"].append(voltage_multiplier(comp.profile_decay_v, regs.decay_bits)[prof])
        parts["bias"].append(bias_value(comp.bias_mant, comp.bias_exp))
        parts["threshold"].append(threshold[prof])
        parts["refract"].append(comp.profile_refract_delay[prof])
        parts["vmin"].append(np.full(n, comp.vmin, np.int64))
        parts["vmax"].append(np.full(n, comp.vmax, np.int64))
        parts["comp_core"].append(np.full(n, pos, np.int64))
    arrays = {k: np.concatenate(v).astype(np.int64) for k, v in parts.items()}
    # Rest (u = v = 0, no count) is a fixed point only without bias, with 0 in [vmin, vmax]
    # and a threshold >= 0; any other compartment is advanced every step.
    arrays["always_active"] = ((arrays["bias"] != 0) | (arrays["vmin"] > 0) |
                               (arrays["vmax"] < 0) | (arrays["threshold"] < 0))
    return arrays


def _output_routes(tables: Tables, target: Target, axon_offset: np.ndarray) -> dict[str, np.ndarray]:
    """Per global compartment, its output axons as global axon ids, kinds and mesh hops."""
    ptr, chips, cores, axons, src_chip, src_core = [np.zeros(1, np.int64)], [], [], [], [], []
    n_entries = 0
    for core in tables.cores:
        out = core.output_axons
        ptr.append(out.ptr[1:] + n_entries)
        n_entries += out.n_entries
        chips.append(out.chip)
        cores.append(out.core)
        axons.append(out.axon)
        src_chip.append(np.full(out.n_entries, core.chip_id, np.int64))
        src_core.append(np.full(out.n_entries, core.core_id, np.int64))
    chip, core, axon, s_chip, s_core = (np.concatenate(p).astype(np.int64)
                                        for p in (chips, cores, axons, src_chip, src_core))
    out_axon, _ = global_axons(tables, axon_offset, chip, core, axon, "output axons")
    kind = np.where(chip != s_chip, KIND_BOARD, np.where(core != s_core, KIND_CHIP, KIND_CORE))
    hops_ew, hops_ns = mesh_hops(target, s_chip, s_core, chip, core)
    out_ptr = np.concatenate(ptr).astype(np.int64)
    owner = np.repeat(np.arange(out_ptr.size - 1), np.diff(out_ptr))
    columns = (kind == KIND_CORE, kind == KIND_CHIP, kind == KIND_BOARD, hops_ew, hops_ns)
    spike_cost = np.stack([np.bincount(owner, weights=w, minlength=out_ptr.size - 1)
                           for w in columns], axis=1).round().astype(np.int64)
    return {"out_ptr": _narrow(out_ptr), "out_axon": _narrow(out_axon),
            "spike_cost": _narrow(spike_cost.reshape(-1, 5))}


def _axon_arrays(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    r"""``axon_table`` (columns ``AXON_*``), the lists' *runs* and the scaled synapse values.

    A run is a maximal stretch of a list whose offsets go up by one from synapse to synapse:
    synapses ``run[j, RUN_SYNAPSE]:run[j + 1, RUN_SYNAPSE]`` reach ``base + run[j,
    RUN_OFFSET]`` onwards, one compartment each (the last row is a sentinel). An axon's runs
    are its list's; the first is inline in its row, the others are rows
    ``AXON_RUN_LO:AXON_RUN_HI``. ``AXON_SHIFT`` is the largest
    :math:`s` for which :math:`2^s` divides every value of its list, and ``syn_weight``
    holds :math:`w_s 2^{-s}`: the kernel adds :math:`(k 2^s)(w_s 2^{-s}) = k w_s` exactly,
    from int8 values for DodgeNet's :math:`W 2^{6 + e}` (half the traffic of int16). All
    in the narrowest integer type (:func:`_narrow`): the kernel is memory-bound.
    """
    axon_list, axon_base, list_ptr, offset, weight = (arrays[k] for k in (
        "axon_list", "axon_base", "list_ptr", "offset", "weight"))
    n_lists, n_syn = list_ptr.size - 1, offset.size
    owner = np.repeat(np.arange(n_lists), np.diff(list_ptr))
    opens = np.ones(n_syn, bool)
    opens[1:] = (offset[1:] != offset[:-1] + 1) | (owner[1:] != owner[:-1])
    run_first = np.flatnonzero(opens)
    run_ptr = offsets(np.bincount(owner[run_first], minlength=n_lists).tolist())
    run = np.zeros((run_first.size + 1, 2), np.int64)
    run[:, RUN_SYNAPSE], run[:-1, RUN_OFFSET] = np.append(run_first, n_syn), offset[run_first]
    bits = np.zeros(n_lists, np.int64)
    np.bitwise_or.at(bits, owner, np.abs(weight))
    shift = sum((bits & ((1 << s) - 1)) == 0 for s in range(1, 62)) * (bits != 0)
    run_lo, run_hi = run_ptr[axon_list], run_ptr[axon_list + 1]
    some = run_hi > run_lo
    # Run starts and offsets, padded so that the first run of any list (empty ones too)
    # and the start of the run after it can be looked up.
    run_start, run_offset = np.append(run[:, RUN_SYNAPSE], n_syn), np.append(run[:, RUN_OFFSET], 0)
    table = np.zeros((axon_list.size, 8), np.int64)
    # An axon with an empty list reaches no compartment: its target is 0, so the kernel's
    # core lookup ``comp_core[target]`` stays inside, and its first run is empty.
    syn_lo, syn_hi = list_ptr[axon_list], list_ptr[axon_list + 1]
    for column, values in ((AXON_SYN_LO, syn_lo), (AXON_SYN_HI, syn_hi),
                           (AXON_FIRST_HI, np.where(some, run_start[run_lo + 1], syn_lo)),
                           (AXON_TARGET, np.where(some, axon_base + run_offset[run_lo], 0)),
                           (AXON_SHIFT, shift[axon_list]), (AXON_BASE, axon_base),
                           (AXON_RUN_LO, np.where(some, run_lo + 1, run_hi)),
                           (AXON_RUN_HI, run_hi)):
        table[:, column] = values
    return {"axon_table": _narrow(table), "run": _narrow(run),
            "syn_weight": _narrow(weight >> shift[owner])}


def _join_routes(axons: dict[str, np.ndarray], routes: dict[str, np.ndarray],
                 comp_core: np.ndarray, enabled: bool = True) -> dict[str, np.ndarray]:
    r"""One message per spike where a compartment's output axons can be *joined*.

    A compartment whose output axons (two or more rows) each have a list of one run, all with
    the same shift and delay, gets one joined axon instead: a new row of ``axon_table`` whose values are
    theirs one after the other (a copy at the end of ``syn_weight``) and whose *parts* are
    their runs, part ``i`` adding ``part_size[i]`` values to the compartments from
    ``part_target[i]`` on, in core ``part_core[i]``. A layer split over several cores is so:
    a spike into DodgeNet's fc1, spread over 10 cores, reads one row and one stretch of 512
    values instead of 10 rows and 10 stretches scattered over the cores' memories, and makes
    the same additions (an integer sum does not depend on its order). What a spike costs on
    the chip is unchanged: its messages and hops come from the original routes
    (``spike_cost``), its synaptic operations are counted per part's core.
    """
    table, weight, axon_delay = axons["axon_table"].astype(np.int64), axons["syn_weight"], axons["axon_delay"]
    out_ptr, out_axon = routes["out_ptr"].astype(np.int64), routes["out_axon"].astype(np.int64)
    n_axons, n_comp = table.shape[0], out_ptr.size - 1
    n_out = np.diff(out_ptr)
    owner = np.repeat(np.arange(n_comp), n_out)
    row = table[out_axon]
    length = row[:, AXON_SYN_HI] - row[:, AXON_SYN_LO]
    single = (row[:, AXON_RUN_LO] >= row[:, AXON_RUN_HI]) & (length > 0)
    same = np.ones(n_comp, bool)
    for values in (row[:, AXON_SHIFT], axon_delay[out_axon].astype(np.int64)):
        low, high = np.full(n_comp, np.iinfo(np.int64).max), np.full(n_comp, -1)
        np.minimum.at(low, owner, values)
        np.maximum.at(high, owner, values)
        same &= low == high
    joined = (enabled & (n_out > 1) & same
              & (np.bincount(owner, weights=~single, minlength=n_comp) == 0))
    mine = joined[owner]  # the route entries that a joined axon replaces, in route order
    comp = np.flatnonzero(joined)
    n_new = comp.size
    total = np.bincount(owner[mine], weights=length[mine], minlength=n_comp)[comp].astype(np.int64)
    lo = weight.size + offsets(total.tolist())[:-1]
    new = np.zeros((n_new, table.shape[1]), np.int64)
    new[:, AXON_SYN_LO], new[:, AXON_SYN_HI], new[:, AXON_FIRST_HI] = lo, lo + total, lo + total
    first = out_ptr[comp]  # each joined compartment's first route entry
    new[:, AXON_TARGET] = new[:, AXON_BASE] = row[first, AXON_TARGET]
    new[:, AXON_SHIFT] = row[first, AXON_SHIFT]
    starts, sizes = row[mine, AXON_SYN_LO], length[mine]
    copy = np.repeat(starts - offsets(sizes.tolist())[:-1], sizes) + np.arange(int(sizes.sum()))
    # Routes: a joined compartment's entries become its one joined axon, in its first's place.
    new_axon = out_axon.copy()
    new_axon[first] = n_axons + np.arange(n_new)
    keep = ~mine
    keep[first] = True
    new_axon = new_axon[keep]
    new_ptr = offsets(np.where(joined, 1, n_out).tolist())
    n_parts = np.zeros(n_axons + n_new, np.int64)
    n_parts[n_axons:] = n_out[comp]
    targets = row[mine, AXON_TARGET]
    return {"axon_table": _narrow(np.concatenate([table, new])), "run": axons["run"],
            "axon_delay": _narrow(np.concatenate([axon_delay, axon_delay[out_axon[first]]])),
            "syn_weight": np.concatenate([weight, weight[copy]]),  # already narrow
            "out_ptr": _narrow(new_ptr), "out_axon": _narrow(new_axon),
            "spike_cost": routes["spike_cost"], "part_ptr": _narrow(offsets(n_parts.tolist())),
            "part_target": _narrow(targets), "part_size": _narrow(sizes),
            "part_core": _narrow(comp_core[targets])}


def _segments(constants: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``segment`` (columns ``SEG_*``) and ``block_segments``: each kernel block cut into runs
    of consecutive compartments that share every constant and the core; the segments of
    block ``b`` are rows ``block_segments[b]:block_segments[b + 1]``."""
    columns = {SEG_MULT_U: "mult_u", SEG_MULT_V: "mult_v", SEG_BIAS: "bias",
               SEG_THRESHOLD: "threshold", SEG_REFRACT: "refract", SEG_VMIN: "vmin",
               SEG_VMAX: "vmax", SEG_ALWAYS: "always_active", SEG_CORE: "comp_core"}
    n = constants["comp_core"].size
    start = np.arange(n) & ((1 << BLOCK_BITS) - 1) == 0
    for name in columns.values():
        start[1:] |= constants[name][1:] != constants[name][:-1]
    first = np.flatnonzero(start)
    segment = np.zeros((first.size, 12), np.int64)
    segment[:, SEG_FIRST] = first
    segment[:, SEG_SIZE] = np.diff(np.append(first, n))
    for column, name in columns.items():
        segment[:, column] = constants[name][first]
    n_blocks = (n + (1 << BLOCK_BITS) - 1) >> BLOCK_BITS
    block_segments = np.searchsorted(first >> BLOCK_BITS, np.arange(n_blocks + 1)).astype(np.int64)
    return {"segment": _narrow(segment), "block_segments": _narrow(block_segments)}


def _check_int32_state(tables: Tables, target: Target) -> None:
    """The kernel holds q, u and v in int32 (its module docstring proves when that is exact)."""
    regs, limit = target.chip.registers, np.iinfo(np.int32)
    problems = [f"{name} = {bits}: the reference simulator needs at most {most}"
                for name, bits, most in (("input_bits", regs.input_bits, 31),
                                         ("current_bits", regs.current_bits, 30))
                if bits > most]
    problems += [f"chip {c.chip_id} core {c.core_id}: vmin..vmax = {c.compartments.vmin}.."
                 f"{c.compartments.vmax} does not fit int32" for c in tables.cores
                 if c.compartments.vmin < limit.min or c.compartments.vmax > limit.max]
    problems += [f"chip {c.chip_id} core {c.core_id}: a refractory delay does not fit int32"
                 for c in tables.cores if c.compartments.profile_refract_delay.size
                 and not 0 <= c.compartments.profile_refract_delay.min()
                 <= c.compartments.profile_refract_delay.max() <= limit.max]
    if problems:
        raise ArtifactError("the tables or target exceed the reference simulator's int32 state",
                            problems)


def _narrow(values: np.ndarray) -> np.ndarray:
    """``values`` in the narrowest of int8, int16, int32, int64 that holds them (booleans kept)."""
    if values.dtype == bool:
        return values
    for dtype in (np.int8, np.int16, np.int32):
        info = np.iinfo(dtype)
        if values.size == 0 or (values.min() >= info.min and values.max() <= info.max):
            return values.astype(dtype)
    return values


def _neuron_index(compartment_layer: np.ndarray, compartment_neuron: np.ndarray,
                  layer_sizes: list[int]) -> np.ndarray:
    """Flat neuron index (layers one after the other) of every compartment, -1 for none."""
    first = offsets(layer_sizes)
    return np.where(compartment_layer >= 0, first[compartment_layer] + compartment_neuron, -1)


def flatten(tables: Tables, target: Target, comp_offset: np.ndarray, axon_offset: np.ndarray,
            compartment_layer: np.ndarray, compartment_neuron: np.ndarray,
            join_routes: bool = True) -> FlatNetwork:
    """The kernel's arrays for ``tables`` (module docstring; raises ArtifactError);
    ``join_routes=False`` keeps every route as it is (:func:`_join_routes`: the same results,
    more messages), for comparing the two."""
    _check_int32_state(tables, target)
    arrays = split_by_delay(_synapse_arrays(tables, comp_offset))
    constants = _compartment_arrays(tables, target)
    segments = _segments(constants)
    constants["comp_neuron"] = _neuron_index(compartment_layer, compartment_neuron,
                                             [layer.n_neurons for layer in tables.layers])
    routes = _output_routes(tables, target, axon_offset)
    out_ptr, out_axon = split_routes(routes["out_ptr"], routes["out_axon"], arrays["axon_split"])
    routes.update(out_ptr=_narrow(out_ptr), out_axon=_narrow(out_axon))
    axons = _axon_arrays(arrays)
    axons["axon_delay"] = _narrow(arrays["axon_delay"])
    slots, stride = ring_geometry(int(comp_offset[-1]), int(arrays["axon_delay"].max(initial=0)))
    return FlatNetwork(**_join_routes(axons, routes, constants["comp_core"], join_routes),
                       **{k: _narrow(constants[k]) for k in ("refract", "always_active", "comp_core",
                                                          "comp_neuron")},
                       **segments, axon_split=arrays["axon_split"], ring_slots=slots,
                       ring_stride=stride)

"""The reference simulator over the tables against the quantized-graph simulator, bit for bit.

Tables come from tests/naive_tables.py (an obvious builder independent of the compiler's
partition and place stages); the oracle is :func:`snncompiler.sim.quantized.simulate_quantized`,
which never sees the tables.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from torch import nn

import snncompiler.nn as snn
from naive_tables import naive_tables
from conftest import active_dodgenet
from snncompiler.errors import ArtifactError, SimulationInputError
from snncompiler.ir.event_map import input_address
from snncompiler.frontends.torch_fx import trace
from snncompiler.passes.quantize import QuantizeOptions, quantize
from snncompiler.sim.compartment import CompartmentConstants, compartment_step
from snncompiler.sim.quantized import simulate_quantized, with_drain
from snncompiler.sim.reference import load_program, simulate_addresses, simulate_tables
from snncompiler.sim.reference_kernel import (AXON_BASE, AXON_FIRST_HI, AXON_RUN_HI, AXON_RUN_LO,
                                              AXON_SHIFT, AXON_SYN_HI, AXON_SYN_LO, AXON_TARGET,
                                              RUN_OFFSET, RUN_SYNAPSE, advance)
from snncompiler.target import TARGETS_DIR, load_target
from snncompiler.ir.tables import Tables


def small_target(tmp_path, compartments: int, cores_per_chip: int, chips: tuple[int, int]):
    """A Loihi 1 copy with tiny cores, few cores per chip and a ``chips`` grid of chips."""
    chip = yaml.safe_load((TARGETS_DIR / "loihi1.yaml").read_text())
    chip["core"]["compartments"] = compartments
    chip["cores_per_chip"] = cores_per_chip
    chip["cores_per_tile"] = 2
    chip["tile_grid"] = [cores_per_chip // 2, 1]
    (tmp_path / "tiny-chip.yaml").write_text(yaml.safe_dump(chip))
    board = {"name": "tiny-board", "chip": "tiny-chip.yaml", "n_chips": chips[0] * chips[1],
             "chip_grid": list(chips)}
    (tmp_path / "tiny-board.yaml").write_text(yaml.safe_dump(board))
    return load_target(tmp_path / "tiny-board.yaml")


def random_model(rng) -> tuple[nn.Sequential, tuple[int, ...]]:
    """A random chain: conv (stride, padding) / avg pool / dense layers, random neurons."""
    channels, size = int(rng.integers(1, 4)), int(rng.integers(4, 9))
    shape = (channels, size, size)
    modules: list[nn.Module] = []
    for _ in range(int(rng.integers(1, 4))):
        kind = rng.choice(["conv", "pool", "dense"]) if len(shape) == 3 else "dense"
        if kind == "conv" and shape[1] >= 3:
            out, k = int(rng.integers(1, 5)), int(rng.integers(1, 4))
            stride, pad = int(rng.integers(1, 3)), int(rng.integers(0, 2))
            modules.append(snn.Conv2d(shape[0], out, k, stride=stride, padding=pad))
            side = (shape[1] + 2 * pad - k) // stride + 1
            shape = (out, side, side)
        elif kind == "pool" and shape[1] >= 2:
            modules.append(snn.AvgPool2d(2))
            shape = (shape[0], shape[1] // 2, shape[2] // 2)
        else:
            if len(shape) == 3:
                modules.append(snn.Flatten())
            out = int(rng.integers(2, 30))
            modules.append(snn.Linear(int(np.prod(shape)), out))
            shape = (out,)
        has_bias = bool(rng.random() < 0.5)
        modules.append(snn.CubaLIF(current_decay=float(rng.choice([0.0, 0.5, 0.75])),
                                   voltage_decay=float(rng.choice([0.5, 0.9, 0.96875, 1.0])),
                                   threshold=float(rng.uniform(0.2, 1.5)),
                                   refractory_steps=int(rng.integers(1, 5)),
                                   bias_shape=shape if has_bias else None))
    model = nn.Sequential(*modules)
    with torch.no_grad():
        for module in model:
            if isinstance(module, (nn.Conv2d, nn.Linear)):
                module.weight.mul_(float(rng.uniform(1.0, 6.0)))
            if isinstance(module, snn.CubaLIF) and module.bias is not None:
                module.bias.uniform_(-0.3, 0.3)
    return model, (channels, size, size)


def assert_bit_exact(ref, expected) -> int:
    """Every layer, step, sample and neuron equal; returns the total spike count."""
    for name, spikes in expected.spikes.items():
        diff = np.argwhere(ref.spikes[name] != spikes)
        assert diff.size == 0, f"layer {name}: first difference at (step, sample, neuron) {diff[0]}"
    return sum(int(s.sum()) for s in expected.spikes.values())


@pytest.mark.parametrize("seed", range(52))
def test_random_networks_bit_exact(seed, tmp_path):
    rng = np.random.default_rng(seed)
    model, input_shape = random_model(rng)
    target = (small_target(tmp_path, int(rng.integers(8, 40)), 4, (2, 2)) if seed % 3 == 0 else
              load_target("wolf-mountain" if seed % 3 == 1 else "kapoho-bay"))
    options = QuantizeOptions(weight_exponent=int(rng.choice([0, 0, 2, -1])))
    qgraph = quantize(trace(model, input_shape), target, options).qgraph
    cap = min(target.chip.core.compartments, int(rng.integers(5, 60)))
    tables = naive_tables(qgraph, target, cap=cap, seed=seed)
    # Several arrivals per input and step (up to 120) drive q and u to their wrap limits.
    heavy = rng.random() < 0.4
    counts = rng.integers(0, 120 if heavy else 2, (20, 2, int(np.prod(input_shape))))
    x = with_drain(counts * (rng.random(counts.shape) < 0.3), len(qgraph.layers) + 2)
    ref = simulate_tables(load_program(tables, target), x)
    total = assert_bit_exact(ref, simulate_quantized(qgraph, target, x))
    assert ref.counters["spikes"] == total
    assert ref.counters["input_spikes"] == int(x.sum())


def dodgenet_case(dodgenet, kapoho):
    model = active_dodgenet(dodgenet)
    qgraph = quantize(trace(model, dodgenet.INPUT_SHAPE), kapoho).qgraph
    x = with_drain(dodgenet.example_input(steps=20, batch=2, rate=0.06, seed=1).numpy().astype(np.int64), 7)
    return qgraph, x


def test_dodgenet_bit_exact_through_input_routes_and_event_map(dodgenet, kapoho):
    qgraph, x = dodgenet_case(dodgenet, kapoho)
    program = load_program(naive_tables(qgraph, kapoho, seed=3), kapoho)
    expected = simulate_quantized(qgraph, kapoho, x)
    assert all(s.sum() > 0 for s in expected.spikes.values())
    assert_bit_exact(simulate_tables(program, x), expected)
    # The same spikes as input addresses (paper Eq. 3) through the event map.
    samples = []
    for b in range(x.shape[1]):
        step, p, y, col = np.nonzero(x[:, b].reshape(x.shape[0], *dodgenet.INPUT_SHAPE))
        samples.append((step, input_address(col, y, p, dodgenet.INPUT_SHAPE[1])))
    by_events = simulate_addresses(program, x.shape[0], samples)
    assert_bit_exact(by_events, expected)
    assert by_events.counters["messages_between_chips"] > 0


def tiny_net(kapoho):
    model = nn.Sequential(snn.Linear(6, 5), snn.CubaLIF(current_decay=0.5, voltage_decay=0.5, threshold=0.5),
                          snn.Linear(5, 3), snn.CubaLIF(current_decay=0.5, voltage_decay=0.5, threshold=0.5))
    with torch.no_grad():
        model[0].weight.fill_(1.0)
        model[2].weight.fill_(1.0)
    return quantize(trace(model, (6,)), kapoho).qgraph


def test_resting_compartments_are_not_touched(kapoho):
    qgraph = tiny_net(kapoho)
    program = load_program(naive_tables(qgraph, kapoho, seed=0), kapoho)
    silent = simulate_tables(program, np.zeros((50, 1, 6), np.int64))
    assert silent.counters["compartment_updates"] == 0 and silent.counters["synaptic_ops"] == 0
    runs = []
    for steps in (50, 500):
        x = np.zeros((steps, 1, 6), np.int64)
        x[0, 0, 0] = 1
        runs.append(simulate_tables(program, x))
    # One input spike reaches 5 synapses; updates stop once every state has decayed to rest,
    # so ten times the steps cost no more updates.
    assert runs[0].counters["synaptic_ops"] >= 5
    assert 0 < runs[0].counters["compartment_updates"] < 50 * 8 / 2
    assert runs[1].counters["compartment_updates"] == runs[0].counters["compartment_updates"]


def test_advance_matches_compartment_step_at_the_limits(kapoho):
    regs = kapoho.chip.registers
    rng = np.random.default_rng(0)
    n = 4000
    lim = 1 << regs.current_bits
    u = rng.integers(-lim, lim, n)
    v = rng.integers(regs.voltage.min, regs.voltage.max + 1, n)
    r = rng.integers(0, 4, n)
    q = rng.integers(-4 * lim, 4 * lim, n)
    const = CompartmentConstants(mult_u=rng.integers(0, 4097, n), mult_v=rng.integers(0, 4097, n),
                                 bias=rng.integers(-4095, 4096, n) << rng.integers(0, 8, n),
                                 threshold=rng.integers(1, 1 << 17, n) << 6,
                                 refract_delay=rng.integers(1, 64, n), vmin=regs.voltage.min,
                                 vmax=regs.voltage.max, decay_bits=regs.decay_bits,
                                 current_bits=regs.current_bits)
    from snncompiler.quant import wrap_signed
    want = compartment_step(u, v, r, wrap_signed(q, regs.input_bits), const)
    got = np.array([advance(u[i], v[i], r[i], q[i], const.mult_u[i], const.mult_v[i], const.bias[i],
                            const.threshold[i], const.refract_delay[i], const.vmin, const.vmax,
                            regs.decay_bits, regs.input_bits, regs.current_bits) for i in range(n)])
    for k in range(4):
        np.testing.assert_array_equal(got[:, k], want[k].astype(np.int64))


def corrupt(tables: Tables, core_index: int, **synapse_fields) -> Tables:
    core = tables.cores[core_index]
    cores = list(tables.cores)
    cores[core_index] = dataclasses.replace(core, synapses=dataclasses.replace(core.synapses, **synapse_fields))
    return Tables(**{**tables.__dict__, "cores": tuple(cores)})


def test_out_of_range_tables_are_refused_not_run(kapoho):
    tables = naive_tables(tiny_net(kapoho), kapoho, seed=0)
    offset = tables.cores[0].synapses.offset.copy()
    offset[0] = 10_000
    with pytest.raises(ArtifactError, match="outside"):
        load_program(corrupt(tables, 0, offset=offset), kapoho)


def test_bad_inputs_are_typed_errors(kapoho):
    program = load_program(naive_tables(tiny_net(kapoho), kapoho, seed=0), kapoho)
    with pytest.raises(SimulationInputError, match="has 7 values"):
        simulate_tables(program, np.zeros((3, 1, 7), np.int64))
    with pytest.raises(SimulationInputError, match="no event map"):
        simulate_addresses(program, 3, [(np.zeros(1, np.int64), np.zeros(1, np.int64))])


def compiled_tables(qgraph, target):
    """The compiler's own tables: partition, place and build_tables."""
    from snncompiler.passes.partition import partition
    from snncompiler.passes.place import place
    from snncompiler.passes.tables_build import build_tables
    return build_tables(qgraph, place(partition(qgraph, target), target), target)


def test_dodgenet_bit_exact_on_the_compilers_tables(dodgenet, kapoho):
    qgraph, x = dodgenet_case(dodgenet, kapoho)
    tables = compiled_tables(qgraph, kapoho)
    assert len(tables.cores) > 1
    assert_bit_exact(simulate_tables(load_program(tables, kapoho), x), simulate_quantized(qgraph, kapoho, x))


@pytest.mark.parametrize("seed", range(100, 112))
def test_random_networks_bit_exact_on_the_compilers_tables(seed):
    rng = np.random.default_rng(seed)
    model, input_shape = random_model(rng)
    target = load_target("wolf-mountain" if seed % 2 else "kapoho-bay")
    qgraph = quantize(trace(model, input_shape), target).qgraph
    counts = rng.integers(0, 60, (15, 2, int(np.prod(input_shape))))
    x = with_drain(counts * (rng.random(counts.shape) < 0.3), len(qgraph.layers) + 2)
    program = load_program(compiled_tables(qgraph, target), target)
    assert_bit_exact(simulate_tables(program, x), simulate_quantized(qgraph, target, x))


def tables_oracle(tables: Tables, target, raster: np.ndarray):
    """An obvious executor of the tables, one sample: every compartment of every core is
    stepped each step (:func:`compartment_step`) and input is delivered synapse by synapse.

    Returns spikes per ``(core position, compartment)`` ``[T, n]`` per core, the synaptic ops
    and the compartment updates, counted as the compartments reached by a synapse at the
    step or not at rest before it (or always active: a bias, or rest not a fixed point).
    """
    from snncompiler.quant import (bias_value, current_multiplier, synaptic_weight,
                                   voltage_multiplier, wrap_signed)
    regs = target.chip.registers
    where = {(c.chip_id, c.core_id): p for p, c in enumerate(tables.cores)}
    consts, state = [], []
    for core in tables.cores:
        comp = core.compartments
        threshold = (comp.threshold_vth_mant[comp.profile_threshold] << tables.threshold_shift)[comp.profile]
        bias = bias_value(comp.bias_mant, comp.bias_exp)
        consts.append(CompartmentConstants(
            mult_u=current_multiplier(comp.profile_decay_u, regs.decay_bits)[comp.profile],
            mult_v=voltage_multiplier(comp.profile_decay_v, regs.decay_bits)[comp.profile],
            bias=bias, threshold=threshold, refract_delay=comp.profile_refract_delay[comp.profile],
            vmin=comp.vmin, vmax=comp.vmax, decay_bits=regs.decay_bits, current_bits=regs.current_bits))
        always = (bias != 0) | (comp.vmin > 0) | (comp.vmax < 0) | (threshold < 0)
        state.append([np.zeros(comp.n_compartments, np.int64) for _ in range(3)] + [always])
    n_steps = raster.shape[0]
    spikes = [np.zeros((n_steps, c.compartments.n_compartments), np.uint8) for c in tables.cores]
    synops = updates = 0
    for t in range(n_steps):
        q = [np.zeros(c.compartments.n_compartments, np.int64) for c in tables.cores]
        hit = [np.zeros(c.compartments.n_compartments, bool) for c in tables.cores]
        arrivals = []  # (chip, core, axon, count) arriving at t
        if t > 0:
            r = tables.input_routes
            for i in np.flatnonzero(raster[t - 1]):
                arrivals += [(r.chip[e], r.core[e], r.axon[e], raster[t - 1, i]) for e in range(r.ptr[i], r.ptr[i + 1])]
            for p, core in enumerate(tables.cores):
                out = core.output_axons
                for k in np.flatnonzero(spikes[p][t - 1]):
                    arrivals += [(out.chip[e], out.core[e], out.axon[e], 1) for e in range(out.ptr[k], out.ptr[k + 1])]
        for chip, core_id, axon, count in arrivals:
            p = where[(chip, core_id)]
            syn, ax = tables.cores[p].synapses, tables.cores[p].input_axons
            lst = ax.list[axon]
            lo, hi = syn.ptr[lst], syn.ptr[lst + 1]
            w = synaptic_weight(syn.weight[lo:hi], int(syn.wgt_exp[lst]), tables.weight_shift)
            np.add.at(q[p], ax.base[axon] + syn.offset[lo:hi], count * w)
            hit[p][ax.base[axon] + syn.offset[lo:hi]] = True
            synops += count * (hi - lo)
        for p in range(len(tables.cores)):
            u, v, r, always = state[p]
            updates += int((hit[p] | (u != 0) | (v != 0) | (r != 0) | always).sum())
            u, v, r, fired = compartment_step(u, v, r, wrap_signed(q[p], regs.input_bits), consts[p])
            state[p][:3] = [u, v, r]
            spikes[p][t] = fired
    return spikes, synops, updates


def seeded_tables_case(seed: int, folder):
    """A random network and its tables: the compiler's on wolf-mountain (odd seeds), or the
    naive builder's on a small target written to ``folder`` (even seeds); returns
    ``(rng, target, qgraph, tables)`` with ``rng`` ready for further draws."""
    rng = np.random.default_rng(seed)
    model, input_shape = random_model(rng)
    if seed % 2:
        target = load_target("wolf-mountain")
        qgraph = quantize(trace(model, input_shape), target).qgraph
        return rng, target, qgraph, compiled_tables(qgraph, target)
    target = small_target(folder, int(rng.integers(7, 45)), 8, (2, 1))
    qgraph = quantize(trace(model, input_shape), target).qgraph
    return rng, target, qgraph, naive_tables(qgraph, target, cap=int(rng.integers(3, 40)), seed=seed,
                                             shuffle=False)


@pytest.mark.parametrize("seed", range(200, 212))
def test_block_kernel_matches_a_table_oracle_spikes_and_counts(seed, tmp_path):
    """Dense lists ending at a core's last compartment, kernel blocks straddling cores (core
    sizes not a multiple of the block), repeated arrivals on dense lists, and (odd seeds)
    the compiler's tables, whose cores hold several layers: spikes, synaptic ops and
    compartment updates equal an executor that steps every compartment every step."""
    rng, target, qgraph, tables = seeded_tables_case(seed, tmp_path)
    counts = rng.integers(0, 40, (12, 1, qgraph.n_inputs))
    x = with_drain(counts * (rng.random(counts.shape) < 0.3), len(qgraph.layers) + 2)
    program = load_program(tables, target)
    net = program.net
    table = net.axon_table[net.axon_table[:, AXON_SYN_HI] > net.axon_table[:, AXON_SYN_LO]]
    run, last = net.run.astype(np.int64), table[:, AXON_RUN_HI] - 1
    run_end = table[:, AXON_BASE] + run[last, RUN_OFFSET] + run[last + 1, RUN_SYNAPSE] - run[last, RUN_SYNAPSE]
    assert np.isin(run_end, program.comp_offset[1:]).any()  # a run ends a core
    run = simulate_tables(program, x)
    spikes, synops, updates = tables_oracle(tables, target, x[:, 0])
    got = np.zeros((x.shape[0], program.n_compartments), np.uint8)
    for i, comps in enumerate(program.layer_compartments):
        got[:, comps] = run.spikes[tables.layers[i].name][:, 0]
    want = np.concatenate(spikes, axis=1)
    assert np.array_equal(got, want), f"first difference at (step, compartment) {np.argwhere(got != want)[0]}"
    assert (run.counters["synaptic_ops"], run.counters["compartment_updates"]) == (synops, updates)
    assert run.counters["spikes"] == int(want.sum()) > 0
    assert run.core_work[..., 0].sum() == synops and run.core_work[..., 1].sum() == updates


def test_state_wider_than_int32_is_refused(kapoho, tmp_path):
    chip = yaml.safe_load((TARGETS_DIR / "loihi1.yaml").read_text())
    chip["registers"]["input_bits"] = 40
    (tmp_path / "wide.yaml").write_text(yaml.safe_dump(chip))
    (tmp_path / "board.yaml").write_text(yaml.safe_dump(
        {"name": "wide-board", "chip": "wide.yaml", "n_chips": 1, "chip_grid": [1, 1]}))
    wide = load_target(tmp_path / "board.yaml")
    with pytest.raises(ArtifactError, match="int32") as info:
        load_program(naive_tables(tiny_net(kapoho), wide, seed=0), wide)
    assert "input_bits = 40" in str(info.value)


def test_axon_rows_runs_and_shifts_rebuild_every_synapse(tmp_path):
    """The load-time compression of the synapse lists (an axon row with its first run
    inline, the other runs, values divided by a per-list power of two in a narrow type)
    loses nothing: rebuilt per axon, the (compartment, value) pairs equal the tables'
    ``(base + offset, W 2^(6 + e))``, in order, on naive and compiled tables of six seeded
    random networks, some with lists of several runs."""
    n_multi = sum(_rebuild_and_compare(seed, tmp_path) for seed in range(200, 206))
    assert n_multi > 0


def _rebuild_and_compare(seed: int, tmp_path) -> int:
    """Checks one network (see above); returns how many of its lists have several runs."""
    from snncompiler.quant import synaptic_weight
    (tmp_path / str(seed)).mkdir()
    rng, target, qgraph, tables = seeded_tables_case(seed, tmp_path / str(seed))
    program = load_program(tables, target)
    net = program.net
    table, run, value = (a.astype(np.int64) for a in (net.axon_table, net.run, net.syn_weight))
    axon, n_multi = 0, 0
    for pos, core in enumerate(tables.cores):
        syn, ax = core.synapses, core.input_axons
        for a in range(ax.n_axons):
            row, lst = table[axon + a], ax.list[a]
            lo, hi = syn.ptr[lst], syn.ptr[lst + 1]
            want_target = program.comp_offset[pos] + ax.base[a] + syn.offset[lo:hi]
            want_value = synaptic_weight(syn.weight[lo:hi], int(syn.wgt_exp[lst]), tables.weight_shift)
            pieces = [(row[AXON_TARGET], row[AXON_SYN_LO], row[AXON_FIRST_HI])]
            pieces += [(row[AXON_BASE] + run[j, RUN_OFFSET], run[j, RUN_SYNAPSE], run[j + 1, RUN_SYNAPSE])
                       for j in range(row[AXON_RUN_LO], row[AXON_RUN_HI])]
            n_multi += len(pieces) > 1
            got_target = np.concatenate([t + np.arange(e - s) for t, s, e in pieces])
            got_value = np.concatenate([value[s:e] for _, s, e in pieces]) << row[AXON_SHIFT]
            assert row[AXON_SYN_HI] - row[AXON_SYN_LO] == hi - lo
            np.testing.assert_array_equal(got_target, want_target)
            np.testing.assert_array_equal(got_value, np.asarray(want_value, np.int64))
        axon += ax.n_axons
    # Past the tables' axons come only joined ones (test_joined_routes_add_what_their_axons_did).
    n_parts = np.diff(net.part_ptr.astype(np.int64))
    assert n_parts.size == table.shape[0] and not n_parts[:axon].any() and np.all(n_parts[axon:] > 1)
    return n_multi


def test_joined_routes_add_what_their_axons_did(dodgenet, kapoho, tmp_path):
    """A joined axon (reference_flat._join_routes) stands for a compartment's output axons
    in route order: its parts are their targets and list lengths, its values theirs one after
    the other, each part's core its target's. And a run gives the same spikes, counters and
    work per core and step with and without joining, on DodgeNet (whose fc1 input joins)
    and on seeded random networks (which mostly do not)."""
    from snncompiler.passes.partition import partition
    from snncompiler.passes.place import place
    from snncompiler.passes.tables_build import build_tables
    qgraph, x = dodgenet_case(dodgenet, kapoho)
    cases = [(build_tables(qgraph, place(partition(qgraph, kapoho), kapoho), kapoho), kapoho, x)]
    for seed in (200, 203):
        (tmp_path / str(seed)).mkdir()
        rng, target, q, tables = seeded_tables_case(seed, tmp_path / str(seed))
        counts = rng.integers(0, 2, (12, 1, int(np.prod(q.input_shape))))
        cases.append((tables, target, with_drain(counts, len(q.layers) + 2)))
    n_joined = []
    for tables, target, inputs in cases:
        joined, plain = load_program(tables, target), load_program(tables, target, join_routes=False)
        j, u = joined.net, plain.net
        jt, ut = j.axon_table.astype(np.int64), u.axon_table.astype(np.int64)
        n_axons = ut.shape[0]
        n_joined.append(jt.shape[0] - n_axons)
        for c in range(j.out_ptr.size - 1):
            mine = j.out_axon[j.out_ptr[c]:j.out_ptr[c + 1]]
            theirs = u.out_axon[u.out_ptr[c]:u.out_ptr[c + 1]]
            if mine.size and mine[0] >= n_axons:
                lo, hi = j.part_ptr[mine[0]], j.part_ptr[mine[0] + 1]
                assert mine.size == 1 and hi - lo == theirs.size > 1
                np.testing.assert_array_equal(j.part_target[lo:hi], ut[theirs, AXON_TARGET])
                np.testing.assert_array_equal(j.part_size[lo:hi], ut[theirs, AXON_SYN_HI] - ut[theirs, AXON_SYN_LO])
                np.testing.assert_array_equal(j.part_core[lo:hi], u.comp_core[ut[theirs, AXON_TARGET]])
                values = np.concatenate([u.syn_weight[ut[a, AXON_SYN_LO]:ut[a, AXON_SYN_HI]] for a in theirs])
                row = jt[mine[0]]
                np.testing.assert_array_equal(j.syn_weight[row[AXON_SYN_LO]:row[AXON_SYN_HI]], values)
                assert set(ut[theirs, AXON_SHIFT]) == {row[AXON_SHIFT]}
            else:
                np.testing.assert_array_equal(mine, theirs)
        a, b = simulate_tables(joined, inputs), simulate_tables(plain, inputs)
        assert a.counters == b.counters and np.array_equal(a.core_work, b.core_work)
        assert all(np.array_equal(a.spikes[k], b.spikes[k]) for k in a.spikes)
    assert n_joined[0] == 2048  # one per neuron of the third pool, which feeds fc1's 10 cores


@pytest.mark.slow
def test_kernel_indexes_inside_its_arrays(tmp_path):
    """numba does not check indices: the kernel's oracle, random-network and DodgeNet cases
    run again with ``NUMBA_BOUNDSCHECK=1`` (a fresh JIT cache), where an index past an array
    (such as a short run's third block past ``hit``, were its padding gone) is an IndexError."""
    env = {**os.environ, "NUMBA_BOUNDSCHECK": "1", "NUMBA_CACHE_DIR": str(tmp_path / "jit")}
    cases = "block_kernel or random_networks_bit_exact_on or dodgenet_bit_exact_on"
    result = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                             __file__, "-k", cases], env=env, capture_output=True, text=True,
                            cwd=Path(__file__).parents[1])
    assert result.returncode == 0, result.stdout[-3000:]
    assert " passed" in result.stdout and "failed" not in result.stdout

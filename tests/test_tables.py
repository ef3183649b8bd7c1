"""The emitted tables on many seeded random networks and targets: every neuron placed once,
no core over any limit (recomputed here by walking the lists), the weights rebuilt from the
tables equal the quantized weights, and the partition's accounting equals the tables'."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from compile_helpers import random_qgraph, run_words_oracle, tiny_target

from snncompiler.errors import TableCheckError
from snncompiler.ir.event_map import input_address
from snncompiler.passes.checks import check_tables
from snncompiler.passes.partition import partition
from snncompiler.passes.place import place
from snncompiler.passes.tables_build import build_tables
from snncompiler.ir.qgraph import connections, dense_matrix
from snncompiler.ir.tables import FORMAT_SPARSE
from snncompiler.passes.readback import connections_from_tables, weights_from_tables
from snncompiler.costs import list_words
from snncompiler.target import load_target

SEEDS = range(24)


@pytest.fixture(scope="module")
def targets(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("targets")
    return {"small": tiny_target(tmp, "small"), "narrow": tiny_target(tmp, "narrow"),
            "kapoho-bay": load_target("kapoho-bay")}


@pytest.fixture(scope="module")
def compiled(targets):
    """(qgraph, target, partitioning, tables) for every seed x target that fits."""
    out = []
    for seed in SEEDS:
        qgraph = random_qgraph(seed)
        for target in targets.values():
            parts = partition(qgraph, target)
            if parts.n_cores > target.n_cores:
                continue
            out.append((qgraph, target, parts, build_tables(qgraph, place(parts, target), target)))
    assert len(out) >= 2 * len(SEEDS)
    return out


def test_rebuilt_weights_equal_quantized_weights(compiled):
    for qgraph, target, _, tables in compiled:
        for layer in qgraph.layers:
            got = connections_from_tables(tables, layer.name)
            want = connections(layer)
            for g, w in zip(got, want):
                np.testing.assert_array_equal(g, w, err_msg=f"{target.name} {layer.name}")
            np.testing.assert_array_equal(weights_from_tables(tables, layer.name), dense_matrix(layer))


def test_every_neuron_placed_exactly_once(compiled):
    for qgraph, _, _, tables in compiled:
        layer = np.concatenate([c.compartments.layer for c in tables.cores])
        neuron = np.concatenate([c.compartments.neuron for c in tables.cores])
        for index, qlayer in enumerate(qgraph.layers):
            np.testing.assert_array_equal(np.sort(neuron[layer == index]), np.arange(qlayer.n_neurons))
            addr = tables.neuron_addresses[index]
            for n in np.random.default_rng(index).integers(0, qlayer.n_neurons, 5):
                core = tables.cores[tables.core_index()[(addr.chip[n], addr.core[n])]]
                assert core.compartments.layer[addr.compartment[n]] == index
                assert core.compartments.neuron[addr.compartment[n]] == n


def _core_use(core, target):
    """Every resource of one core, recomputed by walking its tables."""
    syn = core.synapses
    words = sum(run_words_oracle(syn.offset[syn.ptr[i]:syn.ptr[i + 1]], syn.storage[i] == FORMAT_SPARSE, target)
                for i in range(syn.n_lists))
    return {"compartments": core.compartments.n_compartments, "input_axons": core.input_axons.n_axons,
            "output_axons": core.output_axons.n_entries, "synapse_words": words,
            "compartment_profiles": np.unique(np.stack([core.compartments.profile_decay_u,
                                                        core.compartments.profile_decay_v,
                                                        core.compartments.profile_refract_delay]),
                                              axis=1).shape[1],
            "threshold_profiles": np.unique(core.compartments.threshold_vth_mant).size}


def test_no_core_over_any_limit(compiled):
    for _, target, _, tables in compiled:
        lim = target.chip.core
        limits = {"compartments": lim.compartments, "input_axons": lim.input_axons,
                  "output_axons": lim.output_axons, "synapse_words": lim.synapse_memory_words,
                  "compartment_profiles": lim.compartment_profiles_max,
                  "threshold_profiles": lim.threshold_profiles_max}
        for core in tables.cores:
            use = _core_use(core, target)
            for resource, used in use.items():
                assert used <= limits[resource], (target.name, core.chip_id, core.core_id, resource)
            assert use["synapse_words"] == int(core.synapses.words.sum())
            if core.input_axons.n_axons:
                assert core.input_axons.base.max() <= lim.axon_compartment_base_max
            comp = core.compartments
            assert np.all(comp.threshold_vth_mant[comp.profile_threshold[comp.profile]] > 0)
        check_tables(tables, target)


def test_partition_accounting_equals_tables(compiled):
    for _, target, parts, tables in compiled:
        by_location = {(c.chip_id, c.core_id): c for c in tables.cores}
        placement = place(parts, target)
        for core in parts.cores:
            table = by_location[(int(placement.chip[core.index]), int(placement.core[core.index]))]
            use = _core_use(table, target)
            for resource in ("compartments", "input_axons", "output_axons", "synapse_words"):
                assert core.usage[resource][0] == use[resource], (target.name, core.index, resource)


def test_merged_axons_and_windows_happen(compiled):
    """The random networks exercise shared lists, merged axons and base windows."""
    merged = windows = shared = 0
    for _, _, parts, _ in compiled:
        for lp in parts.layers:
            merged += lp.layout.entry_pre.size - lp.layout.axon_tile.size
            windows += int(np.count_nonzero(np.bincount(lp.layout.list_pattern) > 1))
        shared += sum(len({parts.pieces[p].layer for p in c.pieces}) > 1 for c in parts.cores)
    assert merged > 0 and windows > 0 and shared > 0


def test_event_map_follows_eq3(compiled):
    qgraph, _, _, tables = compiled[0]
    _, height, width = qgraph.input_shape
    rng = np.random.default_rng(1)
    for _ in range(20):
        p, y, x = int(rng.integers(2)), int(rng.integers(height)), int(rng.integers(width))
        address = int(input_address(x, y, p, height))
        neuron = (p * height + y) * width + x
        for got, want in zip(tables.event_map.targets(address), tables.input_routes.targets(neuron)):
            np.testing.assert_array_equal(got, want)


def test_list_words_formula_against_walk(targets):
    target = targets["kapoho-bay"]
    core, bits = target.chip.core, target.chip.registers.weight_bits
    for n in (0, 1, 63, 64, 65, 128, 200):
        for sparse in (False, True):
            b = bits + (core.synapse_index_bits if sparse else 0)
            want = run_words_oracle(np.arange(n), sparse, target)
            assert int(list_words(n, core.synapse_run_max, b, core.synapse_run_header_bits,
                                  core.synapse_word_bits)) == want


def test_tampered_tables_are_caught(compiled):
    qgraph, target, _, tables = next(c for c in compiled if c[1].name == "tiny-small-board")
    core = tables.cores[0]
    axons = replace(core.input_axons, base=core.input_axons.base + target.chip.core.axon_compartment_base_max + 1)
    bad = replace(tables, cores=(replace(core, input_axons=axons),) + tables.cores[1:])
    with pytest.raises(TableCheckError, match=r"core \(0, \d+\).*axon compartment base"):
        check_tables(bad, target)
    words = replace(core.synapses, words=core.synapses.words + 1)
    bad = replace(tables, cores=(replace(core, synapses=words),) + tables.cores[1:])
    with pytest.raises(TableCheckError, match="stored list words differ"):
        check_tables(bad, target)

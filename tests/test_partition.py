"""The partition stage: pieces cover every layer exactly once, cores stay in limits, the
lower bound is what the layer sizes say, DodgeNet packs within 5% of it, errors name the
layer and the resource."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from compile_helpers import random_qgraph, tiny_target

from snncompiler.errors import ResourceLimitError, TableCheckError
from snncompiler.passes.checks import check_partitioning
from snncompiler.passes.partition import pack_pieces, partition
from snncompiler.ir.partitioning import ADDITIVE
from synthetic_nets import ConvSpec, DenseSpec, PoolSpec, build_qgraph, dodgenet_qgraph
from snncompiler.target import load_target


@pytest.fixture(scope="module")
def kapoho():
    return load_target("kapoho-bay")


@pytest.fixture(scope="module")
def dodgenet_parts(kapoho):
    return dodgenet_qgraph(seed=3), partition(dodgenet_qgraph(seed=3), kapoho)


def _covered(parts, qgraph):
    """Per layer, how many pieces each neuron falls in (from the pieces' ranges alone)."""
    counts = {}
    for index, layer in enumerate(qgraph.layers):
        shape = layer.out_shape if layer.kind == "conv" else (layer.n_neurons, 1, 1)
        hits = np.zeros(shape, dtype=np.int64)
        for p in parts.layers[index].pieces:
            piece = parts.pieces[p]
            (c0, c1), (r0, r1), (q0, q1) = piece.channels, piece.rows, piece.cols
            hits[c0:c1, r0:r1, q0:q1] += 1
            assert piece.n_compartments == (c1 - c0) * (r1 - r0) * (q1 - q0)
        counts[layer.name] = hits
    return counts


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("name", ["small", "narrow"])
def test_pieces_cover_each_neuron_once_and_cores_fit(tmp_path, seed, name):
    target = tiny_target(tmp_path, name)
    qgraph = random_qgraph(seed)
    parts = partition(qgraph, target)
    for layer_name, hits in _covered(parts, qgraph).items():
        assert np.all(hits == 1), layer_name
    check_partitioning(parts)
    for core in parts.cores:
        for resource, (used, limit) in core.usage.items():
            assert used <= limit, (core.index, resource)
    assert parts.lower_bound.cores <= parts.n_cores


def test_lower_bound_from_layer_sizes(dodgenet_parts, kapoho):
    qgraph, parts = dodgenet_parts
    n_neurons = sum(layer.n_neurons for layer in qgraph.layers)
    assert n_neurons == 33282
    total, limit, cores = parts.lower_bound.per_resource["compartments"]
    assert (total, limit) == (n_neurons, kapoho.chip.core.compartments)
    assert parts.lower_bound.cores == cores == -(-n_neurons // kapoho.chip.core.compartments) == 33
    # Every neuron with a consumer needs at least one output axon.
    assert parts.lower_bound.per_resource["output_axons"][0] == n_neurons - 2


def test_dodgenet_within_five_percent_of_lower_bound(dodgenet_parts):
    _, parts = dodgenet_parts
    assert parts.n_cores <= 1.05 * parts.lower_bound.cores
    check_partitioning(parts)


def test_dodgenet_binding_constraints(dodgenet_parts, kapoho):
    qgraph, parts = dodgenet_parts
    fc1, pool3 = parts.layer("L5"), parts.layer("L4")
    assert fc1.binding == "synapse_words"
    # 2048 x 512 weights of 8 bits cannot fit fewer than 8 cores' synapse memory.
    assert len(fc1.pieces) >= 2048 * 512 * 8 // (kapoho.chip.core.synapse_memory_words * 64)
    assert pool3.binding == "output_axons"
    for p in pool3.pieces:   # each pool3 neuron needs one output axon per fc1 piece
        piece = parts.pieces[p]
        assert piece.usage[ADDITIVE.index("output_axons")] == piece.n_compartments * len(fc1.pieces)
    shared = [c for c in parts.cores if len({parts.pieces[p].layer for p in c.pieces}) > 1]
    assert shared, "small pieces of different layers share cores"


def test_single_neuron_fan_in_too_big(kapoho):
    qgraph = build_qgraph((5000,), [DenseSpec(4)])
    with pytest.raises(ResourceLimitError, match=r"layer L0 \(Linear\) does not fit one core") as info:
        partition(qgraph, kapoho)
    fan_in = np.count_nonzero(qgraph.layers[0].weight, axis=1)
    assert f"input_axons: {fan_in.max()} used, limit 4096 (piece neurons {fan_in.argmax()}:" in str(info.value)


def test_conv_fan_in_too_big(tmp_path):
    target = tiny_target(tmp_path, "small")   # 160 input axons per core
    qgraph = build_qgraph((20, 6, 6), [ConvSpec(2, 3, padding=1)])   # 20 x 3 x 3 = 180 inputs
    with pytest.raises(ResourceLimitError, match=r"L0 \(Conv2d\)[\s\S]*input_axons: 180 used, limit 160"):
        partition(qgraph, target)


def test_pack_respects_threshold_profiles():
    limits = {"compartments": 100, "input_axons": 100, "output_axons": 100, "synapse_words": 100,
              "compartment_profiles": 31, "threshold_profiles": 2}
    usage = np.ones((3, 4), dtype=np.int64)
    one = pack_pieces(usage, np.array([0, 1, 2]), np.array([0, 0, 0]), limits)
    two = pack_pieces(usage, np.array([0, 1, 2]), np.array([0, 1, 2]), limits)
    assert len(one) == 1 and len(two) == 2


def test_pack_respects_every_additive_limit():
    limits = {"compartments": 10, "input_axons": 10, "output_axons": 10, "synapse_words": 10,
              "compartment_profiles": 31, "threshold_profiles": 7}
    usage = np.array([[6, 1, 1, 1], [1, 6, 1, 1], [1, 1, 6, 1], [1, 1, 1, 6], [5, 5, 5, 5]])
    cores = pack_pieces(usage, np.zeros(5, np.int64), np.zeros(5, np.int64), limits)
    for members in cores:
        assert np.all(usage[members].sum(axis=0) <= 10)
    assert sorted(p for c in cores for p in c) == list(range(5))
    assert len(cores) == 2


def test_partition_checker_catches_an_overfull_core(tmp_path):
    target = tiny_target(tmp_path, "small")
    parts = partition(build_qgraph((2, 12, 12), [PoolSpec(2), ConvSpec(4, 3, padding=1)]), target)
    cores = list(parts.cores)
    cores[0] = replace(cores[0], pieces=tuple(range(len(parts.pieces))))
    with pytest.raises(TableCheckError, match=r"core 0: compartments \d+ used, limit 48"):
        check_partitioning(replace(parts, cores=tuple(cores)))

"""A tiny hand-built network and its tables, for the artifact and inspect tests.

The tables are laid out the obvious way, independently of the partition stage: layer ``i``
on core ``(0, i)``, compartment = neuron, one private synapse list and one input axon per
source neuron (base 0), one route per (source neuron, next layer).
"""

from __future__ import annotations

import numpy as np

from snncompiler.artifact.format import CoreDoc, LayerPlacementDoc, PieceDoc, PlacementDoc, ResourceUse
from snncompiler.ir.event_map import EventMap, address_to_neuron
from snncompiler.ir.qgraph import CompartmentParams, QuantizedGraph, QuantizedLayer, dense_matrix
from snncompiler.ir.tables import (
    FORMAT_SPARSE, CompartmentTable, CoreTables, InputAxonTable, LayerInfo, NeuronAddresses,
    Routes, SynapseTable, Tables)
from snncompiler.costs import list_words
from snncompiler.target import Target

INPUT_SHAPE = (2, 2, 3)


def tiny_qgraph(seed: int = 0) -> QuantizedGraph:
    """Input (2, 2, 3) -> conv 3x3 pad 1 to 3 channels -> dense 18 -> 4 with a bias."""
    rng = np.random.default_rng(seed)
    conv = QuantizedLayer(
        name="conv", neuron_name="lif1", op="Conv2d", kind="conv", source="input",
        in_shape=INPUT_SHAPE, out_shape=(3, 2, 3),
        weight=2 * rng.integers(-128, 128, (3, 2, 3, 3)), wgt_exp=1,
        compartment=CompartmentParams(1023, 128, 300, 1, np.zeros(0, np.int64), 0),
        scale=127.5, stride=(1, 1), padding=(1, 1))
    fc = QuantizedLayer(
        name="fc", neuron_name="lif2", op="Linear", kind="dense", source="conv",
        in_shape=(18,), out_shape=(4,), weight=2 * rng.integers(-128, 128, (4, 18)), wgt_exp=0,
        compartment=CompartmentParams(1023, 128, 77, 2, rng.integers(-4095, 4096, 4), 3),
        scale=0.1 + 1e-17)
    return QuantizedGraph(input_name="input", input_shape=INPUT_SHAPE, layers=(conv, fc),
                          vmin=-(2 ** 23) + 1, vmax=2 ** 23 - 1)


def _core(qgraph: QuantizedGraph, index: int, target: Target) -> CoreTables:
    layer = qgraph.layers[index]
    matrix = dense_matrix(layer)  # (n_neurons, n_inputs)
    n = layer.n_neurons
    counts = np.count_nonzero(matrix, axis=0)
    post, pre = np.nonzero(matrix.T)[1], np.nonzero(matrix.T)[0]
    lim = target.chip.core
    bits = target.chip.registers.weight_bits + lim.synapse_index_bits
    synapses = SynapseTable(
        ptr=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), offset=post.astype(np.int64),
        weight=matrix.T[pre, post].astype(np.int64), delay=np.zeros(post.size, np.int64), wgt_exp=np.full(layer.n_inputs, layer.wgt_exp),
        storage=np.full(layer.n_inputs, FORMAT_SPARSE), delay_bits=np.zeros(layer.n_inputs, np.int64),
        words=list_words(counts, lim.synapse_run_max, bits, lim.synapse_run_header_bits,
                         lim.synapse_word_bits))
    params = layer.compartment
    compartments = CompartmentTable(
        layer=np.full(n, index), neuron=np.arange(n), profile=np.zeros(n, np.int64),
        bias_mant=params.bias_for(n).astype(np.int64), bias_exp=np.full(n, params.bias_exp),
        profile_decay_u=np.array([params.decay_u]), profile_decay_v=np.array([params.decay_v]),
        profile_refract_delay=np.array([params.refract_delay]), profile_threshold=np.array([0]),
        threshold_vth_mant=np.array([params.vth_mant]), vmin=qgraph.vmin, vmax=qgraph.vmax)
    fed = index + 1 < len(qgraph.layers)
    out = Routes(ptr=np.arange(n + 1) if fed else np.zeros(n + 1, np.int64),
                 chip=np.zeros(n if fed else 0, np.int64),
                 core=np.full(n if fed else 0, index + 1, np.int64),
                 axon=np.arange(n) if fed else np.zeros(0, np.int64))
    return CoreTables(0, index, compartments, synapses,
                      InputAxonTable(list=np.arange(layer.n_inputs), base=np.zeros(layer.n_inputs, np.int64)),
                      out)


def tiny_tables(qgraph: QuantizedGraph, target: Target) -> Tables:
    """The tables of :func:`tiny_qgraph` laid out as the module docstring says."""
    n_in = qgraph.n_inputs
    routes = Routes(ptr=np.arange(n_in + 1), chip=np.zeros(n_in, np.int64),
                    core=np.zeros(n_in, np.int64), axon=np.arange(n_in))
    _, height, width = qgraph.input_shape
    neuron = address_to_neuron(np.arange(2 * height * width), height, width)
    event_map = EventMap(height, width, np.arange(neuron.size + 1), np.zeros(neuron.size, np.int64),
                         np.zeros(neuron.size, np.int64), neuron)
    layers = tuple(LayerInfo(l.name, l.neuron_name, l.source, l.n_neurons, l.n_inputs, l.out_shape)
                   for l in qgraph.layers)
    addresses = tuple(NeuronAddresses(l.name, np.zeros(l.n_neurons, np.int64),
                                      np.full(l.n_neurons, i, np.int64), np.arange(l.n_neurons))
                      for i, l in enumerate(qgraph.layers))
    regs = target.chip.registers
    return Tables(target.name, regs.weight_shift, regs.threshold_shift, qgraph.input_name,
                  qgraph.input_shape, layers,
                  tuple(_core(qgraph, i, target) for i in range(len(qgraph.layers))),
                  addresses, routes, event_map)


def tiny_placement(tables: Tables, target: Target) -> PlacementDoc:
    """A placement document matching :func:`tiny_tables` (usage counted from the tables)."""
    lim = target.chip.core
    cores = tuple(CoreDoc(chip=c.chip_id, core=c.core_id, resources={
        "compartments": ResourceUse(used=c.compartments.n_compartments, limit=lim.compartments),
        "input_axons": ResourceUse(used=c.input_axons.n_axons, limit=lim.input_axons),
        "output_axons": ResourceUse(used=c.output_axons.n_entries, limit=lim.output_axons),
        "synapse_words": ResourceUse(used=int(c.synapses.words.sum()),
                                            limit=lim.synapse_memory_words)})
        for c in tables.cores)
    pieces = tuple(PieceDoc(layer=l.name, piece=0, chip=0, core=i, compartment_start=0,
                            compartment_stop=l.n_neurons, n_neurons=l.n_neurons, tile="all")
                   for i, l in enumerate(tables.layers))
    layers = tuple(LayerPlacementDoc(layer=l.name, n_neurons=l.n_neurons, n_cores=1, n_pieces=1,
                                     tile="all", binding="compartments") for l in tables.layers)
    return PlacementDoc(status="placed", target=target.name, n_chips=target.n_chips,
                        cores_per_chip=target.chip.cores_per_chip,
                        resources=tuple(cores[0].resources), cores_used=len(cores),
                        lower_bound_cores=1, lower_bound_resource="compartments",
                        pieces=pieces, cores=cores, layers=layers)

"""An independent, obvious tables builder for the reference-simulator tests.

It does not use the partition or place stages: each layer's neurons are cut into chunks of
at most ``cap`` compartments, each chunk goes to a randomly drawn free ``(chip, core)`` slot
of the board (so layers spread over cores and chips), and compartments inside a core are
shuffled. For every ``(source neuron, core)`` pair with synapses, the row of
``(local compartment, weight, delay)`` is stored as a list relative to its smallest compartment
(the base); identical rows share one input axon (merged axons, as in pooling windows) and
rows equal up to the base share one list. It exercises every indirection of
:mod:`snncompiler.ir.tables` while being simple enough to trust.
"""

from __future__ import annotations

import numpy as np

from snncompiler.ir.event_map import EventMap, address_to_neuron
from snncompiler.ir.qgraph import QuantizedGraph, connections
from snncompiler.ir.tables import (FORMAT_SPARSE, CompartmentTable, CoreTables, InputAxonTable,
                                LayerInfo, NeuronAddresses, Routes, SynapseTable, Tables)
from snncompiler.target import Target


class _Core:
    def __init__(self, chip: int, core: int):
        self.chip, self.core = chip, core
        self.layer, self.neuron = [], []
        self.lists: dict[tuple[bytes, bytes], int] = {}
        self.list_rows: list[tuple[np.ndarray, np.ndarray, int, np.ndarray, int]] = []
        self.axons: dict[tuple[int, int], int] = {}
        self.routes: dict[int, list[tuple[int, int, int]]] = {}

    def axon_for(self, local: np.ndarray, weight: np.ndarray, wgt_exp: int, delay: np.ndarray,
                 delay_bits: int) -> int:
        base = int(local.min())
        key = ((local - base).tobytes(), weight.tobytes() + bytes([wgt_exp & 0xFF]) + delay.tobytes())
        if key not in self.lists:
            self.lists[key] = len(self.list_rows)
            self.list_rows.append((local - base, weight, wgt_exp, delay, delay_bits))
        return self.axons.setdefault((self.lists[key], base), len(self.axons))


def _place(qgraph: QuantizedGraph, target: Target, cap: int, rng, shuffle: bool) -> tuple[list[_Core], list]:
    slots = rng.permutation(target.n_cores)
    cores, where = [], []
    for index, layer in enumerate(qgraph.layers):
        core_of = np.zeros(layer.n_neurons, np.int64)
        local_of = np.zeros(layer.n_neurons, np.int64)
        for start in range(0, layer.n_neurons, cap):
            slot = int(slots[len(cores)])
            core = _Core(slot // target.chip.cores_per_chip, slot % target.chip.cores_per_chip)
            neurons = np.arange(start, min(start + cap, layer.n_neurons))
            order = rng.permutation(neurons.size) if shuffle else np.arange(neurons.size)
            core.layer, core.neuron = [index] * neurons.size, neurons[order].tolist()
            core_of[neurons[order]] = len(cores)
            local_of[neurons[order]] = np.arange(neurons.size)
            cores.append(core)
        where.append((core_of, local_of))
    return cores, where


def _wire(qgraph: QuantizedGraph, cores: list[_Core], where: list, input_routes: dict) -> None:
    names = [layer.name for layer in qgraph.layers]
    for index, layer in enumerate(qgraph.layers):
        pre, post, weight, delay = connections(layer, with_delay=True)
        core_of, local_of = where[index]
        dest = core_of[post]
        order = np.lexsort((local_of[post], dest, pre))
        pre, dest, local, weight, delay = (pre[order], dest[order], local_of[post][order],
                                           weight[order], delay[order])
        cut = np.flatnonzero(np.diff(pre) | np.diff(dest)) + 1
        for lo, hi in zip(np.concatenate([[0], cut]), np.concatenate([cut, [pre.size]])):
            if hi <= lo:
                continue
            core = cores[dest[lo]]
            axon = core.axon_for(local[lo:hi], weight[lo:hi], layer.wgt_exp, delay[lo:hi],
                                 layer.delay_bits)
            entry = (core.chip, core.core, axon)
            if layer.source == qgraph.input_name:
                input_routes.setdefault(int(pre[lo]), []).append(entry)
            else:
                src_core_of, src_local_of = where[names.index(layer.source)]
                src = cores[src_core_of[pre[lo]]]
                src.routes.setdefault(int(src_local_of[pre[lo]]), []).append(entry)


def _csr(routes: dict, n_sources: int) -> Routes:
    counts = [len(routes.get(s, ())) for s in range(n_sources)]
    entries = [e for s in range(n_sources) for e in routes.get(s, ())]
    arr = np.array(entries, np.int64).reshape(-1, 3)
    return Routes(np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                  arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy())


def _core_tables(core: _Core, qgraph: QuantizedGraph, target: Target) -> CoreTables:
    params = [qgraph.layers[i].compartment for i in core.layer]
    keys = [(p.decay_u, p.decay_v, p.refract_delay, p.vth_mant) for p in params]
    profiles = sorted(set(keys))
    thresholds = sorted({k[3] for k in profiles})
    bias = np.array([p.bias_for(qgraph.layers[i].n_neurons)[n] for p, i, n in
                     zip(params, core.layer, core.neuron)], np.int64)
    rows = core.list_rows
    lengths = np.array([r[0].size for r in rows], np.int64)
    lists = np.array([a[0] for a in sorted(core.axons, key=core.axons.get)], np.int64)
    bases = np.array([a[1] for a in sorted(core.axons, key=core.axons.get)], np.int64)
    n = len(core.neuron)
    return CoreTables(
        core.chip, core.core,
        CompartmentTable(
            layer=np.array(core.layer, np.int64), neuron=np.array(core.neuron, np.int64),
            profile=np.array([profiles.index(k) for k in keys], np.int64), bias_mant=bias,
            bias_exp=np.array([p.bias_exp for p in params], np.int64),
            profile_decay_u=np.array([k[0] for k in profiles], np.int64),
            profile_decay_v=np.array([k[1] for k in profiles], np.int64),
            profile_refract_delay=np.array([k[2] for k in profiles], np.int64),
            profile_threshold=np.array([thresholds.index(k[3]) for k in profiles], np.int64),
            threshold_vth_mant=np.array(thresholds, np.int64), vmin=qgraph.vmin, vmax=qgraph.vmax),
        SynapseTable(
            ptr=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
            offset=np.concatenate([r[0] for r in rows] or [np.zeros(0)]).astype(np.int64),
            weight=np.concatenate([r[1] for r in rows] or [np.zeros(0)]).astype(np.int64),
            delay=np.concatenate([r[3] for r in rows] or [np.zeros(0)]).astype(np.int64),
            wgt_exp=np.array([r[2] for r in rows], np.int64),
            storage=np.full(len(rows), FORMAT_SPARSE, np.int64),
            delay_bits=np.array([r[4] for r in rows], np.int64), words=lengths),
        InputAxonTable(list=lists, base=bases),
        _csr(core.routes, n))


def naive_tables(qgraph: QuantizedGraph, target: Target, cap: int | None = None,
                 seed: int = 0, shuffle: bool = True) -> Tables:
    """Tables for ``qgraph`` on ``target`` built the obvious way (module docstring); with
    ``shuffle=False`` compartments keep neuron order inside a core (dense lists stay
    consecutive, as the compiler lays them out)."""
    rng = np.random.default_rng(seed)
    cores, where = _place(qgraph, target, cap or target.chip.core.compartments, rng, shuffle)
    input_routes: dict = {}
    _wire(qgraph, cores, where, input_routes)
    order = sorted(range(len(cores)), key=lambda i: (cores[i].chip, cores[i].core))
    core_tables = tuple(_core_tables(cores[i], qgraph, target) for i in order)
    addresses = []
    for index, layer in enumerate(qgraph.layers):
        core_of, local_of = where[index]
        addresses.append(NeuronAddresses(
            layer.name, np.array([cores[c].chip for c in core_of], np.int64).reshape(-1),
            np.array([cores[c].core for c in core_of], np.int64).reshape(-1), local_of.copy()))
    routes = _csr(input_routes, qgraph.n_inputs)
    event_map = None
    if len(qgraph.input_shape) == 3 and qgraph.input_shape[0] == 2:
        _, height, width = qgraph.input_shape
        neuron = address_to_neuron(np.arange(2 * height * width), height, width)
        counts = np.diff(routes.ptr)[neuron]
        entry = np.concatenate([np.arange(routes.ptr[n], routes.ptr[n + 1]) for n in neuron]
                               ).astype(np.int64)
        event_map = EventMap(height, width, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                             routes.chip[entry], routes.core[entry], routes.axon[entry])
    layers = tuple(LayerInfo(l.name, l.neuron_name, l.source, l.n_neurons, l.n_inputs, l.out_shape)
                   for l in qgraph.layers)
    regs = target.chip.registers
    return Tables(target.name, regs.weight_shift, regs.threshold_shift, qgraph.input_name,
                  tuple(qgraph.input_shape), layers, core_tables, tuple(addresses), routes, event_map)

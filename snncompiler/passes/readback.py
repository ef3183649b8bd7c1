"""Rebuild a layer's synapses from the emitted tables alone, by following their routes.

:func:`connections_from_tables` (sparse) and :func:`weights_from_tables` (dense) walk every
route leaving the layer's source to an input axon, that axon's list and base, and each
synapse's target compartment: the same semantics the reference simulator executes
(:mod:`snncompiler.ir.tables`), so a wrong route, base, offset or weight shows up as a
difference from :func:`snncompiler.ir.qgraph.connections`.
"""

from __future__ import annotations

import numpy as np

from snncompiler.ir.tables import Tables, expand_ranges


def source_routes(tables: Tables, layer_name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every route leaving the source of ``layer_name``: ``(pre, chip, core, axon)``.

    ``pre`` is the source neuron's flat index (an input neuron when the layer reads the
    network input).
    """
    layer = tables.layers[tables.layer_index(layer_name)]
    if layer.source == tables.input_name:
        r = tables.input_routes
        return r.sources(), r.chip, r.core, r.axon
    pre_all, chip_all, core_all, axon_all = [], [], [], []
    src_idx = tables.layer_index(layer.source)
    for tab in tables.cores:
        mine = np.flatnonzero(tab.compartments.layer == src_idx)
        if mine.size == 0:
            continue
        out = tab.output_axons
        counts = out.ptr[mine + 1] - out.ptr[mine]
        entry = expand_ranges(out.ptr[mine], counts)
        pre_all.append(np.repeat(tab.compartments.neuron[mine], counts))
        chip_all.append(out.chip[entry])
        core_all.append(out.core[entry])
        axon_all.append(out.axon[entry])
    if not pre_all:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty, empty
    return (np.concatenate(pre_all), np.concatenate(chip_all), np.concatenate(core_all),
            np.concatenate(axon_all))


def connections_from_tables(tables: Tables, layer_name: str,
                            with_delay: bool = False) -> tuple[np.ndarray, ...]:
    """Every synapse into a layer, rebuilt from the tables alone, as ``(pre, post, weight)``
    and with ``with_delay`` a fourth array, the delays.

    Follows every route leaving the layer's source to its input axon, that axon's list and
    base, and each synapse's target compartment; keeps the targets that belong to the layer
    (by the cores' compartment tables) and sums the mantissas per ``(pre, post, delay)``. Zero
    sums are dropped and the result is sorted by ``(pre, post)``: the same form as
    :func:`snncompiler.ir.qgraph.connections`, so a wrong route, base, offset, weight or delay
    shows up as a difference (a pair reached at two delays gives two entries).
    """
    layer_id = tables.layer_index(layer_name)
    layer = tables.layers[layer_id]
    pre, chip, core, axon = source_routes(tables, layer_name)
    core_pos = tables.core_positions(chip, core)
    pres, posts, weights, delays = [], [], [], []
    for pos in np.unique(core_pos):
        tab = tables.cores[pos]
        sel = core_pos == pos
        lists = tab.input_axons.list[axon[sel]]
        bases = tab.input_axons.base[axon[sel]]
        syn = tab.synapses
        counts = syn.ptr[lists + 1] - syn.ptr[lists]
        entry = expand_ranges(syn.ptr[lists], counts)
        target = np.repeat(bases, counts) + syn.offset[entry]
        mine = tab.compartments.layer[target] == layer_id
        posts.append(tab.compartments.neuron[target[mine]])
        pres.append(np.repeat(pre[sel], counts)[mine])
        weights.append(syn.weight[entry][mine])
        delays.append(syn.delay[entry][mine])
    if not pres:
        return tuple(np.zeros(0, np.int64) for _ in range(4 if with_delay else 3))
    pre_all, post_all, weight_all, delay_all = (np.concatenate(x).astype(np.int64)
                                                for x in (pres, posts, weights, delays))
    span = int(delay_all.max()) + 1 if delay_all.size else 1
    key = (pre_all * layer.n_neurons + post_all) * span + delay_all
    uniq, inverse = np.unique(key, return_inverse=True)
    summed = np.bincount(inverse.ravel(), weight_all, uniq.size).astype(np.int64)
    keep = summed != 0
    pair, delay = uniq[keep] // span, uniq[keep] % span
    found = (pair // layer.n_neurons, pair % layer.n_neurons, summed[keep])
    return found + (delay,) if with_delay else found


def weights_from_tables(tables: Tables, layer_name: str) -> np.ndarray:
    """A layer's dense ``(n_neurons, n_inputs)`` integer weight matrix rebuilt from the tables
    (see :func:`connections_from_tables`); compare with :func:`snncompiler.ir.qgraph.dense_matrix`."""
    layer = tables.layers[tables.layer_index(layer_name)]
    pre, post, weight = connections_from_tables(tables, layer_name)
    matrix = np.zeros((layer.n_neurons, layer.n_inputs), dtype=np.int64)
    matrix[post, pre] = weight
    return matrix

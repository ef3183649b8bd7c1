"""The emitted tables in a build: ``tables.json`` plus concatenated per-core arrays.

Each per-core array of :class:`~snncompiler.ir.tables.CoreTables` is stored once for all cores,
concatenated in core order, as ``cores/<table>_<field>.npy`` (``cores/synapses_weight.npy``);
``tables.json`` gives each core's counts, so core ``k``'s slice of an array whose count is
``n`` starts at ``sum(n of cores < k)``. The file count does not grow with the core count.

Stored encoded, all exactly invertible (:mod:`snncompiler.artifact.encoding`):

* a CSR ``ptr`` as its per-source entry counts ``diff(ptr)``: ``cores/<table>_counts.npy``
  (``n`` entries per core), ``event_map/counts.npy``, ``input_routes/counts.npy``;
* ``synapses.weight`` as the chip's weight field ``W / TablesDoc.weight_step``;
* ``synapses.offset`` (concatenated over cores) as runs of consecutive offsets,
  ``cores/synapses_offset_{start,length}.npy`` (a dense run costs two numbers, not 64);
* ``synapses.delay`` only when some delay is not 0 (``TablesDoc.has_delays``): a build of a
  network without delays has no ``cores/synapses_delay.npy`` and reads as all delays 0;
* the input routes: with an event map (a ``(2, H, W)`` input) only the event map
  ``event_map/{counts,chip,core,axon}.npy`` is stored and the routes by input neuron are
  its re-indexing (:func:`~snncompiler.ir.tables.routes_of`); else
  ``input_routes/{counts,chip,core,axon}.npy``.

Global tables: ``addresses/{chip,core,compartment}.npy`` (the neuron address table, layers
concatenated in order, ``n_neurons`` each).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from snncompiler.artifact.encoding import (
    check_weight_step, decode_counts, decode_runs, encode_runs, weight_field)
from snncompiler.artifact.format import CoreCountsDoc, LayerInfoDoc, TablesDoc
from snncompiler.artifact.io import DirectoryReader, DirectoryWriter
from snncompiler.errors import ArtifactError
from snncompiler.ir.event_map import EventMap
from snncompiler.ir.tables import (
    CompartmentTable, CoreTables, InputAxonTable, LayerInfo, NeuronAddresses, Routes,
    SynapseTable, Tables, routes_of)

TABLES_NAME = "tables.json"

#: ``(table attribute, field, count of one core's entries)`` of every per-core array
#: (a ``ptr`` is stored as its ``count`` entry counts).
CORE_ARRAYS: tuple[tuple[str, str, Callable[[CoreCountsDoc], int]], ...] = (
    *(("compartments", field, lambda c: c.n_compartments)
      for field in ("layer", "neuron", "profile", "bias_mant", "bias_exp")),
    *(("compartments", field, lambda c: c.n_profiles)
      for field in ("profile_decay_u", "profile_decay_v", "profile_refract_delay",
                    "profile_threshold")),
    ("compartments", "threshold_vth_mant", lambda c: c.n_thresholds),
    ("synapses", "ptr", lambda c: c.n_lists),
    *(("synapses", field, lambda c: c.n_synapses) for field in ("offset", "weight", "delay")),
    *(("synapses", field, lambda c: c.n_lists)
      for field in ("wgt_exp", "storage", "delay_bits", "words")),
    *(("input_axons", field, lambda c: c.n_input_axons) for field in ("list", "base")),
    ("output_axons", "ptr", lambda c: c.n_compartments),
    *(("output_axons", field, lambda c: c.n_output_axons) for field in ("chip", "core", "axon")),
)
OFFSET_NAME = "cores/synapses_offset"
WEIGHT_NAME = "cores/synapses_weight.npy"
DELAY_NAME = "cores/synapses_delay.npy"
ROUTE_FIELDS = ("chip", "core", "axon")
ADDRESS_FIELDS = ("chip", "core", "compartment")


def _counts(core: CoreTables) -> CoreCountsDoc:
    comp, syn = core.compartments, core.synapses
    return CoreCountsDoc(
        chip_id=int(core.chip_id), core_id=int(core.core_id), vmin=int(comp.vmin),
        vmax=int(comp.vmax), n_compartments=comp.n_compartments,
        n_profiles=int(comp.profile_decay_u.size), n_thresholds=int(comp.threshold_vth_mant.size),
        n_lists=syn.n_lists, n_synapses=int(syn.offset.size),
        n_input_axons=core.input_axons.n_axons, n_output_axons=core.output_axons.n_entries)


def _concat(arrays: list[np.ndarray]) -> np.ndarray:
    return np.concatenate([np.asarray(a, np.int64).ravel() for a in arrays] or [np.zeros(0, np.int64)])


def _core_name(table: str, field: str) -> str:
    return f"cores/{table}_{'counts' if field == 'ptr' else field}.npy"


def has_delays(tables: Tables) -> bool:
    """Whether any synapse of ``tables`` has a delay."""
    return any(core.synapses.delay.any() for core in tables.cores)


def _write_core_arrays(writer: DirectoryWriter, cores: tuple[CoreTables, ...], weight_step: int,
                       delays: bool) -> None:
    for table, field, _ in CORE_ARRAYS:
        arrays = [getattr(getattr(core, table), field) for core in cores]
        values = _concat([np.diff(a) for a in arrays] if field == "ptr" else arrays)
        if _core_name(table, field) == DELAY_NAME and not delays:
            continue
        if (table, field) == ("synapses", "offset"):
            start, length = encode_runs(values)
            writer.write_array(f"{OFFSET_NAME}_start.npy", start)
            writer.write_array(f"{OFFSET_NAME}_length.npy", length)
        elif _core_name(table, field) == WEIGHT_NAME:
            writer.write_array(WEIGHT_NAME, weight_field(values, weight_step))
        else:
            writer.write_array(_core_name(table, field), values)


def _write_routes(writer: DirectoryWriter, folder: str, routes: Routes) -> None:
    writer.write_array(f"{folder}/counts.npy", np.diff(routes.ptr))
    for field in ROUTE_FIELDS:
        writer.write_array(f"{folder}/{field}.npy", getattr(routes, field))


def write_tables(writer: DirectoryWriter, tables: Tables, weight_step: int) -> None:
    """Write ``tables.json`` and every table array, see module docstring."""
    delays = has_delays(tables)
    _write_core_arrays(writer, tables.cores, weight_step, delays)
    for field in ADDRESS_FIELDS:
        writer.write_array(f"addresses/{field}.npy",
                           _concat([getattr(a, field) for a in tables.neuron_addresses]))
    em = tables.event_map
    if em is None:
        _write_routes(writer, "input_routes", tables.input_routes)
    else:
        _write_routes(writer, "event_map", Routes(em.offsets, em.chip, em.core, em.axon))
    writer.write_json(TABLES_NAME, TablesDoc(
        target_name=tables.target_name, weight_step=weight_step,
        weight_shift=int(tables.weight_shift),
        threshold_shift=int(tables.threshold_shift), input_name=tables.input_name,
        input_shape=tuple(map(int, tables.input_shape)),
        layers=tuple(LayerInfoDoc(name=l.name, neuron_name=l.neuron_name, source=l.source,
                                  n_neurons=int(l.n_neurons), n_inputs=int(l.n_inputs),
                                  out_shape=tuple(map(int, l.out_shape))) for l in tables.layers),
        cores=tuple(_counts(core) for core in tables.cores),
        event_map_height=None if em is None else int(em.height),
        event_map_width=None if em is None else int(em.width), has_delays=delays))


def _split(array: np.ndarray, counts: list[int], name: str) -> list[np.ndarray]:
    if array.size != sum(counts):
        raise ArtifactError(f"{name}: {array.size} entries, {TABLES_NAME} implies {sum(counts)}")
    return np.split(array, np.cumsum(counts)[:-1]) if counts else []


def _read_offsets(reader: DirectoryReader, n_synapses: int) -> np.ndarray:
    """Decode ``cores/synapses_offset_{start,length}.npy`` (see module docstring)."""
    start = reader.read_array(f"{OFFSET_NAME}_start.npy", 1)
    length = reader.read_array(f"{OFFSET_NAME}_length.npy", 1)
    if start.size != length.size or np.any(length <= 0) or int(length.sum()) != n_synapses:
        raise ArtifactError(f"build {reader.root}: {OFFSET_NAME}_{{start,length}}.npy are not "
                            f"runs covering the {n_synapses} synapses {TABLES_NAME} counts")
    return decode_runs(start, length)


def _read_core_field(reader: DirectoryReader, doc: TablesDoc, table: str, field: str,
                     counts: list[int]) -> list[np.ndarray]:
    name = _core_name(table, field)
    if (table, field) == ("synapses", "offset"):
        return _split(_read_offsets(reader, sum(counts)), counts, name)
    if name == DELAY_NAME and not doc.has_delays:
        return [np.zeros(n, np.int64) for n in counts]
    values = reader.read_array(name, 1)
    if name == WEIGHT_NAME:
        values = values * doc.weight_step
    parts = _split(values, counts, name)
    return [decode_counts(part, name) for part in parts] if field == "ptr" else parts


def _read_cores(reader: DirectoryReader, doc: TablesDoc) -> tuple[CoreTables, ...]:
    fields = {(table, field): _read_core_field(reader, doc, table, field, [count(c) for c in doc.cores])
              for table, field, count in CORE_ARRAYS}
    cores = []
    for k, counts in enumerate(doc.cores):
        part = {key: arrays[k] for key, arrays in fields.items()}
        pick = lambda table: {f: a for (t, f), a in part.items() if t == table}  # noqa: E731
        cores.append(CoreTables(
            chip_id=counts.chip_id, core_id=counts.core_id,
            compartments=CompartmentTable(**pick("compartments"), vmin=counts.vmin, vmax=counts.vmax),
            synapses=SynapseTable(**pick("synapses")),
            input_axons=InputAxonTable(**pick("input_axons")),
            output_axons=Routes(**pick("output_axons"))))
    return tuple(cores)


def _read_routes(reader: DirectoryReader, folder: str) -> Routes:
    ptr = decode_counts(reader.read_array(f"{folder}/counts.npy", 1), f"{folder}/counts.npy")
    return Routes(ptr, *(reader.read_array(f"{folder}/{field}.npy", 1) for field in ROUTE_FIELDS))


def read_tables(reader: DirectoryReader, weight_step: int) -> Tables:
    """Load the tables (array lengths checked; index ranges and limits by :mod:`snncompiler.passes.table_checks`)
    of a build for a target whose mixed-sign weight step is ``weight_step``."""
    doc = reader.read_json(TABLES_NAME, TablesDoc)
    check_weight_step(doc.weight_step, weight_step, f"{reader.root / TABLES_NAME}")
    addresses = {f: _split(reader.read_array(f"addresses/{f}.npy", 1),
                           [l.n_neurons for l in doc.layers], f"addresses/{f}.npy")
                 for f in ADDRESS_FIELDS}
    event_map = None
    if doc.event_map_height is not None and doc.event_map_width is not None:
        by_address = _read_routes(reader, "event_map")
        event_map = EventMap(doc.event_map_height, doc.event_map_width, by_address.ptr,
                             by_address.chip, by_address.core, by_address.axon)
        if by_address.n_sources != event_map.n_addresses:
            raise ArtifactError(f"build {reader.root}: event_map/ has {by_address.n_sources} "
                                f"addresses, a {event_map.height}x{event_map.width} input has "
                                f"{event_map.n_addresses}")
        routes = routes_of(event_map)
    else:
        routes = _read_routes(reader, "input_routes")
    return Tables(
        target_name=doc.target_name, weight_shift=doc.weight_shift,
        threshold_shift=doc.threshold_shift, input_name=doc.input_name,
        input_shape=doc.input_shape,
        layers=tuple(LayerInfo(l.name, l.neuron_name, l.source, l.n_neurons, l.n_inputs,
                               l.out_shape) for l in doc.layers),
        cores=_read_cores(reader, doc),
        neuron_addresses=tuple(NeuronAddresses(layer.name, *(addresses[f][i] for f in ADDRESS_FIELDS))
                               for i, layer in enumerate(doc.layers)),
        input_routes=routes, event_map=event_map)

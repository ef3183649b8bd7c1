r"""The reference simulator: executes the emitted :class:`~snncompiler.ir.tables.Tables`, event by event.

It is the chip's stand-in. It never reads the graph the tables came from: input spikes (or
event addresses) go through ``Tables.input_routes`` (or ``Tables.event_map``) to input axons,
each axon's synapse list is added at its base, the compartments advance with Loihi 1
arithmetic (DESIGN section 3), and every spike leaves through its compartment's output
axons, arriving one step later (and through a synapse of delay ``d``, ``d`` steps later
still). A wrong table therefore shows up as a wrong spike.

At load (:func:`load_program`) the tables are flattened into global index spaces and
checked (:mod:`snncompiler.sim.reference_flat`); the per-step work
(:mod:`snncompiler.sim.reference_kernel`) then touches only active items, and its cost grows
with activity, not with network size times steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from snncompiler.errors import ArtifactError, SimulationInputError
from snncompiler.sim.quantized import check_input_spikes
from snncompiler.sim.delay_rows import split_routes
from snncompiler.sim.reference_flat import FlatNetwork, flatten, global_axons
from snncompiler.sim.reference_kernel import COUNTER_NAMES, run_sample
from snncompiler.ir.tables import Routes, Tables, offsets
from snncompiler.target import Target


@dataclass(frozen=True, eq=False)
class GlobalRoutes:
    """Sources (input neurons or input addresses) -> the kernel's axon rows, CSR, and each
    source's route entries in the tables (``messages``: what one arrival sends on the chip)."""

    ptr: np.ndarray
    axon: np.ndarray
    messages: np.ndarray

    @property
    def n_sources(self) -> int:
        return int(self.ptr.size - 1)


@dataclass(frozen=True, eq=False)
class ReferenceProgram:
    """Tables flattened for execution (module docstring); build with :func:`load_program`.

    ``layer_compartments[i][n]`` is the global compartment of neuron ``n`` of layer ``i``
    (from ``Tables.neuron_addresses``), ``compartment_layer``/``compartment_neuron`` its
    inverse (-1 for a compartment no neuron names); ``comp_offset[c]`` the first global
    compartment of core position ``c``.
    """

    tables: Tables
    target: Target
    net: FlatNetwork
    comp_offset: np.ndarray
    layer_compartments: tuple[np.ndarray, ...]
    compartment_layer: np.ndarray
    compartment_neuron: np.ndarray
    input_routes: GlobalRoutes
    event_routes: GlobalRoutes | None

    @property
    def n_compartments(self) -> int:
        return int(self.net.comp_neuron.size)

    @property
    def n_cores(self) -> int:
        return len(self.tables.cores)

    def locate(self, compartment: int) -> tuple[int, int, int]:
        """``(chip, core, compartment)`` of a global compartment id."""
        pos = int(np.searchsorted(self.comp_offset, compartment, side="right") - 1)
        core = self.tables.cores[pos]
        return core.chip_id, core.core_id, int(compartment - self.comp_offset[pos])


@dataclass(frozen=True, eq=False)
class ReferenceRun:
    """Spikes per layer (``uint8 [T, B, N]``, neuron order), counters summed over the batch,
    and per sample, step and core ``(synaptic ops, compartment updates)``:
    ``core_work [B, T, n_cores, 2]``."""

    spikes: dict[str, np.ndarray]
    counters: dict[str, int]
    core_work: np.ndarray

    @property
    def output_name(self) -> str:
        return list(self.spikes)[-1]

    @property
    def n_samples(self) -> int:
        return int(self.core_work.shape[0])

    def output_counts(self) -> np.ndarray:
        """Output spike counts over the whole run, ``[B, n_outputs]``."""
        return self.spikes[self.output_name].sum(axis=0, dtype=np.int64)


def _source_routes(tables: Tables, axon_offset: np.ndarray, routes: Routes, net: FlatNetwork,
                   where: str) -> GlobalRoutes:
    """Routes of input sources to the kernel's axon rows (one per delay of an axon's list)."""
    axon, _ = global_axons(tables, axon_offset, routes.chip, routes.core, routes.axon, where)
    ptr, rows = split_routes(routes.ptr, axon, net.axon_split)
    return GlobalRoutes(ptr=ptr, axon=rows, messages=np.diff(np.asarray(routes.ptr, np.int64)))


def _layer_compartments(tables: Tables, comp_offset: np.ndarray) -> tuple[np.ndarray, ...]:
    sizes = np.diff(comp_offset)
    found = []
    for addresses in tables.neuron_addresses:
        pos = tables.core_positions(addresses.chip, addresses.core).clip(0, len(tables.cores) - 1)
        ok = np.array([(tables.cores[p].chip_id, tables.cores[p].core_id) for p in pos]).reshape(-1, 2)
        bad = ((ok[:, 0] != addresses.chip) | (ok[:, 1] != addresses.core) |
               (addresses.compartment < 0) | (addresses.compartment >= sizes[pos]))
        if bad.any():
            raise ArtifactError(f"neuron addresses of layer {addresses.layer}: {int(bad.sum())} "
                                "neurons point outside the cores' compartments",
                                ["the tables are corrupt; rebuild them with snnc compile"])
        found.append(comp_offset[pos] + addresses.compartment)
    return tuple(found)


def _invert(layer_compartments: tuple[np.ndarray, ...], n_compartments: int,
            tables: Tables) -> tuple[np.ndarray, np.ndarray]:
    """``(layer, neuron)`` of every global compartment; two neurons on one compartment raise."""
    layer = np.full(n_compartments, -1, np.int64)
    neuron = np.full(n_compartments, -1, np.int64)
    for i, comps in enumerate(layer_compartments):
        taken = layer[comps] >= 0
        if taken.any() or np.unique(comps).size != comps.size:
            raise ArtifactError(f"neuron addresses of layer {tables.layers[i].name}: two neurons "
                                "share one compartment",
                                ["the tables are corrupt; rebuild them with snnc compile"])
        layer[comps] = i
        neuron[comps] = np.arange(comps.size)
    return layer, neuron


def load_program(tables: Tables, target: Target, join_routes: bool = True) -> ReferenceProgram:
    """Flatten ``tables`` for execution on ``target``'s registers and mesh (module docstring;
    ``join_routes``: :func:`~snncompiler.sim.reference_flat.flatten`'s).

    Raises
    ------
    ArtifactError
        When a table points outside the tables (a route to a missing core or axon, a synapse
        past its core's compartments, an axon naming a missing list).
    """
    comp_offset = offsets([c.compartments.n_compartments for c in tables.cores])
    axon_offset = offsets([c.input_axons.n_axons for c in tables.cores])
    layer_compartments = _layer_compartments(tables, comp_offset)
    compartment_layer, compartment_neuron = _invert(layer_compartments, int(comp_offset[-1]), tables)
    net = flatten(tables, target, comp_offset, axon_offset, compartment_layer, compartment_neuron,
                  join_routes)
    em = tables.event_map
    event_routes = None if em is None else _source_routes(
        tables, axon_offset, Routes(em.offsets, em.chip, em.core, em.axon), net, "event map")
    return ReferenceProgram(
        tables=tables, target=target, net=net, comp_offset=comp_offset,
        layer_compartments=layer_compartments, compartment_layer=compartment_layer,
        compartment_neuron=compartment_neuron,
        input_routes=_source_routes(tables, axon_offset, tables.input_routes, net, "input routes"),
        event_routes=event_routes)


@dataclass(frozen=True, eq=False)
class Stimulus:
    """One sample's input arrivals, CSR by step: ``source[ptr[t]:ptr[t+1]]`` (input neuron
    or input address) arrive ``count`` times at step ``t``."""

    n_steps: int
    ptr: np.ndarray
    source: np.ndarray
    count: np.ndarray

    @classmethod
    def from_arrivals(cls, n_steps: int, step: np.ndarray, source: np.ndarray,
                      count: np.ndarray) -> Stimulus:
        """Sort ``(step, source, count)`` triples into a stimulus (zero counts dropped)."""
        keep = count > 0
        step, source, count = step[keep], source[keep], count[keep]
        order = np.lexsort((source, step))
        ptr = np.concatenate([[0], np.cumsum(np.bincount(step, minlength=n_steps))])
        return cls(n_steps, ptr.astype(np.int64), source[order].astype(np.int64),
                   count[order].astype(np.int64))

    @classmethod
    def from_raster(cls, raster: np.ndarray) -> Stimulus:
        """From integer spike counts ``[T, n_sources]``."""
        step, source = np.nonzero(raster)
        return cls.from_arrivals(raster.shape[0], step, source, raster[step, source])


def _execute(program: ReferenceProgram, stimuli: list[Stimulus], routes: GlobalRoutes) -> ReferenceRun:
    """Run every stimulus (one sample each) through the kernel; spikes per layer are views
    of one ``[T, B, all neurons]`` array the kernel writes."""
    regs = program.target.chip.registers
    n_steps, batch = stimuli[0].n_steps, len(stimuli)
    counters = np.zeros(len(COUNTER_NAMES), np.int64)
    core_work = np.zeros((batch, n_steps, program.n_cores, 2), np.int64)
    sizes = [layer.n_neurons for layer in program.tables.layers]
    spiked = np.zeros((n_steps, batch, sum(sizes)), np.uint8)
    for b, stim in enumerate(stimuli):
        run_sample(n_steps, stim.ptr, stim.source, stim.count, routes.ptr, routes.axon,
                   routes.messages, program.net, (regs.decay_bits, regs.input_bits, regs.current_bits),
                   counters, core_work[b], spiked[:, b])
    first = offsets(sizes)
    spikes = {layer.name: spiked[:, :, first[i]:first[i + 1]]
              for i, layer in enumerate(program.tables.layers)}
    return ReferenceRun(spikes=spikes, counters=dict(zip(COUNTER_NAMES, counters.tolist())),
                        core_work=core_work)


def simulate_tables(program: ReferenceProgram, input_spikes: np.ndarray) -> ReferenceRun:
    """Run integer input spikes ``[T, B, n_inputs]`` (or ``[T, B, *input_shape]``) through
    the input routes. Exactly ``T`` steps run (append drain steps with
    :func:`snncompiler.sim.quantized.with_drain`)."""
    tables = program.tables
    shape = SimpleNamespace(input_name=tables.input_name, input_shape=tables.input_shape,
                            n_inputs=int(np.prod(tables.input_shape)))
    flat = check_input_spikes(shape, input_spikes)
    stimuli = [Stimulus.from_raster(flat[:, b]) for b in range(flat.shape[1])]
    return _execute(program, stimuli, program.input_routes)


def simulate_addresses(program: ReferenceProgram, n_steps: int,
                       samples: list[tuple[np.ndarray, np.ndarray]]) -> ReferenceRun:
    """Run input addresses (paper Eq. 3) through the event map: per sample ``(step, address)``
    arrays, one arrival per pair (a repeated pair arrives as often as it is repeated)."""
    routes = program.event_routes
    if routes is None:
        raise SimulationInputError(
            f"this build's input {program.tables.input_name} {tuple(program.tables.input_shape)} "
            "has no event map", ["give an input spike raster instead of events"])
    stimuli = []
    for step, address in samples:
        step, address = np.asarray(step, np.int64), np.asarray(address, np.int64)
        bad = (step < 0) | (step >= n_steps) | (address < 0) | (address >= routes.n_sources)
        if bad.any():
            raise SimulationInputError(
                f"{int(bad.sum())} events fall outside {n_steps} steps or the "
                f"{routes.n_sources} input addresses")
        pair, count = np.unique(step * routes.n_sources + address, return_counts=True)
        stimuli.append(Stimulus.from_arrivals(n_steps, pair // routes.n_sources,
                                              pair % routes.n_sources, count))
    if not stimuli:
        raise SimulationInputError("no samples to simulate")
    return _execute(program, stimuli, routes)

"""What ``snnc simulate`` and ``snnc verify`` feed a build: a spike raster or an event recording.

A FILE is an integer spike raster (``.npy``, or ``.npz`` holding one array or a ``spikes``
array; loaded with ``allow_pickle=False``, every header checked before allocating) of shape ``[T, n_inputs]`` or ``[T, B, ...]``, or
an event recording in any format :func:`snncompiler.events.read_events` reads. Events are
resized to the network's input, binned at the build's ``time.step_us`` (optionally cut into
windows of ``W`` ms, one sample each, and reduced to their key events) and sent through the
build's event map as input addresses (paper Eq. 3). The build's drain steps are appended.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from snncompiler.artifact import Build
from snncompiler.errors import ConfigError, SimulationInputError
from snncompiler.events.readers import read_events
from snncompiler.events.types import EventStream
from snncompiler.ir.event_map import input_address
from snncompiler.ir.tables import Tables
from snncompiler.recipe import MAX_STEPS, TimeOptions
from snncompiler.ir.qgraph import QuantizedGraph
from snncompiler.safe_files import MAX_ARRAY_BYTES, check_input, load_npz, parse_npy, read_input_bytes
from snncompiler.sim.compare import Divergence, agreement, first_divergence
from snncompiler.sim.quantized import simulate_quantized, with_drain
from snncompiler.sim.reference import ReferenceProgram, ReferenceRun, simulate_addresses, simulate_tables

RASTER_SUFFIXES = (".npy", ".npz")


def _read_raster(path: Path) -> np.ndarray | None:
    """The raster in ``path``, or None when it is an event file (an npz of event columns).
    Array headers are checked before anything is allocated (:mod:`snncompiler.safe_files`)."""
    if path.suffix == ".npy":
        return parse_npy(read_input_bytes(path, "spike raster", SimulationInputError), str(path),
                         SimulationInputError)
    data = load_npz(path, "spike raster", SimulationInputError)
    if "spikes" in data:
        return data["spikes"]
    if len(data) == 1:
        return next(iter(data.values()))
    if {"t", "x", "y", "p"} <= set(data):
        return None
    raise SimulationInputError(f"{path} holds arrays {sorted(data)}",
                               ["store one array, or name the raster 'spikes'"])


def check_run_size(path: Path | str, n_steps: int, n_samples: int, shape: tuple[int, ...]) -> None:
    """Refuse a run longer than :data:`~snncompiler.recipe.MAX_STEPS` steps or whose int64
    raster ``[T, B, *shape]`` would exceed :data:`~snncompiler.safe_files.MAX_ARRAY_BYTES`."""
    n_bytes = 8 * n_steps * n_samples * int(np.prod(shape, dtype=object))
    if n_steps > MAX_STEPS or n_bytes > MAX_ARRAY_BYTES:
        raise SimulationInputError(
            f"{path}: {n_steps:,} steps x {n_samples:,} samples of {tuple(shape)} inputs is too "
            f"large to simulate (at most {MAX_STEPS:,} steps and {MAX_ARRAY_BYTES:,} bytes)",
            ["give a shorter input, or cut it into windows with --window-ms"])


def events_as_raster(stream: EventStream, input_shape: tuple[int, ...], step_us: int,
                     window_ms: float | None = None, kep: bool = False) -> np.ndarray:
    """Events resized to a ``(2, H, W)`` input and binned at ``step_us``: ``[T, B, 2, H, W]``,
    one sample for the whole stream or one per window of ``window_ms``."""
    from snncompiler.events import bin_events, cut_windows, extract_key_events, resize_events
    shape = tuple(input_shape)
    if len(shape) != 3 or shape[0] != 2:
        raise SimulationInputError(f"the build's input {tuple(shape)} is not (2, H, W): it "
                                   "takes no events", ["give a spike raster (.npy/.npz)"])
    path = stream.source or "the events"
    stream = resize_events(stream, (shape[2], shape[1]))
    t = stream.events["t"]
    if window_ms is None:
        n_steps = max(1, -(-(int(t[-1]) + 1 - int(t[0])) // step_us)) if len(t) else 1
        windows = [(stream, int(t[0]) if len(t) else 0)]
    else:
        n_steps = int(round(window_ms * 1000)) // step_us
        cut, _ = cut_windows(stream, window_ms, empty="keep")
        windows = [(w.stream, w.start_us) for w in cut]
        if not windows:
            raise SimulationInputError(f"{path} is shorter than one window of {window_ms} ms")
    check_run_size(path, n_steps, len(windows), shape)
    if kep:
        windows = [(extract_key_events(w, seed=i)[0] if len(w.events) else w, start)
                   for i, (w, start) in enumerate(windows)]
    return np.stack([bin_events(w, n_steps, step_us=step_us, start_us=start) for w, start in windows],
                    axis=1)


def read_input(path: str | Path, build: Build, window_ms: float | None = None,
               kep: bool = False) -> tuple[np.ndarray, bool]:
    """``(spikes [T + drain, B, ...] int64, from_events)`` for a build (module docstring)."""
    path = check_input(path, "input file", SimulationInputError)
    raster = _read_raster(path) if path.suffix in RASTER_SUFFIXES else None
    data = read_events(path) if raster is None else raster
    return input_spikes(data, build.tables, build.manifest.recipe.time, window_ms, kep, str(path))


def input_spikes(data: np.ndarray | EventStream, tables: Tables, time: TimeOptions,
                 window_ms: float | None = None, kep: bool = False,
                 what: str = "the input") -> tuple[np.ndarray, bool]:
    """``(spikes [T + drain, B, ...] int64, from_events)`` of a raster or an event stream for
    tables run with ``time`` (its step and drain steps; module docstring)."""
    from_events = isinstance(data, EventStream)
    if from_events:
        raster = events_as_raster(data, tables.input_shape, time.step_us, window_ms, kep)
    elif window_ms is not None or kep:
        raise SimulationInputError("--window-ms and --kep apply to event recordings, not to a spike raster")
    else:
        raster = np.asarray(data)
    if not np.issubdtype(raster.dtype, np.integer) and raster.dtype != bool:
        raise SimulationInputError(f"{what}: a spike raster must hold integers, not {raster.dtype}")
    if raster.ndim == 2:
        raster = raster[:, None]
    if raster.ndim < 2:
        raise SimulationInputError(f"{what}: a spike raster is [T, n_inputs] or [T, B, ...], "
                                   f"not {raster.ndim}-d")
    check_run_size(what, raster.shape[0], raster.shape[1], raster.shape[2:])
    return with_drain(raster.astype(np.int64), time.drain_steps_for(tables.latency_steps())), from_events


def random_inputs(tables: Tables, time: TimeOptions, seed: int, samples: int,
                  rate: float) -> np.ndarray:
    """Seeded sparse 0/1 input ``[T + drain, samples, *input_shape]``: each input neuron spikes
    with probability ``rate`` at each of the recipe's ``time.steps`` steps."""
    if samples < 1 or not 0.0 < rate <= 1.0:
        raise ConfigError(f"samples must be >= 1 and the rate in (0, 1], got {samples} and {rate}")
    check_run_size("the random inputs", time.steps + time.drain_steps_for(tables.latency_steps()),
                   samples, tables.input_shape)
    rng = np.random.default_rng(seed)
    spikes = (rng.random((time.steps, samples, *tables.input_shape)) < rate).astype(np.int64)
    return with_drain(spikes, time.drain_steps_for(tables.latency_steps()))


def run_input(program: ReferenceProgram, spikes: np.ndarray, from_events: bool) -> ReferenceRun:
    """Simulate ``spikes``: as input addresses through the event map when they came from
    events, else through the input routes."""
    if not from_events:
        return simulate_tables(program, spikes)
    _, height, _ = program.tables.input_shape
    samples = []
    for b in range(spikes.shape[1]):
        step, p, y, x = np.nonzero(spikes[:, b])
        samples.append((np.repeat(step, spikes[step, b, p, y, x]),
                        np.repeat(input_address(x, y, p, height), spikes[step, b, p, y, x])))
    return simulate_addresses(program, spikes.shape[0], samples)


def check_tables_run(program: ReferenceProgram, qgraph: QuantizedGraph, spikes: np.ndarray,
                     from_events: bool) -> tuple[ReferenceRun, dict, Divergence | None]:
    """Run ``spikes`` through the tables (reference simulator) and through the quantized graph,
    and compare: ``(reference run, report, first divergence or None)``. The report holds the
    steps, the samples and :func:`~snncompiler.sim.compare.agreement` of the two runs."""
    reference = run_input(program, spikes, from_events)
    quantized = simulate_quantized(qgraph, program.target, spikes)
    divergence = first_divergence(quantized.spikes, reference.spikes, program)
    report = {"steps": int(spikes.shape[0]), "samples": int(spikes.shape[1]),
              "reference_vs_quantized": agreement(reference.spikes, quantized.spikes),
              "divergence": None if divergence is None else divergence.as_dict()}
    return reference, report, divergence

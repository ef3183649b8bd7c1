"""``snnc simulate DIR --input FILE``: run a build's tables on input spikes or events.

FILE is an integer spike raster (``.npy``, or ``.npz`` holding one array or a ``spikes``
array; loaded with ``allow_pickle=False``) of shape ``[T, n_inputs]`` or ``[T, B, ...]``, or
an event recording in any format :func:`snncompiler.events.read_events` reads. Events are
resized to the network's input, binned at the build's ``time.step_us`` and sent through the
build's event map as input addresses (paper Eq. 3). The build's drain steps (one per layer
unless its recipe says otherwise) are appended. The decoded class is the output channel with
the most spikes; ties go to the lowest channel and are reported as ties.

With ``--window-ms W`` an event recording is cut into consecutive windows of ``W`` ms, each one
sample (optionally reduced to its key events with ``--kep``). For a two-channel network (the
dodging network) the action of paper Eq. 21 is printed per sample: the approach direction, the
dodge the other way, and the speed ``2 N_r / N_DT`` with ``N_DT`` of Table 3 for the window.
"""

from __future__ import annotations

import argparse
import zipfile
from pathlib import Path

import numpy as np

from snncompiler.artifact import Build, load
from snncompiler.commands import add_format_option, print_json
from snncompiler.dodging.actions import window_actions
from snncompiler.errors import SimulationInputError
from snncompiler.event_map import input_address
from snncompiler.sim.compare import decide
from snncompiler.sim.energy import estimate, format_estimate
from snncompiler.sim.quantized import with_drain
from snncompiler.sim.reference import (ReferenceProgram, ReferenceRun, load_program,
                                       simulate_addresses, simulate_tables)

RASTER_SUFFIXES = (".npy", ".npz")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("simulate", help="run a build's tables on input spikes or events")
    parser.add_argument("build", help="build directory written by snnc compile")
    parser.add_argument("--input", required=True, help="spike raster (.npy/.npz) or event file")
    parser.add_argument("--window-ms", type=float,
                        help="cut an event recording into windows of this many ms, one sample each")
    parser.add_argument("--kep", action="store_true", help="keep only the key events of each window")
    parser.add_argument("--raster", help="draw a spike raster per layer to this PNG")
    add_format_option(parser)
    parser.set_defaults(func=run)


def _read_raster(path: Path) -> np.ndarray | None:
    """The raster in ``path``, or None when it is an event file (an npz of event columns)."""
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise SimulationInputError(f"{path}: not a readable numpy file ({exc})") from None
    if isinstance(data, np.ndarray):
        return data
    with data:
        if "spikes" in data.files:
            return data["spikes"]
        if len(data.files) == 1:
            return data[data.files[0]]
        if {"t", "x", "y", "p"} <= set(data.files):
            return None
        raise SimulationInputError(f"{path} holds arrays {sorted(data.files)}",
                                   ["store one array, or name the raster 'spikes'"])


def _events_as_raster(path: Path, build: Build, window_ms: float | None, kep: bool) -> np.ndarray:
    """Events of ``path`` resized and binned at the build's step: ``[T, B, 2, H, W]``, one
    sample for the whole recording or one per window."""
    from snncompiler.events import bin_events, cut_windows, extract_key_events, read_events, resize_events
    shape = build.tables.input_shape
    if len(shape) != 3 or shape[0] != 2:
        raise SimulationInputError(f"the build's input {tuple(shape)} is not (2, H, W): it "
                                   "takes no events", ["give a spike raster (.npy/.npz)"])
    stream = resize_events(read_events(path), (shape[2], shape[1]))
    step_us = build.manifest.recipe.time.step_us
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
    if kep:
        windows = [(extract_key_events(w, seed=i)[0] if len(w.events) else w, start)
                   for i, (w, start) in enumerate(windows)]
    return np.stack([bin_events(w, n_steps, step_us=step_us, start_us=start) for w, start in windows],
                    axis=1)


def read_input(path: str | Path, build: Build, window_ms: float | None = None,
               kep: bool = False) -> tuple[np.ndarray, bool]:
    """``(spikes [T + drain, B, ...] int64, from_events)`` for a build (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise SimulationInputError(f"input file {path} does not exist")
    raster = _read_raster(path) if path.suffix in RASTER_SUFFIXES else None
    from_events = raster is None
    if from_events:
        raster = _events_as_raster(path, build, window_ms, kep)
    elif window_ms is not None or kep:
        raise SimulationInputError("--window-ms and --kep apply to event recordings, not to a spike raster")
    if not np.issubdtype(raster.dtype, np.integer) and raster.dtype != bool:
        raise SimulationInputError(f"{path}: a spike raster must hold integers, not {raster.dtype}")
    if raster.ndim == 2:
        raster = raster[:, None]
    drain = build.manifest.recipe.time.drain_steps_for(len(build.tables.layers))
    return with_drain(raster.astype(np.int64), drain), from_events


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


def draw_raster(run: ReferenceRun, path: str | Path, sample: int = 0) -> None:
    """One panel per layer: a dot per spike at (step, neuron) of ``sample``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(run.spikes), 1, figsize=(8, 1.6 * len(run.spikes) + 0.6),
                             sharex=True, squeeze=False)
    for ax, (name, spikes) in zip(axes[:, 0], run.spikes.items()):
        step, neuron = np.nonzero(spikes[:, sample])
        ax.scatter(step, neuron, s=1, marker="|", color="black")
        ax.set_ylabel(f"{name}\n({spikes.shape[2]})", fontsize=8)
    axes[-1, 0].set_xlabel("time step")
    fig.suptitle(f"spike raster, sample {sample}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def summary(run: ReferenceRun, program: ReferenceProgram) -> dict:
    """Output counts, decisions, counters and the energy estimate of a run, as JSON data."""
    counts = run.output_counts()
    decision, ties = decide(counts)
    sizes = np.diff(program.comp_offset)
    energy = estimate(run.counters, run.core_work, sizes, program.target)
    return {"output_layer": run.output_name, "output_counts": counts.tolist(),
            "decision": decision.tolist(), "tie": ties.tolist(),
            "layer_spikes": {k: int(v.sum()) for k, v in run.spikes.items()},
            "counters": run.counters, "samples": run.n_samples,
            "energy_per_inference": energy.as_dict(), "energy_text": format_estimate(energy, program.target)}


def run(args: argparse.Namespace) -> int:
    build = load(args.build)
    program = load_program(build.tables, build.target)
    spikes, from_events = read_input(args.input, build, args.window_ms, args.kep)
    result = run_input(program, spikes, from_events)
    if args.raster:
        draw_raster(result, args.raster)
    data = summary(result, program)
    if from_events:
        drain = build.manifest.recipe.time.drain_steps_for(len(build.tables.layers))
        window_ms = (spikes.shape[0] - drain) * build.manifest.recipe.time.step_us / 1000
        data["actions"] = window_actions(result.output_counts(), window_ms)
    text = data.pop("energy_text")
    if args.format == "json":
        print_json(data)
        return 0
    print(f"{build.path}: {spikes.shape[0]} steps x {spikes.shape[1]} sample(s) "
          f"({'events through the event map' if from_events else 'spike raster'})")
    actions = data.get("actions") or [None] * len(data["output_counts"])
    for b, (counts, decision, tie, action) in enumerate(zip(data["output_counts"], data["decision"],
                                                              data["tie"], actions)):
        line = (f"sample {b}: output spikes per channel {counts} -> class {decision}"
                f"{' (tie: lowest channel wins)' if tie else ''}")
        if action is not None:
            speed = "" if action["speed"] is None else f" at speed {action['speed']:.2f}"
            line += (f"; object from {action['approach']}, dodge {action['direction']}{speed}"
                     if action["approach"] else "; no decision: stay")
        print(line)
    print("counters (all samples): " + ", ".join(f"{k} {v}" for k, v in data["counters"].items()))
    print(text)
    return 0

"""``snnc simulate DIR --input FILE``: run a build's tables on input spikes or events.

FILE is an integer spike raster (``.npy``, or ``.npz`` holding one array or a ``spikes``
array; loaded with ``allow_pickle=False``) of shape ``[T, n_inputs]`` or ``[T, B, ...]``, or
an event recording in any format :func:`snncompiler.events.read_events` reads. Events are
resized to the network's input, binned at the build's ``time.step_us`` and sent through the
build's event map as input addresses (paper Eq. 3). The build's drain steps (its latency,
one per layer plus each layer's longest synaptic delay, unless its recipe says otherwise)
are appended. The decoded class is the output channel with
the most spikes (:func:`snncompiler.sim.compare.decide`); a tie is no class (-1).

With ``--window-ms W`` an event recording is cut into consecutive windows of ``W`` ms, each one
sample (optionally reduced to its key events with ``--kep``). For a two-channel network (the
dodging network) the action of paper Eq. 21 is printed per sample: the approach direction, the
dodge the other way, and the speed ``2 N_r / N_DT`` with ``N_DT`` of Table 3 for the window.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from snncompiler.artifact import load
from snncompiler.commands import WINDOW_MS, add_format_option, print_json
from snncompiler.dodging.actions import window_actions
from snncompiler.safe_files import check_output_file, write_file_atomically
from snncompiler.sim.compare import decide
from snncompiler.sim.energy import estimate, format_estimate
from snncompiler.sim.inputs import read_input, run_input
from snncompiler.sim.reference import ReferenceProgram, ReferenceRun, load_program


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("simulate")
    parser.add_argument("build", help="build directory written by snnc compile")
    parser.add_argument("--input", required=True, help="spike raster (.npy/.npz) or event file")
    parser.add_argument("--window-ms", type=WINDOW_MS,
                        help="cut an event recording into windows of this many ms, one sample each")
    parser.add_argument("--kep", action="store_true", help="keep only the key events of each window")
    parser.add_argument("--raster", help="draw a spike raster per layer to this PNG")
    add_format_option(parser)
    parser.set_defaults(func=run)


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
    write_file_atomically(path, "the raster plot", lambda handle: fig.savefig(handle, format="png", dpi=120))
    plt.close(fig)


def summary(run: ReferenceRun, program: ReferenceProgram) -> dict:
    """Output counts, decisions, counters and the energy estimate of a run, as JSON data."""
    counts = run.output_counts()
    decision = decide(counts)
    sizes = np.diff(program.comp_offset)
    energy = estimate(run.counters, run.core_work, sizes, program.target)
    return {"output_layer": run.output_name, "output_counts": counts.tolist(),
            "decision": decision.tolist(), "tie": (decision < 0).tolist(),
            "layer_spikes": {k: int(v.sum()) for k, v in run.spikes.items()},
            "counters": run.counters, "samples": run.n_samples,
            "energy_per_inference": energy.as_dict(), "energy_text": format_estimate(energy, program.target)}


def run(args: argparse.Namespace) -> int:
    if args.raster:
        check_output_file(args.raster, "the raster plot")  # before any work
    build = load(args.build)
    program = load_program(build.tables, build.target)
    spikes, from_events = read_input(args.input, build, args.window_ms, args.kep)
    result = run_input(program, spikes, from_events)
    if args.raster:
        draw_raster(result, args.raster)
    data = summary(result, program)
    if from_events:
        drain = build.manifest.recipe.time.drain_steps_for(build.tables.latency_steps())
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
        line = (f"sample {b}: output spikes per channel {counts} -> "
                + ("a tie, no class" if tie else f"class {decision}"))
        if action is not None:
            speed = "" if action["speed"] is None else f" at speed {action['speed']:.2f}"
            line += (f"; object from {action['approach']}, dodge {action['direction']}{speed}"
                     if action["approach"] else "; no decision: stay")
        print(line)
    print("counters (all samples): " + ", ".join(f"{k} {v}" for k, v in data["counters"].items()))
    print(text)
    return 0

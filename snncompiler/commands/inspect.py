"""``snnc inspect DIR``: per-chip and per-core utilization and per-layer tiles of a build.

The build is loaded through :func:`snncompiler.artifact.load`, so a tampered or truncated
build is refused (exit 2) before anything is printed. A failure-report folder (what a compile
that did not fit writes, ``OUTPUT.failed``) holds no manifest; it is shown as it is, marked
as failed.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from snncompiler.artifact import MANIFEST_NAME, PLACEMENT_NAME, load, load_placement_report
from snncompiler.commands import add_format_option, print_json
from snncompiler.report.utilization import format_text, utilization_report


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("inspect")
    parser.add_argument("build", type=Path, help="build directory written by snnc compile")
    add_format_option(parser)
    parser.set_defaults(func=run)


def _report(folder: Path) -> tuple[dict[str, Any], str]:
    """The utilization report of a build (verified) or of a failure-report folder."""
    if not (folder / MANIFEST_NAME).exists() and (folder / PLACEMENT_NAME).is_file():
        return utilization_report(load_placement_report(folder)), f"failure report {folder}"
    build = load(folder)
    manifest = build.manifest
    report = utilization_report(build.placement)
    report["build"] = {"path": str(folder), "compiler_version": manifest.compiler_version,
                       "schema_version": manifest.schema_version, "inputs": sorted(manifest.inputs)}
    report["run"] = _run(build)
    model = ", ".join(sorted(manifest.inputs))
    if manifest.recipe.network is not None:
        model = "network declared in the recipe, " + (f"weights {model}" if model else "random weights")
    return report, f"build {folder} (snnc {manifest.compiler_version}, model {model})"


def _run(build) -> dict[str, Any]:
    """The run the build's recipe asks for, with the tables' latency and per-layer delays."""
    time, tables = build.manifest.recipe.time, build.tables
    latency = tables.latency_steps()
    return {"steps": time.steps, "step_us": time.step_us, "latency_steps": latency,
            "drain_steps": time.drain_steps_for(latency),
            "longest_delay": {layer.name: delay for layer, delay in zip(tables.layers, tables.layer_max_delays())}}


def _run_text(run: dict[str, Any]) -> str:
    delays = ", ".join(f"{name} {delay}" for name, delay in run["longest_delay"].items() if delay)
    return (f"\nrun: {run['steps']} steps of {run['step_us']} us, then {run['drain_steps']} drain steps "
            f"(latency {run['latency_steps']} steps: one per layer"
            f"{', plus the longest synaptic delays ' + delays if delays else ''})\n")


def run(args: argparse.Namespace) -> int:
    report, title = _report(args.build)
    if args.format == "json":
        print_json(report)
    else:
        print(title)
        print(format_text(report), end="")
        if "run" in report:
            print(_run_text(report["run"]), end="")
    return 0

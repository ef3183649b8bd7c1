"""The Python API, for torch users: compile a module in memory, run it, check it, read it back.

    import snncompiler
    build = snncompiler.compile(model, input_shape=(2, 128, 128), target="kapoho-bay")
    run = build.simulate(spikes)          # [T, B, *input_shape] integers, or an EventStream
    build.verify(model)                   # tables vs quantized graph vs the float model
    print(build.report())                 # cores, chips, utilization per layer
    same = snncompiler.load("build/")     # a build directory snnc compile (or output=) wrote

:func:`compile` runs the same stages as ``snnc compile`` (:mod:`snncompiler.pipeline`) on a
module that need not live in a file: traced with torch.fx, quantized, partitioned, placed, its
tables built and checked. With ``output`` it also writes the build directory; the network is
then recorded in the manifest as declared data (an ``nn.Sequential`` of
:mod:`snncompiler.nn` modules is required for that), and its weights are the quantized
weights the build holds. :func:`load` reads a build directory, verified, without torch.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from snncompiler.artifact import load as load_build
from snncompiler.artifact.format import PlacementDoc
from snncompiler.artifact.placement_doc import placement_doc
from snncompiler.events.types import EventStream
from snncompiler.ir.qgraph import QuantizedGraph
from snncompiler.ir.tables import Tables
from snncompiler.recipe import Recipe, TimeOptions, resolve_recipe
from snncompiler.report.utilization import format_text, utilization_report
from snncompiler.sim.compare import agreement
from snncompiler.sim.inputs import check_tables_run, input_spikes, random_inputs, run_input
from snncompiler.sim.reference import ReferenceProgram, ReferenceRun, load_program
from snncompiler.target import Target


@dataclass(frozen=True, eq=False)
class Compiled:
    """A compiled network: its tables, quantized graph and placement for one target.

    ``path`` is the build directory it was written to or read from (None: in memory only);
    ``time`` the run it is meant for (input steps, drain steps, event time per step).
    """

    target: Target
    qgraph: QuantizedGraph
    tables: Tables
    placement: PlacementDoc
    time: TimeOptions
    path: Path | None = None

    def program(self) -> ReferenceProgram:
        """The reference simulator's program of the tables (the chip's stand-in)."""
        return load_program(self.tables, self.target)

    def simulate(self, spikes_or_events: np.ndarray | EventStream, *, window_ms: float | None = None,
                 kep: bool = False) -> ReferenceRun:
        """Run the tables on input spikes ``[T, B, *input_shape]`` (or ``[T, n_inputs]``) or on
        an event stream (resized, binned at ``time.step_us``, through the event map; cut into
        windows of ``window_ms``, one sample each, reduced to key events with ``kep``). The
        drain steps are appended. Spikes per layer and sample: ``run.spikes``, counts of the
        output layer: ``run.output_counts()``."""
        spikes, from_events = input_spikes(spikes_or_events, self.tables, self.time, window_ms, kep)
        return run_input(self.program(), spikes, from_events)

    def verify(self, model: Any = None, *, samples: int = 4, seed: int = 0,
               rate: float = 0.05) -> dict[str, Any]:
        """What ``snnc verify`` checks, as data: the tables against the quantized graph, bit for
        bit, on seeded random inputs (``samples`` of them, each input spiking with probability
        ``rate`` per step) and, given the torch ``model``, the float model and its
        chip-equivalent copy against the tables. ``report["ok"]`` is True when the tables
        reproduce the quantized graph exactly."""
        spikes = random_inputs(self.tables, self.time, seed, samples, rate)
        reference, report, divergence = check_tables_run(self.program(), self.qgraph, spikes, False)
        if model is not None:
            for name, out in _float_runs(model, self, spikes, reference.output_name).items():
                report[f"reference_vs_{name}"] = agreement(reference.spikes, out)
        return {**report, "ok": divergence is None}

    def report(self) -> str:
        """The placement report as text (what ``snnc inspect`` prints)."""
        return format_text(utilization_report(self.placement))


def _float_runs(model: Any, compiled: Compiled, spikes: np.ndarray, output: str) -> dict[str, dict]:
    """Output spikes of ``model`` as it is and of its chip-equivalent copy on ``spikes`` (both
    float64 copies: the caller's module is left as it is)."""
    import torch

    from snncompiler.nn.fixed_point import chip_equivalent
    x = torch.from_numpy(spikes.reshape(spikes.shape[0], spikes.shape[1], *compiled.tables.input_shape))
    models = {"float": copy.deepcopy(model).double(),
              "chip_equivalent": chip_equivalent(model, compiled.qgraph, compiled.target.chip.registers)}
    runs = {}
    for name, module in models.items():
        with torch.no_grad():
            out = module(x.double()).numpy()
        runs[name] = {output: out.reshape(out.shape[0], out.shape[1], -1).astype(np.uint8)}
    return runs


def compile(model: Any, input_shape: tuple[int, ...], target: str = "kapoho-bay",
            output: str | Path | None = None, *, steps: int | None = None,
            options: dict[str, Any] | None = None) -> Compiled:
    """Compile an in-memory torch module for ``target`` (module docstring).

    Parameters
    ----------
    model
        A torch module built from :mod:`snncompiler.nn` layers (as ``snnc compile`` takes).
    input_shape
        Per-sample input shape, channels first, e.g. ``(2, 128, 128)``.
    target
        A target name (``snnc targets``) or the path of a target YAML.
    output
        A build directory to write, or None to keep the build in memory.
    steps
        Input steps of one run (default 30, the paper's shortest window).
    options
        Further recipe keys by dotted name, e.g. ``{"partition.tolerance": 0.05}``.
    """
    from snncompiler.frontends.model_files import LoadedModel
    from snncompiler.frontends.sequential import describe_module
    from snncompiler.frontends.torch_fx import trace
    from snncompiler.pipeline import compile_recipe

    shape = tuple(int(s) for s in input_shape)
    loaded = LoadedModel(trace(model, shape), model, shape, "an in-memory torch module", {})
    flags: dict[str, Any] = {"target": str(target), "time.steps": steps, **(options or {})}
    if output is not None:
        flags |= {"output": str(output), "network": describe_module(model, shape).to_data()}
    else:
        flags["model"] = "<in memory>"
    recipe: Recipe = resolve_recipe(None, flags)
    outcome = compile_recipe(recipe, until="emit" if output is not None else "place", loaded=loaded)
    if outcome.build_dir is not None:
        return load(outcome.build_dir)
    placement = outcome.placement
    doc = placement_doc(placement.partitioning, outcome.target,
                        np.stack([placement.chip, placement.core], axis=1))
    return Compiled(outcome.target, outcome.quantized.qgraph, outcome.tables, doc,
                    outcome.recipe.time)


def load(path: str | Path) -> Compiled:
    """A build directory, verified (hashes, schema, index ranges, limits), as :class:`Compiled`."""
    build = load_build(path)
    return Compiled(build.target, build.qgraph, build.tables, build.placement,
                    build.manifest.recipe.time, build.path)

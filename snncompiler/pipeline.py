"""The compiler's stage order, written down in one place.

    model file --load/trace--> Graph --quantize--> QuantizedGraph --partition--> Partitioning
               --place--> Placement --tables--> Tables --emit--> build directory

Each stage is a function from one type to a new type and is followed by its checker (the
partitioning against every core limit, the tables against the target and the quantized
graph); :func:`compile_recipe` runs them in this order up to ``until``, reporting each stage's
name and time through ``progress``. When the network does not fit, the placement report is
written beside the requested output (``OUTPUT.failed``) and the error says where.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from snncompiler.allocator import reuse_large_allocations
from snncompiler.artifact import check_destination, failure_report_dir, write_build, write_failure_report
from snncompiler.artifact.placement_doc import placement_doc
from snncompiler.errors import ConfigError, PlacementError
from snncompiler.frontends.checkpoint import load_declared
from snncompiler.frontends.model_files import LoadedModel, load_model
from snncompiler.ir.partitioning import Partitioning
from snncompiler.ir.placement import Placement
from snncompiler.ir.tables import Tables
from snncompiler.passes.checks import check_partitioning, check_tables
from snncompiler.passes.partition import partition
from snncompiler.passes.place import place
from snncompiler.passes.quantize import QuantizeResult, quantize
from snncompiler.passes.tables_build import build_tables
from snncompiler.recipe import Recipe
from snncompiler.report.html import render_html
from snncompiler.target import Target, load_target

#: The stages, in the order they run; ``--until`` takes one of these names.
STAGES = ("quantize", "partition", "place", "emit")


@dataclass
class CompileOutcome:
    """What the stages produced, up to the last one run (later fields stay None)."""

    recipe: Recipe
    target: Target
    loaded: LoadedModel
    quantized: QuantizeResult
    partitioning: Partitioning | None = None
    placement: Placement | None = None
    tables: Tables | None = None
    build_dir: Path | None = None
    stage_seconds: dict[str, float] = field(default_factory=dict)


def _timed(name: str, progress: Callable[[str], None], seconds: dict[str, float], fn, *args) -> Any:
    progress(f"[snnc] {name} ...")
    start = time.perf_counter()
    value = fn(*args)
    seconds[name] = time.perf_counter() - start
    progress(f"[snnc] {name} done in {seconds[name]:.2f} s")
    return value


def _place_or_report(partitioning: Partitioning, target: Target, output: Path | None) -> Placement:
    """Place, or write the failed placement's report beside ``output`` and re-raise saying where."""
    try:
        return place(partitioning, target)
    except PlacementError as exc:
        if output is None:
            raise
        locations = np.stack([exc.placement.chip, exc.placement.core], axis=1)
        doc = placement_doc(exc.partitioning, target, locations, error=exc.message)
        report = write_failure_report(failure_report_dir(output), doc, render_html(doc, target))
        raise PlacementError(exc.summary, [*exc.problems, f"placement report written to {report}"],
                             placement=exc.placement, partitioning=exc.partitioning) from None


def load_network(recipe: Recipe) -> LoadedModel:
    """The recipe's network: its model file, or its declared ``network`` with its weights."""
    if recipe.network is not None:
        return load_declared(recipe.network, recipe.weights_path, "the recipe's network: section")
    return load_model(recipe.model_path, weights=recipe.weights_path, nir_options=recipe.nir)


def compile_recipe(recipe: Recipe, *, until: str = STAGES[-1],
                   progress: Callable[[str], None] = lambda message: None,
                   loaded: LoadedModel | None = None) -> CompileOutcome:
    """Run the stages of :data:`STAGES` on ``recipe`` up to and including ``until``; the
    network is ``loaded`` when given (an in-memory module, :func:`snncompiler.api.compile`),
    else the recipe's.

    The outcome's (and the manifest's) recipe has ``time.steps`` resolved: when the recipe
    leaves it open, the window the model records (a self-describing checkpoint), else 30.
    """
    if until == "emit" and recipe.output is None:
        raise ConfigError("no build directory given", ["pass -o DIR, set `output:` in the recipe, "
                                                       "or stop earlier with --until"])
    if until == "emit":
        check_destination(recipe.output_path)  # refuse an unwritable output before the work
    reuse_large_allocations()  # speed only (snncompiler/allocator.py)
    seconds: dict[str, float] = {}
    target = load_target(recipe.target)
    if loaded is None:
        loaded = _timed("load", progress, seconds, load_network, recipe)
    window = None if loaded.architecture is None else loaded.architecture.time
    recipe = recipe.model_copy(update={"time": recipe.time.with_model_window(window)})
    quantized = _timed("quantize", progress, seconds, quantize, loaded.graph, target,
                       recipe.quantization)
    outcome = CompileOutcome(recipe=recipe, target=target, loaded=loaded, quantized=quantized,
                             stage_seconds=seconds)
    if until == "quantize":
        return outcome
    qgraph = quantized.qgraph
    outcome.partitioning = _timed("partition", progress, seconds, partition, qgraph, target,
                                  recipe.partition)
    check_partitioning(outcome.partitioning)
    if until == "partition":
        return outcome
    outcome.placement = _timed("place", progress, seconds, _place_or_report, outcome.partitioning,
                               target, recipe.output_path)
    outcome.tables = _timed("tables", progress, seconds, build_tables, qgraph, outcome.placement, target)
    _timed("check", progress, seconds, check_tables, outcome.tables, target, qgraph)
    if until == "place":
        return outcome
    placement = outcome.placement
    doc = placement_doc(placement.partitioning, target, np.stack([placement.chip, placement.core], axis=1))
    outcome.build_dir = _timed("emit", progress, seconds, lambda: write_build(
        recipe.output_path, recipe=recipe, target=target, qgraph=qgraph, placement=doc,
        tables=outcome.tables, report_html=render_html(doc, target)))
    return outcome

"""Checkers after the compiler's stages: the partitioning and the emitted tables keep their
meaning and every limit.

Each checker recomputes what it checks from the data itself (sums from the pieces, words from
the stored lists), never trusting a stored total, and reports every problem found at once in
one :class:`~snncompiler.errors.TableCheckError` naming the layer or core, the resource, used
and limit. The tables' checks are :mod:`snncompiler.passes.table_checks`, the same ones a
build's tables pass when loaded.
"""

from __future__ import annotations

import numpy as np

from snncompiler.errors import TableCheckError
from snncompiler.ir.partitioning import ADDITIVE, Partitioning
from snncompiler.ir.qgraph import QuantizedGraph
from snncompiler.ir.tables import Tables
from snncompiler.passes.table_checks import table_problems
from snncompiler.target import Target


def _raise(summary: str, problems: list[str]) -> None:
    if problems:
        raise TableCheckError(summary, problems)


def check_partitioning(partitioning: Partitioning) -> None:
    """Every piece on exactly one core; no core over any limit (sums recomputed from pieces)."""
    problems = []
    count = np.zeros(len(partitioning.pieces), dtype=np.int64)
    for core in partitioning.cores:
        np.add.at(count, list(core.pieces), 1)
        used = np.sum([partitioning.pieces[p].usage for p in core.pieces], axis=0)
        for r, u in zip(ADDITIVE, used):
            if u > partitioning.limits[r]:
                problems.append(f"core {core.index}: {r} {int(u)} used, limit {partitioning.limits[r]}")
        layers = {partitioning.pieces[p].layer for p in core.pieces}
        for r, field in (("compartment_profiles", "compartment_profile"),
                         ("threshold_profiles", "threshold_profile")):
            n = len({getattr(partitioning.pieces[p], field) for p in core.pieces})
            if n > partitioning.limits[r]:
                problems.append(f"core {core.index} ({', '.join(sorted(layers))}): {r} {n} used, "
                                f"limit {partitioning.limits[r]}")
    for p in np.flatnonzero(count != 1):
        piece = partitioning.pieces[p]
        problems.append(f"layer {piece.layer} piece {piece.tile}: on {count[p]} cores, must be on 1")
    _raise("the partitioning breaks an invariant", problems)


def check_tables(tables: Tables, target: Target, qgraph: QuantizedGraph | None = None) -> None:
    """Every problem :func:`~snncompiler.passes.table_checks.table_problems` finds and, given the
    quantized graph, whether the tables hold its layers (names and neuron counts, in order)."""
    problems = table_problems(tables, target)
    if qgraph is not None:
        want = [(layer.name, layer.n_neurons) for layer in qgraph.layers]
        got = [(layer.name, layer.n_neurons) for layer in tables.layers]
        if want != got:
            problems.append(f"the tables hold layers {got}, the quantized graph {want}")
    _raise("the tables break a core limit or index range", problems)

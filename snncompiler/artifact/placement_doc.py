"""``placement.json`` from the partition and place stages: what went where, and how full;
and, on load, whether it describes the build's tables (:func:`placement_problems`).

:func:`placement_doc` turns a :class:`~snncompiler.passes.partition.Partitioning` (pieces
packed onto virtual cores ``0..n-1``, each with ``(used, limit)`` per resource) and the place
stage's ``(chip, core)`` of every virtual core into a
:class:`~snncompiler.artifact.format.PlacementDoc`. A core's pieces sit in its compartments
in the order the partitioning lists them, so piece ``p`` on a core occupies compartments

.. math:: [\\textstyle\\sum_{q < p} n_q,\\; \\sum_{q \\le p} n_q).

When placing failed there are no locations; virtual core ``k`` is then shown at chip
``k // cores_per_chip``, core ``k mod cores_per_chip`` (chips past the target's are what the
network would need).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from snncompiler.artifact.format import (
    CoreDoc, LayerPlacementDoc, PieceDoc, PlacementDoc, ResourceUse)
from snncompiler.ir.partitioning import Partitioning
from snncompiler.ir.tables import Tables
from snncompiler.target import Target


def _tiling_summary(partitioning: Partitioning, index: int) -> str:
    layer = partitioning.layers[index]
    sizes = layer.tiling.tile_sizes()
    sizes_text = f"{sizes.min()}" if sizes.min() == sizes.max() else f"{sizes.min()}-{sizes.max()}"
    if layer.kind == "dense":
        blocks = "block" if layer.tiling.n_tiles == 1 else "blocks"
        return f"{layer.tiling.n_tiles} {blocks} of {sizes_text} neurons"
    kc, kr, kq = layer.tiling.grid
    return f"{kc}x{kr}x{kq} grid (ch x rows x cols), {sizes_text} compartments per tile"


def default_locations(n_cores: int, cores_per_chip: int) -> np.ndarray:
    """``(n_cores, 2)`` chip and core of virtual cores filled chip by chip (failure reports)."""
    index = np.arange(n_cores, dtype=np.int64)
    return np.stack([index // cores_per_chip, index % cores_per_chip], axis=1)


def placement_doc(partitioning: Partitioning | None, target: Target,
                  locations: Sequence[tuple[int, int]] | np.ndarray | None = None,
                  error: str | None = None) -> PlacementDoc:
    """The placement document of a partitioning placed at ``locations``.

    Parameters
    ----------
    partitioning
        The partition stage's result, or None when partitioning itself failed.
    target
        The target compiled for (chip and core counts).
    locations
        ``(chip, core)`` of every virtual core, in ``partitioning.cores`` order; None when the
        place stage failed (see module docstring). Cores a failed placement left unplaced
        (``-1``) are shown on virtual chips after the board's.
    error
        The error message of a failed compile; the document's status is then ``failed``.
    """
    cores_per_chip = target.chip.cores_per_chip
    if partitioning is None:
        return PlacementDoc(status="failed", error=error, target=target.name,
                            n_chips=target.n_chips, cores_per_chip=cores_per_chip, resources=(),
                            cores_used=0, lower_bound_cores=0, lower_bound_resource="unknown",
                            pieces=(), cores=(), layers=())
    where = np.asarray(default_locations(partitioning.n_cores, cores_per_chip)
                       if locations is None else locations, dtype=np.int64).reshape(-1, 2).copy()
    unplaced = np.flatnonzero((where < 0).any(axis=1))  # cores a failed place stage left out
    where[unplaced] = default_locations(unplaced.size, cores_per_chip) + [target.n_chips, 0]
    kind = {layer.name: layer.kind for layer in partitioning.layers}
    pieces, cores = [], []
    for core, (chip_id, core_id) in zip(partitioning.cores, where.tolist()):
        start = 0
        for piece_id in core.pieces:
            piece = partitioning.pieces[piece_id]
            pieces.append(PieceDoc(
                layer=piece.layer, piece=piece.piece_id, chip=chip_id, core=core_id,
                compartment_start=start, compartment_stop=start + piece.n_compartments,
                n_neurons=piece.n_compartments, tile=piece.describe(kind[piece.layer])))
            start += piece.n_compartments
        cores.append(CoreDoc(chip=chip_id, core=core_id, resources={
            name: ResourceUse(used=int(used), limit=int(limit))
            for name, (used, limit) in core.usage.items()}))
    core_of_piece = {p.piece: (p.chip, p.core) for p in pieces}
    layers = tuple(LayerPlacementDoc(
        layer=layer.name, n_neurons=int(sum(partitioning.pieces[p].n_compartments for p in layer.pieces)),
        n_cores=len({core_of_piece[p] for p in layer.pieces if p in core_of_piece}),
        n_pieces=len(layer.pieces), tile=_tiling_summary(partitioning, index), binding=layer.binding)
        for index, layer in enumerate(partitioning.layers))
    return PlacementDoc(
        status="placed" if error is None else "failed", error=error, target=target.name,
        n_chips=target.n_chips, cores_per_chip=cores_per_chip,
        resources=tuple(partitioning.limits), cores_used=partitioning.n_cores,
        lower_bound_cores=partitioning.lower_bound.cores,
        lower_bound_resource=partitioning.lower_bound.binding,
        pieces=tuple(sorted(pieces, key=lambda p: (p.chip, p.core, p.compartment_start))),
        cores=tuple(sorted(cores, key=lambda c: (c.chip, c.core))), layers=layers)


def placement_problems(placement: PlacementDoc, tables: Tables) -> list[str]:
    """``placement.json`` must describe the tables: every piece's compartment range on its
    core holds exactly that layer's compartments, and the pieces cover every compartment."""
    if placement.status != "placed":
        return [f"placement.json: status is {placement.status!r}, a build must be 'placed'"]
    cores = {(c.chip_id, c.core_id): c.compartments for c in tables.cores}
    layer_names = [layer.name for layer in tables.layers]
    covered = dict.fromkeys(cores, 0)
    problems = []
    for piece in placement.pieces:
        where = f"placement.json piece {piece.piece} (layer {piece.layer})"
        comp = cores.get((piece.chip, piece.core))
        if comp is None or piece.layer not in layer_names or \
                not 0 <= piece.compartment_start <= piece.compartment_stop <= comp.n_compartments:
            problems.append(f"{where}: names a core, layer or compartment range the tables lack")
            continue
        span = comp.layer[piece.compartment_start:piece.compartment_stop]
        if np.any(span != layer_names.index(piece.layer)):
            problems.append(f"{where}: compartments {piece.compartment_start}.."
                            f"{piece.compartment_stop - 1} of core ({piece.chip}, {piece.core}) "
                            "belong to another layer")
        covered[piece.chip, piece.core] += piece.compartment_stop - piece.compartment_start
    problems += [f"placement.json: core {key} has {comp.n_compartments} compartments, its pieces "
                 f"cover {covered[key]}" for key, comp in cores.items() if covered[key] != comp.n_compartments]
    return problems

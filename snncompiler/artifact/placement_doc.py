"""``placement.json`` from the partition and place stages: what went where, and how full.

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
        place stage failed (see module docstring).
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
                       if locations is None else locations, dtype=np.int64).reshape(-1, 2)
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

"""``placement.json`` against the tables of the same build, before anything trusts it."""

from __future__ import annotations

import numpy as np

from snncompiler.artifact.format import PlacementDoc
from snncompiler.ir.tables import Tables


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

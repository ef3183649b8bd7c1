"""The place stage's product: every virtual core of a partitioning at a ``(chip, core)``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from snncompiler.ir.partitioning import RESOURCES, Partitioning


@dataclass(frozen=True, eq=False)
class Placement:
    """Virtual core ``v`` sits at ``(chip[v], core[v])`` (``-1`` when it did not fit).

    ``traffic`` holds the traffic graph's edges ``(src_core, dst_core, routes)`` over
    virtual cores; ``inter_chip_routes`` the routes whose ends are on different chips.
    """

    partitioning: Partitioning
    target_name: str
    chip: np.ndarray
    core: np.ndarray
    traffic: np.ndarray
    inter_chip_routes: int

    @property
    def complete(self) -> bool:
        return bool(np.all(self.chip >= 0))

    @property
    def n_chips_used(self) -> int:
        return int(np.unique(self.chip[self.chip >= 0]).size)

    def report(self) -> dict:
        """Plain data for a placement report: per core its location, pieces and usage."""
        parts = self.partitioning
        return {
            "target": self.target_name, "complete": self.complete,
            "cores_used": parts.n_cores, "lower_bound": parts.lower_bound.cores,
            "lower_bound_binding": parts.lower_bound.binding,
            "inter_chip_routes": self.inter_chip_routes,
            "total_routes": int(self.traffic[:, 2].sum()) if self.traffic.size else 0,
            "cores": [{"virtual_core": c.index, "chip": int(self.chip[c.index]),
                       "core": int(self.core[c.index]),
                       "pieces": [{"layer": parts.pieces[p].layer, "tile": parts.pieces[p].describe(
                           parts.layers[parts.pieces[p].layer_index].kind)} for p in c.pieces],
                       "usage": {r: list(c.usage[r]) for r in RESOURCES}} for c in parts.cores],
        }

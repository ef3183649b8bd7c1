"""The placement report as one self-contained HTML file (no network, no scripts).

It holds a per-chip heat map of core utilization (inline SVG: one square per core, no
plotting library to import), the per-chip and per-layer tables and, folded, the per-core
table. A core's colour is its binding fraction :math:`\\max_r used(r) / limit(r)` on the
viridis scale (:func:`viridis`); grey cores are unused, red ones over a limit (only in a
failure report).

Cores are drawn on the chip's tile mesh (``tile_grid`` east-west x north-south, from the
target): tile ``t = core // cores_per_tile`` sits at column ``t mod tile_grid[0]`` and row
``t div tile_grid[0]``, its cores in a small block inside it. Output is deterministic text.
"""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np

from snncompiler.artifact.format import PlacementDoc
from snncompiler.report.utilization import core_utilization_grid, utilization_report
from snncompiler.target import Chip, Target

#: At most this many chips are drawn (those with the most cores in use come first).
MAX_CHIPS_DRAWN = 16


def core_cells(chip: Chip) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """Row and column of every core's cell in a chip's picture, and the picture's shape."""
    side_x = math.ceil(math.sqrt(chip.cores_per_tile))
    side_y = math.ceil(chip.cores_per_tile / side_x)
    core = np.arange(chip.cores_per_chip)
    tile, slot = core // chip.cores_per_tile, core % chip.cores_per_tile
    rows = (tile // chip.tile_grid[0]) * side_y + slot // side_x
    cols = (tile % chip.tile_grid[0]) * side_x + slot % side_x
    return rows, cols, (chip.tile_grid[1] * side_y, chip.tile_grid[0] * side_x)


def chips_to_draw(grid: np.ndarray) -> list[int]:
    """Every chip when there are at most :data:`MAX_CHIPS_DRAWN`; else the chips with the
    most cores in use, that many."""
    if grid.shape[0] <= MAX_CHIPS_DRAWN:
        return list(range(grid.shape[0]))
    in_use = np.sum(~np.isnan(grid), axis=1)
    order = sorted((int(c) for c in np.flatnonzero(in_use)), key=lambda c: (-in_use[c], c))
    return sorted(order[:MAX_CHIPS_DRAWN])


#: viridis (matplotlib's default colour map) at 0, 1/8, ..., 1; :func:`viridis` interpolates.
VIRIDIS = ("#440154", "#472d7b", "#3b528b", "#2c728e", "#21918c", "#28ae80", "#5ec962",
           "#addc30", "#fde725")
UNUSED, OVER = "#d9d9d9", "#d62728"
_CELL = 18  # pixels per core square


def viridis(fraction: float) -> str:
    """The colour of a utilization fraction: viridis on 0..1 (linear between the anchors of
    :data:`VIRIDIS`), :data:`UNUSED` for NaN (no core), :data:`OVER` above 1."""
    if math.isnan(fraction):
        return UNUSED
    if fraction > 1.0:
        return OVER
    x = max(fraction, 0.0) * (len(VIRIDIS) - 1)
    i = min(int(x), len(VIRIDIS) - 2)
    lo, hi = (np.array([int(c[k:k + 2], 16) for k in (1, 3, 5)], float) for c in VIRIDIS[i:i + 2])
    rgb = np.rint(lo + (x - i) * (hi - lo)).astype(int)
    return "#" + "".join(f"{v:02x}" for v in rgb)


def _chip_panel(values: np.ndarray, chip: Chip, chip_id: int, x0: int, y0: int) -> list[str]:
    """One chip's core squares, the ids of the cores in use and the tile borders (exact
    fractions are in the per-core table)."""
    rows, cols, (height, width) = core_cells(chip)
    parts = [f"<text x='{x0 + width * _CELL / 2:.0f}' y='{y0 + 14}' text-anchor='middle' "
             f"font-size='12'>chip {chip_id}</text>"]
    y0 += 20
    labels = []
    for core_id, (r, c) in enumerate(zip(rows.tolist(), cols.tolist())):
        x, y, value = x0 + c * _CELL, y0 + r * _CELL, float(values[core_id])
        parts.append(f"<rect class='core' x='{x}' y='{y}' width='{_CELL - 1}' height='{_CELL - 1}' "
                     f"fill='{viridis(value)}'/>")
        if not math.isnan(value):
            ink = "white" if value < 0.6 else "black"
            labels.append(f"<text x='{x + _CELL / 2 - 0.5:.1f}' y='{y + _CELL / 2 + 2.5:.1f}' "
                          f"fill='{ink}'>{core_id}</text>")
    parts.append("<g text-anchor='middle' font-size='7'>" + "".join(labels) + "</g>")
    side_x = width // chip.tile_grid[0]
    parts += [f"<line x1='{x0 + k * side_x * _CELL - 1}' y1='{y0}' x2='{x0 + k * side_x * _CELL - 1}' "
              f"y2='{y0 + height * _CELL}' stroke='white' stroke-width='2'/>"
              for k in range(1, chip.tile_grid[0])]
    side_y = height // chip.tile_grid[1]
    parts += [f"<line x1='{x0}' y1='{y0 + k * side_y * _CELL - 1}' x2='{x0 + width * _CELL}' "
              f"y2='{y0 + k * side_y * _CELL - 1}' stroke='white' stroke-width='2'/>"
              for k in range(1, chip.tile_grid[1])]
    return parts


def heatmap_svg(grid: np.ndarray, chip: Chip) -> str:
    """One panel per drawn chip of ``grid`` (``[chips, cores_per_chip]``) and a colour scale,
    as an inline SVG element."""
    chips = chips_to_draw(grid) or [0]
    _, _, (height, width) = core_cells(chip)
    panel_w, panel_h, per_row = width * _CELL + 16, height * _CELL + 30, 4
    parts = []
    for k, chip_id in enumerate(chips):
        values = grid[chip_id] if chip_id < grid.shape[0] else np.full(chip.cores_per_chip, np.nan)
        parts += _chip_panel(values, chip, chip_id, (k % per_row) * panel_w, (k // per_row) * panel_h)
    scale_y = math.ceil(len(chips) / per_row) * panel_h
    stops = "".join(f"<stop offset='{k / (len(VIRIDIS) - 1):.3f}' stop-color='{c}'/>"
                    for k, c in enumerate(VIRIDIS))
    parts += [f"<defs><linearGradient id='viridis'>{stops}</linearGradient></defs>",
              f"<rect x='0' y='{scale_y}' width='200' height='10' fill='url(#viridis)'/>",
              f"<rect x='204' y='{scale_y}' width='14' height='10' fill='{OVER}'/>",
              f"<text x='0' y='{scale_y + 22}' font-size='10'>0</text>",
              f"<text x='200' y='{scale_y + 22}' font-size='10' text-anchor='end'>1</text>",
              f"<text x='224' y='{scale_y + 9}' font-size='10'>over a limit; core utilization = "
              f"max over resources of used / limit; grey: unused</text>"]
    return (f"<svg role='img' aria-label='core utilization "
            f"heat map' width='{max(min(len(chips), per_row) * panel_w, 560)}' height='{scale_y + 28}' "
            f"font-family='sans-serif'>" + "".join(parts) + "</svg>")


def _cells(cells: list[Any], tag: str = "td") -> str:
    return "".join(f"<{tag}>{html.escape(str(cell))}</{tag}>" for cell in cells)


def _html_table(header: list[str], rows: list[list[Any]]) -> str:
    body = "".join(f"<tr>{_cells(row)}</tr>" for row in rows)
    return f"<table><thead><tr>{_cells(header, 'th')}</tr></thead><tbody>{body}</tbody></table>"


def _use(use: dict[str, int] | None) -> str:
    if use is None:
        return "-"
    percent = f" ({100 * use['used'] / use['limit']:.0f}%)" if use["limit"] else ""
    return f"{use['used']}/{use['limit']}{percent}"


_STYLE = """body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse;
margin:1em 0;font-size:0.85em}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}
th{background:#f0f0f0}.error{background:#fde8e8;border:1px solid #d62728;padding:1em;
white-space:pre-wrap}svg{max-width:100%;height:auto}"""


def render_html(placement: PlacementDoc, target: Target) -> str:
    """The whole report (see module docstring) as an HTML string."""
    report = utilization_report(placement)
    resources = report["resources"]
    grid = core_utilization_grid(placement)
    drawn = chips_to_draw(grid)
    in_use = int(np.sum(np.any(~np.isnan(grid), axis=1)))
    not_drawn = int(np.sum(np.any(~np.isnan(np.delete(grid, drawn, axis=0)), axis=1)))
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>snnc placement: "
             f"{html.escape(target.name)}</title><style>{_STYLE}</style></head><body>",
             f"<h1>Placement on {html.escape(target.name)}</h1>"]
    if placement.status == "failed":
        parts.append(f"<div class='error'><b>Placement failed.</b>\n{html.escape(placement.error or '')}</div>")
    parts.append(f"<p>{placement.cores_used} cores used on {in_use} of {target.n_chips} chips "
                 f"({target.chip.cores_per_chip} cores each); lower bound {placement.lower_bound_cores}"
                 f" cores, set by {html.escape(placement.lower_bound_resource)}.</p>")
    parts.append(f"<h2>Core utilization per chip</h2>{heatmap_svg(grid, target.chip)}")
    if not_drawn:
        parts.append(f"<p>{not_drawn} more chips with cores in use are not drawn.</p>")
    parts.append("<h2>Chips</h2>" + _html_table(
        ["chip", "cores", *resources],
        [[c["chip"], _use(c["cores"]), *(_use(c["resources"][r]) for r in resources)]
         for c in report["chips"]]))
    parts.append("<h2>Layers</h2>" + _html_table(
        ["layer", "neurons", "cores", "pieces", "tile", "binding constraint"],
        [[l["layer"], l["n_neurons"], l["n_cores"], l["n_pieces"], l["tile"], l["binding"]]
         for l in report["layers"]]))
    parts.append(f"<details><summary>Cores ({len(report['cores'])})</summary>" + _html_table(
        ["chip", "core", *resources],
        [[c["chip"], c["core"], *(_use(c["resources"].get(r)) for r in resources)]
         for c in report["cores"]]) + "</details>")
    parts.append("</body></html>\n")
    return "\n".join(parts)

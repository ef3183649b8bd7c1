"""The dodging evaluation as a table and a plot, next to the paper's figures.

The paper's numbers we hold (DESIGN section 5): 98.00% success on indoor normal-light balls
(Table 4, W = 100 ms); KEP keeps 29.9% of ball events and 17.49% of human events
(1765 -> 529 and 3345 -> 585 on average) at almost the same success rate (Table 5). The other
cells of Tables 4 and 5 are not in our sources and are shown as "-".
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import numpy as np  # noqa: E402

from snncompiler.dodging.evaluate import SetResult  # noqa: E402
from snncompiler.dodging.shortcut import LEAK_LIMIT  # noqa: E402
from snncompiler.report import paper  # noqa: E402


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def _position(value: float | None) -> str:
    return _pct(value) + (" LEAK" if value is not None and value > LEAK_LIMIT else "")


def result_table(results: Sequence[SetResult]) -> str:
    """A Markdown table: per set, window and KEP the chip and float success, events used,
    and the position-only classifier's accuracy (flagged LEAK above :data:`LEAK_LIMIT`)."""
    lines = ["| set | W ms | KEP | n | chip success % | float success % | chip=float % | "
             "events raw | events used | kept % | energy uJ/inf | position-only % | "
             "paper success % |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        kept = r.mean_events_used / r.mean_events_raw if r.mean_events_raw else 0.0
        published = paper.SUCCESS.get(("ours", r.set_name, r.window_ms))
        lines.append(f"| {r.set_name} | {r.window_ms} | {'yes' if r.kep else 'no'} | {r.n_samples} | "
                     f"{_pct(r.chip_success)} | {_pct(r.float_success)} | {_pct(r.chip_float_agreement)} | "
                     f"{r.mean_events_raw:.0f} | {r.mean_events_used:.0f} | {100 * kept:.1f} | "
                     f"{r.energy_uj:.1f} | {_position(r.position_only_success)} | {_pct(published)} |")
    lines.append("")
    drains = sorted({r.drain_steps for r in results if r.drain_steps is not None})
    if drains:
        lines.append(f"Outputs read {' / '.join(map(str, drains))} steps after each window "
                     "(the default is the network's latency: one per layer plus each layer's "
                     "longest synaptic delay).")
        lines.append("")
    leaks = sorted({(r.set_name, r.window_ms) for r in results
                    if r.position_only_success is not None and r.position_only_success > LEAK_LIMIT})
    if leaks:
        lines.append("LEAKING POSITION (a position-only classifier scores above "
                     f"{100 * LEAK_LIMIT:.0f}%): " + ", ".join(f"{s} at W = {w}" for s, w in leaks))
        lines.append("")
    lines.append("Paper (DESIGN section 5): 98.00% on indoor normal-light balls; KEP keeps "
                 + "; ".join(f"{k} {b} -> {a} events ({100 * f:.2f}%)" for k, (b, a, f) in paper.KEP.items()))
    return "\n".join(lines)


def plot_results(results: Sequence[SetResult], path: str | Path) -> None:
    """Bars of chip success per set, one group per window, raw vs KEP; float as markers."""
    windows = sorted({r.window_ms for r in results})
    lowest = min(100 * min(r.chip_success, r.float_success if r.float_success is not None else 1.0)
                 for r in results)
    floor = max(0.0, 5 * np.floor((lowest - 2) / 5))  # zoom in: the differences are points, not tens
    sets = list(dict.fromkeys(r.set_name for r in results))
    fig, axes = plt.subplots(1, len(windows), figsize=(5 * len(windows), 4.5), sharey=True, squeeze=False)
    for ax, window in zip(axes[0], windows):
        for offset, kep in ((-0.2, False), (0.2, True)):
            rows = {r.set_name: r for r in results if r.window_ms == window and r.kep == kep}
            xs = [i + offset for i, s in enumerate(sets) if s in rows]
            chip = [100 * rows[s].chip_success for s in sets if s in rows]
            ax.bar(xs, chip, width=0.38, label=f"chip, {'KEP' if kep else 'all events'}")
            floats = [(x, 100 * rows[s].float_success) for x, s in zip(xs, [s for s in sets if s in rows])
                      if rows[s].float_success is not None]
            if floats:
                ax.plot(*zip(*floats), "k.", label="float model" if not kep else None)
        ax.axhline(98.0, color="grey", linestyle="--", linewidth=1, label="paper, indoor normal ball")
        ax.set_title(f"W = {window} ms")
        ax.set_xticks(range(len(sets)), [s.replace("_", "\n", 1) for s in sets], fontsize=7, rotation=45)
        ax.set_ylim(floor, 100.5)
    axes[0][0].set_ylabel("success rate (%)")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

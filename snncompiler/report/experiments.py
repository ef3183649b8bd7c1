"""The paper's comparison as Markdown tables and PNG figures, built from the experiments' JSON.

Only the JSON written by :func:`snncompiler.dodging.experiments.run_experiment` is read, so a
table can be rebuilt from a committed result without rerunning anything. The paper's figures
are those DESIGN.md section 5 holds; a cell it does not give is shown as "-".
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

LABELS = {"ours": "Ours", "ef-snn": "EF-SNN", "ef-ann": "EF-ANN", "est-ann": "EST-ANN"}
from snncompiler.report.paper import (KEP as PAPER_KEP, KEP_MAX_LOSS as PAPER_KEP_MAX_LOSS,  # noqa: E402
                                      OURS_RANGE as PAPER_OURS_RANGE, SUCCESS as PAPER_SUCCESS,
                                      TABLE6 as PAPER_TABLE6)

#: Ours against EF-SNN on Kapoho Bay in the paper's Table 6, energy per inference: -98.36%.
PAPER_RATIO = PAPER_TABLE6[("ours", "Kapoho Bay")][1] / PAPER_TABLE6[("ef-snn", "Kapoho Bay")][1] - 1.0


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f}"


def _paper(scheme: str, set_name: str, window: int) -> float | None:
    return PAPER_SUCCESS.get((scheme, set_name, window), PAPER_SUCCESS.get((scheme, set_name, None)))


def _head(row: dict) -> dict:
    return row.get("chip", row["float"])


def _failures(head: dict) -> str:
    return f"{head['n_wrong']} / {head['n_ties']} / {head['n_silent']}"


def _success_rows(rows: list[dict], show_set: bool) -> list[str]:
    head = ("| scheme | " + ("set | " if show_set else "") + "W ms | n | success % | paper % | "
            "wrong / ties / silent | float success % (n) | chip = float % |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for row in rows:
        h, f = _head(row), row["float"]
        chip = "chip" in row
        cells = [LABELS[row["scheme"]]] + ([row["set"]] if show_set else []) + [
            str(row["window_ms"]), str(h["n_samples"]), _pct(h["success"]),
            _pct(_paper(row["scheme"], row["set"], row["window_ms"])), _failures(h),
            f"{_pct(f['success'])} ({f['n_samples']})" if chip else "(float network)",
            _pct(row["chip"]["agreement_with_float"]) if chip else "-"]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def fig6_markdown(data: dict) -> list[str]:
    return (["Success on indoor normal-light balls per window (spiking schemes: on the compiled "
             "network in the reference simulator; float schemes: the float network).", ""]
            + _success_rows(data["rows"], show_set=False))


def table4_markdown(data: dict) -> list[str]:
    best = ", ".join(f"{label} W = {data['best_window'][s]} ms" for s, label in LABELS.items()
                     if s in data["best_window"])
    lo, hi = PAPER_OURS_RANGE
    return ([f"Each scheme at its best fig6 window ({best}) on the eight test sets. Paper: ours "
             f"{_pct(lo)}-{_pct(hi)}% on every set, EF-SNN 89.75% on indoor low-light balls.", ""]
            + _success_rows(data["rows"], show_set=True))


def table5_markdown(data: dict) -> list[str]:
    lines = [f"Ours at W = {data['window_ms']} ms without and with KEP. Paper: ball "
             f"{PAPER_KEP['ball'][0]} -> {PAPER_KEP['ball'][1]} events, human "
             f"{PAPER_KEP['human'][0]} -> {PAPER_KEP['human'][1]}, at most "
             f"{100 * PAPER_KEP_MAX_LOSS:.2f} points lost.", "",
             "| set | n | success % | KEP success % | change (points) | events | KEP events | "
             "kept % | paper events -> KEP | wrong / ties / silent (KEP) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    rows = {(r["set"], r["kep"]): r for r in data["rows"]}
    for name in dict.fromkeys(r["set"] for r in data["rows"]):
        raw, kep = rows[(name, False)], rows[(name, True)]
        a, b = _head(raw), _head(kep)
        paper = PAPER_KEP[name.split("_")[0]]
        lines.append(f"| {name} | {a['n_samples']} | {_pct(a['success'])} | {_pct(b['success'])} | "
                     f"{100 * (b['success'] - a['success']):+.2f} | {raw['mean_events']:.0f} | "
                     f"{kep['mean_events']:.0f} | {100 * kep['mean_events'] / max(raw['mean_events'], 1):.1f} | "
                     f"{paper[0]} -> {paper[1]} | {_failures(b)} |")
    return lines


def table6_markdown(data: dict) -> list[str]:
    lines = ["| scheme | W ms | platform | synaptic ops | updates | spikes | input spikes | MACs | "
             "inferences/s | mJ / inference | paper platform: inf/s, mJ |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in data["rows"]:
        scheme = row["scheme"]
        paper = "; ".join(f"{p}: {r:g}, {e:g}" for (s, p), (r, e) in PAPER_TABLE6.items() if s == scheme)
        if "per_inference" in row:
            per, lat = row["per_inference"], row["latency_s"]
            cells = ["chip model (Loihi 1 estimate)", f"{per['synaptic_ops']:.0f}",
                     f"{per['compartment_updates']:.0f}", f"{per['spikes']:.0f}",
                     f"{per['input_spikes']:.0f}", "-", f"{1 / lat[1]:.0f} - {1 / lat[0]:.0f}",
                     f"{row['energy_mj']:.4f}"]
        else:
            cells = [f"measured: {row['device']}", "-", "-", "-", "-", f"{row['macs']:.3g}",
                     f"{row['inferences_per_s']:.0f}", "-"]
        lines.append(f"| {LABELS[scheme]} | {row['window_ms']} | " + " | ".join(cells) + f" | {paper} |")
    lines += ["", f"Energy of ours relative to EF-SNN on the same chip model: "
              f"{100 * data['ours_vs_ef_snn_energy']:+.2f}% (paper, measured on Kapoho Bay: "
              f"{100 * PAPER_RATIO:+.2f}%). The chip figures are the energy and latency model of "
              "snncompiler.sim.energy (Davies 2018 per-operation figures, no idle power, no host "
              "I/O), not a measurement; the float networks' rates are measured on this CPU."]
    return lines


MARKDOWN = {"fig6": fig6_markdown, "table4": table4_markdown, "table5": table5_markdown,
            "table6": table6_markdown}
TITLES = {"fig6": "Fig. 6: success per window", "table4": "Table 4: success per test set",
          "table5": "Table 5: KEP", "table6": "Table 6: cost per inference"}


def experiment_markdown(data: dict) -> str:
    """The Markdown of one experiment's JSON (with its settings and run time)."""
    name = data["experiment"]
    settings = data["settings"]
    dataset = ", ".join(f"{k} {v}" for k, v in sorted(settings["dataset"].items()))
    lines = [f"# {TITLES[name]}", ""] + MARKDOWN[name](data) + [
        "", "Failures: wrong = decided the other side; tie = equal non-zero outputs; silent = no "
        "output spike. Ties and silence count as failures.",
        f"Settings: data {settings['data']} ({dataset}), models {settings['models']}, "
        f"samples per set {settings['n'] or 'all'}, chip subsets {settings['chip_n'] or 'none'} "
        f"(seed {settings['seed']}), target {settings['target']}; {data['seconds']:.0f} s."]
    return "\n".join(lines) + "\n"


def _bars(ax, groups: list[str], series: dict[str, list[float]], paper: dict[str, list]) -> None:
    width = 0.8 / max(len(series), 1)
    for k, (label, values) in enumerate(series.items()):
        xs = np.arange(len(groups)) + (k - (len(series) - 1) / 2) * width
        ax.bar(xs, values, width=width * 0.95, label=label)
        marks = [(x, p) for x, p in zip(xs, paper.get(label, [])) if p is not None]
        if marks:
            ax.plot(*zip(*marks), "k_", markersize=14, markeredgewidth=2)
    ax.set_xticks(range(len(groups)), groups, fontsize=7)
    ax.set_ylabel("success (%)")


def experiment_plot(data: dict, path: str | Path) -> None:
    """A PNG of one experiment; the paper's figures, where known, as black dashes."""
    name = data["experiment"]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    if name in ("fig6", "table4"):
        key = "window_ms" if name == "fig6" else "set"
        groups = list(dict.fromkeys(str(r[key]) for r in data["rows"]))
        series, paper = {}, {}
        for r in data["rows"]:
            label = LABELS[r["scheme"]]
            series.setdefault(label, []).append(100 * _head(r)["success"])
            p = _paper(r["scheme"], r["set"], r["window_ms"])
            paper.setdefault(label, []).append(None if p is None else 100 * p)
        _bars(ax, [f"W = {g} ms" if name == "fig6" else g.replace("_", "\n", 1) for g in groups],
              series, paper)
    elif name == "table5":
        groups = list(dict.fromkeys(r["set"] for r in data["rows"]))
        series = {label: [100 * _head(r)["success"] for r in data["rows"] if r["kep"] == kep]
                  for label, kep in (("all events", False), ("KEP", True))}
        _bars(ax, [g.replace("_", "\n", 1) for g in groups], series, {})
    else:
        chip = [r for r in data["rows"] if "energy_mj" in r]
        labels = [LABELS[r["scheme"]] for r in chip]
        ax.bar(labels, [r["energy_mj"] for r in chip], label="chip model")
        ax.plot(labels, [PAPER_TABLE6[(r["scheme"], "Kapoho Bay")][1] for r in chip], "k_",
                markersize=30, markeredgewidth=2, label="paper (Kapoho Bay)")
        ax.set_yscale("log")
        ax.set_ylabel("mJ per inference")
    ax.set_title(TITLES[name])
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

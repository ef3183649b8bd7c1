r"""What the compiled DodgeNet says about a real recording, beside how its events move.

No labels exist for real data, so each window's answer is set against a judge that does not
use the network: the sign of a delay-and-compare (Reichardt) correlation of the window's
events at the network's input resolution (128 x 128, 1 ms steps), on columns of ``COLUMN``
pixels, polarities summed:

.. math:: R = \sum_{d=1}^{16} \sum_{t, x} a[t, x]\, a[t + d, x + 1] - a[t, x + 1]\, a[t + d, x],

:math:`R > 0`: the events move left to right, i.e. the object comes from the left (class 0).
:math:`|R| / (\text{pairs})` says how clear the motion is. On the synthetic training balls this
judge decides 96.4% of the W = 100 windows (``models/dodgenet_training.md``). The picture is
the judge's raw material for a human eye: every event's x over time (an x-t plot), where a
car is a slanted streak (rising: moving right), with the network's answer per window.

Usage::

    snnc simulate BUILD --input REC --window-ms 100 --format json > answers.json
    python experiments/real_recording.py REC --answers answers.json --window-ms 100 -o DIR

writes ``DIR/real_recording.md`` (a table per window) and ``DIR/real_recording.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from snncompiler.events import bin_events, cut_windows, read_events, resize_events

COLUMN = 4  # pixels per column of the judge (the network's first pool is 4 x 4)
LAGS = range(1, 17)  # ms


def motion_judge(raster: np.ndarray) -> tuple[float, int]:
    """``(R / pairs, pairs)`` of one window's spikes ``[T, 2, H, W]`` (module docstring)."""
    steps, width = raster.shape[0], raster.shape[-1]
    columns = raster.sum(axis=(1, 2)).reshape(steps, width // COLUMN, COLUMN).sum(-1).astype(np.float64)
    rightward = leftward = 0.0
    for lag in LAGS:
        early, late = columns[:-lag], columns[lag:]
        rightward += float((early[:, :-1] * late[:, 1:]).sum())
        leftward += float((early[:, 1:] * late[:, :-1]).sum())
    pairs = rightward + leftward
    return ((rightward - leftward) / pairs if pairs else 0.0), int(pairs)


def judged_side(strength: float) -> int:
    """The class the judge gives: 0 (from the left) for :math:`R > 0`, 1 for :math:`R < 0`,
    -1 (no decision) for no motion or no event pairs."""
    return -1 if strength == 0 else (0 if strength > 0 else 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("recording")
    parser.add_argument("--answers", required=True, help="`snnc simulate ... --format json` output")
    parser.add_argument("--window-ms", type=float, default=100.0)
    parser.add_argument("-o", "--output", required=True, type=Path)
    args = parser.parse_args()
    answers = json.loads(Path(args.answers).read_text())
    stream = read_events(args.recording)
    small = resize_events(stream, (128, 128))
    windows, _ = cut_windows(small, args.window_ms, empty="keep")
    if len(windows) != len(answers["decision"]):
        raise SystemExit(f"{len(windows)} windows here, {len(answers['decision'])} answers: "
                         "give the same --window-ms as the simulate run")
    steps = int(round(args.window_ms))
    rows = []
    for i, window in enumerate(windows):
        raster = bin_events(window.stream, steps, step_us=1000, start_us=window.start_us)
        strength, _ = motion_judge(raster)
        judged = judged_side(strength)
        rows.append({"window": i, "start_ms": (window.start_us - windows[0].start_us) / 1000, "events": len(window.stream.events),
                     "counts": answers["output_counts"][i], "network": answers["decision"][i],
                     "judge": judged, "strength": strength})
    args.output.mkdir(parents=True, exist_ok=True)
    write_table(rows, args, args.output / "real_recording.md")
    draw(stream, rows, args.window_ms, windows[0].start_us, args.output / "real_recording.png")


SIDE = {0: "left", 1: "right", -1: "-"}


def write_table(rows: list[dict], args, path: Path) -> None:
    decided = [r for r in rows if r["network"] >= 0 and r["judge"] >= 0]
    agree = sum(r["network"] == r["judge"] for r in decided)
    answers = {side: sum(r["network"] == c for r in rows) for c, side in SIDE.items()}
    lines = [f"# {Path(args.recording).name}: DodgeNet's answer per {args.window_ms:g} ms window",
             "", f"The network answers 'from left' {answers['left']} times, 'from right' "
             f"{answers['right']} times and ties {answers['-']} times; it agrees with the motion "
             f"judge on {agree} of the {len(decided)} windows both decide.",
             "", "| window | start (ms) | events | counts (left, right) | network: from | judge: from | judge R |",
             "|---:|---:|---:|---|---|---|---:|"]
    for r in rows:
        lines.append(f"| {r['window']} | {r['start_ms']:.0f} | {r['events']} | {tuple(r['counts'])} | "
                     f"{SIDE[r['network']]} | {SIDE[r['judge']]} | {r['strength']:+.3f} |")
    path.write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:3]))


def draw(stream, rows: list[dict], window_ms: float, windows_start_us: int, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ev = stream.events
    t_ms = (ev["t"] - ev["t"][0]) / 1000
    fig, ax = plt.subplots(figsize=(12, 4.5))
    ax.scatter(t_ms, ev["x"], s=0.2, c=np.where(ev["p"] > 0, "tab:red", "tab:blue"), alpha=0.4,
               linewidths=0)
    top = int(ev["x"].max()) + 1
    for r in rows:
        start = r["start_ms"] + (windows_start_us - int(ev["t"][0])) / 1000
        colour = {0: "tab:green", 1: "tab:orange", -1: "grey"}[r["network"]]
        ax.axvspan(start, start + window_ms, ymin=1.0, ymax=1.06, color=colour, clip_on=False)
        ax.text(start + window_ms / 2, top * 1.09, f"{SIDE[r['network']][0].upper()}",
                ha="center", fontsize=7)
        ax.axvline(start, color="0.85", lw=0.5, zorder=0)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("x (pixel)")
    ax.set_title("events' x over time (ON red, OFF blue); top band: DodgeNet's answer "
                 "(L = from left, green; R = from right, orange)", fontsize=9, pad=22)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()

"""How often the network-free motion judge of ``real_recording.py`` is right on labelled
synthetic windows: the check that makes it a fair judge of the real recording.

    python experiments/judge_accuracy.py DATA [--windows 30 50 100] [--n 400]

prints, per set and window, the share of windows whose judged side is the label (a window
with no event pairs counts as wrong).
"""

from __future__ import annotations

import argparse

import numpy as np

from real_recording import judged_side, motion_judge
from snncompiler.dodging.dataset import SET_NAMES, load_set, window_spikes


def judge_accuracy(samples, window_ms: int, n: int) -> float:
    """Share of the first ``n`` samples whose judged side is their label."""
    n = min(n, len(samples))
    right = 0
    for i in range(n):
        strength, _ = motion_judge(window_spikes(samples, i, window_ms))
        right += judged_side(strength) == samples.labels[i]
    return right / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data")
    parser.add_argument("--windows", type=int, nargs="+", default=[30, 50, 100])
    parser.add_argument("--n", type=int, default=400)
    args = parser.parse_args()
    print("| set | " + " | ".join(f"W = {w}" for w in args.windows) + " |")
    print("|---|" + "---:|" * len(args.windows))
    for name in SET_NAMES:
        samples = load_set(args.data, name)
        rates = [judge_accuracy(samples, w, args.n) for w in args.windows]
        print(f"| {name} | " + " | ".join(f"{100 * r:.1f}" for r in rates) + " |", flush=True)


if __name__ == "__main__":
    main()

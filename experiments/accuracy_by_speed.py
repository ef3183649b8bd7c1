"""How the compiled DodgeNet's success rate depends on how far the object moves in the window.

    python experiments/accuracy_by_speed.py DATA [--sets ball_indoor_normal] [--windows 30 100] [--n 800]

DATA is a ``crossing`` data set written by ``snnc dataset synth`` (its manifest's seed is
used). Each sample's lateral image speed is drawn again from its seed
(:func:`snncompiler.dodging.dataset.lateral_speeds`, no events rendered), and turned into
the distance it moves in the window in pooled pixels: DodgeNet's first layer sums 4 x 4 input
pixels of the 128 x 128 image (346 DAVIS346 pixels wide), so

    d = |v| * W / 1000 * (128 / 346) / 4.

The shipped weights for each window are compiled for Kapoho Bay and every window runs in
the reference simulator without KEP (as ``snnc eval --kep off``; a tie is a failure). Prints
a markdown table per set and window: samples, success and ties per distance bin.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from snncompiler.dodging.dataset import lateral_speeds, load_set
from snncompiler.dodging.evaluate import chip_counts, compile_dodgenet, shipped_weights, window_set
from snncompiler.sim.compare import decide

#: Input pixels per pooled pixel along x, and DAVIS346 pixels per input pixel.
POOL, SENSOR_PER_INPUT = 4, 346 / 128
BINS = (0.0, 0.5, 1.0, 2.0, 4.0, np.inf)


def pooled_distance(speed_px_s: np.ndarray, window_ms: float) -> np.ndarray:
    """Pooled pixels moved in ``window_ms`` at DAVIS346 lateral speed ``speed_px_s``."""
    return np.abs(speed_px_s) * window_ms / 1000 / SENSOR_PER_INPUT / POOL


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("--sets", nargs="+", default=["ball_indoor_normal"])
    parser.add_argument("--windows", type=int, nargs="+", default=[30, 100])
    parser.add_argument("--n", type=int, default=800)
    args = parser.parse_args()
    seed = json.loads((args.data / "manifest.json").read_text())["seed"]
    with tempfile.TemporaryDirectory() as tmp:
        networks = {w: compile_dodgenet(shipped_weights(w), "kapoho-bay", Path(tmp) / f"w{w}")
                    for w in args.windows}
        for name in args.sets:
            samples = load_set(args.data, name)
            samples = samples.subset(np.arange(min(args.n, len(samples))))
            speeds = lateral_speeds(name, len(samples), seed)
            for w, net in networks.items():
                counts, _ = chip_counts(net.program, window_set(samples, w, False), w, net.drain_steps)
                decision = decide(counts)
                right, tie = decision == samples.labels, decision < 0
                distance = pooled_distance(speeds, w)
                print(f"\n{name}, W = {w} ms: {right.mean():.1%} of {len(samples)} "
                      f"(ties {tie.mean():.1%})\n")
                print("| pooled pixels moved in the window | samples | success % | ties % |")
                print("|---|---:|---:|---:|")
                for lo, hi in zip(BINS[:-1], BINS[1:]):
                    m = (distance >= lo) & (distance < hi)
                    if m.any():
                        print(f"| {lo:g}-{hi:g} | {m.sum()} | {100 * right[m].mean():.1f} | "
                              f"{100 * tie[m].mean():.1f} |")


if __name__ == "__main__":
    main()

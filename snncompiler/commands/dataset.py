"""``snnc dataset synth``: write the nine synthetic sets of the paper's Table 1."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from snncompiler.commands import SEED, add_format_option, count, print_json
from snncompiler.dodging.dataset import (DEFAULT_N_PER_SET, LABEL_NAMES, SET_NAMES, load_set,
                                         synthesize_dataset)
from snncompiler.events.encode import event_frame
from snncompiler.events.synthetic import SCENARIOS
from snncompiler.safe_files import check_output_dir


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("dataset")
    sub = parser.add_subparsers(dest="dataset_command", metavar="synth", required=True)
    synth = sub.add_parser("synth", help="render the nine sets of Table 1 with the synthetic "
                                         "event camera")
    synth.add_argument("-o", "--output", required=True, type=Path, help="output directory")
    synth.add_argument("--n", type=count(100_000), default=DEFAULT_N_PER_SET,
                       help=f"samples per set (default {DEFAULT_N_PER_SET})")
    synth.add_argument("--seed", type=SEED, default=0, help="random seed (default 0)")
    synth.add_argument("--sets", nargs="+", choices=SET_NAMES, default=list(SET_NAMES),
                       metavar="SET", help="only these sets (default: all nine)")
    synth.add_argument("--jobs", type=count(64), default=1,
                       help="worker processes (default 1; the files are the same for any value)")
    synth.add_argument("--scenario", choices=SCENARIOS, default=SCENARIOS[0],
                       help="crossing: the object moves across the view while it approaches "
                            "(default); looming: it keeps its bearing (position = label)")
    synth.add_argument("--png", action="store_true",
                       help="also draw example event frames per set (examples.png)")
    add_format_option(synth)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_output_dir(args.output, "the data set")  # before any work
    manifest = synthesize_dataset(args.output, args.n, args.seed, tuple(args.sets),
                                  jobs=args.jobs, scenario=args.scenario)
    if args.png:
        manifest["examples_png"] = str(draw_examples(args.output, tuple(args.sets)))
    if args.format == "json":
        print_json(manifest)
        return 0
    print(f"{'set':<28}{'lux':>7}{'samples':>9}{'events':>9}{'object':>9}{'noise':>8}")
    for name, info in manifest["sets"].items():
        print(f"{name:<28}{info['lux']:>7.0f}{info['n_samples']:>9}{info['mean_events']:>9.0f}"
              f"{info['mean_object_events']:>9.0f}{info['mean_noise_events']:>8.0f}")
    print(f"written to {args.output}" + (f" (examples: {manifest['examples_png']})"
                                         if args.png else ""))
    return 0


def frame_colours(frame: np.ndarray) -> np.ndarray:
    """RGB image ``[H, W, 3]`` of an event frame ``[2, H, W]`` (:func:`snncompiler.events.event_frame`):
    pixels with ON events red, OFF blue, both magenta, none white."""
    off, on = frame[0] > 0, frame[1] > 0
    image = np.ones((*frame.shape[1:], 3))
    image[on] = (0.85, 0.1, 0.1)
    image[off] = (0.1, 0.2, 0.85)
    image[on & off] = (0.6, 0.1, 0.6)
    return image


def draw_examples(data_dir: Path, sets: tuple[str, ...], n_columns: int = 4) -> Path:
    """Draw the first ``n_columns`` samples of each set as event frames (like Fig. 5)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(sets), n_columns, figsize=(2.2 * n_columns, 2.3 * len(sets)),
                             squeeze=False)
    for row, name in enumerate(sets):
        samples = load_set(data_dir, name)
        for col in range(n_columns):
            ax = axes[row, col]
            ax.set_xticks([])
            ax.set_yticks([])
            if col >= len(samples):
                ax.axis("off")
                continue
            stream = samples.stream(col)
            ax.imshow(frame_colours(event_frame(stream)))
            ax.set_title(f"from {LABEL_NAMES[samples.labels[col]]}, {len(stream)} ev",
                         fontsize=8)
            if col == 0:
                ax.set_ylabel(name, fontsize=7)
    fig.suptitle("synthetic events, 100 ms per sample (ON red, OFF blue)")
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    path = Path(data_dir) / "examples.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path

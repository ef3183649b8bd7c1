"""``snnc kep FILE -o OUT.npz``: keep the key events of a recording (paper III-B)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from snncompiler.commands import SEED, WINDOW_MS, add_format_option, bounded, count, print_json
from snncompiler.commands.event_options import add_reader_options, read_from_args, sensor_size
from snncompiler.events.kep import DEFAULT_RADIUS, DEFAULT_TRIES, extract_key_events
from snncompiler.events.prepare import PAPER_SIZE, cut_windows, resize_events, validate_events
from snncompiler.events.readers import write_events_npz
from snncompiler.events.types import EventStream
from snncompiler.safe_files import check_output_file, write_file_atomically

#: At most this many raw events are drawn in the --png figure (a seeded subsample).
_MAX_DRAWN = 20000


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("kep")
    add_reader_options(parser)
    parser.add_argument("-o", "--output", required=True, type=Path, help="output .npz")
    parser.add_argument("--size", type=sensor_size, default=PAPER_SIZE, metavar="WxH",
                        help="resize to this grid first (default 128x128, the paper's)")
    parser.add_argument("--window-ms", type=WINDOW_MS,
                        help="run KEP on each window of this length (default: whole file)")
    parser.add_argument("--radius", type=bounded(float, 0.0, 100.0, low_open=True), default=DEFAULT_RADIUS,
                        help=f"main-stream radius, normalised units (default {DEFAULT_RADIUS})")
    parser.add_argument("--tries", type=count(10_000), default=DEFAULT_TRIES,
                        help=f"random subsets compared by KL (default {DEFAULT_TRIES})")
    parser.add_argument("--seed", type=SEED, default=0, help="seed of the subset draws")
    parser.add_argument("--png", type=Path, help="draw raw vs key events side by side")
    add_format_option(parser)
    parser.set_defaults(func=run)


def _samples(stream: EventStream, window_ms: float | None) -> list[EventStream]:
    if window_ms is None:
        return [stream]
    windows, _ = cut_windows(stream, window_ms, empty="skip")
    return [w.stream for w in windows]


def draw_key_events(raw: EventStream, key: EventStream, path: Path) -> None:
    """Two 3-D scatter plots (x, t, y), raw events left and key events right (Fig. 5)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    shown = raw.events
    if len(shown) > _MAX_DRAWN:
        shown = shown[np.sort(rng.choice(len(shown), _MAX_DRAWN, replace=False))]
    fig = plt.figure(figsize=(11, 5))
    for k, (events, title) in enumerate(((shown, f"raw events ({len(raw):,})"),
                                         (key.events, f"key events ({len(key):,})"))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        t_ms = (events["t"] - raw.events["t"][0]) / 1000 if len(raw) else events["t"]
        ax.scatter(events["x"], t_ms, events["y"], c=events["p"], cmap="coolwarm", s=1,
                   vmin=0, vmax=1)
        ax.set(xlabel="x", ylabel="t (ms)", zlabel="y", title=title,
               xlim=(0, raw.width), zlim=(raw.height, 0))
    fig.tight_layout()
    write_file_atomically(path, "the plot", lambda handle: fig.savefig(handle, format="png", dpi=100))
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    check_output_file(args.output, "the key events file")  # before any work
    if args.png:
        check_output_file(args.png, "the plot")
    stream, _ = validate_events(read_from_args(args))
    stream = resize_events(stream, args.size)
    kept, reports = [], []
    for k, sample in enumerate(_samples(stream, args.window_ms)):
        key, report = extract_key_events(sample, radius=args.radius, n_tries=args.tries,
                                         seed=args.seed + k)
        kept.append(key.events)
        reports.append(report)
    key_stream = stream.with_events(np.concatenate(kept) if kept else stream.events[:0])
    write_events_npz(args.output, key_stream)
    if args.png:
        draw_key_events(stream, key_stream, args.png)
    data = {"source": stream.source, "events_before": len(stream),
            "events_after": len(key_stream), "samples": len(reports),
            "kept_fraction": len(key_stream) / len(stream) if len(stream) else 0.0,
            "main_stream_events": sum(r.n_main for r in reports),
            "output": str(args.output), "png": str(args.png) if args.png else None}
    if args.format == "json":
        print_json(data)
        return 0
    print(f"{data['source']}: {data['events_before']:,} events -> {data['events_after']:,} key "
          f"events ({100 * data['kept_fraction']:.2f}% kept, {data['samples']} samples) "
          f"-> {args.output}")
    return 0

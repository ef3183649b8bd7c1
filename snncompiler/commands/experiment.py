"""``snnc experiment NAME``: the paper's Fig. 6 and Tables 4, 5, 6 (or all) on a data set.

Writes ``OUT/NAME.md`` (the table, the paper's figures beside), ``OUT/NAME.json`` (the data the
table is built from) and ``OUT/NAME.png``; the evaluations they share are cached in
``OUT/evaluations.json`` (:mod:`snncompiler.dodging.experiments`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from snncompiler.commands import SEED, count
from snncompiler.errors import ConfigError
from snncompiler.shipped import shipped_dir

NAMES = ("fig6", "table4", "table5", "table6", "all")
#: Where `snnc train --scheme S --window W -o MODELS/S_wW.pt` puts the baselines by default.
DEFAULT_MODELS = shipped_dir("models") / "baselines"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "experiment", description="Evaluate the four schemes (ours, EF-SNN on the compiled network; EF-ANN, "
                    "EST-ANN in float) and write OUT/NAME.md, .json and .png.")
    parser.add_argument("name", choices=NAMES)
    parser.add_argument("--data", required=True, type=Path, help="data set folder (snnc dataset synth)")
    parser.add_argument("-o", "--output", required=True, type=Path, help="output folder")
    parser.add_argument("--models", type=Path, default=DEFAULT_MODELS,
                        help="folder of <scheme>_w<W>.pt weights (ours falls back to the shipped "
                             f"models/dodgenet_w<W>.pt; default {DEFAULT_MODELS})")
    parser.add_argument("--n", type=count(100_000), help="use the first N samples of each set (default all)")
    parser.add_argument("--chip-n", action="append", default=[], metavar="SCHEME=N",
                        help="run only a seeded subset of N samples per set on the chip for a "
                             "spiking scheme (e.g. ef-snn=100); the float network still sees all")
    parser.add_argument("--windows", nargs="+", type=count(10_000), default=[30, 50, 100],
                        help="windows W in ms (default 30 50 100)")
    parser.add_argument("--seed", type=SEED, default=0, help="seed of KEP and the chip subsets")
    parser.add_argument("--target", default="kapoho-bay")
    parser.add_argument("--threads", type=count(1024), default=1, help="torch CPU threads (default 1)")
    parser.set_defaults(func=run)


def parse_chip_n(items: list[str]) -> dict[str, int]:
    """``["ef-snn=100"]`` -> ``{"ef-snn": 100}``."""
    from snncompiler.dodging.schemes import SPIKE_INPUT
    limits = {}
    for item in items:
        scheme, _, value = item.partition("=")
        if scheme not in SPIKE_INPUT or not value.isdigit() or int(value) < 1:
            raise ConfigError(f"--chip-n {item!r}: expected SCHEME=N with SCHEME one of "
                              f"{', '.join(SPIKE_INPUT)} and N >= 1")
        limits[scheme] = int(value)
    return limits


def run(args: argparse.Namespace) -> int:
    import torch

    from snncompiler.dodging.experiments import EXPERIMENTS, Runner, run_experiment
    from snncompiler.report.experiments import experiment_markdown, experiment_plot

    if args.n is not None and args.n < 1:
        raise ConfigError(f"--n {args.n} must be at least 1")
    if args.threads < 1:
        raise ConfigError(f"--threads {args.threads} must be at least 1")
    torch.set_num_threads(args.threads)
    if args.output.exists() and not args.output.is_dir():
        raise ConfigError(f"output {args.output} is a file, not a folder")
    runner = Runner(args.data, args.models, args.output, args.n, parse_chip_n(args.chip_n),
                    args.seed, args.target, tuple(args.windows))
    for name in EXPERIMENTS if args.name == "all" else (args.name,):
        data = run_experiment(name, runner)
        (args.output / f"{name}.json").write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
        text = experiment_markdown(data)
        (args.output / f"{name}.md").write_text(text)
        experiment_plot(data, args.output / f"{name}.png")
        print(text)
        print(f"written: {args.output / name}.md, .json, .png", file=sys.stderr)
    return 0

"""Run a part of `snnc experiment all`'s evaluations into its own cache, so that parts can run
side by side on the two cores; `merge_caches.py` joins the caches and `snnc experiment all`
then rebuilds every table from them (cache hits) and measures table6's CPU rates.

    python run_part.py ours   DATA MODELS OUT_A   # ours: fig6 rows, table4 rows and table5
    python run_part.py float  DATA MODELS OUT_B   # EF-ANN, EST-ANN: fig6 and table4 rows
    python run_part.py ef-snn DATA MODELS OUT_C [--chip-n N]

--chip-n: the chip sees a seeded subset of N samples per set (as `snnc experiment --chip-n`);
a row already in OUT's cache is kept (this run gave EF-SNN's fig6 rows all 800 samples first).
--only raw|kep with --best W: ours' raw rows (fig6, table4) or its KEP rows (table5) alone,
the latter at window W without the fig6 rows (the rebuild checks W against them), so that
ours' two halves run side by side.
"""

import argparse
from pathlib import Path

from snncompiler.dodging.experiments import FIG6_SET, TEST_SETS, Runner, best_window

PARTS = {"ours": ("ours",), "float": ("ef-ann", "est-ann"), "ef-snn": ("ef-snn",)}

parser = argparse.ArgumentParser()
parser.add_argument("part", choices=PARTS)
parser.add_argument("data", type=Path)
parser.add_argument("models", type=Path)
parser.add_argument("out", type=Path)
parser.add_argument("--chip-n", type=int, default=None)
parser.add_argument("--only", choices=("raw", "kep"), default=None)
parser.add_argument("--best", type=int, default=None)
args = parser.parse_args()
if args.only == "kep" and args.best is None:
    parser.error("--only kep needs --best W")
runner = Runner(data=args.data, models=args.models, out=args.out,
                chip_n={scheme: args.chip_n for scheme in PARTS[args.part]})
for scheme in PARTS[args.part]:
    if args.only != "kep":
        for window in runner.windows:
            runner.evaluate(scheme, window, FIG6_SET)
    best = args.best if args.only == "kep" else best_window(runner, scheme)
    for name in TEST_SETS:
        if args.only != "kep":
            runner.evaluate(scheme, best, name)
        if scheme == "ours" and args.only != "raw":
            runner.evaluate(scheme, best, name, kep=True)

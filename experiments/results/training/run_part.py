"""Run a part of `snnc experiment all`'s evaluations into its own cache, so that parts can run
side by side on the two cores; `merge_caches.py` joins the caches and `snnc experiment all`
then rebuilds every table from them (cache hits) and measures table6's CPU rates.

    python run_part.py ours   DATA MODELS OUT_A   # ours: fig6 rows, table4 rows and table5
    python run_part.py float  DATA MODELS OUT_B   # EF-ANN, EST-ANN: fig6 and table4 rows
    python run_part.py ef-snn DATA MODELS OUT_C [--chip-n N]

--chip-n: the chip sees a seeded subset of N samples per set (as `snnc experiment --chip-n`);
a row already in OUT's cache is kept (this run gave EF-SNN's fig6 rows all 800 samples first).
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
args = parser.parse_args()
runner = Runner(data=args.data, models=args.models, out=args.out,
                chip_n={scheme: args.chip_n for scheme in PARTS[args.part]})
for scheme in PARTS[args.part]:
    for window in runner.windows:
        runner.evaluate(scheme, window, FIG6_SET)
    best = best_window(runner, scheme)
    for name in TEST_SETS:
        runner.evaluate(scheme, best, name)
        if scheme == "ours":
            runner.evaluate(scheme, best, name, kep=True)

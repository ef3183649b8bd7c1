"""table4 / table5 evaluations as soon as the fig6 evaluations a scheme's best window needs are cached.
Usage: tables_incremental.py DATA N OUT table4|table5  (OUT starts as a copy of the fig6 results folder)."""
import json, sys, time
from pathlib import Path
import torch
torch.set_num_threads(1)
from snncompiler.dodging.experiments import FIG6_SET, TEST_SETS, Runner, best_window
from snncompiler.dodging.schemes import SCHEMES
data, n, out, which = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]
fig6 = Path("/work/data/i11/results/evaluations.json")
schemes = list(SCHEMES) if which == "table4" else ["ours"]
while schemes:
    cached = json.loads(fig6.read_text())
    runner = Runner(Path(data), Path("/work/data/i11/models"), out, n)
    runner.cache.update({k: v for k, v in cached.items() if k not in runner.cache})
    for scheme in list(schemes):
        if all(f"{scheme}/{w}/{FIG6_SET}/raw" in runner.cache for w in runner.windows):
            w = best_window(runner, scheme)
            for name in TEST_SETS:
                for kep in ((False,) if which == "table4" else (False, True)):
                    runner.evaluate(scheme, w, name, kep)
            schemes.remove(scheme)
    if schemes:
        print("waiting for fig6 of", schemes, file=sys.stderr, flush=True)
        time.sleep(60)

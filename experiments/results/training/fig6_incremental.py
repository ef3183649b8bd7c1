"""Evaluate the fig6 (scheme, window) pairs as their models appear (cache shared with snnc experiment)."""
import sys, time
from pathlib import Path
import torch
torch.set_num_threads(1)
from snncompiler.dodging.experiments import FIG6_SET, WINDOWS, Runner
from snncompiler.dodging.schemes import SCHEMES
data, n = sys.argv[1], int(sys.argv[2])
runner = Runner(Path(data), Path("/work/data/i11/models"), Path("/work/data/i11/results"), n)
todo = [(s, w) for s in SCHEMES for w in WINDOWS]
while todo:
    ready = [(s, w) for s, w in todo if (runner.models / f"{s}_w{w}.json").is_file()]
    for s, w in ready:
        runner.evaluate(s, w, FIG6_SET)
        todo.remove((s, w))
    if todo:
        print("waiting for", todo, file=sys.stderr, flush=True)
        time.sleep(60)

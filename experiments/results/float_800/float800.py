"""EF-ANN and EST-ANN (float, cheap) on all 800 samples of every set: fig6 and table4 for them alone."""
import json, time
from pathlib import Path
import torch
torch.set_num_threads(1)
from snncompiler.dodging.experiments import FIG6_SET, TEST_SETS, Runner, best_window
from snncompiler.dodging.dataset import load_manifest
from snncompiler.report.experiments import experiment_markdown, experiment_plot
data = Path("/work/data/crossing")
runner = Runner(data, Path("/work/data/i11/models"), Path("/work/data/i11/results800"), 800)
schemes = ("ef-ann", "est-ann")
manifest = load_manifest(data)
settings = {"data": str(data), "models": str(runner.models), "n": 800, "chip_n": {}, "seed": 0,
            "target": runner.target, "windows": list(runner.windows),
            "dataset": {k: manifest.get(k) for k in ("generator", "format_version", "scenario", "seed", "n_per_set")}}
start = time.perf_counter()
fig6 = {"experiment": "fig6", "rows": [runner.evaluate(s, w, FIG6_SET) for s in schemes for w in runner.windows]}
best = {s: best_window(runner, s) for s in schemes}
table4 = {"experiment": "table4", "best_window": best,
          "rows": [runner.evaluate(s, best[s], name) for s in schemes for name in TEST_SETS]}
for data_ in (fig6, table4):
    data_["settings"] = settings
    data_["seconds"] = round(time.perf_counter() - start, 1)
    name = data_["experiment"]
    out = Path("/work/data/i11/results800")
    (out / f"float_{name}.json").write_text(json.dumps(data_, indent=1, sort_keys=True) + "\n")
    (out / f"float_{name}.md").write_text(experiment_markdown(data_))
    experiment_plot(data_, out / f"float_{name}.png")
print("done", round(time.perf_counter() - start))

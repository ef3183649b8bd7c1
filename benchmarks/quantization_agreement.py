"""How closely the 8-bit chip network follows the float model it came from (issue 2).

For the shipped trained DodgeNet (models/dodgenet.pt) and seeded synthetic samples of several
sets, the same binned 100 ms windows run through

* the float model as trained (plain float arithmetic, no state truncation),
* its chip-equivalent float64 copy (parameters on the grid, fixed-point states): the baseline,
  which must agree exactly,
* the quantized-graph simulator (Loihi 1 integer arithmetic).

Printed per set: output spike-count difference (mean, max), decision agreement with the
quantized network, and success of each; the ratio column is float agreement / baseline.

    .venv/bin/python benchmarks/quantization_agreement.py [--n 32]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from snncompiler.sim.compare import decide  # noqa: E402
from snncompiler.dodging.dataset import synthesize_set, window_spikes  # noqa: E402
from snncompiler.dodging.train import drain_steps  # noqa: E402
from snncompiler.frontends.model_files import load_model  # noqa: E402
from snncompiler.nn.fixed_point import chip_equivalent  # noqa: E402
from snncompiler.passes.quantize import quantize  # noqa: E402
from snncompiler.sim.quantized import simulate_quantized, with_drain  # noqa: E402
from snncompiler.target import load_target  # noqa: E402

SETS = ("ball_indoor_normal", "ball_outdoor_low", "human_indoor_normal", "human_indoor_low")
WINDOW_MS = 100


def counts_of(module: torch.nn.Module, x: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return module(torch.from_numpy(x).double()).sum(0).round().long().numpy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=32, help="samples per set")
    args = parser.parse_args()
    target = load_target("kapoho-bay")
    loaded = load_model(ROOT / "models" / "dodgenet.py")
    print(f"model: {loaded.source}")
    result = quantize(loaded.graph, target)
    float_model = loaded.module.double().eval()
    chip_model = chip_equivalent(loaded.module, result.qgraph, target.chip.registers).eval()
    n_drain = drain_steps(loaded.module)  # the network's latency, its delays included
    print(f"{'set':<22}{'|dN| mean':>10}{'|dN| max':>9}{'float=chip':>11}{'equiv=chip':>11}"
          f"{'ratio':>7}{'chip ok':>8}{'float ok':>9}")
    for name in SETS:
        samples = synthesize_set(name, args.n, seed=7)
        raster = np.stack([window_spikes(samples, i, WINDOW_MS) for i in range(args.n)], axis=1)
        x = with_drain(raster.astype(np.int64), n_drain)
        chip = simulate_quantized(result.qgraph, target, x).output_counts()
        plain, equiv = counts_of(float_model, x), counts_of(chip_model, x)
        diff = np.abs(plain - chip)
        agree = float(np.mean(decide(plain) == decide(chip)))
        baseline = float(np.mean(decide(equiv) == decide(chip)))
        print(f"{name:<22}{diff.mean():>10.2f}{diff.max():>9d}{agree:>11.3f}{baseline:>11.3f}"
              f"{agree / baseline:>7.3f}{np.mean(decide(chip) == samples.labels):>8.3f}"
              f"{np.mean(decide(plain) == samples.labels):>9.3f}")


if __name__ == "__main__":
    main()

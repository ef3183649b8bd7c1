"""Inter-chip traffic of our placement against METIS partitioning the same core graph.

    .venv/bin/python benchmarks/bench_placement.py [--skip-1e6] [--steps T]

For each synthetic network of ``bench_compile.py`` on pohoiki-springs: partition (ours), then
assign the same virtual cores to the same number of chips twice, by our place stage and by
METIS alone (:func:`snncompiler.passes.place.metis_chips`: pymetis k-way, edge weights =
routes between cores, then capped at ``cores_per_chip`` cores per chip), and print for both the inter-chip routes and the spike-weighted inter-chip
traffic (every spike of a source neuron travels each of its routes once; spike counts from
the quantized-graph simulator on ``T`` steps of seeded random input at 5% per pixel and
step). Ratios ours / METIS (<= 1: ours cuts no more).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_compile import SYNTHETIC  # noqa: E402

from snncompiler.ir.partitioning import Partitioning  # noqa: E402
from snncompiler.passes.partition import partition  # noqa: E402
from snncompiler.passes.place import metis_chips, place, traffic_graph  # noqa: E402
from snncompiler.sim.quantized import simulate_quantized  # noqa: E402
from snncompiler.target import Target, load_target  # noqa: E402
from synthetic_nets import build_qgraph  # noqa: E402  (tests/, put on the path by bench_compile)


def spike_counts(qgraph, target: Target, steps: int) -> dict[str, np.ndarray]:
    """Spikes per neuron of every layer over ``steps`` of 5% random input (seeded)."""
    rng = np.random.default_rng(0)
    x = (rng.random((steps, 1, *qgraph.input_shape)) < 0.05).astype(np.int64)
    run = simulate_quantized(qgraph, target, x)
    return {name: s[:, 0].sum(axis=0, dtype=np.int64) for name, s in run.spikes.items()}


def cut(traffic: np.ndarray, chip: np.ndarray) -> int:
    cross = chip[traffic[:, 0]] != chip[traffic[:, 1]]
    return int(traffic[cross, 2].sum())


def bench(name: str, qgraph, target: Target, steps: int) -> None:
    start = time.perf_counter()
    parts: Partitioning = partition(qgraph, target)
    placement = place(parts, target)
    ours_s = time.perf_counter() - start
    routes = traffic_graph(parts)
    spikes = traffic_graph(parts, spike_counts(qgraph, target, steps))
    n_chips, per_chip = placement.n_chips_used, target.chip.cores_per_chip
    start = time.perf_counter()
    metis = metis_chips(routes, parts.n_cores, n_chips, per_chip, seed=0)
    metis_s = time.perf_counter() - start
    fullest = int(np.bincount(metis).max())  # capped at per_chip
    n_neurons = sum(layer.n_neurons for layer in qgraph.layers)
    print(f"{name} on {target.name}: {n_neurons:,} neurons, {parts.n_cores} cores on {n_chips} chips "
          f"({per_chip} per chip); METIS fullest chip {fullest} cores")
    total_r, total_s = int(routes[:, 2].sum()), int(spikes[:, 2].sum())
    for label, total, graph in (("routes", total_r, routes), (f"spikes ({steps} steps)", total_s, spikes)):
        ours, theirs = cut(graph, placement.chip), cut(graph, metis)
        print(f"  inter-chip {label:18}: ours {ours:>12,} ({ours / max(total, 1):6.1%})  METIS "
              f"{theirs:>12,} ({theirs / max(total, 1):6.1%})  ours/METIS {ours / max(theirs, 1):.3f}")
    print(f"  time: our partition + place {ours_s:.2f} s; METIS {metis_s:.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-1e6", action="store_true", help="skip the 1e6-neuron network")
    parser.add_argument("--steps", type=int, default=20, help="simulated steps for spike counts")
    args = parser.parse_args()
    springs = load_target("pohoiki-springs")
    for name, (shape, specs) in SYNTHETIC.items():
        if name == "synthetic-1e6" and args.skip_1e6:
            continue
        bench(name, build_qgraph(shape, specs), springs, args.steps)


if __name__ == "__main__":
    main()

"""Batch mode: ``snnc eval`` and ``snnc dataset synth`` work on 1 vs ``--jobs`` processes.

    .venv/bin/python benchmarks/bench_batch.py [--jobs 2] [--n 96]

Times, in one process, the evaluation of the shipped DodgeNet (compiled for Kapoho Bay) on
four synthetic sets of ``--n`` samples at W = 100 ms without KEP, chip only
(:func:`snncompiler.dodging.evaluate.evaluate_tasks`), and the rendering of the same four
sets (:func:`snncompiler.dodging.dataset.synthesize_sets`), first on one process (the
baseline) and then on ``--jobs`` worker processes, whose start-up (a fresh interpreter
importing the package, loading the build) is inside the timed region. Prints the speed-up
and whether the results are identical. The evaluation is imported only where it runs: a
``spawn`` worker re-imports this script, and the renderers need no torch.

The machine's own ceiling comes first: a CPU-bound loop timed alone and then as ``--jobs``
copies at once. Where the cores slow each other down (virtual CPUs sharing a physical core,
a shared cache, a busy host), ``jobs`` copies do less than ``jobs`` times the work of one,
and no batch mode can beat that ratio; each speed-up is also printed as a share of it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from host import machine_ceiling  # benchmarks/host.py

from snncompiler.dodging.dataset import synthesize_sets

SETS = ("ball_indoor_normal", "ball_indoor_low", "human_indoor_normal", "human_outdoor_low")


def timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--n", type=int, default=96, help="samples per set")
    args = parser.parse_args()
    ceiling = machine_ceiling(args.jobs)
    print(f"machine: {args.jobs} copies of a CPU-bound loop at once do {ceiling:.2f}x the work "
          f"of one (the most --jobs {args.jobs} can gain here)")
    from snncompiler.dodging.evaluate import EvalTask, compile_dodgenet, evaluate_tasks, shipped_weights
    weights = shipped_weights(100)
    with tempfile.TemporaryDirectory() as tmp:
        build_dir = Path(tmp) / "build"
        compiled = {build_dir: compile_dodgenet(weights, "kapoho-bay", build_dir)}
        tasks = [EvalTask(build_dir, weights, name, 100, False, False, None, None, args.n, 0)
                 for name in SETS]
        one, t_one = timed(lambda: evaluate_tasks(tasks, 1, compiled))
        many, t_many = timed(lambda: evaluate_tasks(tasks, args.jobs))
    same = all(a.as_dict() == b.as_dict() for a, b in zip(one, many))
    n = len(tasks) * args.n
    print(f"eval: {n} windows (W = 100 ms, chip only): 1 process {n / t_one:.1f} inf/s, "
          f"{args.jobs} processes {n / t_many:.1f} inf/s: speed-up {t_one / t_many:.2f}x "
          f"({t_one / t_many / ceiling:.0%} of the machine's); identical: {same}")
    sets_one, d_one = timed(lambda: synthesize_sets(SETS, args.n, 0, 1))
    sets_many, d_many = timed(lambda: synthesize_sets(SETS, args.n, 0, args.jobs))
    same = all(np.array_equal(a.events, b.events) and np.array_equal(a.labels, b.labels)
               for a, b in zip(sets_one, sets_many))
    print(f"dataset synth: {n} samples: 1 process {d_one:.1f} s, {args.jobs} processes "
          f"{d_many:.1f} s: speed-up {d_one / d_many:.2f}x ({d_one / d_many / ceiling:.0%} of the "
          f"machine's); identical: {same}")


if __name__ == "__main__":
    main()

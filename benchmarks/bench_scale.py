"""Compile time and peak memory of synthetic conv networks of 1e5, 1e6 (and 1e7) neurons.

    .venv/bin/python benchmarks/bench_scale.py [--with-1e7] [--memory-gb 14] [--repeat 3] [--repeat-1e7 1]

The network family (input ``(2, s, s)``): Conv 3x3 2->3 pad 1, AvgPool 2, Conv 3x3 3->2
pad 1, AvgPool 4, about ``4.28 s^2`` neurons; ``s`` = 152, 480, 1528 give 0.10,
0.99 and 10.0 million. Each size runs in its own process (so its peak RSS is its own, and
an address-space limit of ``--memory-gb`` guards the shared machine): partition, place and
tables for pohoiki-springs. Prints seconds, peak RSS and, as the baseline in the same run,
the cost exponent between consecutive sizes, ``log(t2 / t1) / log(n2 / n1)`` (1 = linear).
The smaller sizes run ``--repeat`` times (default 3) and report the median, since a few
seconds on a shared VM vary by half from run to run, and the exponent rests on them.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
SIDES = {"1e5": 152, "1e6": 480, "1e7": 1528}


def compile_one(side: int) -> dict:
    from bench_compile import compile_timed
    from synthetic_nets import ConvSpec, PoolSpec, build_qgraph  # tests/, put on the path by bench_compile
    from snncompiler.target import load_target

    target = load_target("pohoiki-springs")
    qgraph = build_qgraph((2, side, side), [ConvSpec(3, 3, padding=1), PoolSpec(2),
                                            ConvSpec(2, 3, padding=1), PoolSpec(4)])
    parts, placement, seconds = compile_timed(qgraph, target)
    return {"neurons": sum(layer.n_neurons for layer in qgraph.layers), "cores": parts.n_cores,
            "chips": placement.n_chips_used, "seconds": sum(seconds.values()),
            **{f"{stage}_s": s for stage, s in seconds.items()},
            "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
            "inter_chip": placement.inter_chip_routes / max(1, int(placement.traffic[:, 2].sum()))}


def run_child(side: int, memory_gb: float) -> dict | None:
    limit = int(memory_gb * 2**30)

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    done = subprocess.run([sys.executable, __file__, "--one", str(side)], capture_output=True,
                          text=True, preexec_fn=cap)
    if done.returncode != 0:
        print(f"  s = {side}: failed (exit {done.returncode}): {done.stderr.strip().splitlines()[-1:]}")
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def median_run(side: int, memory_gb: float, repeat: int) -> dict | None:
    """The run of median total time of ``repeat`` fresh processes, with every run's total
    (``all_seconds``); None when one fails."""
    runs = []
    for _ in range(repeat):
        r = run_child(side, memory_gb)
        if r is None:
            return None
        runs.append(r)
    runs.sort(key=lambda r: r["seconds"])
    return runs[(len(runs) - 1) // 2] | {"all_seconds": [r["seconds"] for r in runs]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--with-1e7", action="store_true", help="also the 1e7-neuron network")
    parser.add_argument("--memory-gb", type=float, default=14.0, help="address-space limit per size")
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs of the 1e5 and 1e6 networks; the median is reported (default 3)")
    parser.add_argument("--repeat-1e7", type=int, default=1, help="runs of the 1e7 network (default 1)")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(compile_one(args.one)))
        return
    sizes = [k for k in SIDES if k != "1e7" or args.with_1e7]
    results = []
    for key in sizes:
        r = median_run(SIDES[key], args.memory_gb, args.repeat_1e7 if key == "1e7" else args.repeat)
        if r is None:
            break
        spread = "" if len(r["all_seconds"]) == 1 else \
            f" (median of {', '.join(f'{t:.1f}' for t in r['all_seconds'])})"
        print(f"{r['neurons']:>12,} neurons: {r['cores']:6d} cores on {r['chips']:3d} chips, "
              f"{r['seconds']:7.1f} s{spread} (partition {r['partition_s']:.1f}, place {r['place_s']:.1f}, "
              f"tables {r['tables_s']:.1f}), peak RSS {r['peak_gb']:.2f} GB, "
              f"inter-chip routes {r['inter_chip']:.1%}")
        if results:
            prev = results[-1]
            exponent = math.log(r["seconds"] / prev["seconds"]) / math.log(r["neurons"] / prev["neurons"])
            print(f"    cost exponent from {prev['neurons']:,}: {exponent:.2f} (time), "
                  f"{math.log(r['peak_gb'] / prev['peak_gb']) / math.log(r['neurons'] / prev['neurons']):.2f} (memory)")
        results.append(r)


if __name__ == "__main__":
    main()

"""The reference simulator's kernel against the kernel of an earlier commit, in one process.

    .venv/bin/python benchmarks/bench_kernel_ab.py [--baseline REV] [--runs 20] [--rounds 8] [--loaded]

A kernel change of 5-10% is smaller than the swings of a shared VM's speed from one minute to
the next (``host.py``), so two benchmark runs cannot show it. This script loads
``snncompiler/sim/reference_kernel.py`` as it was at ``--baseline`` (default ``HEAD``: the
last commit, against the working tree) beside the current one and runs both on the same
DodgeNet inferences as ``bench_reference_sim.py``, alternating inference by inference, so that
a change in the host's speed hits both alike. It checks that both give the same spikes and
counters, and prints the median ratio of CPU seconds per inference (current / baseline);
``--loaded`` runs the comparison beside a CPU-bound process. The two kernels must agree on
the flat network's columns (``AXON_*``, ``RUN_*``, ``SEG_*``, ``BLOCK_BITS``), which
:mod:`snncompiler.sim.reference_flat` lays out with the current one, and on ``run_sample``'s
arguments (a baseline from before the synaptic delays' accumulator ring takes others).
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import bench_reference_sim as bench  # noqa: I001  (sets the thread pools before numpy starts)
import numpy as np

from snncompiler.passes.partition import partition
from snncompiler.passes.place import place
from snncompiler.passes.tables_build import build_tables
from snncompiler.sim import reference, reference_kernel
from snncompiler.sim.reference import load_program, simulate_addresses
from snncompiler.target import load_target

LAYOUT = [name for name in dir(reference_kernel)
          if name.startswith(("AXON_", "RUN_", "SEG_")) or name == "BLOCK_BITS"]


def baseline_kernel(revision: str, folder: Path):
    """``reference_kernel`` as committed at ``revision``, imported from ``folder``."""
    shown = subprocess.run(["git", "show", f"{revision}:snncompiler/sim/reference_kernel.py"],
                           cwd=bench.ROOT, capture_output=True, text=True)
    if shown.returncode:
        sys.exit(f"no kernel at --baseline {revision}: {shown.stderr.strip()} (give a commit of "
                 "this repository's history)")
    source = shown.stdout
    path = folder / "baseline_kernel.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("baseline_kernel", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    differ = [n for n in LAYOUT if getattr(module, n, None) != getattr(reference_kernel, n)]
    if differ:
        sys.exit(f"the kernel at {revision} lays out the flat network otherwise ({', '.join(differ)}): "
                 "compare kernels of one layout")
    return module


def run_with(kernel, program, steps: int, address):
    with mock.patch.object(reference, "run_sample", kernel.run_sample):
        start = time.process_time()
        run = simulate_addresses(program, steps, [address])
        return run, time.process_time() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="HEAD", help="git revision of the baseline kernel")
    parser.add_argument("--runs", type=int, default=20, help="distinct inferences")
    parser.add_argument("--rounds", type=int, default=8, help="passes over them")
    parser.add_argument("--loaded", action="store_true", help="beside a CPU-bound process")
    args = parser.parse_args()
    target = load_target("kapoho-bay")
    qgraph, input_shape = bench.benchmark_network(target)
    tables = build_tables(qgraph, place(partition(qgraph, target), target), target)
    program = load_program(tables, target)
    rng = np.random.default_rng(0)
    inputs = [bench.clustered_events(rng, input_shape, len(qgraph.layers)) for _ in range(args.runs)]
    addresses = [bench._addresses(x, input_shape) for x in inputs]
    steps = inputs[0].shape[0]
    with tempfile.TemporaryDirectory() as tmp:
        kernels = {"baseline": baseline_kernel(args.baseline, Path(tmp)), "current": reference_kernel}
        # A kernel from before joined routes (reference_flat._join_routes) runs the same
        # tables without them: the same results, so the ratio includes what joining saves.
        joins = "part_ptr" in Path(kernels["baseline"].__file__).read_text()
        programs = {"baseline": program if joins else load_program(tables, target, join_routes=False),
                    "current": program}
        same = True
        for a in addresses:  # JIT compilation, warm caches, and the bit-exact check
            base, current = (run_with(k, programs[n], steps, a)[0] for n, k in kernels.items())
            same &= base.counters == current.counters and all(
                np.array_equal(base.spikes[n], current.spikes[n]) for n in base.spikes)
        busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.loaded else None
        try:
            seconds = {name: [] for name in kernels}
            for _ in range(args.rounds):
                for a in addresses:
                    for name, kernel in kernels.items():
                        seconds[name].append(run_with(kernel, programs[name], steps, a)[1])
        finally:
            if busy is not None:
                busy.kill()
                busy.wait()
    base, current = (np.array(seconds[n]) for n in ("baseline", "current"))
    print(f"DodgeNet, {args.runs} inferences x {args.rounds} rounds, alternating"
          f"{', beside a CPU-bound process' if args.loaded else ''}: baseline ({args.baseline}) "
          f"{np.median(base) * 1e3:.2f} ms, current {np.median(current) * 1e3:.2f} ms CPU per "
          f"inference (medians); current / baseline {np.median(current / base):.3f}; "
          f"identical spikes and counters: {same}")


if __name__ == "__main__":
    main()

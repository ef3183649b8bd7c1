"""Inferences per second of the reference simulator on DodgeNet, T = 100, ~600 input events.

    .venv/bin/python benchmarks/bench_reference_sim.py [--runs N] [--profile]

DodgeNet with random weights (seeded), scaled so that one inference makes about the issue's
~41,000 spikes in all layers: the first pooling layer's threshold is lowered to 0.3 (600
events over 16,384 pixels seldom fill a 4x4 window) and the synapse layers' weights are
multiplied by 2, 2, 1.5 and 8. Input: 600 events per inference, clustered around the image
centre like an approaching object, over 100 steps, plus the drain steps. One CPU thread
(numba, torch and numpy's BLAS pools). The JIT warm-up (compilation, or loading numba's
cache) happens before the timed region and is printed, and one untimed pass over the
inputs warms the caches before the first rate. The quantized-graph simulator runs
the same inputs one inference at a time (its batch of 1) and, for reference, batched; the
ratio compares the per-inference rates at batch 1. The tables are the compiler's own (partition, place,
build_tables) for Kapoho Bay. The reference simulator is timed twice: on the events as input
addresses through the event map (how the chip receives them) and on the dense raster
through the input routes. Then the event-map rate is measured again while a second
CPU-bound process (a busy loop this script starts and stops) runs beside it: the quiet and
the loaded rate (on a machine that others share, "quiet" means without our second process).
A busy loop timed before and after the rates (:mod:`host`) shows whether the host itself
changed speed during the run.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import subprocess
import sys
import time
from pathlib import Path

from snncompiler.parallel import WORKER_THREADS  # noqa: E402  (standard library only)

# One thread in every pool, set before numpy starts OpenBLAS: its idle threads otherwise spin
# after the quantized simulator's matrix products and take CPU from the timed loop (measured:
# 93 inf/s per CPU second with them, 144 without).
for _key, _value in {**WORKER_THREADS, "NUMBA_NUM_THREADS": "1"}.items():
    os.environ.setdefault(_key, _value)
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402
import torch  # noqa: E402
from host import busy_loop_seconds  # noqa: E402  (benchmarks/host.py)

from snncompiler.frontends.model_files import import_definition  # noqa: E402
from snncompiler.ir.event_map import input_address  # noqa: E402
from snncompiler.frontends.torch_fx import trace  # noqa: E402
from snncompiler.passes.partition import partition  # noqa: E402
from snncompiler.passes.place import place  # noqa: E402
from snncompiler.passes.quantize import quantize  # noqa: E402
from snncompiler.passes.tables_build import build_tables  # noqa: E402
from snncompiler.sim.quantized import simulate_quantized, with_drain  # noqa: E402
from snncompiler.sim.reference import load_program, simulate_addresses, simulate_tables  # noqa: E402
from snncompiler.target import load_target  # noqa: E402

STEPS, EVENTS = 100, 600
POOL1_THRESHOLD = 0.3
WEIGHT_GAINS = {2: 2.0, 6: 2.0, 11: 1.5, 13: 8.0}


def benchmark_network(target):
    dodgenet = import_definition(ROOT / "models" / "dodgenet.py")
    torch.manual_seed(0)
    model = dodgenet.build()
    with torch.no_grad():
        model[1].threshold = POOL1_THRESHOLD
        for index, gain in WEIGHT_GAINS.items():
            model[index].weight.mul_(gain)
    qgraph = quantize(trace(model, dodgenet.INPUT_SHAPE), target).qgraph
    return qgraph, dodgenet.INPUT_SHAPE


def clustered_events(rng, input_shape, n_drain: int) -> np.ndarray:
    """``EVENTS`` events (at most one per pixel and step) around the centre, ``[T, 1, n]``."""
    channels, height, width = input_shape
    x = np.zeros((STEPS, 1, channels * height * width), np.int64)
    t = rng.integers(0, STEPS, EVENTS)
    col = np.clip(width / 2 + rng.normal(0, width / 10, EVENTS), 0, width - 1).astype(int)
    row = np.clip(height / 2 + rng.normal(0, height / 10, EVENTS), 0, height - 1).astype(int)
    x[t, 0, (rng.integers(0, channels, EVENTS) * height + row) * width + col] = 1
    return with_drain(x, n_drain)


def rate(fn, inputs) -> tuple[float, list]:
    start = time.perf_counter()
    results = [fn(x) for x in inputs]
    return len(inputs) / (time.perf_counter() - start), results


def cpu_rate(fn, inputs) -> float:
    """Inferences per second of this process's CPU time: what the rate would be with a core
    to itself (on a machine shared with others, wall-clock rates measure the others too)."""
    start = time.process_time()
    for x in inputs:
        fn(x)
    return len(inputs) / (time.process_time() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="inferences to time")
    parser.add_argument("--profile", action="store_true", help="print where the time goes")
    args = parser.parse_args()
    torch.set_num_threads(1)
    host_before = busy_loop_seconds()
    target = load_target("kapoho-bay")
    qgraph, input_shape = benchmark_network(target)
    tables = build_tables(qgraph, place(partition(qgraph, target), target), target)
    start = time.perf_counter()
    program = load_program(tables, target)
    load_s = time.perf_counter() - start
    rng = np.random.default_rng(0)
    n_drain = tables.latency_steps()
    inputs = [clustered_events(rng, input_shape, n_drain) for _ in range(args.runs)]
    start = time.perf_counter()
    simulate_tables(program, inputs[0])
    print(f"load_program {load_s * 1e3:.0f} ms; JIT warm-up (first run) {time.perf_counter() - start:.2f} s")
    addresses = [_addresses(x, input_shape) for x in inputs]
    steps = inputs[0].shape[0]
    for a in addresses:  # one untimed pass: caches and the CPU's clock as in the loaded run
        simulate_addresses(program, steps, [a])
    ev_rate, ev_runs = rate(lambda a: simulate_addresses(program, steps, [a]), addresses)
    ref_rate, ref_runs = rate(lambda x: simulate_tables(program, x), inputs)
    q_rate, q_runs = rate(lambda x: simulate_quantized(qgraph, target, x), inputs)
    batched = np.concatenate(inputs, axis=1)
    start = time.perf_counter()
    simulate_quantized(qgraph, target, batched)
    q_batch_rate = args.runs / (time.perf_counter() - start)
    same = all(np.array_equal(r.spikes[k], q.spikes[k]) and np.array_equal(e.spikes[k], q.spikes[k])
               for r, e, q in zip(ref_runs, ev_runs, q_runs) for k in q.spikes)
    counters = {k: v / args.runs for k, v in _sum_counters(ev_runs).items()}
    print(f"DodgeNet, T = {STEPS} + {n_drain} drain steps, {EVENTS} events per inference, "
          f"{args.runs} inferences, one thread")
    print(f"spikes per inference (all layers): {counters['spikes']:.0f}; synaptic ops per "
          f"inference: {counters['synaptic_ops']:.0f}; compartment updates: "
          f"{counters['compartment_updates']:.0f}")
    print(f"{len(tables.cores)} cores on {target.name}")
    print(f"reference simulator, events via event map: {ev_rate:8.1f} inf/s ({1e3 / ev_rate:.2f} ms per inference)")
    print(f"reference simulator, dense raster:         {ref_rate:8.1f} inf/s ({1e3 / ref_rate:.2f} ms per inference)")
    print(f"quantized-graph (batch 1): {q_rate:8.1f} inf/s; batched x{args.runs}: {q_batch_rate:.1f} inf/s")
    print(f"reference simulator, events, per CPU second: {cpu_rate(lambda a: simulate_addresses(program, steps, [a]), addresses):8.1f} inf/s "
          f"(machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    loaded_rate = rate_beside_busy_process(lambda a: simulate_addresses(program, steps, [a]), addresses)
    print(f"reference simulator, events, beside a CPU-bound process: {loaded_rate:8.1f} inf/s "
          f"(loaded / quiet = {loaded_rate / ev_rate:.2f}; paper's Kapoho Bay "
          f"{target.measured.inferences_per_s:g} inf/s: {loaded_rate / target.measured.inferences_per_s:.2f}x)")
    host_after = busy_loop_seconds()
    print(f"host speed: the busy loop took {host_before:.2f} s before and {host_after:.2f} s "
          f"after the rates (about 1.5 s on a quiet 2-core VM: a larger figure means a slower "
          f"host, and the rates above are slower with it)")
    print(f"ratio reference (events) / quantized (batch 1): {ev_rate / q_rate:.2f}; "
          f"paper's Kapoho Bay: {target.measured.inferences_per_s:g} inf/s "
          f"(reference / paper = {ev_rate / target.measured.inferences_per_s:.2f}); bit-exact: {same}")
    if args.profile:
        profiler = cProfile.Profile()
        profiler.runcall(lambda: [simulate_addresses(program, steps, [a]) for a in addresses])
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(12)
        print_kernel_breakdown(program, ev_runs[0], addresses[0], steps)


def rate_beside_busy_process(fn, inputs) -> float:
    """``rate(fn, inputs)`` while a second process spins on a CPU core (started and stopped here)."""
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.5)  # let it reach full speed
        return rate(fn, inputs)[0]
    finally:
        busy.kill()
        busy.wait()


def print_kernel_breakdown(program, run, address, steps: int) -> None:
    """Replay one inference's messages through the delivery kernel alone (axons whose list is
    one run, and the others, apart; each event arrives once), and attribute the rest of one inference's time
    to the compartment updates, message gathering and the Python around the kernel."""
    from snncompiler.sim import reference_kernel as kernel
    net, routes = program.net, program.event_routes
    step, source = address[0] + 1, address[1]  # an event at step t arrives at t + 1
    comp = np.concatenate([program.layer_compartments[i][np.nonzero(s[:, 0])[1]]
                           for i, s in enumerate(run.spikes.values())])
    when = np.concatenate([np.nonzero(s[:, 0])[0] + 1 for s in run.spikes.values()])
    messages = []
    for t in range(1, steps):
        axons = [routes.axon[routes.ptr[a]:routes.ptr[a + 1]] for a in source[step == t]]
        axons += [net.out_axon[net.out_ptr[c]:net.out_ptr[c + 1]] for c in comp[when == t]]
        messages.append(np.concatenate(axons + [np.zeros(0, np.int64)]))
    (_, _, q, _, hit), pending = kernel.initial_state(net)
    core_step = np.zeros((len(program.tables.cores), 2), np.int64)
    dense = net.axon_table[:, kernel.AXON_RUN_HI] <= net.axon_table[:, kernel.AXON_RUN_LO]

    def replay(select) -> float:
        chosen = [m[select(m)] for m in messages]
        start = time.perf_counter()
        for m in chosen:
            kernel.deliver(m.size, m, np.ones(m.size, np.int64), net, q, hit, pending, core_step, 0)
        return time.perf_counter() - start

    replay(lambda m: dense[m])
    total_s = min(_inference_seconds(program, address, steps) for _ in range(3))
    parts = {"one-run lists": min(replay(lambda m: dense[m]) for _ in range(3)),
             "lists of several runs": min(replay(lambda m: ~dense[m]) for _ in range(3))}
    for label, seconds in parts.items():
        print(f"  delivery, {label}: {seconds * 1e3:.2f} ms")
    print(f"  the rest (compartment updates, message gathering, Python): "
          f"{(total_s - sum(parts.values())) * 1e3:.2f} ms of {total_s * 1e3:.2f} ms per inference")


def _inference_seconds(program, address, steps: int) -> float:
    start = time.perf_counter()
    simulate_addresses(program, steps, [address])
    return time.perf_counter() - start


def _addresses(x: np.ndarray, input_shape) -> tuple[np.ndarray, np.ndarray]:
    """``(step, address)`` of a one-sample raster ``[T, 1, n]`` (paper Eq. 3)."""
    step, p, y, col = np.nonzero(x[:, 0].reshape(x.shape[0], *input_shape))
    return step, input_address(col, y, p, input_shape[1])


def _sum_counters(runs) -> dict[str, int]:
    total: dict[str, int] = {}
    for run in runs:
        for key, value in run.counters.items():
            total[key] = total.get(key, 0) + value
    return total


if __name__ == "__main__":
    main()

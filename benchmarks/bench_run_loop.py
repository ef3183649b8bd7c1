"""Decision latency of the robot loop (``snnc run``) on a real recording, real time and 2x.

    .venv/bin/python benchmarks/bench_run_loop.py [--window-ms 100] [--recording PATH]

Compiles the shipped DodgeNet (``models/dodgenet.yaml``: the trained weights beside the
definition, Kapoho Bay) into a temporary folder, then replays ``../shared/data/
davis346_cars.aedat4`` (2.36 s, 78,830 events, DAVIS346 resized to 128x128) through
:func:`snncompiler.runtime.run_loop`:

- the work left when a window closes (its last step, the drain steps, the action), wall and
  CPU time, fed synchronously window by window;
- as fast as it goes (``--speed 0``): windows per second and CPU time per window, i.e. the
  share of one CPU that real time needs;
- at real-time pace (``--speed 1``) and at ``--speed 2``, the queue bounded at two windows
  as in ``snnc run``: per window, the decision latency after the window closes (target
  <= 10 ms) and after its last event, median and p99, and whether the loop keeps up (no
  step dropped, p99 within the target).

Baseline, in the same process: the whole-window path of ``snnc simulate --window-ms``
(:func:`simulate_addresses` over the read, cut and binned windows) per window: what a loop
that simulates each window after it closes would add to every decision. The loop's
actions are checked equal to the baseline's. Wall-clock figures stretch with the machine's
load (printed); CPU figures much less so.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

from snncompiler.artifact import load  # noqa: E402
from snncompiler.cli import main  # noqa: E402
from snncompiler.sim.inputs import read_input, run_input  # noqa: E402
from snncompiler.dodging.actions import window_actions  # noqa: E402
from snncompiler.runtime import RecordingSource, Runtime, run_loop  # noqa: E402
from snncompiler.sim.reference import load_program  # noqa: E402

RECORDING = ROOT.parent / "shared" / "data" / "davis346_cars.aedat4"


def baseline(build, path: Path, window_ms: float) -> tuple[float, float, float, list]:
    """The whole-window simulate path: seconds to read, cut and bin the recording; wall and
    CPU seconds per window to simulate the windows; its actions."""
    program = load_program(build.tables, build.target)
    started = time.perf_counter()
    spikes, from_events = read_input(path, build, window_ms)
    read_s = time.perf_counter() - started
    started, cpu = time.perf_counter(), time.process_time()
    run = run_input(program, spikes, from_events)
    n = spikes.shape[1]
    return (read_s, (time.perf_counter() - started) / n, (time.process_time() - cpu) / n,
            window_actions(run.output_counts(), window_ms))


def decision_cost(build, path: Path, window_ms: float) -> tuple[np.ndarray, np.ndarray]:
    """Per window, wall and CPU ms of what remains after it closes (its last step, the drain
    steps and the action), fed synchronously through :class:`Runtime` (no threads, no pacing)."""
    runtime = Runtime(build, window_ms=window_ms)
    stream = RecordingSource(path, speed=0).stream
    t, window_us, step_us = stream.events["t"], int(window_ms * 1000), runtime.step_us
    n_windows = (int(t[-1]) + 1 - int(t[0])) // window_us
    wall, cpu, lo = [], [], 0
    for end in int(t[0]) + window_us * np.arange(1, n_windows + 1):
        hi = int(np.searchsorted(t, end - step_us))
        runtime.feed(stream.events[lo:hi], stream.width, stream.height, clock_us=end - step_us)
        lo, hi = hi, int(np.searchsorted(t, end))
        w0, c0 = time.perf_counter(), time.thread_time()
        closed = runtime.feed(stream.events[lo:hi], stream.width, stream.height, clock_us=end)
        assert len(closed) == 1
        wall.append(1000 * (time.perf_counter() - w0))
        cpu.append(1000 * (time.thread_time() - c0))
        lo = hi
    return np.array(wall), np.array(cpu)


def replay(build, path: Path, window_ms: float, speed: float):
    """One replay through the loop: (report, actions, wall seconds)."""
    runtime = Runtime(build, window_ms=window_ms)
    source = RecordingSource(path, speed=speed, tick_us=runtime.step_us)
    actions = []
    started = time.perf_counter()
    report = run_loop(source, runtime, lambda r: actions.append(r.action),
                      max_steps=2 * runtime.runner.n_steps,  # as snnc run
                      policy="block" if speed == 0 else "drop-oldest")
    return report, actions, time.perf_counter() - started


def main_bench() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--window-ms", type=float, default=100.0)
    parser.add_argument("--recording", type=Path, default=RECORDING)
    args = parser.parse_args()
    if not args.recording.is_file():
        print(f"{args.recording} is absent (the shared data folder is not mounted)")
        return 2
    folder = Path(tempfile.mkdtemp(prefix="bench_run_loop_"))
    assert main(["compile", "--config", str(ROOT / "models" / "dodgenet.yaml"), "-o",
                 str(folder / "build")]) == 0
    build = load(folder / "build")
    replay(build, args.recording, args.window_ms, 0)  # numba cache / JIT warm-up
    print(f"\nload average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs (wall-clock "
          "figures below stretch with it; CPU figures do not)")
    read_s, per_window_s, cpu_per_window, expected = baseline(build, args.recording, args.window_ms)
    cpu_per_window *= 1000
    print(f"baseline (whole-window simulate path): {1000 * per_window_s:.2f} ms per window "
          f"of {args.window_ms:g} ms ({cpu_per_window:.2f} ms CPU), {len(expected)} windows, "
          f"after {read_s:.2f} s to read, cut and bin the recording")
    wall, cpu = decision_cost(build, args.recording, args.window_ms)
    print(f"work left after a window closes (last step + drain + action): median "
          f"{np.median(wall):.2f} ms, p99 {np.percentile(wall, 99):.2f} ms wall; median "
          f"{np.median(cpu):.2f} ms, p99 {np.percentile(cpu, 99):.2f} ms CPU; "
          f"x{cpu_per_window / np.median(cpu):.0f} less than the baseline's CPU per window")
    cpu0 = time.process_time()
    report, actions, wall = replay(build, args.recording, args.window_ms, 0)
    loop_cpu = 1000 * (time.process_time() - cpu0) / report.n_windows
    print(f"loop as fast as it goes (--speed 0): {report.n_windows / wall:.1f} windows/s "
          f"({1000 * wall / report.n_windows:.2f} ms per window, {loop_cpu:.2f} ms CPU: "
          f"{loop_cpu / args.window_ms:.2f} CPU-s per second of events at real time; x"
          f"{per_window_s * report.n_windows / wall:.2f} the baseline's rate); actions "
          f"{'equal' if actions == expected else 'DIFFER from'} the baseline's")
    for speed in (1.0, 2.0):
        report, actions, wall = replay(build, args.recording, args.window_ms, speed)
        summary = report.as_dict()
        close, last = summary["after_close_ms"], summary["latency_ms"]
        keeps_up = report.dropped_steps == 0 and close["p99"] <= 10
        print(f"--speed {speed:g}: {report.n_windows} windows in {wall:.2f} s; decision after "
              f"the window closes: median {close['median']:.2f} ms, p99 {close['p99']:.2f} ms "
              f"(target <= 10 ms; x{per_window_s * 1000 / close['median']:.1f} sooner than the "
              f"baseline's time per window); after the last event: median {last['median']:.2f} "
              f"ms, p99 {last['p99']:.2f} ms; dropped steps {report.dropped_steps}; "
              f"{'keeps up' if keeps_up else 'does NOT keep up'}; actions "
              f"{'equal' if actions == expected else 'DIFFER from'} the baseline's")
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main_bench())

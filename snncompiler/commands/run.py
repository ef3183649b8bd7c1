"""``snnc run BUILD --source SRC``: the robot loop, events in as they arrive, actions out.

SRC is a recording (AEDAT 4, ROS1 bag, npz/HDF5, ...) replayed at ``--speed`` times real
time (0: as fast as the network runs, nothing dropped), ``udp://HOST:PORT`` (event packets,
see :mod:`snncompiler.runtime.packets`) or ``camera[:NAME]`` (dv-processing). One line per
window of ``--window-ms``: counts, the Eq. 21 action and the decision latency; with
``--serial PORT`` each action also goes to the chassis controller and its acknowledgement
is awaited (:mod:`snncompiler.runtime.chassis`). A summary (latency median and p99, dropped
steps, packet counters) ends the run. A live source runs until ``--duration-s`` or Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import threading

from snncompiler.commands import WINDOW_MS, bounded, count
from snncompiler.dodging.actions import desired_counts
from snncompiler.errors import ConfigError
from snncompiler.runtime import Runtime, WindowResult, open_source, run_loop
from snncompiler.runtime.chassis import ChassisLink


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("run")
    parser.add_argument("build", help="build directory written by snnc compile")
    parser.add_argument("--source", required=True,
                        help="a recording, udp://HOST:PORT, or camera[:NAME]")
    parser.add_argument("--window-ms", type=WINDOW_MS, default=100.0, help="window W (default 100)")
    parser.add_argument("--kep", action="store_true", help="keep only the key events of each window")
    parser.add_argument("--speed", type=bounded(float, 0.0, 1000.0), default=1.0,
                        help="replay speed of a recording (default 1: real time; 0: as fast as possible)")
    parser.add_argument("--topic", help="the event topic of a ROS bag holding several")
    parser.add_argument("--serial", metavar="PORT", help="send each action to the chassis controller")
    parser.add_argument("--duration-s", type=bounded(float, 0.0, 1e7, low_open=True), help="stop a live source after this long")
    parser.add_argument("--queue-steps", type=count(1 << 20),
                        help="bound of the step queue, oldest steps dropped when full "
                             "(default: two windows)")
    parser.add_argument("--format", choices=("text", "jsonl"), default="text",
                        help="one human-readable line per window (text) or one JSON object (jsonl)")
    parser.set_defaults(func=run)


def _text_line(result: WindowResult) -> str:
    action = result.action
    if action is None:
        decided = "no action (not a two-channel network)"
    elif action["approach"] is None:
        decided = "no decision: stay"
    else:
        speed = "" if action["speed"] is None else f" at speed {action['speed']:.2f}"
        decided = f"object from {action['approach']}, dodge {action['direction']}{speed}"
    since = "" if result.latency_ms is None else f", {result.latency_ms:.1f} ms after its last event"
    return (f"window {result.window} [{result.start_us}, {result.end_us}) us: {result.n_events} "
            f"events, output spikes {list(result.counts)} -> {decided}; decided "
            f"{result.after_close_ms:.1f} ms after the window closed{since}")


def _open_chassis(port: str, runtime: Runtime, window_ms: float) -> ChassisLink:
    desired_counts(window_ms)  # the speed of Eq. 21 needs Table 3's N_DT for the window
    if runtime.runner.session.n_outputs != 2:
        raise ConfigError(f"--serial: the build has {runtime.runner.session.n_outputs} outputs; "
                          "only the two-channel dodging network gives a dodge action")
    return ChassisLink(port)


def run(args: argparse.Namespace) -> int:
    runtime = Runtime(args.build, window_ms=args.window_ms, kep=args.kep)
    source = open_source(args.source, speed=args.speed, tick_us=runtime.step_us, topic=args.topic)
    chassis = _open_chassis(args.serial, runtime, args.window_ms) if args.serial else None
    stop = threading.Event()
    timer = threading.Timer(args.duration_s or 0.0, stop.set)
    timer.daemon = True
    if args.duration_s is not None:
        timer.start()

    def on_window(result: WindowResult) -> None:
        data = result.as_dict()
        if chassis is not None:
            data["serial_ms"] = chassis.send(result.action["direction"], result.action["speed"])
        print(json.dumps(data, sort_keys=True) if args.format == "jsonl" else _text_line(result),
              flush=True)

    try:
        report = run_loop(source, runtime, on_window, stop=stop,
                          max_steps=args.queue_steps or 2 * runtime.runner.n_steps,
                          policy="block" if args.speed == 0 else "drop-oldest")
    finally:
        timer.cancel()
        if chassis is not None:
            chassis.close()
    summary = report.as_dict()
    if args.format == "jsonl":
        print(json.dumps({"summary": summary}, sort_keys=True))
        return 0
    lat, close = summary["latency_ms"], summary["after_close_ms"]
    print(f"{summary['windows']} windows; decision after the window closed: " +
          ("-" if close is None else f"median {close['median']:.2f} ms, p99 {close['p99']:.2f} ms") +
          "; after the last event: " +
          ("-" if lat is None else f"median {lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms"))
    print(f"dropped steps {summary['dropped_steps']} ({summary['dropped_events']} events), late "
          f"events {summary['late_events']}; source: " +
          ", ".join(f"{k} {v}" for k, v in summary["source"].items()))
    return 0

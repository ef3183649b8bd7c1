"""The robot loop: a build, a source, a bounded queue, one action per window.

:class:`Runtime` is the loop without threads, for a caller that has the events itself (a
ROS node's callback, a notebook): :meth:`Runtime.feed` takes an array of events and returns
the actions of the windows they close. :func:`run_loop` adds a source thread and the
bounded :class:`~snncompiler.runtime.queue.StepQueue`: the source closes steps at its own
pace (:mod:`snncompiler.runtime.assemble`), the caller's thread runs them through the
network (:mod:`snncompiler.runtime.windows`) and hands each window's result to
``on_window`` as soon as it is decided. Neither imports torch or matplotlib.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from snncompiler.artifact import Build, load
from snncompiler.events.types import EVENT_DTYPE, make_events
from snncompiler.runtime.assemble import EventBatch, Step, StepAssembler
from snncompiler.runtime.queue import END, StepQueue
from snncompiler.runtime.windows import WindowResult, WindowRunner
from snncompiler.sim.reference import load_program
from snncompiler.sim.session import ReferenceSession

#: The thread switch interval while a loop runs (:func:`run_loop`).
SWITCH_INTERVAL_S = 0.0005


class Runtime:
    """A build's network fed with events, one window's action at a time.

    Parameters
    ----------
    build
        A loaded build (:func:`snncompiler.artifact.load`) or its directory.
    window_ms
        The window ``W``; its action comes when the source's clock passes its end.
    kep
        Reduce each window to its key events (paper III-B) first.
    """

    def __init__(self, build: Build | str | Path, window_ms: float = 100.0, kep: bool = False):
        self.build = build if isinstance(build, Build) else load(build)
        time_options = self.build.manifest.recipe.time
        _, height, width = self.build.tables.input_shape
        self.step_us = time_options.step_us
        program = load_program(self.build.tables, self.build.target)
        self.runner = WindowRunner(ReferenceSession(program), window_ms, self.step_us,
                                   time_options.drain_steps_for(self.build.tables.latency_steps()),
                                   kep)
        self.assembler = StepAssembler(width, height, self.step_us)

    def process(self, step: Step) -> list[WindowResult]:
        """Run one closed step; the windows it ends."""
        self.runner.t0_us = self.assembler.t0_us
        return self.runner.feed(step)

    def feed(self, events, width: int, height: int, clock_us: int | None = None) -> list[WindowResult]:
        """Take sensor events (a structured array with fields ``t x y p``, t in us, or a
        dict of those columns) in time order; returns the windows closed by ``clock_us``
        (default: the last event's time, i.e. no earlier event will come)."""
        events = _as_events(events)
        if clock_us is None and len(events):
            clock_us = int(events["t"].max())
        now = time.perf_counter()
        steps = self.assembler.add(EventBatch(events, width, height, now, clock_us, now))
        return [result for step in steps for result in self.process(step)]

    def finish(self) -> list[WindowResult]:
        """The events have ended: the windows that end by the last event + 1 us."""
        steps = self.assembler.finish(time.perf_counter())
        return [result for step in steps for result in self.process(step)]


def _as_events(events) -> np.ndarray:
    if isinstance(events, np.ndarray) and events.dtype.names:
        return events if events.dtype == EVENT_DTYPE else make_events(
            events["t"], events["x"], events["y"], events["p"])
    if not len(events["t"]):
        return np.empty(0, EVENT_DTYPE)
    return make_events(*(np.asarray(events[k]) for k in ("t", "x", "y", "p")))


@dataclass
class LoopReport:
    """What a finished loop counted: windows, the source's counters, overload and late
    events, and the decision latencies (ms) of the windows."""

    n_windows: int
    source: dict
    dropped_steps: int
    dropped_events: int
    late_events: int
    latency_ms: list[float]
    after_close_ms: list[float]

    def as_dict(self) -> dict:
        def summary(values):
            if not values:
                return None
            return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99)),
                    "max": float(np.max(values))}
        return {"windows": self.n_windows, "source": dict(self.source),
                "dropped_steps": self.dropped_steps, "dropped_events": self.dropped_events,
                "late_events": self.late_events, "latency_ms": summary(self.latency_ms),
                "after_close_ms": summary(self.after_close_ms)}


def _produce(source, runtime: Runtime, queue: StepQueue, stop: threading.Event,
             failure: list[BaseException]) -> None:
    """The source thread: batches to closed steps into the queue; any error is kept for
    the caller's thread to raise."""
    try:
        for batch in source.batches(stop):
            for step in runtime.assembler.add(batch):
                queue.put(step)
        for step in runtime.assembler.finish(time.perf_counter()):
            queue.put(step)
    except BaseException as exc:  # handed to the consumer, which raises it
        failure.append(exc)
    finally:
        queue.end()


def run_loop(source, runtime: Runtime, on_window: Callable[[WindowResult], None],
             stop: threading.Event | None = None, max_steps: int = 1000,
             policy: str = "drop-oldest") -> LoopReport:
    """Run ``source`` through ``runtime`` until the source ends or ``stop`` is set.

    ``max_steps`` bounds the queue (module docstring of :mod:`snncompiler.runtime.queue`
    for ``policy``). Returns the :class:`LoopReport`. While it runs, the interpreter's
    thread switch interval is at most :data:`SWITCH_INTERVAL_S` (restored after): the
    network's thread holds the GIL while it steps, and the source thread must not wait the
    default 5 ms for it to close a window.
    """
    switch = sys.getswitchinterval()
    sys.setswitchinterval(min(switch, SWITCH_INTERVAL_S))
    try:
        return _run_threads(source, runtime, on_window, stop or threading.Event(), max_steps,
                            policy)
    finally:
        sys.setswitchinterval(switch)


def _run_threads(source, runtime: Runtime, on_window, stop: threading.Event, max_steps: int,
                 policy: str) -> LoopReport:
    """The source thread fills the queue; this thread steps the network and reports."""
    queue, failure = StepQueue(max_steps, policy), []
    thread = threading.Thread(target=_produce, args=(source, runtime, queue, stop, failure),
                              name="snnc-source", daemon=True)
    latency, after_close, n_windows = [], [], 0
    thread.start()
    try:
        while (step := queue.get()) is not END:
            for result in runtime.process(step):
                n_windows += 1
                if result.latency_ms is not None:
                    latency.append(result.latency_ms)
                after_close.append(result.after_close_ms)
                on_window(result)
    finally:
        stop.set()
        queue.end()
        thread.join(timeout=5.0)
    if failure:
        raise failure[0]
    return LoopReport(n_windows, dict(source.counters), queue.dropped_steps, queue.dropped_events,
                      runtime.assembler.late_events, latency, after_close)

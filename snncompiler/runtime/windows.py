r"""Closed steps into the chip network, one window at a time, and the action at its end.

Window ``w`` is the steps ``w T .. (w + 1) T - 1`` (``T = W / \Delta``), i.e. the events of
``[t_0 + w W, t_0 + (w + 1) W)``: the windows of ``snnc simulate --window-ms W``. Each window
is one sample: the network starts it at rest. Without KEP each step enters the network as
soon as it is closed (:class:`~snncompiler.sim.session.ReferenceSession`, one call per
step), so at the window's end only the drain steps (the network's latency: one per layer
plus each layer's longest synaptic delay) are left to run. With KEP the window's events are
needed whole (Eq. 4-7 look at all of them): they are kept, and at the window's end reduced
(seeded with the window index, as ``snnc simulate --kep``), binned and stepped.

At the end of a window: the output counts over its steps and the drain steps, the Eq. 21
action (:func:`snncompiler.dodging.actions.window_actions`), and the latencies from the
arrival of the window's last event, and from the moment the window was known closed, to
the action.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from snncompiler.dodging.actions import window_actions
from snncompiler.errors import ConfigError
from snncompiler.ir.event_map import input_address
from snncompiler.events.kep import extract_key_events
from snncompiler.events.types import EVENT_DTYPE, EventStream
from snncompiler.runtime.assemble import Step
from snncompiler.sim.session import ReferenceSession


@dataclass(frozen=True)
class WindowResult:
    """One window's decision (module docstring); times in microseconds of the source's
    clock, latencies in milliseconds of wall time (None for a window with no event)."""

    window: int
    start_us: int
    end_us: int
    n_events: int
    n_input_spikes: int
    n_key_events: int | None
    counts: tuple[int, ...]
    action: dict | None
    latency_ms: float | None
    after_close_ms: float

    def as_dict(self) -> dict:
        return {"window": self.window, "start_us": self.start_us, "end_us": self.end_us,
                "events": self.n_events, "input_spikes": self.n_input_spikes,
                "key_events": self.n_key_events, "counts": list(self.counts),
                "action": self.action, "latency_ms": self.latency_ms,
                "after_close_ms": self.after_close_ms}


def window_steps(window_ms: float, step_us: int) -> int:
    """``T = W / step``; a window that is not a whole number of steps raises."""
    window_us = int(round(window_ms * 1000))
    if window_ms <= 0 or window_us % step_us:
        raise ConfigError(f"--window-ms {window_ms}: a window must be a positive whole number "
                          f"of the build's {step_us} us steps")
    return window_us // step_us


class WindowRunner:
    """Feeds closed steps to a session and decides at each window's end (module docstring).

    Parameters
    ----------
    session
        The build's stepping session.
    window_ms, step_us, drain_steps
        The window, the build's step and its drain steps.
    kep
        Reduce each window to its key events first.
    """

    def __init__(self, session: ReferenceSession, window_ms: float, step_us: int,
                 drain_steps: int, kep: bool = False):
        self.session, self.window_ms, self.step_us = session, window_ms, step_us
        self.drain_steps, self.kep = drain_steps, kep
        self.n_steps = window_steps(window_ms, step_us)
        _, self._height, self._width = session.program.tables.input_shape
        self.t0_us: int | None = None
        self._begin(0)

    def _begin(self, window: int) -> None:
        self.window, self._next = window, window * self.n_steps
        self.session.reset()
        self._counts = np.zeros(self.session.n_outputs, np.int64)
        self._events: list[np.ndarray] = []
        self._n_input_spikes = self._n_events = 0
        self._last_event_s: float | None = None
        self._closed_s = 0.0

    def feed(self, step: Step) -> list[WindowResult]:
        """Take the next closed step (earlier steps lost to overload are run empty); returns
        the windows it ends."""
        done = []
        while step.index // self.n_steps > self.window:  # steps of this window were dropped
            self._advance_to((self.window + 1) * self.n_steps, step.closed_s)
            done.append(self._decide())
        self._advance_to(step.index, step.closed_s)
        self._take(step)
        if self._next == (self.window + 1) * self.n_steps:
            done.append(self._decide())
        return done

    def _advance_to(self, index: int, closed_s: float) -> None:
        while self._next < index:
            self._take(Step(self._next, np.zeros(0, np.int64), np.empty(0, EVENT_DTYPE), None,
                            closed_s))

    def _take(self, step: Step) -> None:
        if self.kep:
            self._events.append(step.events)
        else:
            self._counts += self.session.step(step.addresses)
            self._n_input_spikes += step.addresses.size
        if step.last_event_s is not None:
            self._last_event_s = step.last_event_s
        self._closed_s = step.closed_s
        self._n_events += len(step.events)
        self._next += 1

    def _run_key_events(self) -> int:
        """KEP over the kept events, then the window's steps; returns the key-event count."""
        events = np.concatenate(self._events)
        if len(events):
            stream = EventStream(events, self._width, self._height)
            events = extract_key_events(stream, seed=self.window)[0].events
        start = self.t0_us + self.window * self.n_steps * self.step_us
        step = (events["t"] - start) // self.step_us
        address = input_address(events["x"], events["y"], events["p"], self._height)
        for k in range(self.n_steps):
            addresses = np.unique(address[step == k])
            self._counts += self.session.step(addresses)
            self._n_input_spikes += addresses.size
        return int(len(events))

    def _decide(self) -> WindowResult:
        n_key = self._run_key_events() if self.kep else None
        self._counts += self.session.drain(self.drain_steps)
        action = window_actions(self._counts[None], self.window_ms)
        now = time.perf_counter()
        start = self.t0_us + self.window * self.n_steps * self.step_us
        result = WindowResult(
            self.window, start, start + self.n_steps * self.step_us, self._n_events,
            self._n_input_spikes, n_key, tuple(self._counts.tolist()),
            None if action is None else action[0],
            None if self._last_event_s is None else 1000 * (now - self._last_event_s),
            1000 * (now - self._closed_s))
        self._begin(self.window + 1)
        return result

r"""From event batches as they arrive to whole 1 ms steps of input addresses.

A source hands over :class:`EventBatch`\ es: sensor events in arrival order, when they
arrived (``arrival_s``, :func:`time.perf_counter` seconds) and the source's *clock*
(``clock_us`` at wall time ``clock_s``): no event earlier than ``clock_us`` is still to
come. The :class:`StepAssembler` resizes the events to the network's input
(:func:`snncompiler.events.resize_events`), numbers time steps from the first event ``t_0``,

.. math:: k = \lfloor (t - t_0) / \Delta \rfloor, \qquad \Delta = \text{step\_us},

and closes step ``k`` once the clock has passed its end, :math:`t_0 + (k + 1) \Delta \le`
``clock_us``, empty steps included (so windows end on time even when the scene is still).
A closed :class:`Step` holds its input addresses (paper Eq. 3), each at most once (the
chip's input axon carries one spike per step, as :func:`snncompiler.events.bin_events`
absorbs a second event in a cell). An event for a step already closed is *late*: counted
and dropped. At the end of a recording the clock is the last event + 1 us, so the steps
closed are those :func:`snncompiler.events.cut_windows` would cut.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from snncompiler.ir.event_map import input_address
from snncompiler.events.prepare import resize_events
from snncompiler.events.types import EVENT_DTYPE, EventStream


@dataclass(frozen=True, eq=False)
class EventBatch:
    """Events (:data:`~snncompiler.events.EVENT_DTYPE`, sensor pixels) of one arrival, and
    the source's clock (module docstring). ``clock_us`` None: the clock has not moved."""

    events: np.ndarray
    width: int
    height: int
    arrival_s: float
    clock_us: int | None = None
    clock_s: float | None = None


@dataclass(frozen=True, eq=False)
class Step:
    """One closed step: index from ``t_0``, its distinct input addresses, its events
    (resized, arrival order), the arrival of its last event (None if empty) and when it
    was known closed."""

    index: int
    addresses: np.ndarray
    events: np.ndarray
    last_event_s: float | None
    closed_s: float


@dataclass
class _OpenStep:
    parts: list[np.ndarray] = field(default_factory=list)
    last_event_s: float = 0.0


class StepAssembler:
    """Events to closed steps (module docstring) for a network input ``(2, height, width)``.

    Attributes
    ----------
    t0_us
        The first event's time (None before it); steps are numbered from it.
    late_events
        Events dropped because their step had already closed.
    """

    def __init__(self, width: int, height: int, step_us: int):
        self.width, self.height, self.step_us = width, height, step_us
        self.t0_us: int | None = None
        self.next_index = 0
        self.late_events = 0
        self._open: dict[int, _OpenStep] = {}
        self.last_event_us: int | None = None

    def add(self, batch: EventBatch) -> list[Step]:
        """Take a batch; returns the steps its clock closes, in order."""
        events = batch.events
        if len(events):
            if self.t0_us is None:
                self.t0_us = int(events["t"][0])
            stream = resize_events(EventStream(events, batch.width, batch.height),
                                   (self.width, self.height))
            self._file(stream.events, batch.arrival_s)
        if batch.clock_us is None:
            return []
        return self.close_until(batch.clock_us, batch.clock_s)

    def _file(self, events: np.ndarray, arrival_s: float) -> None:
        index = (events["t"] - self.t0_us) // self.step_us
        late = index < self.next_index
        self.late_events += int(late.sum())
        events, index = events[~late], index[~late]
        if not len(events):
            return
        last = int(events["t"].max())
        self.last_event_us = last if self.last_event_us is None else max(self.last_event_us, last)
        if index[0] == index[-1] and (index == index[0]).all():  # one step: most batches
            parts = [(int(index[0]), events)]
        else:
            order = np.argsort(index, kind="stable")
            steps, starts = np.unique(index[order], return_index=True)
            parts = zip(steps.tolist(), np.split(events[order], starts[1:]))
        for k, part in parts:
            step = self._open.setdefault(k, _OpenStep())
            step.parts.append(part)
            step.last_event_s = arrival_s

    def close_until(self, clock_us: int, clock_s: float) -> list[Step]:
        """Close every step whose end is at or before ``clock_us``."""
        if self.t0_us is None:
            return []
        end = (clock_us - self.t0_us) // self.step_us
        closed = []
        for k in range(self.next_index, max(end, self.next_index)):
            step = self._open.pop(k, None)
            events = np.concatenate(step.parts) if step else np.empty(0, EVENT_DTYPE)
            address = np.unique(input_address(events["x"], events["y"], events["p"], self.height))
            closed.append(Step(k, address, events, step.last_event_s if step else None, clock_s))
        self.next_index = max(end, self.next_index)
        return closed

    def finish(self, clock_s: float) -> list[Step]:
        """The source has ended: close the steps up to its last event + 1 us."""
        if self.last_event_us is None:
            return []
        return self.close_until(self.last_event_us + 1, clock_s)

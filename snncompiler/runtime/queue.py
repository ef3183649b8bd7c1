"""The bounded queue between a source and the network, with its overload policy.

A source does not wait for the network: when it produces closed steps faster than the
network runs them, the queue is full and the policy decides. ``"drop-oldest"`` (the default,
for live sources and paced replays) removes the oldest whole step to make room and counts
it and its events: the network then runs that step without input, so windows stay aligned
to the source's clock and the decision for the newest events is never late because of old
ones. ``"block"`` makes the source wait (for replays as fast as possible, where nothing may be
lost). Memory is bounded by ``max_steps`` steps either way.
"""

from __future__ import annotations

import threading
from collections import deque

from snncompiler.errors import ConfigError
from snncompiler.runtime.assemble import Step

POLICIES = ("drop-oldest", "block")
#: Returned by :meth:`StepQueue.get` once the source has ended and the queue is empty.
END = None


class StepQueue:
    """A FIFO of at most ``max_steps`` closed steps (module docstring)."""

    def __init__(self, max_steps: int = 1000, policy: str = "drop-oldest"):
        if policy not in POLICIES:
            raise ConfigError(f"overload policy {policy!r} is not one of {POLICIES}")
        if max_steps < 1:
            raise ConfigError(f"a queue of {max_steps} steps holds nothing")
        self.max_steps, self.policy = max_steps, policy
        self.dropped_steps = self.dropped_events = 0
        self._items: deque[Step] = deque()
        self._ended = False
        self._cond = threading.Condition()

    def put(self, step: Step) -> None:
        """Append ``step``; when full, drop the oldest or wait, by the policy."""
        with self._cond:
            while self.policy == "block" and len(self._items) >= self.max_steps and not self._ended:
                self._cond.wait()
            if len(self._items) >= self.max_steps:
                old = self._items.popleft()
                self.dropped_steps += 1
                self.dropped_events += len(old.events)
            self._items.append(step)
            self._cond.notify_all()

    def end(self) -> None:
        """No more steps will come (also releases a blocked :meth:`put`)."""
        with self._cond:
            self._ended = True
            self._cond.notify_all()

    def get(self) -> Step | None:
        """The oldest step, waiting for one; :data:`END` once ended and empty."""
        with self._cond:
            while not self._items and not self._ended:
                self._cond.wait()
            if not self._items:
                return END
            step = self._items.popleft()
            self._cond.notify_all()
            return step

    def __len__(self) -> int:
        return len(self._items)

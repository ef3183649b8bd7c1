r"""Event sources for the loop: a recording replayed in time, a UDP socket, a live camera.

A source's :meth:`batches` runs in the loop's source thread and yields
:class:`~snncompiler.runtime.assemble.EventBatch`\ es until it ends or ``stop`` is set; its
``counters`` say what went wrong on the way (it never raises for a bad packet or a lost
camera, it counts them and goes on).

- :class:`RecordingSource`: any file :func:`snncompiler.events.read_events` reads (AEDAT 4,
  ROS1 bag with ``dvs_msgs`` or evt3 packets, our npz/HDF5, text). The event at ``t`` is
  handed over at wall time :math:`s_0 + (t - t_0) / (10^6 \cdot \text{speed})` in ticks of
  one step of event time, each with the clock at the tick; ``speed = 0`` replays as fast
  as the consumer takes it.
- :class:`UdpSource`: datagrams of :mod:`snncompiler.runtime.packets`. The sender's clock is
  tied to ours at the first event (:math:`t_{ref}` at :math:`s_{ref}`), and the clock
  reads :math:`t_{ref} + 10^6 (s - s_{ref}) - \text{slack}`: a step closes ``slack_ms``
  after its end, so a packet reordered by less than that still counts.
- :class:`CameraSource`: a camera through dv-processing (the optional ``camera`` extra),
  reopened when it disconnects; the clock is tied as for UDP.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import numpy as np

from snncompiler.errors import SourceError
from snncompiler.events.readers import read_events
from snncompiler.events.types import EVENT_DTYPE, make_events
from snncompiler.runtime.assemble import EventBatch
from snncompiler.runtime.packets import MalformedPacket, decode_packet, sequence_delta

_NO_EVENTS = np.empty(0, EVENT_DTYPE)


class RecordingSource:
    """A recording replayed at ``speed`` times real time (module docstring)."""

    def __init__(self, path, speed: float = 1.0, tick_us: int = 1000, topic: str | None = None):
        if speed < 0:
            raise SourceError(f"--speed {speed}: a replay speed must be positive (0: as fast "
                              "as the network runs)")
        self.stream = read_events(path, topic=topic)
        self.speed, self.tick_us = speed, tick_us
        self.counters: dict[str, int] = {"events": len(self.stream)}

    def batches(self, stop: threading.Event) -> Iterator[EventBatch]:
        t = np.ascontiguousarray(self.stream.events["t"])  # a field view: searchsorted would copy it
        if not len(t):
            return
        t0, end, start = int(t[0]), int(t[-1]) + 1, time.perf_counter()
        lo, clock = 0, t0
        while clock < end and not stop.is_set():
            clock = min(self._next_clock(clock, t0, start), end)
            hi = int(np.searchsorted(t, clock))
            now = time.perf_counter()
            last = int(t[hi - 1]) if hi > lo else None
            yield EventBatch(self.stream.events[lo:hi], self.stream.width, self.stream.height,
                             self._wall(last, t0, start, now), clock,
                             self._wall(clock, t0, start, now))
            lo = hi

    def _wall(self, t_us: int | None, t0: int, start: float, now: float) -> float:
        """When event time ``t_us`` is due on the wall clock (``now`` for None, or when
        replaying as fast as possible)."""
        if t_us is None or not self.speed:
            return now
        return start + (t_us - t0) / (1e6 * self.speed)

    def _next_clock(self, clock: int, t0: int, start: float) -> int:
        """The next tick after ``clock``; at pace, waited for, or every tick already due when
        the replay is late (one batch then catches up, instead of one per tick)."""
        tick = clock - (clock - t0) % self.tick_us + self.tick_us
        if not self.speed:
            return tick
        delay = self._wall(tick, t0, start, 0.0) - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
            return tick
        due = int((time.perf_counter() - start) * 1e6 * self.speed)
        return max(tick, t0 + due - due % self.tick_us)


class _TiedClock:
    """The sender's clock tied to ours at its first event, read ``slack_us`` behind."""

    def __init__(self, slack_us: int):
        self.slack_us = slack_us
        self.ref: tuple[int, float] | None = None

    def tie(self, events: np.ndarray, now: float) -> None:
        if self.ref is None and len(events):
            self.ref = (int(events["t"][0]), now)

    def read(self, now: float) -> int | None:
        if self.ref is None:
            return None
        return self.ref[0] + int(1e6 * (now - self.ref[1])) - self.slack_us


class UdpSource:
    """Event packets on a UDP socket (module docstring). Counters: ``packets``,
    ``malformed_packets``, ``sequence_gaps`` (jumps forward), ``missing_packets`` (the
    sequence numbers jumped over), ``reordered_packets`` (older than one already seen)."""

    def __init__(self, host: str, port: int, slack_ms: float = 5.0, poll_s: float = 0.0005):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host, port))
        except (OSError, OverflowError) as exc:
            self.sock.close()
            raise SourceError(f"cannot listen for event packets on udp://{host}:{port} ({exc})",
                              ["choose a free port, e.g. udp://127.0.0.1:0 picks one"]) from None
        self.sock.settimeout(poll_s)
        self.address = self.sock.getsockname()
        self.clock = _TiedClock(int(slack_ms * 1000))
        self.counters = {k: 0 for k in ("packets", "malformed_packets", "sequence_gaps",
                                        "missing_packets", "reordered_packets")}
        self._newest: int | None = None

    def _sequence(self, sequence: int) -> None:
        if self._newest is None:
            self._newest = sequence
            return
        delta = sequence_delta(sequence, self._newest)
        if delta <= 0:
            self.counters["reordered_packets"] += 1
            return
        if delta > 1:
            self.counters["sequence_gaps"] += 1
            self.counters["missing_packets"] += delta - 1
        self._newest = sequence

    def _receive(self) -> tuple[np.ndarray, int, int]:
        """One datagram's events (none on a timeout or a malformed datagram)."""
        try:
            data = self.sock.recv(65_535)
        except (TimeoutError, socket.timeout):
            return _NO_EVENTS, 0, 0
        try:
            packet = decode_packet(data)
        except MalformedPacket:
            self.counters["malformed_packets"] += 1
            return _NO_EVENTS, 0, 0
        self.counters["packets"] += 1
        self._sequence(packet.sequence)
        return packet.events, packet.width, packet.height

    def batches(self, stop: threading.Event) -> Iterator[EventBatch]:
        try:
            while not stop.is_set():
                events, width, height = self._receive()
                now = time.perf_counter()
                self.clock.tie(events, now)
                yield EventBatch(events, width, height, now, self.clock.read(now), now)
        finally:
            self.sock.close()


class CameraSource:
    """A live camera through dv-processing (module docstring). Counters: ``disconnects``,
    ``reconnect_failures``."""

    def __init__(self, name: str = "", slack_ms: float = 5.0):
        try:
            import dv_processing
        except ImportError:
            raise SourceError("a live camera needs dv-processing, which is not installed",
                              ["pip install 'snncompiler[camera]'",
                               "or replay a recording: --source rec.aedat4"]) from None
        self._dv, self.name = dv_processing, name
        self.clock = _TiedClock(int(slack_ms * 1000))
        self.counters = {"disconnects": 0, "reconnect_failures": 0}

    def _open(self):
        try:
            return self._dv.io.CameraCapture(self.name)
        except RuntimeError:
            self.counters["reconnect_failures"] += 1
            return None

    def batches(self, stop: threading.Event) -> Iterator[EventBatch]:
        camera = self._open()
        if camera is None:
            raise SourceError(f"no camera {self.name or '(any)'} found by dv-processing",
                              ["plug the camera in, or name it with --source camera:NAME"])
        while not stop.is_set():
            now = time.perf_counter()
            if camera is None or not camera.isRunning():
                self.counters["disconnects"] += camera is not None
                camera = self._open()
                time.sleep(0.1 if camera is None else 0.0)
                yield EventBatch(_NO_EVENTS, 1, 1, now, self.clock.read(now), now)
                continue
            store = camera.getNextEventBatch()
            raw = store.numpy() if store is not None else None
            events = _NO_EVENTS if raw is None else make_events(
                raw["timestamp"], raw["x"], raw["y"], raw["polarity"])
            width, height = camera.getEventResolution()
            self.clock.tie(events, now)
            yield EventBatch(events, int(width), int(height), now, self.clock.read(now), now)
            if raw is None:
                time.sleep(0.0005)


def open_source(spec: str, speed: float = 1.0, tick_us: int = 1000, topic: str | None = None):
    """``udp://HOST:PORT``, ``camera`` or ``camera:NAME``, or a recording's path (``topic``:
    a ROS bag's event topic)."""
    if spec.startswith("udp://"):
        host, _, port = spec[len("udp://"):].rpartition(":")
        if not port.isdigit() or int(port) > 65_535:
            raise SourceError(f"--source {spec}: expected udp://HOST:PORT with a port in 0..65535")
        return UdpSource(host or "127.0.0.1", int(port))
    if spec == "camera" or spec.startswith("camera:"):
        return CameraSource(spec.partition(":")[2])
    return RecordingSource(spec, speed=speed, tick_us=tick_us, topic=topic)

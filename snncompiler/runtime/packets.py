r"""The UDP event packet: a small little-endian format with a sequence number.

One datagram carries a header of 16 bytes and ``n`` events of 13 bytes each:

======  ====  ===========================================================================
offset  size  field
======  ====  ===========================================================================
0       4     magic ``b"SNEV"``
4       1     version, :data:`VERSION` (1)
5       1     reserved, 0
6       2     sensor width (``u16``)
8       2     sensor height (``u16``)
10      2     ``n``, the number of events (``u16``, at most :data:`MAX_EVENTS`)
12      4     sequence number (``u32``): the sender adds 1 per datagram, wrapping at 2^32
16      13 n  events: ``t`` (``u64``, microseconds of the sender's clock), ``x`` (``u16``),
              ``y`` (``u16``), ``p`` (``u8``, 1 = ON)
======  ====  ===========================================================================

A datagram is *malformed* when its magic, version or length is wrong, or an event lies
outside the sensor or has a polarity other than 0 or 1: :func:`decode_packet` raises
:class:`MalformedPacket` and the receiver counts it (it never stops the loop).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from snncompiler.events.types import make_events

MAGIC = b"SNEV"
VERSION = 1
HEADER = struct.Struct("<4sBBHHHI")
EVENT = np.dtype({"names": ["t", "x", "y", "p"], "formats": ["<u8", "<u2", "<u2", "u1"],
                  "offsets": [0, 8, 10, 12], "itemsize": 13})
#: The most events one datagram holds (65,507 bytes of UDP payload).
MAX_EVENTS = (65_507 - HEADER.size) // EVENT.itemsize
SEQUENCE_MOD = 2 ** 32


class MalformedPacket(ValueError):
    """A datagram that is not a valid event packet (counted by the receiver, not raised
    to the user)."""


@dataclass(frozen=True, eq=False)
class EventPacket:
    """One decoded datagram: its sequence number, sensor size and events (EVENT_DTYPE)."""

    sequence: int
    width: int
    height: int
    events: np.ndarray


def encode_packet(sequence: int, width: int, height: int, events: np.ndarray) -> bytes:
    """The datagram for ``events`` (any array with fields t, x, y, p)."""
    if len(events) > MAX_EVENTS:
        raise ValueError(f"{len(events)} events do not fit one datagram (at most {MAX_EVENTS})")
    body = np.empty(len(events), EVENT)
    for name in EVENT.names:
        body[name] = events[name]
    header = HEADER.pack(MAGIC, VERSION, 0, width, height, len(events), sequence % SEQUENCE_MOD)
    return header + body.tobytes()


def decode_packet(data: bytes) -> EventPacket:
    """Parse one datagram (module docstring); raises :class:`MalformedPacket`."""
    if len(data) < HEADER.size:
        raise MalformedPacket(f"{len(data)} bytes: shorter than the {HEADER.size}-byte header")
    magic, version, _, width, height, n, sequence = HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        raise MalformedPacket(f"magic {magic!r} version {version}: not an event packet")
    if len(data) != HEADER.size + n * EVENT.itemsize:
        raise MalformedPacket(f"{len(data)} bytes for {n} events "
                              f"({HEADER.size + n * EVENT.itemsize} expected)")
    raw = np.frombuffer(data, EVENT, n, HEADER.size)
    if n and (raw["x"].max() >= width or raw["y"].max() >= height or raw["p"].max() > 1):
        raise MalformedPacket(f"events outside the {width}x{height} sensor or polarity not 0/1")
    events = make_events(raw["t"].astype(np.int64), raw["x"], raw["y"], raw["p"])
    return EventPacket(int(sequence), int(width), int(height), events)


def sequence_delta(sequence: int, newest: int) -> int:
    """``sequence - newest`` modulo 2^32, in ``-2^31 .. 2^31 - 1`` (wrap-around aware)."""
    return (sequence - newest + SEQUENCE_MOD // 2) % SEQUENCE_MOD - SEQUENCE_MOD // 2

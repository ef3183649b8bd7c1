"""Encodings of events: the chip's address sequence, and the frames the baselines need.

**Address sequence.** Binned spikes ``[T, 2, H, W]`` (see
:func:`snncompiler.events.prepare.bin_events`) become the word stream the embedded x86
cores replay. Each spike ``(step, p, y, x)`` has the input address of paper Eq. 3,
``A = 2 (x H + y) + p``; the build's :class:`~snncompiler.ir.event_map.EventMap` sends ``A``
to its ``(chip, core, axon)`` targets. The sequence is, for each step in order, the words
of that step's spikes (by increasing address, each address's targets in event-map order)
followed by one :data:`TIME_FLAG`. Words are int64:

.. math:: \\text{word} = (chip \\ll 40) \\,|\\, (core \\ll 24) \\,|\\, axon \\ge 0,
          \\qquad \\text{TIME\\_FLAG} = -1

(:data:`AXON_BITS` = 24, :data:`CORE_BITS` = 16, :data:`CHIP_BITS` = 16: field widths of
this file format, far wider than any Loihi register; a value that does not fit raises).
:func:`decode_address_sequence` inverts it.

**Event frame (EF).** Per-pixel event counts per polarity over a window: ``[2, H, W]``.

**Event spike tensor / voxel grid (EST).** ``B`` temporal bins per polarity with bilinear
time weighting: with :math:`t^* = (B - 1)(t - t_0)/(t_1 - t_0)`, an event adds
:math:`\\max(0, 1 - |t^* - b|)` to bin ``b`` (so to the two nearest bins); ``[2, B, H, W]``.
"""

from __future__ import annotations

import numpy as np

from snncompiler.errors import ArtifactError, EventDataError
from snncompiler.ir.event_map import EventMap, input_address
from snncompiler.events.prepare import DEFAULT_STEP_US, bin_events
from snncompiler.events.types import EventStream

AXON_BITS, CORE_BITS, CHIP_BITS = 24, 16, 16
TIME_FLAG = -1
_CORE_SHIFT = AXON_BITS
_CHIP_SHIFT = AXON_BITS + CORE_BITS


def event_addresses(stream: EventStream) -> np.ndarray:
    """Paper Eq. 3 for every event of ``stream``: ``A = 2 (x H + y) + p`` (int64)."""
    ev = stream.events
    return input_address(ev["x"], ev["y"], ev["p"], stream.height)


def _spikes_of(source: np.ndarray | EventStream, step_us: int, start_us: int | None,
               n_steps: int | None) -> np.ndarray:
    if isinstance(source, np.ndarray):
        return source
    t = source.events["t"]
    t0 = (int(t[0]) if len(t) else 0) if start_us is None else int(start_us)
    if n_steps is None:
        n_steps = -(-(int(t[-1]) + 1 - t0) // step_us) if len(t) else 0
    return bin_events(source, n_steps, step_us=step_us, start_us=t0)


def pack_words(chip: np.ndarray, core: np.ndarray, axon: np.ndarray) -> np.ndarray:
    """``(chip << 40) | (core << 24) | axon`` as int64; a field too wide raises."""
    fields = {"chip": (chip, CHIP_BITS), "core": (core, CORE_BITS), "axon": (axon, AXON_BITS)}
    bad = [f"{name} values must lie in 0..{2 ** bits - 1}" for name, (v, bits) in fields.items()
           if len(v) and (np.min(v) < 0 or np.max(v) >= 2 ** bits)]
    if bad:
        raise ArtifactError("the event map holds targets the address-sequence words cannot "
                            "encode", bad + ["the event map is corrupt; rebuild it"])
    return ((np.asarray(chip, np.int64) << _CHIP_SHIFT) | (np.asarray(core, np.int64) << _CORE_SHIFT)
            | np.asarray(axon, np.int64))


def address_sequence(source: np.ndarray | EventStream, event_map: EventMap, *,
                     step_us: int = DEFAULT_STEP_US, start_us: int | None = None,
                     n_steps: int | None = None) -> np.ndarray:
    """The per-step input-axon words and time flags for a build (module docstring).

    Parameters
    ----------
    source
        Binned spikes ``[T, 2, H, W]``, or an :class:`EventStream` binned here with
        ``step_us`` from ``start_us`` (default: its first event) over ``n_steps`` (default:
        up to its last event).
    event_map
        The build's event map; its ``height x width`` must be the spikes' ``H x W``.
    """
    spikes = _spikes_of(source, step_us, start_us, n_steps)
    if spikes.ndim != 4 or spikes.shape[1:] != (2, event_map.height, event_map.width):
        raise EventDataError(f"spikes of shape {spikes.shape} do not fit the event map's input "
                             f"[T, 2, {event_map.height}, {event_map.width}]",
                             ["resize the events to the network's input size first"])
    step, p, y, x = np.nonzero(spikes)
    address = input_address(x, y, p, event_map.height)
    order = np.lexsort((address, step))
    step, address = step[order], address[order]
    counts = event_map.offsets[address + 1] - event_map.offsets[address]
    first = np.cumsum(counts) - counts
    target = np.repeat(event_map.offsets[address] - first, counts) + np.arange(counts.sum())
    words = pack_words(event_map.chip[target], event_map.core[target], event_map.axon[target])
    word_step = np.repeat(step, counts)
    n_steps = spikes.shape[0]
    sequence = np.empty(words.shape[0] + n_steps, np.int64)
    sequence[np.arange(words.shape[0]) + word_step] = words
    per_step = np.bincount(word_step, minlength=n_steps)
    sequence[np.cumsum(per_step) + np.arange(n_steps)] = TIME_FLAG
    return sequence


def decode_address_sequence(sequence: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Split a word sequence into per-step ``(chip, core, axon)`` arrays (inverse of above)."""
    sequence = np.asarray(sequence, np.int64)
    flags = np.flatnonzero(sequence == TIME_FLAG)
    if len(sequence) and (not len(flags) or flags[-1] != len(sequence) - 1):
        raise EventDataError("an address sequence must end with a time flag")
    steps = []
    for lo, hi in zip(np.concatenate(([0], flags[:-1] + 1)), flags):
        words = sequence[lo:hi]
        steps.append((words >> _CHIP_SHIFT, (words >> _CORE_SHIFT) & (2 ** CORE_BITS - 1),
                      words & (2 ** AXON_BITS - 1)))
    return steps


def event_frame(stream: EventStream) -> np.ndarray:
    """EF: per-pixel event counts per polarity, ``[2, H, W]`` int32."""
    ev = stream.events
    flat = (ev["p"].astype(np.int64) * stream.height + ev["y"]) * stream.width + ev["x"]
    counts = np.bincount(flat, minlength=2 * stream.height * stream.width)
    return counts.astype(np.int32).reshape(2, stream.height, stream.width)


def event_spike_tensor(stream: EventStream, n_bins: int, *, start_us: int | None = None,
                       end_us: int | None = None) -> np.ndarray:
    """EST / voxel grid: ``[2, n_bins, H, W]`` float32 with bilinear time weights.

    ``t_0`` = ``start_us`` (default: first event), ``t_1`` = ``end_us`` (default: last
    event); events outside ``[t_0, t_1]`` raise :class:`EventDataError`.
    """
    ev = stream.events
    h, w = stream.height, stream.width
    grid = np.zeros(2 * n_bins * h * w, np.float64)
    if len(ev):
        t0 = int(ev["t"][0]) if start_us is None else int(start_us)
        t1 = int(ev["t"][-1]) if end_us is None else int(end_us)
        if (ev["t"] < t0).any() or (ev["t"] > t1).any():
            raise EventDataError(f"{stream.source or 'events'}: events outside [{t0}, {t1}] us")
        t_star = (n_bins - 1) * (ev["t"] - t0) / max(t1 - t0, 1)
        lower = np.floor(t_star).astype(np.int64)
        pixel = ev["y"].astype(np.int64) * w + ev["x"]
        for b, weight in ((lower, 1.0 - (t_star - lower)), (lower + 1, t_star - lower)):
            inside = b < n_bins
            flat = (ev["p"][inside].astype(np.int64) * n_bins + b[inside]) * h * w + pixel[inside]
            grid += np.bincount(flat, weights=weight[inside], minlength=grid.shape[0])
    return grid.astype(np.float32).reshape(2, n_bins, h, w)

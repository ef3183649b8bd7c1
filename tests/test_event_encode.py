"""Encodings: input addresses, address sequences through an event map, EF and EST."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.errors import ArtifactError, EventDataError
from snncompiler.ir.event_map import EventMap
from snncompiler.events.encode import (TIME_FLAG, address_sequence, decode_address_sequence,
                                       event_addresses, event_frame, event_spike_tensor,
                                       pack_words)
from snncompiler.events.types import EventStream, make_events

H, W = 3, 4


def random_stream(n=200, seed=0, duration_us=5000) -> EventStream:
    rng = np.random.default_rng(seed)
    events = make_events(np.sort(rng.integers(0, duration_us, n)), rng.integers(0, W, n),
                         rng.integers(0, H, n), rng.integers(0, 2, n))
    return EventStream(events, W, H, "test")


def random_event_map(seed=0) -> EventMap:
    """Each address feeds 0..3 random (chip, core, axon) targets."""
    rng = np.random.default_rng(seed)
    n_addresses = 2 * H * W
    counts = rng.integers(0, 4, n_addresses)
    offsets = np.concatenate(([0], np.cumsum(counts)))
    total = int(offsets[-1])
    return EventMap(H, W, offsets, rng.integers(0, 2, total), rng.integers(0, 128, total),
                    rng.integers(0, 4096, total))


def test_event_addresses_follow_eq3():
    stream = random_stream()
    expected = [2 * (int(x) * H + int(y)) + int(p) for x, y, p in
                zip(stream.events["x"], stream.events["y"], stream.events["p"])]
    assert event_addresses(stream).tolist() == expected


def naive_sequence(spikes: np.ndarray, event_map: EventMap) -> list[int]:
    words = []
    for step in range(spikes.shape[0]):
        addresses = sorted(2 * (x * H + y) + p for p in range(2) for y in range(H)
                           for x in range(W) if spikes[step, p, y, x])
        for a in addresses:
            for k in range(event_map.offsets[a], event_map.offsets[a + 1]):
                words.append((int(event_map.chip[k]) << 40) | (int(event_map.core[k]) << 24)
                             | int(event_map.axon[k]))
        words.append(-1)
    return words


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_address_sequence_matches_naive_loop_and_round_trips(seed):
    rng = np.random.default_rng(seed)
    spikes = (rng.random((6, 2, H, W)) < 0.3).astype(np.uint8)
    spikes[2] = 0  # a silent step still gets its time flag
    event_map = random_event_map(seed)
    sequence = address_sequence(spikes, event_map)
    assert sequence.tolist() == naive_sequence(spikes, event_map)
    assert (sequence == TIME_FLAG).sum() == 6
    steps = decode_address_sequence(sequence)
    assert len(steps) == 6 and len(steps[2][0]) == 0
    for step, (chip, core, axon) in enumerate(steps):
        assert pack_words(chip, core, axon).tolist() == [
            w for w in naive_sequence(spikes[step:step + 1], event_map) if w != -1]


def test_address_sequence_from_events_bins_first():
    stream = random_stream(seed=4)
    event_map = random_event_map(4)
    from_events = address_sequence(stream, event_map, step_us=1000, start_us=0, n_steps=5)
    spikes = np.zeros((5, 2, H, W), np.uint8)
    for t, x, y, p in stream.events:
        spikes[t // 1000, p, y, x] = 1
    np.testing.assert_array_equal(from_events, address_sequence(spikes, event_map))


def test_address_sequence_refuses_wrong_size_and_bad_map():
    event_map = random_event_map()
    with pytest.raises(EventDataError, match=r"do not fit the event map's input \[T, 2, 3, 4\]"):
        address_sequence(np.zeros((2, 2, 4, 4), np.uint8), event_map)
    with pytest.raises(ArtifactError, match="axon values must lie in 0..16777215"):
        pack_words(np.array([0]), np.array([0]), np.array([2 ** 24]))
    with pytest.raises(EventDataError, match="end with a time flag"):
        decode_address_sequence(np.array([5, -1, 7]))


def test_event_frame_counts_per_polarity():
    stream = random_stream(seed=5)
    expected = np.zeros((2, H, W), np.int32)
    for _, x, y, p in stream.events:
        expected[p, y, x] += 1
    np.testing.assert_array_equal(event_frame(stream), expected)


def test_event_spike_tensor_bilinear_time_weights():
    stream = random_stream(n=300, seed=6)
    n_bins, t0, t1 = 5, 0, 5000
    expected = np.zeros((2, n_bins, H, W))
    for t, x, y, p in stream.events:
        t_star = (n_bins - 1) * (t - t0) / (t1 - t0)
        for b in range(n_bins):
            expected[p, b, y, x] += max(0.0, 1 - abs(t_star - b))
    got = event_spike_tensor(stream, n_bins, start_us=t0, end_us=t1)
    assert got.shape == (2, n_bins, H, W) and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)
    assert got.sum() == pytest.approx(len(stream), rel=1e-5)  # each event weighs 1 in all
    with pytest.raises(EventDataError, match="outside"):
        event_spike_tensor(stream, n_bins, start_us=100, end_us=t1)

"""The synthetic event camera: threshold crossings, refractory period, noise and lighting."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.errors import ConfigError
from snncompiler.events.synthetic import (LIGHTINGS, SENSOR, PixelArray, background_activity,
                                          render_resized, render_sample)
from snncompiler.events.synthetic_scene import DAVIS346_SIZE


def _run_frames(pixels: PixelArray, frames: list[np.ndarray], frame_us: int) -> list[tuple]:
    """Step every frame over the whole array; events as (t, x, y, p) tuples."""
    box = (0, frames[0].shape[0], 0, frames[0].shape[1])
    out = []
    for k, frame in enumerate(frames, start=1):
        t, x, y, p = pixels.step(frame, box, (k - 1) * frame_us, k * frame_us)
        out += list(zip(t.tolist(), x.tolist(), y.tolist(), p.tolist()))
    return out


def test_ramp_gives_one_event_per_threshold_at_the_crossing_times():
    # Two pixels with thresholds 0.25 and 0.5 (exact in binary), log intensity rising
    # linearly from 0 to 1 over 4 frames of 1000 us: floor(1 / C) ON events each, the k-th
    # when the ramp reaches k C, i.e. at t = k C / 1 * 4000 us.
    thresholds = np.array([[0.25, 0.5]])
    pixels = PixelArray(np.zeros((1, 2)), thresholds, thresholds, refractory_us=0)
    frames = [np.full((1, 2), 0.25 * k) for k in range(1, 5)]
    events = _run_frames(pixels, frames, 1000)
    left = sorted(t for t, x, _, p in events if x == 0 and p == 1)
    right = sorted(t for t, x, _, p in events if x == 1 and p == 1)
    assert len(events) == 4 + 2
    # A crossing exactly at a frame boundary is emitted in the step that reaches it.
    assert left == [1000, 2000, 3000, 4000]
    assert right == [2000, 4000]


def test_falling_ramp_gives_off_events_and_several_per_step():
    # One frame falling by 1.0 with C = 0.125: 8 OFF crossings in one 1000 us step, the k-th
    # at the fraction k/8 of it.
    pixels = PixelArray(np.zeros((1, 1)), np.full((1, 1), 0.125), np.full((1, 1), 0.125), 0)
    events = _run_frames(pixels, [np.full((1, 1), -1.0)], 1000)
    assert [p for *_, p in events] == [0] * 8
    assert [t for t, *_ in events] == [125 * k for k in range(1, 9)]


def test_refractory_period_spaces_events_and_defers_the_rest():
    # A jump of 1.0 in the first step with C = 0.125 (8 crossings at k * 125 us), then flat.
    # Refractory 300 us: event k at max(125 k, t_{k-1} + 300), any pushed past the end of its
    # step waits for the next: 125, 425, 725 | 1025, 1325, 1625, 1925 | 2225.
    pixels = PixelArray(np.zeros((1, 1)), np.full((1, 1), 0.125), np.full((1, 1), 0.125), 300)
    frames = [np.full((1, 1), 1.0)] * 3
    events = _run_frames(pixels, frames, 1000)
    assert [t for t, *_ in events] == [125, 425, 725, 1025, 1325, 1625, 1925, 2225]


def test_events_of_different_pixels_do_not_share_a_refractory_clock():
    pixels = PixelArray(np.zeros((1, 2)), np.full((1, 2), 0.125), np.full((1, 2), 0.125), 300)
    events = _run_frames(pixels, [np.array([[1.0, 0.25]])], 1000)
    right = [t for t, x, *_ in events if x == 1]
    assert right == [500, 1000]   # crossings at 1/2 and 2/2 of the step, 500 us apart


@pytest.mark.parametrize("lux", [15.0, 1200.0])
def test_background_rate_matches_the_documented_formula(lux):
    expected_hz = SENSOR.leak_rate_hz + SENSOR.shot_rate_hz * np.sqrt(SENSOR.reference_lux / lux)
    assert SENSOR.background_rate_hz(lux) == pytest.approx(expected_hz)
    rng = np.random.default_rng(3)
    duration_us, size = 2_000_000, (346, 260)
    t, x, y, p = background_activity(rng, expected_hz, duration_us, size, 0.6)
    mean = expected_hz * size[0] * size[1] * duration_us * 1e-6
    assert abs(t.size - mean) < 5 * np.sqrt(mean)
    assert t.min() >= 0 and t.max() < duration_us and x.max() < 346 and y.max() < 260
    assert abs(p.mean() - 0.6) < 0.02


def test_noise_grows_and_object_events_thin_as_light_falls():
    # Same scenes (same seeds) under 1200 and 15 lux: darker -> more noise, fewer object events.
    counts = {}
    for name in ("indoor_normal", "indoor_low"):
        samples = [render_sample(np.random.default_rng(seed), "ball", 1, LIGHTINGS[name],
                                 scenario="looming") for seed in range(6)]
        counts[name] = (sum(s.n_object_events for s in samples),
                        sum(s.n_noise_events for s in samples))
    ratio = SENSOR.background_rate_hz(15.0) / SENSOR.background_rate_hz(1200.0)
    assert counts["indoor_low"][0] < 0.6 * counts["indoor_normal"][0]
    assert counts["indoor_low"][1] == pytest.approx(ratio * counts["indoor_normal"][1], rel=0.25)


@pytest.mark.parametrize("kind", ["ball", "human"])
def test_looming_sample_is_valid_seeded_and_on_the_approach_side(kind):
    a = render_sample(np.random.default_rng(11), kind, -1, LIGHTINGS["indoor_normal"],
                      scenario="looming")
    b = render_sample(np.random.default_rng(11), kind, -1, LIGHTINGS["indoor_normal"],
                      scenario="looming")
    assert np.array_equal(a.stream.events, b.stream.events)
    ev = a.stream.events
    assert (a.stream.width, a.stream.height) == DAVIS346_SIZE
    assert np.all(np.diff(ev["t"]) >= 0) and ev["t"][0] >= 0 and ev["t"][-1] < 100_000
    assert ev["x"].max() < DAVIS346_SIZE[0] and ev["y"].max() < DAVIS346_SIZE[1]
    assert len(ev) == a.n_object_events + a.n_noise_events and a.label == 0
    # The object (most events, noise is uniform) lies in the left half for "from the left".
    assert np.median(ev["x"]) < DAVIS346_SIZE[0] / 2
    right = render_sample(np.random.default_rng(11), kind, 1, LIGHTINGS["indoor_normal"],
                          scenario="looming")
    assert np.median(right.stream.events["x"]) > DAVIS346_SIZE[0] / 2 and right.label == 1


def test_resized_sample_is_128_by_128():
    sample = render_resized(np.random.default_rng(0), "ball", 1, LIGHTINGS["outdoor_low"])
    assert (sample.stream.width, sample.stream.height) == (128, 128)
    assert sample.stream.events["x"].max() < 128 and sample.stream.events["y"].max() < 128


def test_bad_kind_and_side_are_refused():
    with pytest.raises(ConfigError, match="object kind 'car'"):
        render_sample(np.random.default_rng(0), "car", 1, LIGHTINGS["indoor_normal"])
    with pytest.raises(ConfigError, match="side=0"):
        render_sample(np.random.default_rng(0), "ball", 0, LIGHTINGS["indoor_normal"])

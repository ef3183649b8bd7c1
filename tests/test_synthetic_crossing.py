"""The crossing scenario: label = direction of lateral motion, position independent of it,
flicker and hot pixels at their configured rates, everything seeded."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.dodging.dataset import SET_NAMES, balanced_labels, lateral_speeds
from snncompiler.errors import ConfigError
from snncompiler.events.synthetic import LIGHTINGS, render_resized, render_sample
from snncompiler.events.synthetic_crossing import (ANCHOR_S, CROSSING, CrossingParams,
                                                   crossing_scene, flicker_events,
                                                   hot_pixel_events, random_shake)
from snncompiler.events.synthetic_scene import DAVIS346_SIZE, _project

WIDTH, HEIGHT = DAVIS346_SIZE
FLAT = np.full((HEIGHT, WIDTH), 0.5, np.float32)


def _image_u(obj, t_s: float) -> float:
    return _project(obj.trajectory.position(t_s), DAVIS346_SIZE)[0]


def _ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample Kolmogorov-Smirnov statistic: the largest gap between the two CDFs."""
    grid = np.sort(np.concatenate([a, b]))
    cdf_a = np.searchsorted(np.sort(a), grid, side="right") / a.size
    cdf_b = np.searchsorted(np.sort(b), grid, side="right") / b.size
    return float(np.abs(cdf_a - cdf_b).max())


@pytest.mark.parametrize("kind", ["ball", "human"])
def test_position_at_the_anchor_is_independent_of_the_label(kind):
    # 600 scenes per side on a flat background: the main object's image column at the anchor
    # time must have the same distribution for both labels. KS critical value at alpha = 0.001
    # for n = m = 600 is 1.95 * sqrt(2 / 600) = 0.113; a side-dependent start (as in
    # `looming`) gives ~1.0.
    u = {side: np.array([_image_u(crossing_scene(np.random.default_rng([side + 1, i]), kind, side,
                                                 FLAT).objects[-1], ANCHOR_S)
                         for i in range(600)]) for side in (-1, 1)}
    assert _ks_statistic(u[-1], u[1]) < 0.113
    # ...and it covers the whole width for both: each third of the image holds 25-42%.
    for side in (-1, 1):
        thirds = np.histogram(u[side], bins=3, range=(0, WIDTH))[0] / 600
        assert thirds.min() > 0.25


@pytest.mark.parametrize("kind", ["ball", "human"])
def test_lateral_motion_sign_is_the_label_at_every_instant(kind):
    # From the left (side -1) = moving left to right (u increasing), shake included.
    times = np.linspace(0.0, 0.1, 51)
    for i in range(40):
        for side in (-1, 1):
            obj = crossing_scene(np.random.default_rng([9, i]), kind, side, FLAT).objects[-1]
            u = np.array([_image_u(obj, t) for t in times])
            if kind == "ball":  # balls are faster than the peak shake speed
                assert np.all(np.sign(np.diff(u)) == -side)
            else:  # a slow walker: the net motion over the sample
                assert np.sign(u[-1] - u[0]) == -side


def test_ball_speeds_span_the_papers_slow_and_fast_cases():
    speeds = np.array([abs(crossing_scene(np.random.default_rng([4, i]), "ball", 1,
                                          FLAT).speed_px_s) for i in range(400)])
    at_128 = speeds * 128 / WIDTH
    assert (at_128 * 0.03 < 3).mean() > 0.2      # slow: 1-3 px in 30 ms
    assert (at_128 * 0.1 > 40).mean() > 0.05     # fast: more than 40 px in 100 ms
    assert at_128.min() * 0.03 >= 0.99


def test_shake_stays_below_the_slowest_ball():
    t = np.linspace(0, 0.1, 2001)
    for i in range(200):
        shake = random_shake(np.random.default_rng(i))
        speed = np.abs(np.diff(shake.offset(t), axis=1)).max() / (t[1] - t[0])
        assert speed < CROSSING.ball_speed_px_s[0]
        assert np.abs(shake.offset(t)).max() <= CROSSING.shake_amplitude_px[1] + 1e-12


def test_distractor_appears_at_its_configured_rate():
    n = 1500
    has = sum(len(crossing_scene(np.random.default_rng([2, i]), "ball", 1, FLAT).objects) == 2
              for i in range(n))
    p = CROSSING.distractor_probability
    assert abs(has - p * n) < 4 * np.sqrt(n * p * (1 - p))


def test_flicker_rate_and_100_hz_polarity():
    rate_hz, duration_us = 0.02, 1_000_000
    t, x, y, p = flicker_events(np.random.default_rng(0), FLAT, rate_hz, duration_us)
    expected = rate_hz * WIDTH * HEIGHT * duration_us * 1e-6
    assert abs(t.size - expected) < 5 * np.sqrt(expected)
    assert t.min() >= 0 and t.max() < duration_us and x.max() < WIDTH and y.max() < HEIGHT
    # ON in the brightening half of each 10 ms period, OFF in the dimming half (peaks at
    # 2.5 and 7.5 ms; jitter 0.4 ms, so nearly all fall in their own half).
    phase = t % 10_000
    assert np.mean((phase[p == 1] < 5_000)) > 0.99
    assert np.mean((phase[p == 0] >= 5_000)) > 0.99
    # Bright pixels flicker more: the right half at reflectance 0.9, the left at 0.1.
    split = FLAT.copy()
    split[:, :WIDTH // 2], split[:, WIDTH // 2:] = 0.1, 0.9
    _, x2, _, _ = flicker_events(np.random.default_rng(1), split, rate_hz, duration_us)
    assert (x2 >= WIDTH // 2).mean() == pytest.approx(0.9, abs=0.02)


def test_flicker_only_indoors_and_strongest_in_low_light():
    rates = {name: light.flicker_rate_hz for name, light in LIGHTINGS.items()}
    assert rates["outdoor_normal"] == rates["outdoor_low"] == 0.0
    assert rates["indoor_low"] > 2 * rates["indoor_normal"] > 0
    assert all(x.size == 0 for x in flicker_events(np.random.default_rng(0), FLAT, 0.0, 100_000))


def test_hot_pixels_at_their_configured_rates():
    params = CrossingParams(hot_pixel_fraction=1e-3, hot_pixel_rate_hz=(50.0, 50.0))
    duration_us = 2_000_000
    t, x, y, p = hot_pixel_events(np.random.default_rng(5), DAVIS346_SIZE, duration_us, params)
    pixels, counts = np.unique(y * WIDTH + x, return_counts=True)
    n_expected = 1e-3 * WIDTH * HEIGHT
    assert abs(pixels.size - n_expected) < 4 * np.sqrt(n_expected)
    # Each hot pixel: Poisson(50 Hz * 2 s = 100) events; all of them together within 5 sigma.
    assert abs(counts.sum() - 100 * pixels.size) < 5 * np.sqrt(100 * pixels.size)
    assert t.min() >= 0 and t.max() < duration_us
    # One polarity per hot pixel, ON for about 80% of them.
    first = {}
    for key, pol in zip((y * WIDTH + x).tolist(), p.tolist()):
        assert first.setdefault(key, pol) == pol
    assert np.mean(list(first.values())) == pytest.approx(0.8, abs=0.15)


def test_crossing_sample_is_seeded_and_reproducible():
    a = render_sample(np.random.default_rng(3), "ball", 1, LIGHTINGS["indoor_low"])
    b = render_sample(np.random.default_rng(3), "ball", 1, LIGHTINGS["indoor_low"])
    c = render_sample(np.random.default_rng(4), "ball", 1, LIGHTINGS["indoor_low"])
    assert np.array_equal(a.stream.events, b.stream.events)
    assert not np.array_equal(a.stream.events, c.stream.events)
    ev = a.stream.events
    assert np.all(np.diff(ev["t"]) >= 0) and ev["t"][-1] < 100_000
    assert len(ev) == a.n_object_events + a.n_noise_events


def test_rendered_object_events_drift_with_the_label():
    # The events move left to right for label 0: median x of the last 20 ms minus that of the
    # first 20 ms, lit outdoors (no flicker). Noise, hot pixels, the distractor and the
    # slowest balls (7 px in 80 ms) can hide a drift, so the sign must hold on 90% of samples.
    agree = []
    for i in range(12):
        for side in (-1, 1):
            s = render_sample(np.random.default_rng([6, i]), "ball", side,
                              LIGHTINGS["outdoor_normal"])
            ev = s.stream.events
            early, late = ev[ev["t"] < 20_000], ev[ev["t"] >= 80_000]
            assert len(early) > 30 and len(late) > 30
            agree.append(np.sign(np.median(late["x"]) - np.median(early["x"])) == -side)
    assert np.mean(agree) >= 0.9, agree


def test_unknown_scenario_is_refused():
    with pytest.raises(ConfigError, match="scenario 'spiral'"):
        render_sample(np.random.default_rng(0), "ball", 1, LIGHTINGS["indoor_normal"],
                      scenario="spiral")


def test_lateral_speeds_are_those_the_samples_are_rendered_with():
    """``lateral_speeds`` draws only each sample's scene; the rendered sample (the same
    generator, as ``snnc dataset synth`` seeds it) reports the same speed, whose sign is
    the label's side (positive, left to right, is label 0)."""
    name, n, seed = "ball_indoor_low", 6, 2
    set_index = SET_NAMES.index(name)
    speeds = lateral_speeds(name, n, seed)
    for i, (speed, label) in enumerate(zip(speeds, balanced_labels(n, seed, set_index))):
        side = -1 if label == 0 else 1
        sample = render_resized(np.random.default_rng([seed, set_index, i]), "ball", side,
                                LIGHTINGS["indoor_low"])
        assert sample.speed_px_s == speed and np.sign(speed) == -side
    low, high = CROSSING.ball_speed_px_s
    assert np.all((np.abs(speeds) >= low * 0.99) & (np.abs(speeds) <= high * 1.01))

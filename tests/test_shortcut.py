"""The position-only shortcut check: features by hand, a classifier that can fail, and the
leak it must flag on the looming scenario but not on crossing."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.dodging.dataset import TRAIN_SET, SampleSet, synthesize_set
from snncompiler.dodging.evaluate import window_set
from snncompiler.dodging.shortcut import (FEATURE_NAMES, LEAK_LIMIT, fit_position_classifier,
                                          position_features)
from snncompiler.events.types import make_events


def _set(samples: list[list[tuple[int, int, int]]], labels: list[int]) -> SampleSet:
    """A SampleSet from per-sample lists of (x, y, p) events (t = index)."""
    parts = [make_events(np.arange(len(s)), [e[0] for e in s], [e[1] for e in s],
                         [e[2] for e in s]) for s in samples]
    sizes = np.array([len(p) for p in parts])
    n = len(samples)
    return SampleSet("toy", np.concatenate(parts), np.concatenate([[0], np.cumsum(sizes)]),
                     np.array(labels), np.zeros(n, np.int64), np.zeros(n, np.int64))


def test_features_of_a_hand_built_sample():
    # ON events at x = 10, 20 (y = 4, 8); OFF event at (100, 50); second sample: no OFF events.
    samples = _set([[(10, 4, 1), (20, 8, 1), (100, 50, 0)], [(5, 5, 1)]], [0, 1])
    f = dict(zip(FEATURE_NAMES, position_features(samples)[0]))
    assert (f["mean_x_on"], f["mean_y_on"], f["std_x_on"], f["std_y_on"]) == (15, 6, 5, 2)
    assert (f["mean_x_off"], f["mean_y_off"], f["std_x_off"]) == (100, 50, 0)
    assert f["log_count_on"] == pytest.approx(np.log(3)) and f["log_count_off"] == pytest.approx(np.log(2))
    empty_off = dict(zip(FEATURE_NAMES, position_features(samples)[1]))
    assert (empty_off["mean_x_off"], empty_off["mean_y_off"], empty_off["log_count_off"]) == (64, 64, 0)


def test_classifier_reads_position_when_position_is_the_label():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 2, 200)
    samples = _set([[(int(rng.integers(0, 60) + 64 * lab), int(rng.integers(0, 128)), 1)
                     for _ in range(20)] for lab in labels], labels.tolist())
    assert fit_position_classifier(samples).accuracy(samples) == 1.0


def test_classifier_is_at_chance_when_position_says_nothing():
    rng = np.random.default_rng(1)
    make = lambda n: _set([[(int(rng.integers(0, 128)), int(rng.integers(0, 128)),  # noqa: E731
                            int(rng.integers(0, 2))) for _ in range(20)] for _ in range(n)],
                          rng.integers(0, 2, n).tolist())
    train, test = make(300), make(300)
    assert abs(fit_position_classifier(train).accuracy(test) - 0.5) < 0.1


def test_looming_leaks_position_and_crossing_does_not():
    # Fitted on 40 training samples, scored on 40 held-out test samples at W = 100.
    def score(scenario: str) -> float:
        train = window_set(synthesize_set(TRAIN_SET, 40, 3, scenario=scenario), 100, False)
        test = window_set(synthesize_set("ball_indoor_normal", 40, 3, scenario=scenario), 100,
                          False)
        return fit_position_classifier(train).accuracy(test)
    assert score("looming") > 0.9 > LEAK_LIMIT
    assert score("crossing") < 0.75

"""experiments/pooling_ceiling.py: its window tensors hold exactly the window's events or a
layer's spikes, its augmentation keeps the label's meaning, and its classifier cannot read
position."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import torch

from conftest import ROOT
from snncompiler.dodging.dataset import SAMPLE_MS, synthesize_set
from snncompiler.dodging.evaluate import DEFINITION, shipped_weights
from snncompiler.dodging.train import batch_input, drain_steps
from snncompiler.frontends.model_files import load_model
from snncompiler.nn import CubaLIF

spec = importlib.util.spec_from_file_location("pooling_ceiling",
                                              ROOT / "experiments" / "pooling_ceiling.py")
pooling_ceiling = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pooling_ceiling)


@pytest.fixture(scope="module")
def samples():
    return synthesize_set("ball_indoor_normal", 3, seed=5)


@pytest.mark.parametrize("pooled", [True, False])
def test_each_event_of_the_window_is_counted_once_in_its_voxel(samples, pooled):
    window_ms, bins = 30, 10
    counts = np.expm1(pooling_ceiling.Windows.from_events(samples, window_ms, bins, pooled)
                      .tensor([2, 0]).numpy()).round().astype(np.int64)
    size = 4 if pooled else 1
    for row, index in enumerate([2, 0]):
        ev = samples.events[samples.offsets[index]:samples.offsets[index + 1]]
        ev = ev[ev["t"] >= (SAMPLE_MS - window_ms) * 1000]
        expected = np.zeros_like(counts[row])
        b = ((ev["t"] - (SAMPLE_MS - window_ms) * 1000) * bins // (window_ms * 1000)).astype(int)
        np.add.at(expected, (ev["p"].astype(int), b, ev["y"] // size, ev["x"] // size), 1)
        assert len(ev) > 0 and np.array_equal(counts[row], expected)


def test_mirroring_flips_the_label_and_swapping_polarity_keeps_it():
    x = torch.rand(64, 2, 3, 8, 8)
    y = torch.randint(0, 2, (64,))
    out, label = pooling_ceiling.augment(x, y, torch.Generator().manual_seed(0))
    for i in range(64):
        mirrored = not torch.equal(out[i], x[i]) and not torch.equal(out[i], x[i].flip(0))
        assert label[i] == (1 - y[i] if mirrored else y[i])
        candidates = [x[i], x[i].flip(0), x[i].flip(-1), x[i].flip(0).flip(-1)]
        assert any(torch.equal(out[i], c) for c in candidates)


@pytest.mark.parametrize("pooled", [True, False])
def test_the_classifier_gives_a_shifted_lone_blob_nearly_the_same_answer(pooled):
    """Translation invariance away from the borders: the global pools see no position."""
    torch.manual_seed(0)
    model = pooling_ceiling.Classifier(pooled, bins=4).eval()
    scale = 1 if pooled else 4  # input pixels per pooled pixel
    # An image twice the data's (the classifier takes any size) and a blob in its middle, so
    # that no layer's zero padding sees it, moved by a multiple of the max pools' stride 4.
    x = torch.zeros(2, 2, 4, 64 * scale, 64 * scale)
    x[0, :, :, 28 * scale:30 * scale, 28 * scale:30 * scale] = torch.rand(2, 4, 2 * scale, 2 * scale)
    step = 4 * scale
    x[1] = x[0].roll((step, step), dims=(-2, -1))
    with torch.no_grad():
        logits = model(x)
    assert torch.allclose(logits[0], logits[1], atol=1e-5)


@pytest.mark.parametrize("layer, depth, channels", [("pool1", 1, 2), ("conv1", 2, 16)])
def test_each_spike_of_a_layer_is_counted_once_in_its_bin(samples, layer, depth, channels):
    """A layer's spikes, step by step, land in the bin of the input step they answer."""
    window_ms, bins = 30, 10
    windows = pooling_ceiling.Windows.from_layer_spikes(samples, window_ms, bins, layer)
    counts = np.expm1(windows.tensor([1, 2]).numpy()).round().astype(np.int64)
    model = load_model(DEFINITION, weights=shipped_weights(window_ms)).module
    prefix = pooling_ceiling.layer_prefix(model, layer)
    assert sum(isinstance(m, CubaLIF) for m in prefix) == depth
    n_drain = drain_steps(model)
    with torch.no_grad():
        spikes = prefix(batch_input(samples, np.array([1, 2]), window_ms, n_drain)).numpy()
    assert windows.channels == channels and counts.shape[1] == channels
    per_step = spikes.sum(axis=(2, 3, 4))  # [steps, samples]
    expected = np.zeros((2, bins), np.int64)
    for s in range(spikes.shape[0]):
        expected[:, min(max(s - depth, 0) * bins // window_ms, bins - 1)] += per_step[s].astype(np.int64)
    assert expected.sum() > 0 and np.array_equal(counts.sum(axis=(1, 3, 4)), expected)

"""experiments/global_readout.py: its totals are each layer's spikes over the whole run, and its
readout decides what a linear function of the totals can decide, and no more."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
import torch

from conftest import ROOT
from snncompiler.dodging.dataset import synthesize_set
from snncompiler.dodging.evaluate import DEFINITION, shipped_weights
from snncompiler.dodging.motion_init import initialise_motion
from snncompiler.dodging.train import batch_input, drain_steps, output_counts
from snncompiler.frontends.model_files import load_model

spec = importlib.util.spec_from_file_location("global_readout", ROOT / "experiments" / "global_readout.py")
global_readout = importlib.util.module_from_spec(spec)
spec.loader.exec_module(global_readout)


@pytest.fixture(scope="module")
def run():
    samples = synthesize_set("ball_indoor_normal", 3, seed=5)
    model = load_model(DEFINITION, weights=shipped_weights(30)).module
    return model, samples, global_readout.layer_totals(model, samples, 30, batch=2)


def test_every_spiking_layer_is_summed_per_channel_in_layer_order(run):
    _, _, totals = run
    layers = ("pool1", "conv1", "pool2", "conv2", "pool3", "fc1", "fc2")
    assert list(totals) == [f"{name}_lif" for name in layers]
    channels = [t.shape[1] for t in totals.values()]
    assert channels == [2, 16, 16, 32, 32, 512, 2] and all(len(t) == 3 for t in totals.values())
    assert all(t.dtype == np.int64 and t.min() >= 0 for t in totals.values())


def test_the_totals_are_the_layer_spikes_over_window_and_drain(run):
    model, samples, totals = run
    assert np.array_equal(totals["fc2_lif"], output_counts(model, samples, 30))
    prefix = torch.nn.Sequential(model.pool1, model.pool1_lif, model.conv1, model.conv1_lif)
    with torch.no_grad():
        spikes = prefix(batch_input(samples, np.arange(3), 30, drain_steps(model)))
    assert totals["conv1_lif"].sum() > 0
    assert np.array_equal(totals["conv1_lif"], spikes.sum(dim=(0, 3, 4)).long().numpy())


def test_the_readout_decides_a_linear_rule_and_not_noise():
    gen = np.random.default_rng(0)
    totals = gen.poisson(20, size=(800, 4))
    rule = (totals[:, 0] < totals[:, 1]).astype(np.int64)       # a function of two channels
    readout = global_readout.TotalsReadout(totals[:600], rule[:600])
    assert readout.accuracy(totals[600:], rule[600:]) > 0.9
    noise = gen.integers(0, 2, size=800)                          # labels the totals do not hold
    readout = global_readout.TotalsReadout(totals[:600], noise[:600])
    assert abs(readout.accuracy(totals[600:], noise[600:]) - 0.5) < 0.1


def test_the_pathway_sign_reads_the_channels_the_motion_start_wires(run):
    _, samples, totals = run
    model = initialise_motion(load_model(DEFINITION).module)
    rightward = global_readout.rightward_channels
    conv2_from_rightward = model.conv2.weight.detach()[:, 0::2].sum(dim=(1, 2, 3)) > 0
    assert np.array_equal(rightward("conv2_lif", 32), conv2_from_rightward.numpy())
    assert np.array_equal(rightward("fc1_lif", 512), (model.fc2.weight.detach()[0] > 0).numpy())
    inhibited_from_the_right = model.conv1.weight.detach()[:, :, :, 2].sum(dim=(1, 2)) < 0
    assert np.array_equal(rightward("conv1_lif", 16), inhibited_from_the_right.numpy())
    assert global_readout.pathway_sign("pool1_lif", totals["pool1_lif"], samples.labels) is None
    counts = totals["fc2_lif"]
    decided = np.where(counts[:, 0] > counts[:, 1], 0, np.where(counts[:, 0] < counts[:, 1], 1, -1))
    assert global_readout.pathway_sign("fc2_lif", counts, samples.labels) == float(np.mean(decided == samples.labels))

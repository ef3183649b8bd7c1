"""experiments/delayed_detectors.py: zero delays are the shipped first layer without its delays, the bank is the
mirror-paired detectors, and the delayed layer is the compiler's (``snncompiler.nn.Conv2d``
with delays; that a delay moves a synapse's input exactly that many steps later is
``tests/test_delays.py``'s)."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
import torch

import snncompiler.nn as snn
from conftest import ROOT
from snncompiler.dodging.dataset import synthesize_set
from snncompiler.dodging.evaluate import DEFINITION, shipped_weights
from snncompiler.dodging.motion_init import motion_kernels, set_layer_gain, synapse_layers
from snncompiler.frontends.model_files import load_model

sys.path.insert(0, str(ROOT / "experiments"))  # the script imports global_readout beside it
spec = importlib.util.spec_from_file_location("delayed_detectors",
                                              ROOT / "experiments" / "delayed_detectors.py")
delayed_detectors = importlib.util.module_from_spec(spec)
spec.loader.exec_module(delayed_detectors)


def test_zero_lags_are_the_shipped_first_layer_without_its_delays():
    model = load_model(DEFINITION, weights=shipped_weights(30)).module
    with torch.no_grad():
        model.conv1.delay.zero_()
    weight, delay = delayed_detectors.detector_bank([0] * 8, gain=1.0)
    assert torch.equal(weight, motion_kernels(16, 2, (3, 3))) and not delay.any()
    samples = synthesize_set("ball_indoor_normal", 2, seed=5)
    pool1 = delayed_detectors.first_pool_spikes(model, samples, 30, longest_lag=0)
    g1 = delayed_detectors.shipped_gain(model)
    assert g1 == pytest.approx(0.5)                       # the W = 30 fit's (dodgenet_training.md)
    totals = delayed_detectors.detector_totals(model, pool1, weight * g1, delay)
    with torch.no_grad():
        expected = model.conv1_lif(model.conv1(pool1.float())).sum(dim=(0, 3, 4)).long().numpy()
    assert expected.sum() > 0 and np.array_equal(totals, expected)


def test_each_leftward_detector_is_its_rightward_mirror_with_the_same_lag():
    weight, delay = delayed_detectors.detector_bank([0, 3, 5, 7], gain=0.5)
    assert torch.equal(weight[1::2], weight[0::2].flip(-1)) and torch.equal(delay[1::2], delay[0::2].flip(-1))
    assert delay[2, :, :, 2].unique().tolist() == [3] and delay[3, :, :, 0].unique().tolist() == [3]
    assert delay[:, :, :, 1].eq(0).all()                   # the excitation arrives at once
    with pytest.raises(ValueError, match="0..62"):
        delayed_detectors.detector_bank([63], gain=0.5)


def test_the_opponent_sign_counts_a_tie_as_wrong():
    totals = np.array([[5, 1, 0, 0], [1, 5, 0, 0], [2, 2, 1, 1]])
    assert delayed_detectors.pathway_sign("conv1_lif", totals, np.array([0, 1, 0])) == pytest.approx(2 / 3)
    assert delayed_detectors.pathway_sign("conv1_lif", totals, np.array([1, 0, 1])) == 0.0


def test_the_delayed_layer_takes_the_motion_gains_and_keeps_its_delays():
    model = load_model(DEFINITION, weights=shipped_weights(30)).module
    model.conv1 = delayed_detectors.delayed_layer(*delayed_detectors.detector_bank([0, 2, 4, 8] * 2, 1.0))
    set_layer_gain(model, 0, 0.3)
    weight, delay = delayed_detectors.detector_bank([0, 2, 4, 8] * 2, 0.3)
    assert torch.allclose(model.conv1.weight, weight) and torch.equal(model.conv1.delay, delay)
    assert synapse_layers(model)[0] is model.conv1
    assert isinstance(model.conv1, snn.Conv2d) and "conv1.delay" in model.state_dict()

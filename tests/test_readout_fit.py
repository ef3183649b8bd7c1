"""experiments/readout_fit.py: the fitted direction decides a linear rule of the totals, the
readout it writes is an opponent pair that keeps the start's other layers, and the frozen
layers' spikes are cached exactly."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import torch

from conftest import ROOT
from snncompiler.dodging.dataset import synthesize_set
from snncompiler.dodging.evaluate import shipped_weights
from snncompiler.dodging.motion_init import initialise_motion
from snncompiler.dodging.readout_train import readout_counts, split_readout
from snncompiler.dodging.schemes import load_model
from snncompiler.dodging.train import drain_steps, output_counts

sys.path.insert(0, str(ROOT / "experiments"))  # the script imports global_readout beside it
spec = importlib.util.spec_from_file_location("readout_fit", ROOT / "experiments" / "readout_fit.py")
readout_fit = importlib.util.module_from_spec(spec)
spec.loader.exec_module(readout_fit)


def test_the_direction_decides_a_linear_rule_of_the_totals():
    gen = np.random.default_rng(0)
    totals = gen.poisson(30, size=(600, 5)) * np.array([1, 1, 3, 1, 1])   # channels of unequal spread
    labels = (totals[:, 0] < totals[:, 1]).astype(np.int64)                 # 0: channel 0 leads
    u = readout_fit.direction_weights(totals[:400], labels[:400], l2=1e-4)
    assert u.dtype == torch.float32 and float(u.abs().max()) == 1.0
    assert u[0] > 0 > u[1] and u[2:].abs().max() < 0.2 * u[:2].abs().min()
    decided = np.where(totals[400:] @ u.double().numpy() > 0, 0, 1)
    assert (decided == labels[400:]).mean() > 0.9                            # the bias is dropped


def test_the_readout_is_an_opponent_pair_and_the_start_stays(tmp_path):
    model = load_model("ours", shipped_weights(30))
    prefix, readout = split_readout(model)
    before = readout[0].weight.detach().clone()
    u = torch.linspace(-1, 1, before.shape[1])
    fitted = readout_fit.opponent_readout(readout, u, 0.4)
    assert torch.equal(fitted[0].weight[0], 0.4 * u) and torch.equal(fitted[0].weight[1], -0.4 * u)
    assert torch.equal(readout[0].weight, before)                           # a copy, not the start
    samples = synthesize_set("ball_indoor_normal", 3, seed=4)
    spikes = readout_fit.cached_prefix(prefix, samples, np.arange(3), 30, drain_steps(model), tmp_path)
    assert list(tmp_path.glob("*.npy")) and spikes.dtype == torch.uint8
    again = readout_fit.cached_prefix(None, samples, np.arange(3), 30, drain_steps(model), tmp_path)
    assert torch.equal(spikes, again)                                       # read back, not recomputed
    assert np.array_equal(readout_counts(readout, spikes), output_counts(model, samples, 30))


def test_the_mirrored_fit_gives_each_neuron_the_opposite_of_its_mirror():
    model = initialise_motion(load_model("ours", shipped_weights(100)))
    rightward, mirror = readout_fit.mirror_pairs(512)
    assert len(rightward) == 256 and sorted(np.concatenate([rightward, mirror]).tolist()) == list(range(512))
    readout = model.fc2.weight.detach()[0]                                  # the motion start's own wiring
    assert (readout[rightward] > 0).all() and (readout[mirror] < 0).all()
    gen = np.random.default_rng(1)
    totals = gen.poisson(20, size=(400, 512))
    labels = (totals[:, rightward[:4]].sum(1) < totals[:, mirror[:4]].sum(1)).astype(np.int64)
    u = readout_fit.mirrored_direction(totals, labels, l2=1e-3)
    assert torch.equal(u[mirror], -u[rightward]) and float(u.abs().max()) == 1.0
    assert (u[rightward[:4]] > 0).all()


def test_the_nonnegative_fit_lets_each_neuron_vote_only_for_its_own_side():
    rightward, mirror = readout_fit.mirror_pairs(64)
    gen = np.random.default_rng(2)
    totals = gen.poisson(20, size=(400, 64))
    difference = totals[:, rightward] - totals[:, mirror]
    labels = (difference[:, 0] - difference[:, 1] < 0).astype(np.int64)   # pair 1 counts against
    free = readout_fit.mirrored_direction(totals, labels, l2=1e-3)
    assert free[rightward[1]] < 0                                           # the free fit uses it
    voting = readout_fit.mirrored_direction(totals, labels, l2=1e-3, nonnegative=True)
    assert (voting[rightward] >= 0).all() and torch.equal(voting[mirror], -voting[rightward])
    assert voting[rightward[0]] == 1.0 and voting[rightward[1]] < 1e-3

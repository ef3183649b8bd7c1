"""Fitting the motion start's gains to a window (dodging/motion_fit.py, snnc train --fit-gains)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from snncompiler.cli import main
from snncompiler.dodging.dataset import TRAIN_SET, synthesize_set
from snncompiler.dodging.motion_fit import fit_gains
from snncompiler.dodging.motion_init import GAINS, initialise_motion, synapse_layers
from snncompiler.dodging.train import accuracy, output_counts
from snncompiler.errors import ConfigError

GRID = ((0.25,), (0.05, 0.1), (0.04,), (0.3, 0.6))


@pytest.fixture(scope="module")
def balls():
    return synthesize_set("ball_indoor_normal", 16, seed=11)


def test_every_grid_point_scores_as_the_whole_network_does(dodgenet, balls):
    """The staged search (cached prefixes, the first linear layer on channel totals) gives
    each grid point the success of the full forward pass with those gains; the model is
    left at the winner, the highest score."""
    model = initialise_motion(dodgenet.build())
    fit = fit_gains(model, balls, np.arange(16), 30, grid=GRID, batch=8)
    assert len(fit.table) == 4 and fit.n_samples == 16
    for gains, score in fit.table:
        probe = initialise_motion(dodgenet.build(), gains)
        assert score == accuracy(output_counts(probe, balls, 30), balls.labels), gains
    assert fit.success == max(score for _, score in fit.table)
    assert torch.equal(synapse_layers(model)[3].weight,
                       synapse_layers(initialise_motion(dodgenet.build(), fit.gains))[3].weight)


def test_ties_go_to_the_grid_point_nearest_the_default_gains(dodgenet, balls):
    flat = ((GAINS[0],), (GAINS[1], 100.0), (GAINS[2],), (GAINS[3],))  # g2 = 100 saturates
    fit = fit_gains(initialise_motion(dodgenet.build()), balls, np.arange(4), 30, grid=flat)
    scores = dict(fit.table)
    if scores[GAINS] == scores[(GAINS[0], 100.0, GAINS[2], GAINS[3])]:
        assert fit.gains == GAINS
    with pytest.raises(ConfigError, match="four non-empty"):
        fit_gains(dodgenet.build(), balls, np.arange(4), 30, grid=((0.1,), (0.1,), (0.1,)))


def test_train_cli_fits_the_gains_on_the_training_split_only(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["dataset", "synth", "-o", str(data), "--n", "10", "--sets", TRAIN_SET]) == 0
    capsys.readouterr()
    out = tmp_path / "m.pt"
    assert main(["train", "--data", str(data), "--window", "30", "-o", str(out), "--epochs", "0",
                 "--init", "motion", "--fit-gains", "9", "--format", "json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["config"]["fit_gains"] == 9 and summary["start"]["fit_samples"] == 9
    assert len(summary["start"]["gains"]) == 4 and summary["start"]["grid_points"] == 625
    state = torch.load(out, weights_only=True)["state_dict"]
    expected = initialise_motion(load_dodgenet(), tuple(summary["start"]["gains"])).state_dict()
    assert all(torch.equal(state[k], expected[k]) for k in expected)
    # 10 samples: 9 train, 1 validation; asking for more than the split has is refused
    assert main(["train", "--data", str(data), "--window", "30", "-o", str(tmp_path / "n.pt"),
                 "--epochs", "0", "--init", "motion", "--fit-gains", "10"]) == 2
    assert "training split has only 9" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--window", "30", "-o", str(tmp_path / "r.pt"),
                 "--epochs", "0", "--fit-gains", "4"]) == 2
    assert "--init motion" in capsys.readouterr().err
    assert main(["train", "--scheme", "ef-ann", "--data", str(data), "--window", "30", "-o",
                 str(tmp_path / "a.pt"), "--epochs", "1", "--fit-gains", "4"]) == 2
    assert "--fit-gains applies to the spiking schemes" in capsys.readouterr().err


def load_dodgenet():
    from snncompiler.dodging.schemes import load_dodgenet_module

    return load_dodgenet_module().build()


def test_train_cli_delays_the_detectors_and_refits_the_later_gains(tmp_path, capsys):
    """``--detector-lags``: the start's gains are fitted without delays, then the first layer
    takes its delays and the later gains are fitted again with g1 kept; the checkpoint
    describes the delayed network, which the compiler puts on the chip with its delays."""
    from snncompiler.dodging.motion_fit import REFIT_FACTORS
    from snncompiler.dodging.motion_init import DETECTOR_LAGS, detector_delays
    from snncompiler.dodging.schemes import load_model
    data = tmp_path / "data"
    assert main(["dataset", "synth", "-o", str(data), "--n", "6", "--sets", TRAIN_SET]) == 0
    capsys.readouterr()
    out = tmp_path / "delayed.pt"
    lags = ",".join(map(str, DETECTOR_LAGS))
    assert main(["train", "--data", str(data), "--window", "30", "-o", str(out), "--epochs", "0",
                 "--init", "motion", "--fit-gains", "5", "--detector-lags", lags,
                 "--format", "json"]) == 0
    start = json.loads(capsys.readouterr().out)["start"]
    assert start["detector_lags"] == list(DETECTOR_LAGS)
    assert start["gains"][0] == start["undelayed_gains"][0]
    assert start["grid_points"] == 625 + len(REFIT_FACTORS) ** 3
    model = load_model("ours", out)
    assert torch.equal(model.conv1.delay, detector_delays(DETECTOR_LAGS, 16, 2, (3, 3)))
    assert torch.equal(synapse_layers(model)[3].weight,
                       synapse_layers(initialise_motion(load_dodgenet(), tuple(start["gains"])))[3].weight)
    # the lags need the motion start, one per opponent pair
    assert main(["train", "--data", str(data), "--window", "30", "-o", str(tmp_path / "r.pt"),
                 "--epochs", "0", "--detector-lags", lags]) == 2
    assert "--init motion" in capsys.readouterr().err
    assert main(["train", "--data", str(data), "--window", "30", "-o", str(tmp_path / "s.pt"),
                 "--epochs", "0", "--init", "motion", "--detector-lags", "1,2"]) == 2
    assert "must be 8 whole numbers" in capsys.readouterr().err


def test_delayed_detectors_wait_only_for_their_inhibition():
    from snncompiler.dodging.motion_init import detector_delays, motion_kernels
    weight, delay = motion_kernels(8, 2, (3, 3)), detector_delays((0, 3, 5, 7), 8, 2, (3, 3))
    assert torch.equal(delay[1::2], delay[0::2].flip(-1))
    assert delay[:, :, :, 1].eq(0).all()                      # the centre (excitation) at once
    inhibitory = weight < 0
    assert delay[~inhibitory].eq(0).all() and delay[inhibitory].unique().tolist() == [0, 3, 5, 7]
    with pytest.raises(ConfigError, match="whole numbers of steps >= 0"):
        detector_delays((0, -1, 2, 3), 8, 2, (3, 3))

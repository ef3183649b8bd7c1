"""Training the readout alone on cached spikes (dodging/readout_train.py, snnc train --train readout)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

import snncompiler.nn as snn
from snncompiler.cli import main
from snncompiler.dodging.dataset import TRAIN_SET, synthesize_set
from snncompiler.dodging.motion_init import initialise_motion
from snncompiler.dodging.readout_train import prefix_spikes, readout_counts, split_readout, train_readout
from snncompiler.dodging.evaluate import shipped_weights
from snncompiler.dodging.schemes import load_dodgenet_module, load_model, train_scheme
from snncompiler.dodging.train import (TrainConfig, accuracy, batch_input, drain_steps, kep_windows, output_counts,
                                       split_indices)
from snncompiler.errors import ConfigError

WINDOW = 30


@pytest.fixture(scope="module")
def balls():
    return synthesize_set("ball_indoor_normal", 40, seed=21)


def motion_dodgenet():
    return initialise_motion(load_dodgenet_module().build())


def test_the_readout_is_the_last_synapse_layer_and_what_follows():
    model = motion_dodgenet()
    prefix, readout = split_readout(model)
    assert list(readout) == [model.fc2, model.fc2_lif] and list(prefix)[-1] is model.fc1_lif
    with pytest.raises(ConfigError, match="nn.Sequential"):
        split_readout(torch.nn.ModuleList([model.fc2]))


def test_the_readout_on_cached_spikes_counts_what_the_whole_network_counts(balls):
    model = load_model("ours", shipped_weights(WINDOW))     # delayed detectors: a 39-step drain
    prefix, readout = split_readout(model)
    indices = np.arange(12)
    spikes = prefix_spikes(prefix, balls, indices, WINDOW, drain_steps(model), "events")
    assert spikes.dtype == torch.uint8 and spikes.shape == (WINDOW + 39, 12, 512) and spikes.any()
    np.testing.assert_array_equal(readout_counts(readout, spikes),
                                  output_counts(model, balls, WINDOW, indices=indices))


def test_training_the_readout_teaches_a_silent_one_and_leaves_the_rest(balls):
    """A pooled map of the events read by a silent readout (weights 0: every window a tie),
    labelled by which half of the image holds the events' centroid: ten readout epochs
    learn to tell the halves apart, and only the readout's weights move."""
    summed = batch_input(balls, np.arange(len(balls)), WINDOW, 0).sum(dim=(0, 2, 3)).numpy()
    centroid = (summed * np.arange(summed.shape[1])).sum(1) / np.maximum(summed.sum(1), 1)
    by_side = dataclasses.replace(balls, labels=(centroid > np.median(centroid)).astype(np.int64))
    torch.manual_seed(0)
    model = torch.nn.Sequential(snn.AvgPool2d(32), snn.CubaLIF(threshold=0.02), snn.Flatten(),
                                snn.Linear(2 * 4 * 4, 2), snn.CubaLIF())
    with torch.no_grad():
        model[3].weight.zero_()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    config = TrainConfig(window_ms=WINDOW, epochs=10, batch=8, lr=0.03, val_fraction=0.25, layers="readout")
    result = train_readout(model, by_side, config, verbose=False)
    assert result.history[0]["val_accuracy"] == 0.0            # the start: all ties
    assert result.history[-1]["train_loss"] < result.history[1]["train_loss"] / 3
    model.load_state_dict(result.best_state)
    _, val_idx = split_indices(len(balls), 0.25, 0)
    counts = output_counts(model, by_side, WINDOW, indices=val_idx)
    assert accuracy(counts, by_side.labels[val_idx]) == result.history[result.best_epoch]["val_accuracy"] >= 0.8
    after = model.state_dict()
    assert not torch.equal(after["3.weight"], before["3.weight"])
    assert all(torch.equal(after[k], before[k]) for k in before if not k.startswith("3."))
    assert all(p.requires_grad for p in model.parameters())


def test_kep_aware_readout_training_validates_and_trains_on_the_key_events_too(balls):
    """With ``kep_fraction`` the start's validation has a key-event score equal to the whole
    network's on the key events, the score is the mix, and the epochs see key events (a
    readout trained on key events only differs from one trained on raw windows only)."""
    model = load_model("ours", shipped_weights(WINDOW))
    config = TrainConfig(window_ms=WINDOW, epochs=1, batch=8, lr=0.01, val_fraction=0.25,
                         n_train=16, layers="readout", kep_fraction=0.5)
    start = train_readout(model, balls, config, verbose=False).history[0]
    _, val_idx = split_indices(16, 0.25, 0)
    kep = kep_windows(balls.subset(np.arange(16)), WINDOW, 0)
    assert start["val_kep_accuracy"] == accuracy(output_counts(model, kep, WINDOW, indices=val_idx),
                                                 balls.labels[val_idx])
    assert start["val_score"] == pytest.approx(0.5 * start["val_accuracy"] + 0.5 * start["val_kep_accuracy"])
    trained = {}
    for fraction in (1.0, 0.0):
        model = load_model("ours", shipped_weights(WINDOW))
        train_readout(model, balls, dataclasses.replace(config, kep_fraction=fraction), verbose=False)
        trained[fraction] = model.fc2.weight.detach()
    assert not torch.equal(trained[1.0], trained[0.0])


def test_readout_training_refuses_what_it_cannot_do(balls):
    with pytest.raises(ConfigError, match="kep_fraction"):
        train_readout(motion_dodgenet(), balls, TrainConfig(window_ms=WINDOW, layers="readout", kep_fraction=1.5))
    with pytest.raises(ConfigError, match="--train readout applies to the spiking schemes"):
        train_scheme("ef-ann", balls, TrainConfig(window_ms=WINDOW, epochs=1, layers="readout"))
    with pytest.raises(ConfigError, match="unknown layers"):
        train_scheme("ours", balls, TrainConfig(window_ms=WINDOW, layers="fc1"))
    with pytest.raises(ConfigError, match="--start gives the weights"):
        train_scheme("ours", balls, TrainConfig(window_ms=WINDOW, init="motion",
                                                start=str(shipped_weights(WINDOW))))


def test_train_cli_trains_the_readout_of_a_start_and_keeps_its_delays(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["dataset", "synth", "-o", str(data), "--n", "8", "--sets", TRAIN_SET]) == 0
    capsys.readouterr()
    start, out = shipped_weights(WINDOW), tmp_path / "readout.pt"
    assert main(["train", "--data", str(data), "--window", str(WINDOW), "-o", str(out), "--epochs", "1",
                 "--start", str(start), "--train", "readout", "--lr", "0.01", "--format", "json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["config"]["layers"] == "readout" and summary["start"] == {"weights": str(start)}
    assert [row["epoch"] for row in summary["history"]] == [0, 1]
    trained, shipped = load_model("ours", out), load_model("ours", start)
    assert trained.conv1.delay.max() == 32                      # the start's architecture
    state, shipped_state = trained.state_dict(), shipped.state_dict()
    assert all(torch.equal(state[k], shipped_state[k]) for k in state if not k.startswith("fc2"))
    assert main(["train", "--data", str(data), "--window", str(WINDOW), "-o", str(tmp_path / "x.pt"),
                 "--start", str(start), "--init", "motion"]) == 2
    assert "--start gives the weights" in capsys.readouterr().err

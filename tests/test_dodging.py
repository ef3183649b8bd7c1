"""The dodging application: data set files, Eq. 9 loss, Eq. 21 actions, training, CLI."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from snncompiler.cli import main
from snncompiler.dodging.actions import decode_action, dodge_speed
from snncompiler.sim.compare import decide
from snncompiler.dodging.dataset import (SET_NAMES, TRAIN_SET, load_manifest, load_set,
                                         read_set, synthesize_dataset, synthesize_set, window_spikes,
                                         write_set)
from snncompiler.dodging.actions import desired_counts
from snncompiler.dodging.loss import spike_count_loss
from snncompiler.dodging.evaluate import SHIPPED_SCENARIO
from snncompiler.dodging.train import (TrainConfig, accuracy, batch_input, count_spiking_layers,
                                       kep_mask, kep_windows, run_epochs, train)
from snncompiler.errors import ConfigError, EventFormatError, SimulationInputError
from snncompiler.events.kep import extract_key_events
from snncompiler.frontends.model_files import load_state_dict

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from models import dodgenet  # noqa: E402


@pytest.fixture(scope="module")
def tiny_set():
    return synthesize_set(TRAIN_SET, 16, seed=5)


# --- Eq. 9 -------------------------------------------------------------------------------

def test_spike_count_loss_on_hand_computed_counts():
    counts = torch.tensor([[70.0, 10.0], [50.0, 20.0]])
    labels = torch.tensor([0, 1])
    # sample 0 hits its targets (70, 10): 0; sample 1 wants (10, 70):
    # 1/2 ((50 - 10)^2 + (20 - 70)^2) = 1/2 (1600 + 2500) = 2050; batch mean 1025.
    assert float(spike_count_loss(counts, labels, 70, 10)) == pytest.approx(1025.0)


def test_spike_count_loss_gradient_points_to_the_targets():
    counts = torch.tensor([[20.0, 15.0]], requires_grad=True)
    spike_count_loss(counts, torch.tensor([0]), 25, 5).backward()
    assert counts.grad.tolist() == [[20.0 - 25.0, 15.0 - 5.0]]


def test_desired_counts_of_table_3():
    assert [desired_counts(w) for w in (30, 50, 100)] == [(25, 5), (30, 10), (70, 10)]
    with pytest.raises(ConfigError, match="no desired spike counts for a 40 ms window"):
        desired_counts(40)


# --- Eq. 21 ------------------------------------------------------------------------------

def test_action_dodges_away_from_the_winning_channel():
    left = decode_action([35, 4], n_true=70)
    assert (left.approach, left.direction, left.speed) == ("left", "right", pytest.approx(1.0))
    right = decode_action([3, 84], n_true=70)
    assert (right.approach, right.direction) == ("right", "left")
    assert right.speed == pytest.approx(2 * 84 / 70)   # not clipped at alpha
    assert right.approach_class == 1


@pytest.mark.parametrize("counts", [[0, 0], [7, 7]])
def test_ties_and_silence_mean_stay(counts):
    action = decode_action(counts, n_true=25)
    assert (action.approach, action.direction, action.speed) == (None, "stay", 0.0)
    assert action.approach_class == -1


def test_batched_decisions_and_speeds():
    counts = np.array([[5, 1], [0, 9], [4, 4], [0, 0]])
    assert decide(counts).tolist() == [0, 1, -1, -1]
    assert decide(np.array([[1, 3, 3], [0, 2, 1]])).tolist() == [-1, 1]   # any channel count
    assert dodge_speed(counts, n_true=10, alpha=2.0).tolist() == [1.0, 1.8, 0.0, 0.0]
    assert accuracy(counts, np.array([0, 1, 0, 1])) == 0.5   # ties count as wrong


def test_bad_counts_are_refused():
    with pytest.raises(SimulationInputError, match="2 output channels"):
        dodge_speed(np.zeros((4, 3)), n_true=10)
    with pytest.raises(SimulationInputError, match="negative"):
        decode_action([-1, 2], n_true=70)


# --- data set ------------------------------------------------------------------------------

def test_set_is_balanced_seeded_and_round_trips(tiny_set, tmp_path):
    assert len(tiny_set) == 16 and tiny_set.labels.sum() == 8
    again = synthesize_set(TRAIN_SET, 4, seed=5)   # the first 4 of the same seed are the same
    assert np.array_equal(again.labels, tiny_set.labels[:4])
    assert np.array_equal(again.stream(3).events, tiny_set.stream(3).events)
    back = read_set(write_set(tmp_path / "s.npz", tiny_set), TRAIN_SET)
    assert np.array_equal(back.events, tiny_set.events)
    assert np.array_equal(back.offsets, tiny_set.offsets)
    assert np.array_equal(back.labels, tiny_set.labels)
    other = synthesize_set(TRAIN_SET, 4, seed=6)
    assert not np.array_equal(other.stream(0).events, tiny_set.stream(0).events)


def test_dataset_on_two_jobs_equals_one_job_bit_for_bit(tmp_path):
    """Two sets rendered on 2 worker processes: every written file byte-identical to --jobs 1."""
    sets = (TRAIN_SET, "human_outdoor_low")
    synthesize_dataset(tmp_path / "one", 3, seed=2, sets=sets, verbose=False, jobs=1)
    synthesize_dataset(tmp_path / "two", 3, seed=2, sets=sets, verbose=False, jobs=2)
    names = sorted(p.name for p in (tmp_path / "one").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "two").iterdir()) and len(names) == 4
    for name in names:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name


def test_window_is_the_last_w_ms_binned(tiny_set):
    spikes = window_spikes(tiny_set, 2, 30)
    assert spikes.shape == (30, 2, 128, 128) and spikes.dtype == np.uint8
    ev = tiny_set.stream(2).events
    late = ev[ev["t"] >= 70_000]
    # Every late event lands in its 1 ms step, channel and pixel; duplicates are absorbed.
    cells = {(int(t) // 1000 - 70, int(p), int(y), int(x)) for t, x, y, p in late}
    assert int(spikes.sum()) == len(cells)
    t, p, y, x = next(iter(cells))
    assert spikes[t, p, y, x] == 1
    with pytest.raises(ConfigError, match="window 120 ms"):
        window_spikes(tiny_set, 0, 120)


def test_unknown_set_and_bad_file_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="unknown data set 'balls'"):
        synthesize_set("balls", 2, 0)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(EventFormatError, match="not a dodging data set file"):
        read_set(tmp_path / "bad.npz")
    with pytest.raises(ConfigError, match="no manifest.json"):
        load_manifest(tmp_path)


def test_cli_writes_sets_manifest_labels_and_png(tmp_path, capsys):
    out = tmp_path / "data"
    sets = [TRAIN_SET, "human_outdoor_low"]
    assert main(["dataset", "synth", "-o", str(out), "--n", "3", "--seed", "1", "--png",
                 "--sets", *sets]) == 0
    assert "human_outdoor_low" in capsys.readouterr().out
    manifest = load_manifest(out)
    assert sorted(manifest["sets"]) == sorted(sets)
    assert manifest["sets"]["human_outdoor_low"]["lux"] == 25.0
    assert manifest["label_names"] == ["left", "right"]
    human = load_set(out, "human_outdoor_low")
    assert len(human) == 3 and manifest["sets"]["human_outdoor_low"]["n_samples"] == 3
    rows = (out / "labels.csv").read_text().splitlines()
    assert rows[0] == "set,index,label,n_events" and len(rows) == 1 + 6
    assert (out / "examples.png").stat().st_size > 1000
    assert len(SET_NAMES) == 9


def test_cli_refuses_a_non_positive_count(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:  # refused by argparse, before any work
        main(["dataset", "synth", "-o", str(tmp_path), "--n", "0"])
    assert exit_info.value.code == 2
    assert "argument --n: 0 is outside [1, 100000]" in capsys.readouterr().err


# --- training ------------------------------------------------------------------------------

def _tiny_model() -> nn.Module:
    """Pool 128x128 to 16x16 and read out: the training loop, not DodgeNet, is under test."""
    model = nn.Sequential(snn.AvgPool2d(8), snn.Flatten(), snn.Linear(2 * 16 * 16, 2),
                          snn.CubaLIF(bias_shape=(2,)))
    with torch.no_grad():
        model[2].weight.mul_(20.0)
    return model


def test_short_training_run_lowers_the_loss(tiny_set):
    torch.manual_seed(0)
    model = _tiny_model()
    assert count_spiking_layers(model) == 1
    config = TrainConfig(window_ms=30, epochs=6, batch=8, lr=0.03, seed=0, val_fraction=0.0)
    result = train(model, tiny_set, config, verbose=False)
    assert result.history[0] == {"epoch": 0}  # the start, validated (no validation set here)
    losses = [row["train_loss"] for row in result.history[1:]]
    assert losses[-1] < 0.6 * losses[0], losses
    assert result.best_state is not None


def test_the_start_is_kept_when_no_epoch_beats_it():
    model = nn.Linear(2, 1)
    start = {k: v.clone() for k, v in model.state_dict().items()}

    def epoch_fn(epoch: int) -> dict:
        if epoch == 0:
            return {"epoch": 0, "val_score": 0.9}
        with torch.no_grad():
            model.weight.add_(1.0)
        return {"epoch": epoch, "train_loss": 1.0 / epoch, "val_score": 0.5 + 0.1 * epoch}
    result = run_epochs(model, TrainConfig(epochs=3), epoch_fn, None, verbose=False, first_epoch=0)
    assert result.best_epoch == 0 and [r["epoch"] for r in result.history] == [0, 1, 2, 3]
    assert all(torch.equal(result.best_state[k], start[k]) for k in start)
    beaten = run_epochs(model, TrainConfig(epochs=5), epoch_fn, None, verbose=False, first_epoch=0)
    assert beaten.best_epoch == 5  # 0.5 + 0.1 * 5 > 0.9
    with pytest.raises(ConfigError, match="at least 1 epoch"):
        run_epochs(model, TrainConfig(epochs=0), epoch_fn, None, verbose=False)


def test_train_cli_writes_a_self_describing_checkpoint(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["dataset", "synth", "-o", str(data), "--n", "4", "--sets", TRAIN_SET]) == 0
    capsys.readouterr()
    out = tmp_path / "m.pt"
    assert main(["train", "--data", str(data), "--window", "30", "-o", str(out), "--epochs",
                 "1", "--batch", "4", "--format", "json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["config"]["window_ms"] == 30 and len(summary["history"]) == 2
    for path in (out, tmp_path / "m.pt.checkpoints" / "epoch_000.pt",
                 tmp_path / "m.pt.checkpoints" / "epoch_001.pt"):
        data = torch.load(path, weights_only=True)
        assert data["format"] == "snnc-checkpoint" and data["architecture"]["time"]["steps"] == 30
        dodgenet.build().load_state_dict(data["state_dict"])


def test_kep_augmentation_swaps_in_exactly_the_key_events(tiny_set):
    indices = np.array([5, 0, 11, 3])
    kep = kep_windows(tiny_set, 30, seed=7)
    plain = batch_input(tiny_set, indices, 30, 2)
    off = batch_input(tiny_set, indices, 30, 2, kep, kep_mask(len(tiny_set), 0.0, 7, 1))
    assert torch.equal(off, plain)   # F = 0: the old inputs, bit for bit
    on = batch_input(tiny_set, indices, 30, 2, kep, kep_mask(len(tiny_set), 1.0, 7, 1))
    assert on.shape == plain.shape and not torch.equal(on, plain)
    for column, i in enumerate(indices):
        # Oracle: KEP on the sample's last 30 ms directly, binned by hand.
        stream = tiny_set.stream(int(i))
        late = stream.with_events(stream.events[stream.events["t"] >= 70_000])
        key, _ = extract_key_events(late, seed=7 + int(i))
        expected = torch.zeros(32, 2, 128, 128)
        ev = key.events
        expected[ev["t"] // 1000 - 70, ev["p"].astype(np.int64), ev["y"].astype(np.int64),
                 ev["x"].astype(np.int64)] = 1.0
        assert 0 < len(ev) < len(late.events)
        assert torch.equal(on[:, column], expected)


def test_kep_mask_is_seeded_per_epoch_and_near_its_fraction():
    mask = kep_mask(4000, 0.5, 0, 1)
    assert np.array_equal(mask, kep_mask(4000, 0.5, 0, 1))
    assert not np.array_equal(mask, kep_mask(4000, 0.5, 0, 2))
    assert abs(mask.mean() - 0.5) < 0.03   # binomial sd 0.008
    assert kep_mask(50, 1.0, 3, 4).all() and not kep_mask(50, 0.0, 3, 4).any()
    with pytest.raises(ConfigError, match="kep_fraction=1.5 must be in"):
        kep_mask(10, 1.5, 0, 1)


def test_training_with_kep_scores_validation_on_both_inputs(tiny_set):
    torch.manual_seed(0)
    config = TrainConfig(window_ms=30, epochs=1, batch=8, lr=0.03, seed=0, val_fraction=0.25,
                         kep_fraction=0.5)
    row = train(_tiny_model(), tiny_set, config, verbose=False).history[-1]
    assert row["val_score"] == pytest.approx(0.5 * row["val_accuracy"]
                                             + 0.5 * row["val_kep_accuracy"])


def test_train_cli_refuses_a_kep_fraction_above_one(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:  # refused by argparse, before any work
        main(["train", "--data", str(tmp_path), "--window", "30", "-o", str(tmp_path / "m.pt"),
              "--kep-fraction", "2"])
    assert exit_info.value.code == 2
    assert "argument --kep-fraction: 2 is outside [0, 1]" in capsys.readouterr().err
    assert not (tmp_path / "m.pt").exists()


def test_train_cli_refuses_a_directory_without_manifest(tmp_path, capsys):
    assert main(["train", "--data", str(tmp_path), "-o", str(tmp_path / "m.pt")]) == 2
    assert "no manifest.json" in capsys.readouterr().err


SHIPPED = ROOT / "models" / "dodgenet.pt"


@pytest.mark.skipif(not SHIPPED.is_file(), reason="models/dodgenet.pt not trained yet")
def test_shipped_model_dodges_fresh_indoor_balls():
    model = dodgenet.build()
    model.load_state_dict(load_state_dict(SHIPPED))
    # Seed 1000 is not the seed of the data the start was validated on (0). The float model
    # decides 87% of 400 such balls (models/dodgenet_training.md).
    samples = synthesize_set("ball_indoor_normal", 32, seed=1000, scenario=SHIPPED_SCENARIO)
    from snncompiler.dodging.train import output_counts
    counts = output_counts(model, samples, 100, batch=16)
    assert accuracy(counts, samples.labels) >= 0.75


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["crossing", "looming"])
def test_demo_says_when_its_scene_is_not_the_one_the_shipped_weights_learnt(scenario, tmp_path, capsys):
    assert main(["demo", "--n", "1", "--scenario", scenario, "-o", str(tmp_path / "demo")]) == 0
    out = capsys.readouterr().out
    assert f"scene {scenario}" in out
    assert (f"made for the {SHIPPED_SCENARIO} scene" in out) == (scenario != SHIPPED_SCENARIO)

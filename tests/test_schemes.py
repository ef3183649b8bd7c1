"""The paper's comparison schemes: their inputs, networks, training, and EF-SNN on the chip."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from snncompiler.cli import main
from snncompiler.dodging.baselines import (EST_BINS, EventSpikeTensor, build_ef_ann, cnn_macs,
                                           fit_trilinear, KernelMLP, trilinear_kernel)
from snncompiler.dodging.dataset import TRAIN_SET, SampleSet, synthesize_set
from snncompiler.dodging.evaluate import chip_run, compile_dodgenet
from snncompiler.dodging.inputs import (frame_spikes, normalised_frame, standardised_frame,
                                        window_points)
from snncompiler.dodging.schemes import SCHEMES, float_decisions, load_model, train_scheme
from snncompiler.dodging.train import TrainConfig
from snncompiler.errors import ConfigError
from snncompiler.events.types import make_events
from snncompiler.sim.quantized import simulate_quantized, with_drain


def _hand_set() -> SampleSet:
    """One sample: pixel (x=3, y=5, ON) fires 4 times, (x=7, y=1, OFF) twice, (x=0, y=0, ON)
    once in the last 30 ms; one event before the window (t = 60 ms) at (x=9, y=9, ON)."""
    t = np.array([60_000, 71_000, 75_000, 80_000, 85_000, 90_000, 95_000, 99_000], np.int64)
    x = np.array([9, 3, 7, 3, 3, 7, 3, 0])
    y = np.array([9, 5, 1, 5, 5, 1, 5, 0])
    p = np.array([1, 1, 0, 1, 1, 0, 1, 1])
    events = make_events(t, x, y, p)
    one = np.array([1], np.int64)
    return SampleSet("hand", events, np.array([0, len(t)]), one * 0, one, one * 0)


def test_normalised_frame_divides_by_the_largest_count():
    frame = normalised_frame(_hand_set(), 0, 30)
    assert frame[1, 5, 3] == 1.0 and frame[0, 1, 7] == 0.5 and frame[1, 0, 0] == 0.25
    assert frame[1, 9, 9] == 0.0  # before the window
    assert frame.sum() == pytest.approx(1.75)


def test_standardised_frame_has_zero_mean_and_unit_variance():
    frame = standardised_frame(_hand_set(), 0, 30).astype(np.float64)
    counts = np.zeros(2 * 128 * 128)
    counts[:3] = [4, 2, 1]  # the window's three pixels; the rest zero
    mean, std = counts.mean(), counts.std()
    assert frame[1, 5, 3] == pytest.approx((4 - mean) / std, rel=1e-5)
    assert frame[1, 9, 9] == pytest.approx(-mean / std, rel=1e-5)
    assert frame.mean() == pytest.approx(0, abs=1e-6) and frame.std() == pytest.approx(1, rel=1e-5)


def test_frame_spikes_rate_code_the_frame_at_every_step():
    spikes = frame_spikes(_hand_set(), 0, 30)
    assert spikes.shape == (30, 2, 128, 128) and spikes.max() == 1
    assert spikes[:, 1, 5, 3].tolist() == [1] * 30            # the largest count: every step
    assert spikes[:, 0, 1, 7].tolist() == [0, 1] * 15          # half of it: every second step
    assert spikes[:, 1, 0, 0].sum() == 7                       # floor(30 / 4)
    assert spikes[:, 1, 0, 0].tolist()[:8] == [0, 0, 0, 1, 0, 0, 0, 1]
    assert spikes.sum() == 30 + 15 + 7


def test_window_points_normalise_time_to_the_window():
    points = window_points(_hand_set(), 0, 30)
    assert points.shape == (7, 4)
    assert points[0].tolist() == pytest.approx([3, 5, 1 / 30, 1])
    assert points[-1].tolist() == pytest.approx([0, 0, 29 / 30, 1])


def test_est_kernel_starts_near_the_trilinear_kernel():
    torch.manual_seed(0)
    kernel = KernelMLP()
    error = fit_trilinear(kernel, EST_BINS, steps=150, points=200)
    u = torch.linspace(-1, 1, 201)
    with torch.no_grad():
        start = ((KernelMLP()(u) - trilinear_kernel(u, EST_BINS)) ** 2).mean()
        fitted = ((kernel(u) - trilinear_kernel(u, EST_BINS)) ** 2).mean()
    assert error < 0.02 and fitted < 0.1 * start, (error, fitted, start)


def test_event_spike_tensor_weighs_each_event_by_tau_times_the_kernel():
    torch.manual_seed(1)
    est = EventSpikeTensor(n_bins=3, height=4, width=5)
    points = torch.tensor([[2.0, 1.0, 0.25, 1.0, 1.0], [2.0, 1.0, 0.75, 1.0, 1.0]])
    with torch.no_grad():
        grid = est(points, 2)
    assert grid.shape == (2, 6, 4, 5)
    assert torch.count_nonzero(grid[0]) == 0
    for b in range(3):  # channel = p * B + b; both events land on (y=1, x=2)
        with torch.no_grad():
            expected = sum(tau * est.kernel(torch.tensor(tau - b / 2)) for tau in (0.25, 0.75))
        assert grid[1, 3 + b, 1, 2].item() == pytest.approx(float(expected), rel=1e-5)
        assert torch.count_nonzero(grid[1, 3 + b]) == 1


def test_cnn_macs_by_hand():
    # conv1 32*32 px * 16*2*9, conv2 16*16 px * 32*16*9, FC 2048*512 + 512*2.
    assert cnn_macs(build_ef_ann()) == 32 * 32 * 288 + 16 * 16 * 4608 + 2048 * 512 + 1024


@pytest.fixture(scope="module")
def tiny_set():
    return synthesize_set(TRAIN_SET, 8, seed=5)


def _loss_falls(tiny_set, scheme: str, epochs: int, lr: float) -> None:
    config = TrainConfig(window_ms=30, epochs=epochs, batch=4, lr=lr, seed=0, val_fraction=0.0)
    model, result = train_scheme(scheme, tiny_set, config, verbose=False)
    losses = [row["train_loss"] for row in result.history if "train_loss" in row]
    assert losses[-1] < 0.8 * losses[0], losses
    decisions, outputs = float_decisions(scheme, model, tiny_set, 30)
    assert decisions.shape == (8,) and outputs.shape == (8, 2)


@pytest.mark.parametrize("scheme", ["ef-ann", "est-ann"])
def test_each_float_scheme_trains_and_its_loss_falls(tiny_set, scheme, monkeypatch):
    monkeypatch.setattr("snncompiler.dodging.baselines.EST_FIT_STEPS", 20)  # a rough start
    _loss_falls(tiny_set, scheme, epochs=8, lr=3e-3)


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["ours", "ef-snn"])
def test_each_spiking_scheme_trains_and_its_loss_falls(tiny_set, scheme):
    _loss_falls(tiny_set, scheme, epochs=2, lr=3e-3)


def test_kep_is_refused_for_a_float_scheme(tiny_set):
    with pytest.raises(ConfigError, match="spiking schemes"):
        train_scheme("ef-ann", tiny_set, TrainConfig(window_ms=30, kep_fraction=0.5),
                     verbose=False)


def test_weights_of_another_scheme_are_refused(tmp_path):
    path = tmp_path / "ef.pt"
    torch.save(build_ef_ann().state_dict(), path)
    assert isinstance(load_model("ef-ann", path), torch.nn.Sequential)
    with pytest.raises(ConfigError, match="not a est-ann state_dict"):
        load_model("est-ann", path)


@pytest.fixture(scope="module")
def ef_snn_build(tmp_path_factory, dodgenet):
    torch.manual_seed(3)
    model = dodgenet.build()
    with torch.no_grad():  # strong enough that the output layer spikes
        for index, gain in ((2, 3.0), (6, 3.0), (11, 4.0), (13, 8.0)):
            model[index].weight.mul_(gain)
    weights = tmp_path_factory.mktemp("efsnn") / "ef-snn.pt"
    torch.save(model.state_dict(), weights)
    return weights, compile_dodgenet(weights, "kapoho-bay", weights.parent / "build")


@pytest.mark.slow
def test_ef_snn_on_the_chip_equals_its_quantized_graph(ef_snn_build):
    _, compiled = ef_snn_build
    samples = synthesize_set("ball_indoor_normal", 2, seed=4)
    run = chip_run(compiled.program, samples, 30, 7, encoding="frame")
    raster = np.stack([frame_spikes(samples, i, 30) for i in range(2)], 1).astype(np.int64)
    reference = simulate_quantized(compiled.build.qgraph, compiled.program.target,
                                   with_drain(raster, 7))
    assert np.array_equal(run.counts, reference.output_counts())
    assert run.counters["input_spikes"] == int(raster.sum())
    assert (raster.sum(axis=(2, 3, 4)) > 0).all()  # the frame is presented at every step


@pytest.mark.slow
def test_ef_snn_build_verifies_bit_exact_on_frame_input(ef_snn_build, tmp_path, capsys):
    weights, compiled = ef_snn_build
    samples = synthesize_set("ball_indoor_normal", 2, seed=6)
    raster = np.stack([frame_spikes(samples, i, 30) for i in range(2)], 1)
    np.save(tmp_path / "frames.npy", raster.astype(np.int64))
    code = main(["verify", str(compiled.build.path), "--input", str(tmp_path / "frames.npy")])
    assert code == 0, capsys.readouterr().out


def test_train_cli_writes_a_scheme_state_dict(tmp_path, capsys):
    data = tmp_path / "data"
    assert main(["dataset", "synth", "-o", str(data), "--n", "4", "--sets", TRAIN_SET]) == 0
    capsys.readouterr()
    out = tmp_path / "est.pt"
    assert main(["train", "--scheme", "est-ann", "--data", str(data), "--window", "50", "-o",
                 str(out), "--epochs", "1", "--batch", "4", "--format", "json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["scheme"] == "est-ann" and summary["config"]["window_ms"] == 50
    assert load_model("est-ann", out).est.n_bins == EST_BINS
    written = [p.name for p in [*tmp_path.iterdir(), *Path(summary["checkpoints"]).iterdir()]]
    assert "epoch_001.pt" in written and not [n for n in written if ".tmp-" in n]


def test_dodgenet_weights_saved_before_the_delays_load_with_delays_zero(tmp_path, capsys):
    from snncompiler.dodging.schemes import load_dodgenet_module, load_model
    model = load_dodgenet_module().build()
    old = tmp_path / "old.pt"
    torch.save({k: v for k, v in model.state_dict().items() if k != "conv1.delay"}, old)
    loaded = load_model("ours", old)
    assert "no synaptic delays for conv1" in capsys.readouterr().err
    assert not loaded.conv1.delay.any() and torch.equal(loaded.conv1.weight, model.conv1.weight)

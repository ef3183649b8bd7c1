"""``snnc verify --model`` (float-model agreement) and ``snnc simulate`` on event files, on a
build directory the CLI's own ``snnc compile`` writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from snncompiler.artifact import load
from snncompiler.cli import main
from snncompiler.events import EventStream, make_events, write_events_npz
from snncompiler.sim.quantized import simulate_quantized, with_drain

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

MODEL = '''
import torch
from torch import nn
import snncompiler.nn as snn

INPUT_SHAPE = (2, 8, 8)


def build():
    torch.manual_seed(0)
    model = nn.Sequential(snn.Conv2d(2, 4, 3, padding=1), snn.CubaLIF(threshold=0.4),
                          snn.AvgPool2d(2), snn.CubaLIF(threshold=0.3), snn.Flatten(),
                          snn.Linear(64, 3), snn.CubaLIF(threshold=0.5))
    with torch.no_grad():
        model[0].weight.mul_(3.0)
        model[5].weight.abs_().mul_(12.0)
    return model
'''


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """``snnc compile`` of the 8x8 model above for Wolf Mountain: (model path, build dir)."""
    folder = tmp_path_factory.mktemp("cli")
    model = folder / "small.py"
    model.write_text(MODEL)
    out = folder / "build"
    assert main(["compile", str(model), "--target", "wolf-mountain", "-o", str(out),
                 "--steps", "20"]) == 0
    return model, out


def test_verify_with_the_float_model_prints_agreement_and_chip_equivalent_is_exact(build, capsys):
    model, out = build
    capsys.readouterr()
    args = ["verify", str(out), "--model", str(model), "--samples", "5", "--rate", "0.3"]
    assert main([*args, "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["reference_vs_quantized"]["identical"]
    exact = report["reference_vs_chip_equivalent"]
    assert exact["identical"] and exact["output_count_diff_max"] == 0
    assert exact["decision_agreement"] == 1.0
    floating = report["reference_vs_float"]
    assert 0.0 <= floating["decision_agreement"] <= 1.0 and floating["output_count_diff_max"] >= 0
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "reference_vs_float:" in text and "reference_vs_chip_equivalent: 1/1 layers identical" in text
    assert "output count difference max 0" in text.split("reference_vs_chip_equivalent:")[1]


def test_simulate_events_go_through_the_event_map(build, tmp_path, capsys):
    _, out = build
    rng = np.random.default_rng(4)
    n = 400
    t = np.sort(rng.integers(0, 20_000, n))          # 20 ms of events: 20 steps of 1000 us
    x, y, p = rng.integers(0, 8, n), rng.integers(0, 8, n), rng.integers(0, 2, n)
    events = write_events_npz(tmp_path / "ev.npz", EventStream(make_events(t, x, y, p), 8, 8))
    capsys.readouterr()
    assert main(["simulate", str(out), "--input", str(events), "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    # Oracle: the events binned by hand (step = (t - t0) // 1000 us; a pixel spikes once per
    # step however many events it has), run through the quantized-graph simulator, which
    # never sees the tables or the event map.
    built = load(out)
    steps = (t[-1] - t[0]) // 1000 + 1
    raster = np.zeros((steps, 1, 2, 8, 8), np.int64)
    raster[(t - t[0]) // 1000, 0, p, y, x] = 1
    raster = with_drain(raster, len(built.qgraph.layers))
    expected = simulate_quantized(built.qgraph, built.target, raster)
    assert data["output_counts"] == expected.output_counts().tolist()
    assert data["layer_spikes"] == {k: int(v.sum()) for k, v in expected.spikes.items()}
    assert min(data["layer_spikes"].values()) > 0
    assert data["counters"]["input_spikes"] == int(raster.sum()) < n  # some events coincide
    assert data["counters"]["input_messages"] > 0
    assert main(["simulate", str(out), "--input", str(events)]) == 0
    text = capsys.readouterr().out
    assert "events through the event map" in text and "latency estimate" in text
    assert "1.39 mJ" not in text  # Wolf Mountain carries no measured figures


def test_simulate_a_real_davis346_recording(build, capsys):
    recording = DATA / "davis346_cars.aedat4"
    if not recording.is_file():
        pytest.skip(f"{recording} is absent (the shared data folder is not mounted)")
    _, out = build
    capsys.readouterr()
    assert main(["simulate", str(out), "--input", str(recording), "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["counters"]["input_spikes"] > 0 and data["counters"]["synaptic_ops"] > 0
    assert data["counters"]["steps"] > 20
    assert len(data["output_counts"][0]) == 3


def test_dodge_actions_follow_eq21_and_table3():
    from snncompiler.dodging.actions import window_actions
    actions = window_actions(np.array([[35, 3], [0, 70], [4, 4]]), 100)
    assert actions[0] == {"approach": "left", "direction": "right", "speed": 2 * 35 / 70}
    assert actions[1] == {"approach": "right", "direction": "left", "speed": 2.0}
    assert actions[2]["approach"] is None and actions[2]["direction"] == "stay"
    # A window Table 3 has no N_DT for: direction still decoded, speed unknown.
    assert window_actions(np.array([[5, 1]]), 42) == [{"approach": "left", "direction": "right", "speed": None}]
    assert window_actions(np.array([[1, 2, 3]]), 100) is None  # not the dodging network


def test_simulate_cuts_event_windows_one_sample_each(build, tmp_path, capsys):
    _, out = build
    rng = np.random.default_rng(9)
    n = 900
    t = np.sort(rng.integers(0, 30_000, n))  # 30 ms: three 10 ms windows
    x, y, p = rng.integers(0, 8, n), rng.integers(0, 8, n), rng.integers(0, 2, n)
    events = write_events_npz(tmp_path / "ev.npz", EventStream(make_events(t, x, y, p), 8, 8))
    capsys.readouterr()
    assert main(["simulate", str(out), "--input", str(events), "--window-ms", "10", "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["samples"] == len(data["output_counts"]) == 2 + (int(t[-1]) + 1 - int(t[0]) >= 30_000)
    assert data["actions"] is None  # three output channels: not the dodging network
    assert main(["simulate", str(out), "--input", str(events), "--window-ms", "10", "--kep"]) == 0
    assert main(["simulate", str(out), "--input", str(tmp_path / "ev.npz"), "--window-ms", "100"]) == 2

"""`snnc experiment`: the paper's comparison, its evaluations, and the tables built from JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from snncompiler.cli import main
from snncompiler.dodging import experiments
from snncompiler.dodging.evaluate import chip_run
from snncompiler.dodging.experiments import chip_subset, outcome
from snncompiler.dodging.schemes import SCHEMES, build_model
from snncompiler.report.experiments import experiment_markdown


def test_outcome_counts_wrong_ties_and_silence():
    outputs = np.array([[5, 1], [0, 3], [2, 2], [0, 0], [1, 4]])
    decisions = np.array([0, 1, -1, -1, 1])
    labels = np.array([0, 0, 1, 1, 1])
    got = outcome(decisions, outputs, labels)
    assert got == {"n_samples": 5, "success": 0.4, "n_success": 2, "n_wrong": 1, "n_ties": 1,
                   "n_silent": 1}


def test_chip_subset_is_seeded_sorted_and_per_set():
    a = chip_subset(800, 100, 0, "ball_indoor_normal")
    assert len(a) == 100 and np.all(np.diff(a) > 0) and a.max() < 800
    assert np.array_equal(a, chip_subset(800, 100, 0, "ball_indoor_normal"))
    assert not np.array_equal(a, chip_subset(800, 100, 0, "ball_indoor_low"))
    assert np.array_equal(chip_subset(50, None, 0, "ball_indoor_low"), np.arange(50))


def _row(scheme, set_name, window, success, chip):
    head = {"n_samples": 4, "success": success, "n_success": int(4 * success),
            "n_wrong": 4 - int(4 * success), "n_ties": 0, "n_silent": 0}
    row = {"scheme": scheme, "set": set_name, "window_ms": window, "kep": False,
           "float": dict(head, n_samples=8), "mean_events": 100.0}
    if chip:
        row["chip"] = dict(head, agreement_with_float=0.75)
    return row


def test_fig6_table_is_built_from_the_json_with_the_paper_beside():
    data = {"experiment": "fig6", "seconds": 3.0,
            "rows": [_row("ours", "ball_indoor_normal", 30, 0.75, True),
                     _row("ef-ann", "ball_indoor_normal", 30, 0.5, False)],
            "settings": {"data": "D", "dataset": {}, "models": "M", "n": None,
                         "chip_n": {}, "seed": 0, "target": "kapoho-bay"}}
    text = experiment_markdown(data)
    # ours: chip 3/4 on 4 samples, the paper's 97.25% at W = 30, float beside on 8.
    assert "| Ours | 30 | 4 | 75.00 | 97.25 | 1 / 0 / 0 | 75.00 (8) | 75.00 |" in text
    assert "| EF-ANN | 30 | 8 | 50.00 | - | 2 / 0 / 0 | (float network) | - |" in text


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory, dodgenet):
    folder = tmp_path_factory.mktemp("models")
    for scheme in SCHEMES:
        model = build_model(scheme, seed=1, initialise=False)
        if scheme in ("ours", "ef-snn"):
            with torch.no_grad():  # strong enough that the output layer spikes
                for index, gain in ((2, 3.0), (6, 3.0), (11, 4.0), (13, 8.0)):
                    model[index].weight.mul_(gain)
                if scheme == "ours":
                    model.conv1.delay.fill_(3)  # the chip must drain 7 + 3 steps
        torch.save(model.state_dict(), folder / f"{scheme}_w30.pt")
    return folder


@pytest.mark.slow
def test_experiment_all_on_a_tiny_run(tiny_models, tmp_path, capsys, monkeypatch):
    drains = {}

    def recording_chip_run(program, samples, window_ms, n_drain, **options):
        drains[samples.name] = drains.get(samples.name, set()) | {(program.tables.latency_steps(), n_drain)}
        return chip_run(program, samples, window_ms, n_drain, **options)
    monkeypatch.setattr(experiments, "chip_run", recording_chip_run)
    data = tmp_path / "data"
    assert main(["dataset", "synth", "-o", str(data), "--n", "3"]) == 0
    out = tmp_path / "out"
    code = main(["experiment", "all", "--data", str(data), "-o", str(out), "--models",
                 str(tiny_models), "--windows", "30", "--chip-n", "ef-snn=2"])
    assert code == 0
    capsys.readouterr()
    assert set().union(*drains.values()) == {(10, 10), (7, 7)}  # ours delayed, ef-snn not
    for name in ("fig6", "table4", "table5", "table6"):
        table = json.loads((out / f"{name}.json").read_text())
        assert (out / f"{name}.md").read_text() == experiment_markdown(table)
        assert (out / f"{name}.png").stat().st_size > 1000
    fig6 = json.loads((out / "fig6.json").read_text())
    assert [r["scheme"] for r in fig6["rows"]] == list(SCHEMES)
    for row in fig6["rows"]:
        head = row.get("chip", row["float"])
        assert head["n_success"] + head["n_wrong"] + head["n_ties"] + head["n_silent"] == \
            head["n_samples"]
    ef_snn = fig6["rows"][1]["chip"]
    assert ef_snn["n_samples"] == 2 and len(ef_snn["indices"]) == 2
    table4 = json.loads((out / "table4.json").read_text())
    assert len(table4["rows"]) == 4 * 8
    table5 = json.loads((out / "table5.json").read_text())
    assert all(r["mean_events"] > 0 for r in table5["rows"])
    kep = {(r["set"], r["kep"]): r["mean_events"] for r in table5["rows"]}
    assert all(kep[(s, True)] < kep[(s, False)] for s, _ in kep)
    table6 = json.loads((out / "table6.json").read_text())
    rows = {r["scheme"]: r for r in table6["rows"]}
    assert rows["ef-snn"]["per_inference"]["input_spikes"] > rows["ours"]["per_inference"]["input_spikes"]
    assert rows["ef-ann"]["macs"] < rows["est-ann"]["macs"] and rows["ef-ann"]["inferences_per_s"] > 0


def test_experiment_refuses_a_bad_chip_limit(tmp_path, capsys):
    code = main(["experiment", "fig6", "--data", str(tmp_path), "-o", str(tmp_path / "o"),
                 "--chip-n", "ef-ann=3"])
    assert code == 2
    assert "SCHEME=N" in capsys.readouterr().err

"""``snnc verify`` and ``snnc simulate`` on written build directories."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from build_fixtures import tiny_placement, tiny_qgraph, tiny_tables
from snncompiler.artifact import load, write_build
from snncompiler.cli import main
from snncompiler.recipe import resolve_recipe
from snncompiler.report.html import render_html
from snncompiler.sim.quantized import simulate_quantized, with_drain
from snncompiler.ir.tables import Tables
from snncompiler.target import load_target

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def target():
    return load_target("kapoho-bay")


def write(dest: Path, target, tables: Tables | None = None) -> Path:
    qgraph = tiny_qgraph(seed=3)
    good = tiny_tables(qgraph, target)
    recipe = resolve_recipe(REPO / "models" / "dodgenet.yaml", {"output": str(dest)})
    doc = tiny_placement(good, target)
    return write_build(dest, recipe=recipe, target=target, qgraph=qgraph,
                       placement=doc, tables=tables or good, report_html=render_html(doc, target))


def with_weight(tables: Tables, core_index: int, synapse: int, value: int) -> Tables:
    """``tables`` with one synapse weight of one core replaced."""
    core = tables.cores[core_index]
    syn = core.synapses
    weight = syn.weight.copy()
    weight[synapse] = value
    cores = list(tables.cores)
    cores[core_index] = dataclasses.replace(core, synapses=dataclasses.replace(syn, weight=weight))
    return Tables(**{**tables.__dict__, "cores": tuple(cores)})


def test_verify_passes_on_correct_tables(tmp_path, target, capsys):
    build = write(tmp_path / "good", target)
    assert main(["verify", str(build), "--samples", "6", "--rate", "0.4", "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["divergence"] is None
    assert report["reference_vs_quantized"]["identical"]


def test_one_changed_weight_is_caught_with_its_place(tmp_path, target, capsys):
    qgraph = tiny_qgraph(seed=3)
    good = tiny_tables(qgraph, target)
    # The conv layer's first synapse of input 0, made the largest legal weight of the other sign.
    old = int(good.cores[0].synapses.weight[0])
    bad = with_weight(good, 0, 0, -254 if old > 0 else 254)
    build = write(tmp_path / "bad", target, bad)
    assert main(["verify", str(build), "--samples", "6", "--rate", "0.4"]) == 3
    out = capsys.readouterr().out
    assert "MISMATCH: first divergence at step" in out
    # The changed synapse feeds a conv compartment on chip 0, core 0 (the fixture's layout).
    assert "layer conv" in out and "(chip 0, core 0, compartment" in out
    assert main(["verify", str(build), "--samples", "6", "--rate", "0.4", "--format", "json"]) == 3
    divergence = json.loads(capsys.readouterr().out)["divergence"]
    offset = int(good.cores[0].synapses.offset[0])
    assert divergence["layer"] == "conv" and divergence["neuron"] == offset


def test_simulate_prints_counts_decision_and_energy(tmp_path, target, capsys):
    build = write(tmp_path / "good", target)
    qgraph = tiny_qgraph(seed=3)
    rng = np.random.default_rng(5)
    raster = (rng.random((30, qgraph.n_inputs)) < 0.4).astype(np.int64)
    np.save(tmp_path / "in.npy", raster)
    png = tmp_path / "raster.png"
    assert main(["simulate", str(build), "--input", str(tmp_path / "in.npy"), "--format", "json",
                 "--raster", str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    drained = with_drain(raster[:, None], len(qgraph.layers))
    expected = simulate_quantized(qgraph, target, drained).output_counts()
    assert data["output_counts"] == expected.tolist()
    assert data["decision"] == [int(np.argmax(expected[0]))]
    assert data["counters"]["steps"] == 30 + len(qgraph.layers)
    assert data["energy_per_inference"]["total_pj"] > 0
    assert png.stat().st_size > 1000
    assert main(["simulate", str(build), "--input", str(tmp_path / "in.npy")]) == 0
    text = capsys.readouterr().out
    assert "-> class" in text and "1.39 mJ" in text


def test_simulate_refuses_bad_input(tmp_path, target, capsys):
    build = write(tmp_path / "good", target)
    np.save(tmp_path / "float.npy", np.full((3, 12), 0.5))
    assert main(["simulate", str(build), "--input", str(tmp_path / "float.npy")]) == 2
    assert "must hold integers" in capsys.readouterr().err
    np.save(tmp_path / "wide.npy", np.zeros((3, 13), np.int64))
    assert main(["simulate", str(build), "--input", str(tmp_path / "wide.npy")]) == 2
    assert "13 values per step" in capsys.readouterr().err
    assert load(build).tables.input_shape == (2, 2, 3)

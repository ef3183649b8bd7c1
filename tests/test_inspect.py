"""``snnc inspect``, the utilization report, the HTML report and the failure report."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from build_fixtures import tiny_placement, tiny_qgraph, tiny_tables
from snncompiler.artifact import failure_report_dir, write_build, write_failure_report
from snncompiler.artifact.placement_doc import placement_doc
from snncompiler.cli import main
from snncompiler.passes.partition import partition
from snncompiler.recipe import resolve_recipe
from snncompiler.report.html import OVER, UNUSED, VIRIDIS, core_cells, render_html, viridis
from snncompiler.report.utilization import core_utilization_grid
from snncompiler.target import load_target

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def target():
    return load_target("kapoho-bay")


@pytest.fixture()
def build(tmp_path, target) -> Path:
    qgraph = tiny_qgraph(seed=1)
    tables = tiny_tables(qgraph, target)
    recipe = resolve_recipe(None, {"model": str(REPO / "models" / "dodgenet.py"),
                                   "target": "kapoho-bay", "output": str(tmp_path / "build")})
    doc = tiny_placement(tables, target)
    return write_build(tmp_path / "build", recipe=recipe, target=target, qgraph=qgraph,
                       placement=doc, tables=tables, report_html=render_html(doc, target))


def test_inspect_prints_used_over_limit_per_core_and_per_layer(build, capsys):
    assert main(["inspect", str(build)]) == 0
    out = capsys.readouterr().out
    # the tiny network: conv 3x2x3 = 18 neurons on core 0 fed by 12 inputs, fc 4 on core 1
    assert re.search(r"^0\s+0\s+18/1024 \(2%\)\s+12/4096 \(0%\)\s+18/4096", out, re.M)
    assert re.search(r"^0\s+1\s+4/1024 \(0%\)\s+18/4096 \(0%\)\s+0/4096", out, re.M)
    assert re.search(r"^0\s+2/128 \(2%\)\s+22/131072 \(0%\)", out, re.M)  # chip 0 total
    assert re.search(r"^conv\s+18\s+1\s+1\s+all\s+compartments$", out, re.M)
    assert re.search(r"^fc\s+4\s+1\s+1\s+all\s+compartments$", out, re.M)


def test_inspect_json_gives_the_same_numbers(build, capsys):
    assert main(["inspect", str(build), "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    used = {(c["chip"], c["core"]): {k: v["used"] for k, v in c["resources"].items()}
            for c in report["cores"]}
    assert used[0, 0]["compartments"] == 18 and used[0, 1]["input_axons"] == 18
    assert report["chips"][0]["resources"]["compartments"] == {"used": 22, "limit": 128 * 1024}
    assert [layer["layer"] for layer in report["layers"]] == ["conv", "fc"]
    assert report["build"]["compiler_version"] == "0.1.0"


def test_inspect_refuses_a_tampered_build(build, capsys):
    path = build / "placement.json"
    path.write_text(path.read_text().replace('"used": 18', '"used": 17', 1))
    assert main(["inspect", str(build)]) == 2
    captured = capsys.readouterr()
    assert "placement.json: sha256 differs from the manifest" in captured.err
    assert captured.out == ""


def test_inspect_of_a_missing_folder_exits_2(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "absent")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_report_html_is_self_contained_and_its_heat_map_has_every_core(build, target):
    page = (build / "report.html").read_text()
    assert "http" not in page and "<script" not in page  # opens with no network
    [svg] = re.findall(r"<svg .*?</svg>", page, flags=re.S)
    fills = re.findall(r"<rect class='core' [^>]*fill='(#[0-9a-f]{6})'", svg)
    assert len(fills) == target.n_chips * target.chip.cores_per_chip   # every core of both chips
    used = [f for f in fills if f != UNUSED]
    assert 0 < len(used) < len(fills)                         # the tiny build uses a few cores


def test_viridis_ends_and_extremes():
    assert viridis(0.0) == VIRIDIS[0] and viridis(1.0) == VIRIDIS[-1]
    assert viridis(0.5) == VIRIDIS[4]                         # an anchor, exactly
    assert viridis(float("nan")) == UNUSED and viridis(1.01) == OVER
    # halfway between the first two anchors #440154 and #472d7b, channel by channel
    assert viridis(1 / 16) == "#461768"


def test_core_cells_tile_the_chip_picture_once_each(target):
    rows, cols, shape = core_cells(target.chip)
    assert shape == (16, 8)  # 8 tiles north-south x 2 cores, 4 tiles east-west x 2 cores
    assert len(set(zip(rows.tolist(), cols.tolist()))) == target.chip.cores_per_chip
    tile = np.arange(target.chip.cores_per_chip) // target.chip.cores_per_tile
    assert np.all((rows // 2) * 4 + cols // 2 == tile)  # a tile's cores share one 2x2 block


def test_heat_map_grid_is_each_cores_binding_fraction(target):
    qgraph = tiny_qgraph(seed=2)
    doc = tiny_placement(tiny_tables(qgraph, target), target)
    grid = core_utilization_grid(doc)
    assert grid.shape == (2, 128)
    assert grid[0, 0] == pytest.approx(max(18 / 1024, 12 / 4096, 18 / 4096,
                                           doc.cores[0].resources["synapse_words"].used / 16384))
    assert np.isnan(grid[0, 2:]).all() and np.isnan(grid[1]).all()


def test_placement_doc_of_a_real_partitioning_covers_every_neuron_once(target):
    qgraph = tiny_qgraph(seed=4)
    parts = partition(qgraph, target)
    doc = placement_doc(parts, target, locations=[(1, 7 + k) for k in range(parts.n_cores)])
    for layer in qgraph.layers:
        pieces = [p for p in doc.pieces if p.layer == layer.name]
        assert sum(p.n_neurons for p in pieces) == layer.n_neurons
    for core in doc.cores:
        mine = sorted((p.compartment_start, p.compartment_stop) for p in doc.pieces
                      if (p.chip, p.core) == (core.chip, core.core))
        assert mine[0][0] == 0 and all(a[1] == b[0] for a, b in zip(mine, mine[1:]))
        assert mine[-1][1] == core.resources["compartments"].used
        assert core.chip == 1 and core.core >= 7
    assert doc.lower_bound_cores == parts.lower_bound.cores


def test_failure_report_is_written_beside_the_output_and_inspectable(tmp_path, target, capsys):
    qgraph = tiny_qgraph(seed=5)
    parts = partition(qgraph, target)
    message = "the network needs 300 cores, wolf-mountain has 128"
    doc = placement_doc(parts, target, locations=None, error=message)
    folder = failure_report_dir(tmp_path / "build")
    report = write_failure_report(folder, doc, render_html(doc, target))
    assert report == tmp_path / "build.failed" / "report.html" and report.is_file()
    assert not (tmp_path / "build").exists()
    assert "Placement failed." in report.read_text() and message in report.read_text()
    assert main(["inspect", str(folder)]) == 0
    assert f"PLACEMENT FAILED: {message}" in capsys.readouterr().out


def test_failure_report_when_partitioning_itself_failed(tmp_path, target):
    doc = placement_doc(None, target, error="layer fc does not fit one core")
    page = render_html(doc, target)
    assert "layer fc does not fit one core" in page
    assert page.count("<svg ") == 1 and "fill='#d9d9d9'" in page   # drawn, every core unused

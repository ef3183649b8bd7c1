"""The build directory: round trip, byte-identical rewrites, atomic writes, tamper refusal."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from build_fixtures import tiny_placement, tiny_qgraph, tiny_tables
from fuzz_helpers import rehash
from snncompiler import artifact
from snncompiler.artifact import io as artifact_io
from snncompiler.artifact import load, write_build
from snncompiler.errors import ArtifactError
from snncompiler.ir.qgraph import dense_matrix
from snncompiler.passes.readback import weights_from_tables
from snncompiler.recipe import resolve_recipe
from snncompiler.report.html import render_html
from snncompiler.target import load_target

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def target():
    return load_target("kapoho-bay")


@pytest.fixture(scope="module")
def parts(target):
    qgraph = tiny_qgraph(seed=3)
    tables = tiny_tables(qgraph, target)
    return qgraph, tables, tiny_placement(tables, target)


def _write(dest: Path, parts, target, tables=None) -> Path:
    qgraph, good_tables, placement = parts
    recipe = resolve_recipe(REPO / "models" / "dodgenet.yaml", {"output": str(dest)})
    return write_build(dest, recipe=recipe, target=target, qgraph=qgraph, placement=placement,
                       tables=good_tables if tables is None else tables,
                       report_html=render_html(placement, target))


@pytest.fixture()
def build(tmp_path, parts, target) -> Path:
    return _write(tmp_path / "build", parts, target)


def _files(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _assert_arrays_equal(a, b, where: str) -> None:
    """Every array field of two dataclasses equal (recursing into nested dataclasses)."""
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if dataclasses.is_dataclass(x):
            _assert_arrays_equal(x, y, f"{where}.{field.name}")
        elif isinstance(x, np.ndarray):
            assert np.array_equal(x, y) and x.dtype == y.dtype, f"{where}.{field.name}"
        elif isinstance(x, tuple) and x and dataclasses.is_dataclass(x[0]):
            assert len(x) == len(y)
            for i, (xi, yi) in enumerate(zip(x, y)):
                _assert_arrays_equal(xi, yi, f"{where}.{field.name}[{i}]")
        else:
            assert x == y, f"{where}.{field.name}: {x!r} != {y!r}"


def test_round_trip_gives_equal_qgraph_and_tables(build, parts, target):
    qgraph, tables, placement = parts
    loaded = load(build)
    _assert_arrays_equal(loaded.qgraph, qgraph, "qgraph")
    _assert_arrays_equal(loaded.tables, tables, "tables")
    assert loaded.placement == placement
    assert loaded.target == target
    for layer in qgraph.layers:  # the loaded tables still realise the quantized weights
        assert np.array_equal(weights_from_tables(loaded.tables, layer.name), dense_matrix(layer))


def test_manifest_records_versions_inputs_target_files_and_recipe(build):
    manifest = json.loads((build / "manifest.json").read_text())
    assert manifest["schema_version"] == 2 and manifest["compiler_version"] == "0.1.0"
    sha = lambda p: hashlib.sha256(Path(p).read_bytes()).hexdigest()  # noqa: E731
    assert manifest["target"]["name"] == "kapoho-bay"
    assert {k: v["sha256"] for k, v in manifest["target"]["files"].items()} == {
        "kapoho-bay.yaml": sha(REPO / "targets" / "kapoho-bay.yaml"),
        "loihi1.yaml": sha(REPO / "targets" / "loihi1.yaml")}
    [(weights, entry)] = manifest["inputs"].items()   # the recipe declares the network itself
    assert Path(weights).name == "dodgenet.pt" and entry["sha256"] == sha(weights)
    assert manifest["recipe"]["model"] is None and manifest["recipe"]["network"]["input_shape"] == [2, 128, 128]
    assert manifest["recipe"]["partition"] == {"headroom": [1.0, 0.9, 0.8], "granularity": [0, 1, 2, 3],
                                               "tolerance": 0.02}
    on_disk = {p.relative_to(build).as_posix(): p for p in build.rglob("*") if p.is_file()}
    assert set(manifest["files"]) == set(on_disk) - {"manifest.json"}
    for name, entry in manifest["files"].items():
        assert entry == {"sha256": sha(on_disk[name]), "size": on_disk[name].stat().st_size}
    assert set(manifest["arrays"]) == {name for name in on_disk if name.endswith(".npy")}
    for name, dtype in manifest["arrays"].items():
        assert np.load(on_disk[name]).dtype == np.dtype(dtype)


def test_round_trip_without_an_event_map_keeps_the_input_routes(tmp_path, parts, target):
    qgraph, tables, placement = parts
    no_map = dataclasses.replace(tables, event_map=None)
    loaded = load(_write(tmp_path / "build", parts, target, tables=no_map))
    _assert_arrays_equal(loaded.tables, no_map, "tables")


def test_arrays_are_stored_narrow(build):
    """Indices and weight fields of the tiny build fit one byte; offsets are runs."""
    assert np.load(build / "cores" / "synapses_weight.npy").dtype == np.int8
    assert np.load(build / "cores" / "input_axons_base.npy").dtype == np.uint8
    assert not (build / "cores" / "synapses_offset.npy").exists()


def test_two_writes_are_byte_identical(tmp_path, parts, target):
    first = _files(_write(tmp_path / "a" / "build", parts, target))
    second = _files(_write(tmp_path / "b" / "build", parts, target))
    assert "report.html" in first and "cores/synapses_weight.npy" in first
    # the recipe's output path differs between the two; everything else must match exactly
    del first["manifest.json"], second["manifest.json"]
    assert first == second


def test_rewriting_in_place_replaces_the_build_identically(build, parts, target):
    before = _files(build)
    _write(build, parts, target)
    assert _files(build) == before
    assert sorted(p.name for p in build.parent.iterdir()) == ["build"]  # no temp or old folder


def _manifest_error(build: Path, match: str) -> None:
    with pytest.raises(ArtifactError, match=match):
        load(build)


def test_a_changed_byte_is_refused(build):
    path = build / "cores" / "synapses_weight.npy"
    data = bytearray(path.read_bytes())
    data[-3] ^= 0x01
    path.write_bytes(bytes(data))
    _manifest_error(build, r"cores/synapses_weight\.npy: sha256 differs from the manifest")


def test_a_truncated_file_is_refused(build):
    path = build / "qgraph.json"
    path.write_bytes(path.read_bytes()[:-10])
    _manifest_error(build, r"qgraph\.json: \d+ bytes, the manifest says \d+ \(truncated")


def test_a_missing_file_and_an_unlisted_file_are_both_named(build):
    (build / "tables.json").unlink()
    (build / "extra.txt").write_text("x")
    with pytest.raises(ArtifactError) as info:
        load(build)
    assert "tables.json: missing" in info.value.problems
    assert "extra.txt: not listed in the manifest" in info.value.problems


def test_wrong_schema_version_is_refused(build):
    path = build / "manifest.json"
    path.write_text(path.read_text().replace('"schema_version": 2', '"schema_version": 3'))
    _manifest_error(build, r"schema version 3, this snnc .* reads version 2")


def test_an_older_build_is_refused_with_a_message_to_recompile(build):
    path = build / "manifest.json"
    path.write_text(path.read_text().replace('"schema_version": 2', '"schema_version": 1'))
    with pytest.raises(ArtifactError, match=r"schema version 1 is an older build format") as info:
        load(build)
    assert any("recompile" in hint for hint in info.value.problems)


def test_an_unknown_manifest_key_is_refused(build):
    path = build / "manifest.json"
    data = json.loads(path.read_text())
    data["recipe"]["time"]["stepz"] = 3
    path.write_text(json.dumps(data))
    _manifest_error(build, r"does not follow the build format[\s\S]*recipe\.time\.stepz")


def test_not_a_build(tmp_path):
    _manifest_error(tmp_path / "nowhere", "does not exist")
    _manifest_error(tmp_path, "has no manifest.json")


def test_a_pickled_array_is_never_unpickled(build):
    name = "cores/synapses_offset_start.npy"
    np.save(build / name, np.array([object()], dtype=object), allow_pickle=True)
    rehash(build, name)
    _manifest_error(build, r"synapses_offset_start\.npy is not a valid \.npy array")


def test_a_table_whose_values_exceed_its_declared_type_is_refused(build):
    """A uint8 table rewritten as int16 holding 300 (hash made consistent) is refused."""
    name = "cores/input_axons_base.npy"
    values = np.load(build / name).astype(np.int16)
    values[0] = 300
    np.save(build / name, values)
    rehash(build, name)
    _manifest_error(build, r"input_axons_base\.npy: stored as int16, the manifest declares uint8")


def _with_core(tables, index: int, **changes):
    cores = list(tables.cores)
    core = cores[index]
    for table, fields in changes.items():
        core = dataclasses.replace(core, **{table: dataclasses.replace(getattr(core, table), **fields)})
    cores[index] = core
    return dataclasses.replace(tables, cores=tuple(cores))


@pytest.mark.parametrize("table, field, match", [
    ("input_axons", "base", r"compartment base outside 0\.\.255"),
    ("input_axons", "list", r"input axon list id outside"),
    ("compartments", "neuron", r"neuron index beyond its layer's size"),
    ("output_axons", "axon", r"output axons: routes name input axons the destination"),
])
def test_indices_out_of_range_are_refused(tmp_path, parts, target, table, field, match):
    """One index set to 10000 (past every limit) in core 0; its hash is consistent."""
    _, tables, _ = parts
    value = getattr(getattr(tables.cores[0], table), field).copy()
    value[-1] = 10_000
    bad = _with_core(tables, 0, **{table: {field: value}})
    dest = _write(tmp_path / "bad", parts, target, tables=bad)
    _manifest_error(dest, match)


def test_a_core_the_target_lacks_is_refused(tmp_path, parts, target):
    _, tables, _ = parts
    last = tables.cores[-1]
    moved = dataclasses.replace(last, core_id=target.chip.cores_per_chip)
    bad = dataclasses.replace(tables, cores=tables.cores[:-1] + (moved,))
    with pytest.raises(ArtifactError, match="fails its index checks against kapoho-bay") as info:
        load(_write(tmp_path / "bad", parts, target, tables=bad))
    problems = info.value.problems
    assert "core (0, 128) (fc): no such core on kapoho-bay (2 chips x 128 cores)" in problems
    assert "core (0, 0) (conv) output axons: 18 routes lead to cores the build does not hold" in problems


def test_an_address_table_disagreeing_with_the_compartments_is_refused(tmp_path, parts, target):
    _, tables, _ = parts
    addresses = list(tables.neuron_addresses)
    swapped = addresses[0].compartment[::-1].copy()
    addresses[0] = dataclasses.replace(addresses[0], compartment=swapped)
    bad = dataclasses.replace(tables, neuron_addresses=tuple(addresses))
    _manifest_error(_write(tmp_path / "bad", parts, target, tables=bad),
                    r"addresses/ \(layer conv\): disagrees with the compartment tables")


def test_an_interrupted_write_leaves_nothing_behind(tmp_path, parts, target, monkeypatch):
    calls = []
    original = artifact_io.DirectoryWriter.write_array

    def failing(self, name, array):
        calls.append(name)
        if len(calls) == 5:
            raise KeyboardInterrupt
        original(self, name, array)

    monkeypatch.setattr(artifact_io.DirectoryWriter, "write_array", failing)
    with pytest.raises(KeyboardInterrupt):
        _write(tmp_path / "build", parts, target)
    assert len(calls) == 5
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rewrite_keeps_the_old_build(build, parts, target, monkeypatch):
    before = _files(build)
    monkeypatch.setattr(artifact, "write_tables", lambda *a: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        _write(build, parts, target)
    assert _files(build) == before
    assert sorted(p.name for p in build.parent.iterdir()) == ["build"]
    load(build)


def test_a_folder_that_is_not_a_build_is_never_replaced(tmp_path, parts, target):
    precious = tmp_path / "home"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    with pytest.raises(ArtifactError, match="refusing to replace .*home: it is not empty"):
        _write(precious, parts, target)
    assert (precious / "thesis.tex").read_text() == "years of work"
    (tmp_path / "file").write_text("x")
    with pytest.raises(ArtifactError, match="exists and is not a folder"):
        _write(tmp_path / "file", parts, target)

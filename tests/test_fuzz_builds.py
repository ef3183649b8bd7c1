"""Fuzz: damaged and hostile build directories, against every command that reads a build.

Each class (symlinks, hard links, special files, nesting, forged npy headers, registers out
of range, disagreeing target names, absurd steps, random bytes) is generated with fresh
seeded variants: which file, which link kind, which value. Every case must be refused by
inspect, verify, simulate and export alike (exit 2, the build named, no traceback, nothing
written). FIFOs run in a subprocess under a timeout, since a regression would block.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from build_fixtures import tiny_placement, tiny_qgraph, tiny_tables
from fuzz_helpers import REPO, assert_refused, edit_manifest, rehash, run_in_process, run_limited, snapshot
from snncompiler.artifact import write_build
from snncompiler.recipe import resolve_recipe
from snncompiler.report.html import render_html
from snncompiler.target import load_target

SEED = 16
VARIANTS = 3
COMMANDS = ("inspect", "verify", "simulate", "export")


@pytest.fixture(scope="module")
def good_build(tmp_path_factory) -> Path:
    target = load_target("kapoho-bay")
    qgraph = tiny_qgraph(seed=3)
    tables = tiny_tables(qgraph, target)
    dest = tmp_path_factory.mktemp("good") / "build"
    recipe = resolve_recipe(REPO / "models" / "dodgenet.yaml", {"output": str(dest)})
    placement = tiny_placement(tables, target)
    write_build(dest, recipe=recipe, target=target, qgraph=qgraph, placement=placement,
                tables=tables, report_html=render_html(placement, target))
    np.save(dest.parent / "raster.npy", np.zeros((3, 12), np.int64))
    return dest


def _listed(build: Path) -> list[str]:
    return sorted(json.loads((build / "manifest.json").read_text())["files"])


def _argv(command: str, build: Path) -> list[str]:
    work = build.parent
    return {"inspect": ["inspect", build], "verify": ["verify", build, "--samples", "1"],
            "simulate": ["simulate", build, "--input", work / "raster.npy"],
            "export": ["export", build, "--format", "netx", "-o", work / "out.h5"]}[command]


def _copy(good: Path, tmp_path: Path) -> Path:
    shutil.copy(good.parent / "raster.npy", tmp_path / "raster.npy")
    return Path(shutil.copytree(good, tmp_path / "build", symlinks=True))


def _link_file(build: Path, rng, kind: str) -> str:
    """Replace a listed file by a link to a same-bytes copy outside the build."""
    name = str(rng.choice(_listed(build)))
    outside = build.parent / f"outside-{Path(name).name}"
    shutil.copy(build / name, outside)
    (build / name).unlink()
    if kind == "hard":
        os.link(outside, build / name)
    else:
        os.symlink(outside if kind == "absolute" else os.path.relpath(outside, (build / name).parent),
                   build / name)
    return name


def _link_folder(build: Path, rng) -> str:
    """Replace a subfolder (cores/, qgraph/, ...) by a symlink to a copy outside."""
    folder = str(rng.choice(sorted({n.split("/")[0] for n in _listed(build) if "/" in n})))
    shutil.copytree(build / folder, build.parent / f"outside-{folder}")
    shutil.rmtree(build / folder)
    os.symlink(build.parent / f"outside-{folder}", build / folder)
    return folder


def _npy_with_header(path: Path, shape: tuple[int, ...]) -> None:
    """Keep the data bytes, forge the header's shape."""
    array = np.load(path)
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": np.lib.format.dtype_to_descr(array.dtype),
                                                  "fortran_order": False, "shape": shape})
    path.write_bytes(buffer.getvalue() + array.tobytes())


def _forge_header(build: Path, rng) -> str:
    name = str(rng.choice([n for n in _listed(build) if n.endswith(".npy")]))
    _npy_with_header(build / name, tuple(int(v) for v in 10 ** rng.integers(5, 10, rng.integers(1, 4))))
    rehash(build, name)
    return name


#: Register files of the tiny build and values outside Loihi's ranges that their stored
#: (narrowest) type still holds, so only the range check can catch them.
OUT_OF_RANGE = {"cores/compartments_profile_decay_u.npy": [65535, 4096],
                "cores/compartments_profile_refract_delay.npy": [0, 64, 255],
                "cores/compartments_bias_exp.npy": [8, 255], "cores/compartments_bias_mant.npy": [32767, -4096],
                "cores/compartments_threshold_vth_mant.npy": [0], "cores/synapses_wgt_exp.npy": [8, 255],
                "cores/synapses_delay_bits.npy": [7, 255], "cores/synapses_storage.npy": [2, 255],
                "qgraph/layer001_bias_mant.npy": [4096, -32768]}


def _register_out_of_range(build: Path, rng) -> str:
    name = str(rng.choice(sorted(OUT_OF_RANGE)))
    array = np.load(build / name)
    array.flat[int(rng.integers(array.size))] = int(rng.choice(OUT_OF_RANGE[name]))
    np.save(build / name, array)
    rehash(build, name)
    return name.split("/")[0]


def _rename_target(build: Path, rng) -> str:
    data = json.loads((build / "target.json").read_text())
    data["name"] = str(rng.choice(["wolf-mountain", "nahuku-32", "x" * int(rng.integers(1, 40))]))
    (build / "target.json").write_text(json.dumps(data))
    rehash(build, "target.json")
    return "target"


def _absurd_steps(build: Path, rng) -> str:
    key = str(rng.choice(["steps", "drain_steps", "step_us"]))
    value = int(rng.choice([10 ** 9, 10 ** 7, -5] + ([0] if key != "drain_steps" else [])))
    edit_manifest(build, lambda data: data["recipe"]["time"].update({key: value}))
    return key


def _deep_manifest(build: Path, rng) -> str:
    depth = int(rng.integers(2_000, 200_000))
    (build / "manifest.json").write_text('{"schema_version": 1, "files": ' + "[" * depth + "]" * depth + "}")
    return "manifest.json"


def _truncated_manifest(build: Path, rng) -> str:
    data = (build / "manifest.json").read_bytes()
    (build / "manifest.json").write_bytes(data[:int(rng.integers(1, len(data) - 1))])
    return "manifest.json"


def _random_bytes(build: Path, rng) -> str:
    name = str(rng.choice(_listed(build)))
    (build / name).write_bytes(rng.bytes(int(rng.integers(1, 4000))))
    rehash(build, name)
    return name


CLASSES = {
    "symlink-absolute": lambda b, rng: _link_file(b, rng, "absolute"),
    "symlink-relative": lambda b, rng: _link_file(b, rng, "relative"),
    "hard-link": lambda b, rng: _link_file(b, rng, "hard"),
    "symlinked-folder": _link_folder,
    "forged-npy-header": _forge_header,
    "register-out-of-range": _register_out_of_range,
    "target-name-disagrees": _rename_target,
    "absurd-steps": _absurd_steps,
    "deep-manifest": _deep_manifest,
    "truncated-manifest": _truncated_manifest,
    "random-bytes": _random_bytes,
}


@pytest.mark.parametrize("variant", range(VARIANTS))
@pytest.mark.parametrize("cls", sorted(CLASSES))
def test_damaged_build_is_refused_by_every_command(good_build, tmp_path, cls, variant):
    rng = np.random.default_rng([SEED, sorted(CLASSES).index(cls), variant])
    build = _copy(good_build, tmp_path)
    culprit = CLASSES[cls](build, rng)
    before = snapshot(tmp_path)
    for command in COMMANDS:
        message = assert_refused(run_in_process(_argv(command, build)), build, root=tmp_path,
                                 before=before)
        assert culprit.split("/")[0] in message or cls == "random-bytes", message


@pytest.mark.parametrize("where", ["manifest.json", "cores/synapses_weight.npy", "fifo-extra"])
def test_a_fifo_in_a_build_is_refused_without_blocking(good_build, tmp_path, where):
    build = _copy(good_build, tmp_path)
    if where != "fifo-extra":
        (build / where).unlink()
    os.mkfifo(build / where)
    message = assert_refused(run_limited(_argv("inspect", build), timeout=60), build)
    assert "FIFO" in message

"""A non-editable install carries the shipped targets and models and finds them from anywhere.

Builds the wheel (no isolation, no dependencies: seconds), checks its file list against the
checkout, installs it into a temporary folder and runs the installed package from another
directory: the resolver must find the installed targets and models, not the checkout's.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tracked() -> list[str]:
    """The checkout's tracked files (the test needs a git checkout to know what ships)."""
    done = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if done.returncode != 0 or not done.stdout:
        pytest.skip(f"{ROOT} is not a git checkout")
    return done.stdout.split()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of a copy of the working tree's tracked files (so no stale build/ folder of
    the checkout can slip into it, and the checkout is left clean)."""
    source, out = tmp_path_factory.mktemp("source"), tmp_path_factory.mktemp("wheel")
    for name in _tracked():
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(out), str(source)], check=True, capture_output=True, cwd=out)
    (path,) = out.glob("snncompiler-*.whl")
    return path


@pytest.mark.slow
def test_the_wheel_carries_the_package_targets_and_models(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    tracked = _tracked()
    want = {path for path in tracked if path.startswith("snncompiler/") and path.endswith(".py")}
    want |= {f"snncompiler/_shipped/{path}" for path in tracked
             if path.startswith(("targets/", "models/")) and not path.endswith(".png")}
    assert want <= names, f"missing from the wheel: {sorted(want - names)}"


@pytest.mark.slow
def test_the_installed_package_finds_its_targets_and_models_from_anywhere(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                    "--target", str(site), str(wheel)], check=True, capture_output=True)
    probe = ("import json, snncompiler; from snncompiler.shipped import shipped_dir; "
             "from snncompiler.target import list_target_names, load_target; "
             "from snncompiler.dodging.evaluate import DEFINITION, shipped_weights; "
             "print(json.dumps({'package': snncompiler.__file__, 'targets': str(shipped_dir('targets')), "
             "'names': list_target_names(), 'board': load_target('kapoho-bay').name, "
             "'definition': str(DEFINITION), 'weights': str(shipped_weights(100))}))")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                          cwd=elsewhere, env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"})
    found = json.loads(done.stdout)
    for key in ("package", "targets", "definition", "weights"):
        assert found[key].startswith(str(site)), (key, found[key])
    assert "kapoho-bay" in found["names"] and found["board"] == "kapoho-bay"
    assert Path(found["weights"]).is_file() and Path(found["definition"]).is_file()

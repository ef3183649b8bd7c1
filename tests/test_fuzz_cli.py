"""Fuzz: absurd option values, outputs that are not what they seem, and kill -9 mid-compile.

Every numeric option of every command is given seeded variants of nan, inf, negative, zero,
huge and non-numeric values; each must be refused when the arguments are parsed (exit 2, the
option named). Outputs that are a device, a folder, a path under a file or an unwritable
folder must be refused before any work, writing nothing (no ``/dev/full.npz`` beside
``/dev/full``). A compile killed with SIGKILL while its temporary folder exists leaves that
folder behind; the next compile to the same output must remove it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fuzz_helpers import REPO, TINY_DEFINITION, assert_refused, run_in_process, snapshot
from snncompiler.events.readers import write_events_npz
from snncompiler.events.types import EventStream, make_events

SEED = 160
VARIANTS = 3

#: (argv before the option, option, kind, lowest legal value, highest legal value).
#: Kinds: "int"/"float" (low legal when not "open"), "size" (WxH).
OPTIONS = [
    (["compile", "m.py"], "--steps", "int", 1, 10_000),
    (["compile", "m.py"], "--weight-exponent", "int", -64, 64),
    (["verify", "b"], "--seed", "int", 0, 2**32 - 1),
    (["verify", "b"], "--samples", "int", 1, 1024),
    (["verify", "b"], "--rate", "float-open", 0, 1),
    (["kep", "e.npz", "-o", "k.npz"], "--window-ms", "float-open", 0, 8.64e7),
    (["kep", "e.npz", "-o", "k.npz"], "--radius", "float-open", 0, 100),
    (["kep", "e.npz", "-o", "k.npz"], "--tries", "int", 1, 10_000),
    (["kep", "e.npz", "-o", "k.npz"], "--seed", "int", 0, 2**32 - 1),
    (["kep", "e.npz", "-o", "k.npz"], "--size", "size", 1, 65536),
    (["events", "info", "e.txt"], "--sensor-size", "size", 1, 65536),
    (["simulate", "b", "--input", "r.npy"], "--window-ms", "float-open", 0, 8.64e7),
    (["export", "m.py", "--format", "nir", "-o", "n.nir"], "--dt-s", "float-open", 0, 1),
    (["dataset", "synth", "-o", "d"], "--n", "int", 1, 100_000),
    (["dataset", "synth", "-o", "d"], "--seed", "int", 0, 2**32 - 1),
    (["train", "--data", "d", "-o", "m.pt"], "--epochs", "int", 0, 100_000),
    (["train", "--data", "d", "-o", "m.pt"], "--lr", "float-open", 0, 10),
    (["train", "--data", "d", "-o", "m.pt"], "--kep-fraction", "float", 0, 1),
    (["train", "--data", "d", "-o", "m.pt"], "--threads", "int", 1, 1024),
    (["eval", "-o", "e"], "--windows", "int", 1, 10_000),
    (["demo"], "--n", "int", 1, 10_000),
    (["run", "b", "--source", "r.bag"], "--window-ms", "float-open", 0, 8.64e7),
    (["run", "b", "--source", "r.bag"], "--speed", "float", 0, 1000),
    (["run", "b", "--source", "r.bag"], "--duration-s", "float-open", 0, 1e7),
    (["run", "b", "--source", "r.bag"], "--queue-steps", "int", 1, 1 << 20),
    (["pack", "m.py", "-o", "p.pt"], "--steps", "int", 1, 10_000),
    (["pack", "m.py", "-o", "p.pt"], "--step-us", "int", 1, 1_000_000),
    (["experiment", "fig6", "--data", "d", "-o", "e"], "--n", "int", 1, 100_000),
    (["experiment", "fig6", "--data", "d", "-o", "e"], "--threads", "int", 1, 1024),
]


def _bad_values(kind: str, low: float, high: float, rng) -> list[str]:
    """Values outside what ``kind`` in ``low..high`` accepts: fresh ones each seed."""
    if kind == "size":
        side = int(rng.integers(1, 300))
        return [f"0x{side}", f"{side}x-{side}", f"nanx{side}", f"{high + side:.0f}x{side}",
                str(side), "axb"]
    values = ["nan", "inf", "-inf", "", "abc", f"{high * (1 + rng.random()) + 1:.6g}",
              f"{low - 1 - rng.integers(1, 10 ** 6)}"]
    if kind == "int":
        values += [f"{rng.integers(1, 9)}.5", "1e30"]
    if kind.endswith("open") or (kind == "int" and low == 1):
        values.append("0")
    return values


@pytest.mark.parametrize("prefix, option, kind, low, high", OPTIONS,
                         ids=[f"{o[0][0]}{o[1]}" for o in OPTIONS])
def test_absurd_option_values_are_refused_when_parsed(prefix, option, kind, low, high):
    rng = np.random.default_rng([SEED, OPTIONS.index((prefix, option, kind, low, high))])
    for value in _bad_values(kind, low, high, rng):
        argv = prefix + [f"{option}={value}" if value.startswith("-") or not value else option]
        argv += [] if argv[-1] != option else [value]
        assert_refused(run_in_process(argv), option)


# --- outputs -----------------------------------------------------------------------------------

@pytest.fixture()
def events_file(tmp_path) -> Path:
    rng = np.random.default_rng(SEED)
    n = 400
    events = make_events(np.sort(rng.integers(0, 50_000, n)), rng.integers(0, 32, n),
                         rng.integers(0, 24, n), rng.integers(0, 2, n).astype(bool))
    return write_events_npz(tmp_path / "ev.npz", EventStream(events, 32, 24, "fuzz"))


def _hostile_outputs(tmp_path: Path) -> dict[str, Path]:
    (tmp_path / "a-folder").mkdir()
    (tmp_path / "a-file").write_text("x")
    os.mkfifo(tmp_path / "a-fifo")
    os.symlink(tmp_path / "a-file", tmp_path / "a-link")
    return {"device": Path("/dev/full"), "folder": tmp_path / "a-folder",
            "under a file": tmp_path / "a-file" / "out", "fifo": tmp_path / "a-fifo",
            "symlink": tmp_path / "a-link", "unwritable": Path("/proc/snnc-fuzz-out")}


def test_kep_outputs_land_exactly_where_asked_or_nowhere(tmp_path, events_file):
    for what, out in _hostile_outputs(tmp_path).items():
        before = snapshot(tmp_path)
        for argv in (["kep", events_file, "-o", out],
                     ["kep", events_file, "-o", tmp_path / "key.npz", "--png", out]):
            assert_refused(run_in_process(argv), out, root=tmp_path, before=before)
            assert not Path(f"{out}.npz").exists() and not Path(f"{out}.png").exists(), what
    assert run_in_process(["kep", events_file, "-o", tmp_path / "key"])[0] == 0
    assert (tmp_path / "key").is_file() and not (tmp_path / "key.npz").exists()


@pytest.fixture(scope="module")
def tiny_build(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("tiny")
    (work / "tiny.py").write_text(TINY_DEFINITION)
    assert run_in_process(["compile", work / "tiny.py", "--target", "kapoho-bay",
                           "-o", work / "build"])[0] == 0
    np.save(work / "raster.npy", np.zeros((3, 32), np.int64))
    return work / "build"


def test_simulate_export_and_compile_refuse_hostile_outputs_first(tmp_path, tiny_build):
    raster, model = tiny_build.parent / "raster.npy", tiny_build.parent / "tiny.py"
    for what, out in _hostile_outputs(tmp_path).items():
        before = snapshot(tmp_path)
        for argv in (["simulate", tiny_build, "--input", raster, "--raster", out],
                     ["export", tiny_build, "--format", "netx", "-o", out],
                     ["export", model, "--format", "nir", "-o", out]):
            assert_refused(run_in_process(argv), out, root=tmp_path, before=before)
            assert not Path(f"{out}.png").exists(), what
        if what != "folder":  # an empty folder is a fine build destination
            message = assert_refused(run_in_process(["compile", model, "--target", "kapoho-bay",
                                                     "-o", out]), out, root=tmp_path, before=before)
            assert "[snnc] load" not in message, "refused only after the work"


# --- kill -9 -------------------------------------------------------------------------------

#: Runs ``snnc compile`` with the move of its finished temporary folder into place replaced by
#: a wait: the build is whole in ``.NAME.tmp-PID-*``, the ready file says so, and the signal
#: always lands mid-emit (a poll for a folder that lives a few milliseconds can miss it).
_HELD_COMPILE = """
import sys, time
from pathlib import Path
import snncompiler.artifact.io as artifact_io
from snncompiler.cli import main

def hold(staged, dest):
    Path(sys.argv[1]).write_text(str(staged))
    time.sleep(600)

artifact_io._replace_directory = hold
sys.exit(main(sys.argv[2:]))
"""


def _spawn_held_compile(model: Path, out: Path, ready: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-c", _HELD_COMPILE, str(ready), "compile",
                             str(model), "--target", "kapoho-bay", "-o", str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _temporaries(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir()
                  if p.name.startswith((f".{out.name}.tmp-", f".{out.name}.old-")))


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGKILL, signal.SIGTERM])
def test_a_compile_killed_mid_emit_leaves_nothing_the_next_compile_keeps(tmp_path, sig):
    """Kill DodgeNet's compile while its whole build sits in the temporary folder; the output
    is absent or whole, and the next compile to the same output sweeps the dead temporaries."""
    model, out, ready = REPO / "models" / "dodgenet.py", tmp_path / "build", tmp_path / "ready"
    proc = _spawn_held_compile(model, out, ready)
    deadline = time.monotonic() + 300
    while proc.poll() is None and not ready.exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ready.exists(), f"the compile ended (rc {proc.poll()}) before it emitted its build"
    assert _temporaries(out), "the temporary folder the compile emitted into is missing"
    proc.send_signal(sig)
    proc.wait(timeout=60)
    assert _temporaries(out), "a killed process cannot clean up: its temporary stays behind"
    assert not out.exists() or run_in_process(["inspect", out])[0] == 0
    tiny = tmp_path / "tiny.py"
    tiny.write_text(TINY_DEFINITION)
    assert run_in_process(["compile", tiny, "--target", "kapoho-bay", "-o", out])[0] == 0
    assert _temporaries(out) == [] and run_in_process(["inspect", out])[0] == 0

"""Fuzz: hostile model files, checkpoints, NIR files, recordings, targets and recipes.

Every class is generated with fresh seeded variants (which exception, which shape, which
bytes, which field) and must end with exit 2, one message naming the file and the problem,
no traceback and no file written. The classes whose point is memory (zip bombs, datasets
declaring gigabytes, ``/dev/zero``) or hangs (FIFOs, hopeless targets) run in a subprocess
under :data:`fuzz_helpers.MEMORY_CAP_BYTES` and a timeout.
"""

from __future__ import annotations

import os
import pickle
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
import yaml

from fuzz_helpers import TINY_DEFINITION, assert_refused, run_in_process, run_limited, snapshot
from snncompiler.target import TARGETS_DIR

SEED = 1616
VARIANTS = 4


def _rng(*key) -> np.random.Generator:
    return np.random.default_rng([SEED, *key])


def _compile(model: Path, *extra) -> list:
    return ["compile", model, "--target", "kapoho-bay", "--until", "quantize", *extra]


# --- model definitions ---------------------------------------------------------------------

def _definition(rng) -> tuple[str, str]:
    """A hostile definition's source and the words its message must hold."""
    error = str(rng.choice(["ValueError", "KeyError", "ZeroDivisionError", "RuntimeError"]))
    shape = rng.choice(['"abc"', "(-1, 4)", "(0,)", "(10**6, 10**6)", "[2.5, 3]", "True", "()",
                        "(1, 2, 3, 4, 5)", "None"])
    code = int(rng.integers(0, 4))
    kinds = {
        "build raises": (f"def build():\n    raise {error}('boom')\n", f"raises {error}"),
        "build recurses": ("def build():\n    return build()\n", "RecursionError"),
        "build exits": (f"import sys\ndef build():\n    sys.exit({code})\n", "sys.exit"),
        "import exits": (f"import sys\nsys.exit({code})\n", "fails to import"),
        "returns no module": (f"def build():\n    return {shape}\n", "not a torch.nn.Module"),
        "bad INPUT_SHAPE": (TINY_DEFINITION.replace("(2, 4, 4)", shape), "INPUT_SHAPE"),
        "example_input raises": (TINY_DEFINITION.replace("INPUT_SHAPE = (2, 4, 4)", "")
                                 + f"def example_input():\n    raise {error}('no')\n", "example_input"),
        "empty Sequential": ("from torch import nn\nINPUT_SHAPE = (2, 4, 4)\n"
                             "def build():\n    return nn.Sequential()\n", "no synapse layer"),
        "forward fails": (TINY_DEFINITION.replace("Linear(32", "Linear(31"), "does not run"),
    }
    name = sorted(kinds)[int(rng.integers(len(kinds)))]
    return kinds[name]


@pytest.mark.parametrize("variant", range(3 * VARIANTS))
def test_hostile_definitions_are_user_errors(tmp_path, variant):
    source, words = _definition(_rng(1, variant))
    model = tmp_path / "model.py"
    model.write_text(source)
    before = snapshot(tmp_path)
    message = assert_refused(run_in_process(_compile(model)), model, root=tmp_path, before=before)
    assert words in message


@pytest.mark.parametrize("padding", [1, 2, 3])
def test_a_conv_whose_taps_all_fall_in_the_padding_is_a_user_error(tmp_path, padding):
    """A 1x1 input, kernel 1, stride padding + 1: every output sits in the padding."""
    model = tmp_path / "pad.py"
    model.write_text(TINY_DEFINITION.replace("(2, 4, 4)", "(1, 1, 1)").replace(
        "snn.Flatten(), snn.Linear(32, 4)", f"snn.Conv2d(1, 2, 1, stride={padding + 1}, padding={padding})"))
    argv = ["compile", model, "--target", "wolf-mountain", "-o", tmp_path / "build"]
    assert "padding" in assert_refused(run_in_process(argv), "layer 0 (Conv2d)")


@pytest.mark.parametrize("variant", range(2))
def test_a_threshold_limited_pool_keeps_its_weight_exact_and_verifies(tmp_path, variant):
    """A pool whose threshold, not its weight, limits the scale still realises 1/k^2 exactly:
    the build verifies against its chip-equivalent float model."""
    threshold = float(_rng(11, variant).uniform(100, 5000))
    model = tmp_path / "pool.py"
    model.write_text(TINY_DEFINITION.replace("snn.Flatten(), snn.Linear(32, 4), snn.CubaLIF()",
                                             f"snn.AvgPool2d(2), snn.CubaLIF(threshold={threshold})"))
    out = tmp_path / "build"
    assert run_in_process(["compile", model, "--target", "wolf-mountain", "-o", out])[0] == 0
    status, stdout, err = run_in_process(["verify", out, "--model", model, "--samples", "2"])
    assert status == 0 and "reference_vs_chip_equivalent: 1/1 layers identical" in stdout, err


@pytest.mark.slow
def test_a_network_over_the_board_writes_its_failure_report(tmp_path):
    """Linear(1, 140000) needs 137 cores of wolf-mountain's 128: a report, not a crash."""
    model = tmp_path / "wide.py"
    model.write_text(TINY_DEFINITION.replace("(2, 4, 4)", "(1,)").replace(
        "snn.Flatten(), snn.Linear(32, 4)", "snn.Linear(1, 140000)"))
    out = tmp_path / "build"
    argv = ["compile", model, "--target", "wolf-mountain", "-o", out]
    before = snapshot(tmp_path)
    message = assert_refused(run_in_process(argv), "does not fit wolf-mountain", root=tmp_path,
                             before=before, allowed={"build.failed", "build.failed/report.html",
                                                     "build.failed/placement.json"})
    assert "placement report written" in message
    assert run_in_process(["inspect", out.parent / "build.failed"])[0] == 0


# --- checkpoints ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def definition(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("definition") / "tiny.py"
    path.write_text(TINY_DEFINITION)
    return path


def _zip_bytes(records: dict[str, bytes], compression=zipfile.ZIP_STORED) -> bytes:
    import io
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression) as archive:
        for name, data in records.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _forged_size(data: bytes, size: int) -> bytes:
    """A zip whose central directory declares ``size`` uncompressed bytes for each record."""
    out = bytearray(data)
    at = out.find(b"PK\x01\x02")
    while at >= 0:
        out[at + 24:at + 28] = size.to_bytes(4, "little")
        at = out.find(b"PK\x01\x02", at + 4)
    return bytes(out)


def _checkpoint(rng, tmp_path: Path) -> tuple[bytes, str]:
    """A hostile weights file's bytes and the words its message must hold."""
    weight = torch.from_numpy(rng.standard_normal((4, 32)).astype(np.float32))
    kind = int(rng.integers(7))
    buffer_path = tmp_path / "made.pt"
    if kind == 0:
        return rng.bytes(int(rng.integers(1, 5000))), "not a torch checkpoint"
    if kind == 1:
        return b"weights = [1, 2, 3]\n" * int(rng.integers(1, 50)), "not a torch checkpoint"
    if kind == 2:
        return pickle.dumps({"1.weight": weight.numpy()}), "bare pickle"
    if kind == 3:
        torch.save({"1.weight": weight.to_sparse()}, buffer_path)
        return buffer_path.read_bytes(), "sparse"
    if kind == 4:
        torch.save({"1.weight": weight.to(torch.complex64)}, buffer_path)
        return buffer_path.read_bytes(), "complex"
    if kind == 5:
        torch.save(torch.nn.Linear(32, 4), buffer_path)
        return buffer_path.read_bytes(), "pickled Python objects"
    torch.save({"1.weight": weight}, buffer_path)
    return _forged_size(buffer_path.read_bytes(), int(rng.integers(2**30 + 1, 2**32))), "zip bomb"


@pytest.mark.parametrize("variant", range(2 * VARIANTS))
def test_hostile_checkpoints_are_refused_with_what_they_are(definition, tmp_path, variant):
    data, words = _checkpoint(_rng(2, variant), tmp_path)
    weights = tmp_path / "weights.pt"
    weights.write_bytes(data)
    before = snapshot(tmp_path)
    message = assert_refused(run_in_process(_compile(definition, "--weights", weights)), weights,
                             root=tmp_path, before=before)
    assert words in message


@pytest.mark.slow
def test_a_real_zip_bomb_checkpoint_stays_small(definition, tmp_path):
    """1.25 GiB of zeros deflated to about a megabyte, inflated by nothing."""
    zeros = bytes(1 << 24)
    path = tmp_path / "bomb.pt"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("bomb/data.pkl", pickle.dumps({}))
        with archive.open("bomb/data/0", "w", force_zip64=True) as record:
            for _ in range(80):
                record.write(zeros)
    assert path.stat().st_size < 8 << 20
    assert "zip bomb" in assert_refused(run_limited(_compile(definition, "--weights", path)), path)


# --- NIR and HDF5 ----------------------------------------------------------------------------

def _huge_hdf5(path: Path, rng, group: str) -> None:
    """A small file whose compressed, never-written dataset declares gigabytes."""
    side = int(rng.integers(40_000, 200_000))
    with h5py.File(path, "w") as file:
        file.create_dataset(f"{group}/weight", shape=(side, side), dtype="f8", chunks=(64, 64),
                            compression="gzip")


@pytest.mark.parametrize("variant", range(2))
def test_nir_and_hdf5_events_declaring_gigabytes_are_refused_unread(tmp_path, variant):
    rng = _rng(3, variant)
    nir_file, events = tmp_path / "net.nir", tmp_path / "ev.h5"
    _huge_hdf5(nir_file, rng, "node/nodes/fc")
    _huge_hdf5(events, rng, "events")
    assert nir_file.stat().st_size < 1 << 20
    assert "limit" in assert_refused(run_limited(_compile(nir_file)), nir_file)
    assert "limit" in assert_refused(run_in_process(["events", "info", events]), events)


def test_random_bytes_nir_is_a_user_error(tmp_path):
    path = tmp_path / "junk.nir"
    path.write_bytes(_rng(4).bytes(3000))
    assert_refused(run_in_process(_compile(path)), path)


# --- recordings ----------------------------------------------------------------------------

def _text_events(rng) -> tuple[str, str]:
    """A hostile text event file and the words its message must hold."""
    n = int(rng.integers(3, 50))
    rows = [f"{i * 1e-3:.6f} {rng.integers(8)} {rng.integers(8)} {rng.integers(2)}" for i in range(n)]
    bad = int(rng.integers(n))
    kind = int(rng.integers(5))
    if kind == 0:
        rows[bad] = f"{rng.choice(['nan', 'inf', '-inf'])} 1 1 1"
        return "\n".join(rows), "nan or inf"
    if kind == 1:
        rows[bad] = f"0.1 {rng.choice(['nan', 'inf'])} 1 1"
        return "\n".join(rows), "nan or inf"
    if kind == 2:
        rows[bad] = "0.1 1 1 1 " + " ".join(["1"] * int(rng.integers(1, 5)))
        return "\n".join(rows), "columns"
    if kind == 3:
        rows[bad] = "1" * int(rng.integers(300, 100_000))
        return "\n".join(rows), "longer than"
    rows[bad] = "1e300 1 1 1"
    return "\n".join(rows), "column t"


@pytest.mark.parametrize("variant", range(2 * VARIANTS))
def test_hostile_text_events_are_refused(tmp_path, variant):
    text, words = _text_events(_rng(5, variant))
    path = tmp_path / "ev.txt"
    path.write_text(text)
    argv = ["events", "info", path, "--columns", "txyp", "--sensor-size", "8x8"]
    assert words in assert_refused(run_in_process(argv), path)


def test_non_ascii_text_events_are_refused(tmp_path):
    path = tmp_path / "ev.txt"
    path.write_bytes(b"0.1 1 1 1\n" + _rng(6).bytes(200))
    assert_refused(run_in_process(["events", "info", path, "--columns", "txyp",
                                   "--sensor-size", "8x8"]), path)


@pytest.mark.parametrize("variant", range(VARIANTS))
def test_corrupt_bags_are_typed_errors(tmp_path, variant):
    rng = _rng(7, variant)
    path = tmp_path / "rec.bag"
    head = b"#ROSBAG V2.0\n" if variant % 2 else b""
    path.write_bytes(head + rng.bytes(int(rng.integers(10, 20_000))))
    assert_refused(run_in_process(["events", "info", path]), path)


@pytest.mark.parametrize("variant", range(VARIANTS))
def test_damaged_shipped_bags_are_typed_errors(shared_data, tmp_path, variant):
    rng = _rng(8, variant)
    source = sorted(shared_data.glob("*.bag"))[variant % 2]
    data = np.frombuffer(source.read_bytes(), np.uint8).copy()
    if variant < 2:
        data = data[:int(rng.integers(20, data.size - 1))]
    else:
        data[rng.integers(0, data.size, 64)] = rng.integers(0, 256, 64)
    path = tmp_path / source.name
    path.write_bytes(data.tobytes())
    status, _, err = run_in_process(["events", "info", path])
    assert status in (0, 2) and "Traceback" not in err, err  # a flipped payload byte may still read


# --- targets and recipes -------------------------------------------------------------------

def _hostile_target(tmp_path: Path, rng) -> str:
    chip = yaml.safe_load((TARGETS_DIR / "loihi1.yaml").read_text())
    board = {"name": "hostile", "chip": "chip.yaml", "n_chips": 1, "chip_grid": [1, 1]}
    kind = int(rng.integers(7))
    if kind == 0:
        chip["core"]["compartments"] = int(10 ** rng.integers(7, 13))
    elif kind == 1:
        chip["registers"]["weight_bits"] = int(rng.choice([17, 32, 64, 1000]))
    elif kind == 2:
        chip["registers"]["voltage"] = {"min": 0, "max": 0}
    elif kind == 3:
        board.update(n_chips=10 ** 9, chip_grid=[10 ** 5, 10 ** 4])
    elif kind == 4:
        chip["embedded_x86_cores"] = 0
    elif kind == 5:
        chip["energy"]["synaptic_op_pj"] = float(rng.choice([1e308, 1e30, float("inf")]))
    else:
        chip["registers"]["decay_u"] = {"min": 0, "max": int(10 ** rng.integers(6, 12))}
    (tmp_path / "chip.yaml").write_text(yaml.safe_dump(chip))
    (tmp_path / "board.yaml").write_text(yaml.safe_dump(board))
    return "board.yaml" if kind == 3 else "chip.yaml"


@pytest.mark.parametrize("variant", range(2 * VARIANTS))
def test_impossible_targets_are_refused(definition, tmp_path, variant):
    culprit = _hostile_target(tmp_path, _rng(9, variant))
    argv = ["compile", definition, "--target", tmp_path / "board.yaml", "--until", "quantize"]
    assert_refused(run_in_process(argv), tmp_path / culprit)


def test_a_fifo_or_dev_zero_recipe_neither_hangs_nor_fills_memory(tmp_path):
    fifo = tmp_path / "recipe.yaml"
    os.mkfifo(fifo)
    assert "FIFO" in assert_refused(run_limited(["compile", "--config", fifo], timeout=60), fifo)
    assert_refused(run_limited(["compile", "--config", "/dev/zero"], timeout=60), "/dev/zero")
    fifo_events = tmp_path / "ev.aedat4"
    os.mkfifo(fifo_events)
    assert_refused(run_limited(["events", "info", fifo_events], timeout=60), fifo_events)


@pytest.mark.slow
def test_a_hopeless_target_is_refused_before_partitioning(tmp_path):
    chip = yaml.safe_load((TARGETS_DIR / "loihi1.yaml").read_text())
    chip["core"]["compartments"] = 1
    (tmp_path / "chip.yaml").write_text(yaml.safe_dump(chip))
    board = tmp_path / "board.yaml"
    board.write_text(yaml.safe_dump({"name": "one", "chip": "chip.yaml", "n_chips": 1,
                                     "chip_grid": [1, 1]}))
    model = Path(__file__).resolve().parents[1] / "models" / "dodgenet.py"
    message = assert_refused(run_limited(["compile", model, "--target", board, "-o", tmp_path / "b"],
                                         timeout=120), "cannot fit")
    assert "33282 cores" in message

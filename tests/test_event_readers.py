"""Event readers: real recordings, files written here, truncated and corrupt copies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from snncompiler.cli import main
from snncompiler.errors import EventFormatError
from snncompiler.events.evt3 import decode_evt3
from snncompiler.events.readers import (read_events, write_events_hdf5, write_events_npz)
from snncompiler.events.types import EVENT_DTYPE, EventStream, make_events

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
AEDAT = DATA / "davis346_cars.aedat4"
DVS_BAG = DATA / "davis346_cars_dvs_msgs.bag"
EVT3_BAG = DATA / "prophesee_evt3_event_camera_msgs.bag"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"real recordings not found at {DATA}")


@pytest.fixture(scope="module")
def davis() -> EventStream:
    if not AEDAT.is_file():
        pytest.skip(f"real recordings not found at {DATA}")
    return read_events(AEDAT)


def small_stream(n: int = 500, seed: int = 0) -> EventStream:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, 10**6, n)) + 1_600_000_000_000_000
    events = make_events(t, rng.integers(0, 346, n), rng.integers(0, 260, n), rng.integers(0, 2, n))
    return EventStream(events, 346, 260, "test")


@needs_data
def test_aedat4_and_dvs_bag_agree_event_for_event(davis):
    bag = read_events(DVS_BAG)
    assert len(davis) == len(bag) == 78_830
    assert (davis.width, davis.height) == (bag.width, bag.height) == (346, 260)
    assert davis.events.dtype == bag.events.dtype == EVENT_DTYPE
    np.testing.assert_array_equal(davis.events, bag.events)
    assert 0.50 < davis.events["p"].mean() < 0.54  # README: 52% ON
    assert abs(davis.duration_us / 1e6 - 2.36) < 0.01


@needs_data
def test_dvs_fast_path_matches_rosbags_object_decoding():
    """Oracle: rosbags' own per-Event Python objects for the first messages."""
    from rosbags.highlevel import AnyReader

    with AnyReader([DVS_BAG]) as reader:
        expected = []
        for k, (conn, _, raw) in enumerate(reader.messages()):
            if k == 5:
                break
            for e in reader.deserialize(raw, conn.msgtype).events:
                t_us = e.ts.sec * 1_000_000 + e.ts.nanosec // 1000
                expected.append((t_us, e.x, e.y, int(e.polarity)))
    got = read_events(DVS_BAG).events[:len(expected)]
    assert [tuple(int(v) for v in row) for row in got] == expected


def reference_evt3(words: np.ndarray) -> list[tuple[int, int, int, int]]:
    """A plain word-by-word EVT 3.0 state machine (Prophesee's documented semantics)."""
    events, y, base_x, pol, low, high, epoch, seen_high = [], None, 0, 0, 0, None, 0, False
    for w in map(int, words):
        kind, payload = w >> 12, w & 0xFFF
        if kind == 0x8:
            if high is not None and payload < high:
                epoch += 1
            high, seen_high = payload, True
        elif kind == 0x6:
            low = payload
        elif kind == 0x0:
            y = payload & 0x7FF
        elif kind == 0x3:
            base_x, pol = payload & 0x7FF, payload >> 11
        elif kind in (0x2, 0x4, 0x5) and seen_high and y is not None:
            t = ((high + 4096 * epoch) << 12) | low
            if kind == 0x2:
                events.append((t, payload & 0x7FF, y, payload >> 11))
                continue
            n = 12 if kind == 0x4 else 8
            events += [(t, base_x + i, y, pol) for i in range(n) if payload >> i & 1]
            base_x += n
    return events


def test_evt3_hand_written_words():
    words = np.array([0x8000 | 5, 0x6000 | 7, 0x0000 | 10, 0x2000 | 0x800 | 3,  # one ON at x=3
                      0x3000 | 100, 0x4000 | 0b101, 0x5000 | 0b11,          # OFF vector
                      0x6000 | 9, 0x0000 | 11, 0x2000 | 4], np.uint16)
    got = [tuple(int(v) for v in e) for e in decode_evt3(words.view(np.uint8))]
    t0, t1 = (5 << 12) | 7, (5 << 12) | 9
    assert got == [(t0, 3, 10, 1), (t0, 100, 10, 0), (t0, 102, 10, 0), (t0, 112, 10, 0),
                   (t0, 113, 10, 0), (t1, 4, 11, 0)]
    assert got == reference_evt3(words)


def test_evt3_time_high_wraps_and_odd_length_fails():
    words = np.array([0x8000 | 4095, 0x0000 | 1, 0x2000 | 1, 0x8000 | 0, 0x2000 | 2], np.uint16)
    t = decode_evt3(words.view(np.uint8))["t"]
    assert t.tolist() == [4095 << 12, 4096 << 12]
    with pytest.raises(EventFormatError, match="odd number of bytes"):
        decode_evt3(np.zeros(3, np.uint8))


@needs_data
def test_evt3_bag_matches_reference_decoder():
    from rosbags.highlevel import AnyReader

    stream = read_events(EVT3_BAG)
    assert len(stream) == 343_474 and (stream.width, stream.height) == (640, 480)
    assert abs(stream.duration_us / 1e6 - 2.08) < 0.01
    assert (np.diff(stream.events["t"]) >= 0).all()
    with AnyReader([EVT3_BAG]) as reader:
        payloads = [reader.deserialize(raw, conn.msgtype).events
                    for k, (conn, _, raw) in zip(range(40), reader.messages())]
    words = np.concatenate(payloads).view("<u2")
    expected = reference_evt3(words)
    got = [tuple(int(v) for v in e) for e in stream.events[:len(expected)]]
    assert len(expected) > 1000 and got == expected


def write_text(path: Path, stream: EventStream, columns: str) -> Path:
    ev = stream.events
    with path.open("w") as f:
        f.write("# events\n")
        for t, x, y, p in zip(ev["t"], ev["x"], ev["y"], ev["p"]):
            row = {"t": f"{(t - ev['t'][0]) / 1e6:.6f}" if columns == "txyp" else str(t),
                   "x": str(x), "y": str(y), "p": str(p)}
            f.write(" ".join(row[c] for c in columns) + "\n")
    return path


@pytest.mark.parametrize("columns", ["txyp", "xypt"])
def test_text_round_trip_and_wrong_column_choice(tmp_path, columns):
    stream = small_stream()
    path = write_text(tmp_path / "ev.txt", stream, columns)
    back = read_events(path, columns=columns, sensor_size=(346, 260))
    offset = stream.events["t"][0] if columns == "txyp" else 0
    np.testing.assert_array_equal(back.events["t"], stream.events["t"] - offset)
    for name in "xyp":
        np.testing.assert_array_equal(back.events[name], stream.events[name])
    wrong = "xypt" if columns == "txyp" else "txyp"
    with pytest.raises(EventFormatError, match=f"does not read as '{wrong}'"):
        read_events(path, columns=wrong, sensor_size=(346, 260))


def test_text_needs_explicit_options(tmp_path):
    path = write_text(tmp_path / "ev.txt", small_stream(20), "txyp")
    with pytest.raises(EventFormatError, match="columns=None") as info:
        read_events(path)
    assert "sensor_size" in info.value.message
    with pytest.raises(EventFormatError, match="values are not integers in 0..99"):
        read_events(path, columns="txyp", sensor_size=(100, 100))
    (tmp_path / "bad.txt").write_text("0.1 1 2\n0.2 1 2 1\n")
    with pytest.raises(EventFormatError, match="not a table of numbers"):
        read_events(tmp_path / "bad.txt", columns="txyp", sensor_size=(346, 260))


@pytest.mark.parametrize("suffix,writer", [(".npz", write_events_npz), (".h5", write_events_hdf5)])
def test_own_formats_round_trip_and_truncation(tmp_path, suffix, writer):
    stream = small_stream()
    path = writer(tmp_path / f"ev{suffix}", stream)
    back = read_events(path)
    np.testing.assert_array_equal(back.events, stream.events)
    assert (back.width, back.height) == (346, 260)
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(EventFormatError, match="not a readable"):
        read_events(cut)


def test_npz_with_pickled_objects_or_missing_keys_is_refused(tmp_path):
    np.savez(tmp_path / "obj.npz", t=np.array([{"evil": 1}], dtype=object))
    with pytest.raises(EventFormatError, match=r"obj\.npz\[t\] .* never unpickled"):
        read_events(tmp_path / "obj.npz")
    np.savez(tmp_path / "keys.npz", t=np.zeros(3))
    with pytest.raises(EventFormatError, match="missing x, y, p, width, height"):
        read_events(tmp_path / "keys.npz")


@needs_data
@pytest.mark.parametrize("source,fraction", [(AEDAT, 0.5), (DVS_BAG, 0.5), (EVT3_BAG, 0.3)])
def test_truncated_recordings_fail_clearly(tmp_path, source, fraction):
    cut = tmp_path / f"cut{source.suffix}"
    cut.write_bytes(source.read_bytes()[: int(source.stat().st_size * fraction)])
    with pytest.raises(EventFormatError, match="not a readable"):
        read_events(cut)


@pytest.mark.parametrize("suffix", [".aedat4", ".bag", ".h5"])
def test_junk_files_fail_clearly(tmp_path, suffix):
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(b"this is not an event file\n" * 10)
    with pytest.raises(EventFormatError, match="not a readable"):
        read_events(path)


@needs_data
def test_bag_topic_and_sensor_size_choices():
    with pytest.raises(EventFormatError, match="(?s)no event topic '/nope'.*/dvs/events"):
        read_events(DVS_BAG, topic="/nope")
    assert len(read_events(DVS_BAG, topic="/dvs/events")) == 78_830
    with pytest.raises(EventFormatError, match="the file says the sensor is 346x260"):
        read_events(AEDAT, sensor_size=(128, 128))


def test_unknown_suffix_and_missing_file(tmp_path):
    (tmp_path / "ev.bin").write_bytes(b"x")
    with pytest.raises(EventFormatError, match="cannot tell the event format"):
        read_events(tmp_path / "ev.bin")
    with pytest.raises(EventFormatError, match="missing.aedat4 does not exist"):
        read_events(tmp_path / "missing.aedat4")


@needs_data
def test_cli_events_info_json(capsys):
    assert main(["events", "info", str(DVS_BAG), "--format", "json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["events"] == 78_830 and (data["width"], data["height"]) == (346, 260)
    assert abs(data["rate_events_per_s"] - 78_830 / data["duration_s"]) < 1e-6
    assert 0.5 < data["on_fraction"] < 0.54


def test_cli_events_info_text_and_user_error(tmp_path, capsys):
    path = write_text(tmp_path / "ev.txt", small_stream(50), "xypt")
    assert main(["events", "info", str(path), "--columns", "xypt", "--sensor-size", "346x260"]) == 0
    assert "50" in capsys.readouterr().out
    assert main(["events", "info", str(path), "--columns", "txyp",
                 "--sensor-size", "346x260"]) == 2
    assert "does not read as 'txyp'" in capsys.readouterr().err

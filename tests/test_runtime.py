"""The robot loop: ``snnc run`` against ``snnc simulate --window-ms``, the serial link through a
pseudo-terminal, UDP packets with faults, the overload policy and the Python API."""

from __future__ import annotations

import json
import os
import socket
import threading
import time

import numpy as np
import pytest

from snncompiler.cli import main
from snncompiler.events import EventStream, make_events, write_events_npz
from snncompiler.runtime import Runtime, UdpSource, run_loop
from snncompiler.runtime.assemble import Step
from snncompiler.runtime.packets import encode_packet
from snncompiler.runtime.queue import StepQueue
from snncompiler.events.types import EVENT_DTYPE
from test_simulate_verify_cli import MODEL as CLI_MODEL

#: The 8x8 model of the simulate tests with two outputs (a dodging-like network) whose
#: counts differ from window to window.
MODEL = (CLI_MODEL.replace("snn.Linear(64, 3)", "snn.Linear(64, 2)")
         .replace("model[5].weight.abs_().mul_(12.0)", "model[5].weight.mul_(2.0)"))


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    """A two-output (dodging-like) 8x8 network compiled by ``snnc compile``."""
    folder = tmp_path_factory.mktemp("run")
    (folder / "two.py").write_text(MODEL)
    assert main(["compile", str(folder / "two.py"), "--target", "wolf-mountain", "-o",
                 str(folder / "build")]) == 0
    return folder / "build"


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """100 ms of random events on a 16x12 sensor (resized to 8x8 by both paths)."""
    rng = np.random.default_rng(5)
    n = 1500
    t = np.sort(rng.integers(0, 100_000, n)) + 1_000_000
    x, y, p = rng.integers(0, 16, n), rng.integers(0, 12, n), rng.integers(0, 2, n)
    path = tmp_path_factory.mktemp("rec") / "ev.npz"
    return write_events_npz(path, EventStream(make_events(t, x, y, p), 16, 12))


def run_cli(capsys, *args) -> tuple[int, list[dict]]:
    capsys.readouterr()
    status = main(["run", *map(str, args), "--format", "jsonl"])
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line.strip()]
    return status, lines


def simulate_cli(capsys, build, source, *options) -> dict:
    capsys.readouterr()
    assert main(["simulate", str(build), "--input", str(source), *options, "--format", "json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("options", [(), ("--kep",)])
def test_run_actions_equal_simulate_window_for_window(build, recording, capsys, options):
    expected = simulate_cli(capsys, build, recording, "--window-ms", "30", *options)
    status, lines = run_cli(capsys, build, "--source", recording, "--window-ms", 30, "--speed", 0,
                            *options)
    assert status == 0
    windows, summary = lines[:-1], lines[-1]["summary"]
    assert [w["counts"] for w in windows] == expected["output_counts"]
    assert [w["action"] for w in windows] == expected["actions"]
    assert len(windows) == 3 and any(sum(w["counts"]) for w in windows)
    assert {w["action"]["direction"] for w in windows} - {"stay"}  # a real decision among them
    assert summary["windows"] == 3 and summary["dropped_steps"] == 0
    with np.load(recording) as data:
        t0 = int(data["t"][0])
    assert [(w["start_us"], w["end_us"]) for w in windows] == [
        (t0 + 30_000 * k, t0 + 30_000 * (k + 1)) for k in range(3)]


def test_run_replays_the_real_recording_like_simulate(build, shared_data, capsys):
    source = shared_data / "davis346_cars.aedat4"
    expected = simulate_cli(capsys, build, source, "--window-ms", "100")
    status, lines = run_cli(capsys, build, "--source", source, "--window-ms", 100, "--speed", 0)
    assert status == 0 and len(lines) - 1 == len(expected["output_counts"]) == 23
    assert [w["counts"] for w in lines[:-1]] == expected["output_counts"]
    assert [w["action"] for w in lines[:-1]] == expected["actions"]


def test_run_in_real_time_reports_latencies(build, recording, capsys):
    status, lines = run_cli(capsys, build, "--source", recording, "--window-ms", 30, "--speed", 4,
                            "--queue-steps", 10_000)  # a busy machine may stall the loop a while
    assert status == 0
    summary = lines[-1]["summary"]
    assert summary["windows"] == 3 and summary["dropped_steps"] == 0
    assert 0 <= summary["after_close_ms"]["median"] <= summary["after_close_ms"]["p99"]
    assert all(w["latency_ms"] >= w["after_close_ms"] for w in lines[:-1])


class FakeController(threading.Thread):
    """The chassis end of a pseudo-terminal: checks each 6-byte frame by hand and answers
    ``0x55, seq, sum`` (or stays silent)."""

    def __init__(self, master: int, answer: bool):
        super().__init__(daemon=True)
        self.master, self.answer, self.frames, self.problems = master, answer, [], []

    def run(self):
        buffer = b""
        while True:
            try:
                buffer += os.read(self.master, 64)
            except OSError:  # the other end closed
                return
            while len(buffer) >= 6:
                frame, buffer = buffer[:6], buffer[6:]
                if frame[0] != 0xAA or (frame[1] + frame[2] + frame[3] + frame[4]) % 256 != frame[5]:
                    self.problems.append(frame.hex())
                if frame[4] != len(self.frames) % 256:
                    self.problems.append(f"sequence {frame[4]} for frame {len(self.frames)}")
                self.frames.append(frame)
                if self.answer:
                    os.write(self.master, bytes([0x55, frame[4], (0x55 + frame[4]) % 256]))


def pty_pair():
    master, slave = os.openpty()
    return master, slave, os.ttyname(slave)


def test_serial_frames_reach_a_fake_controller_and_are_acknowledged(build, recording, capsys):
    master, slave, name = pty_pair()
    controller = FakeController(master, answer=True)
    controller.start()
    try:
        status, lines = run_cli(capsys, build, "--source", recording, "--window-ms", 30,
                                "--speed", 0, "--serial", name)
    finally:
        os.close(slave)
    assert status == 0 and not controller.problems
    windows = lines[:-1]
    assert len(controller.frames) == len(windows) == 3
    codes = {"stay": 0, "left": 1, "right": 2}
    for frame, window in zip(controller.frames, windows):
        assert frame[1] == codes[window["action"]["direction"]]
        assert frame[2] + 256 * frame[3] == round(1000 * window["action"]["speed"])
        assert 0 < window["serial_ms"] < 1000
    os.close(master)


def test_silent_or_missing_serial_port_is_a_clear_error(build, recording, capsys):
    master, slave, name = pty_pair()
    FakeController(master, answer=False).start()
    started = time.perf_counter()
    capsys.readouterr()
    status = main(["run", str(build), "--source", str(recording), "--window-ms", "30",
                   "--speed", "0", "--serial", name])
    assert status == 2 and time.perf_counter() - started < 10
    assert "did not acknowledge frame 0 within 100 ms" in capsys.readouterr().err
    os.close(slave)
    os.close(master)
    assert main(["run", str(build), "--source", str(recording), "--window-ms", "30",
                 "--serial", "/dev/snnc-no-such-tty"]) == 2
    assert "cannot open the chassis controller's serial port" in capsys.readouterr().err
    # Window without Table 3 counts: no speed to send.
    assert main(["run", str(build), "--source", str(recording), "--window-ms", "20",
                 "--serial", name]) == 2


def start_loop(source, runtime, results: list, stop: threading.Event, report: dict):
    """:func:`run_loop` in a thread; its report lands in ``report["r"]``."""
    worker = threading.Thread(target=lambda: report.update(
        r=run_loop(source, runtime, results.append, stop=stop)), daemon=True)
    worker.start()
    return worker


def wait_for(results: list, n: int, stop: threading.Event, worker, timeout_s: float = 10.0):
    """Wait (bounded) until ``n`` windows are decided, then stop the loop."""
    deadline = time.perf_counter() + timeout_s
    while len(results) < n and time.perf_counter() < deadline:
        time.sleep(0.01)
    stop.set()
    worker.join(timeout=5)
    assert not worker.is_alive()


def packet_events(rng, lo_us: int, hi_us: int, n: int) -> np.ndarray:
    return make_events(np.sort(rng.integers(lo_us, hi_us, n)), rng.integers(0, 16, n),
                       rng.integers(0, 12, n), rng.integers(0, 2, n))


def test_udp_burst_with_faults_is_counted_and_the_loop_survives(build):
    source = UdpSource("127.0.0.1", 0, slack_ms=500)  # a busy machine may stall the sender
    results, stop, report = [], threading.Event(), {}
    worker = start_loop(source, Runtime(build, window_ms=30), results, stop, report)
    rng = np.random.default_rng(2)
    chunks = [packet_events(rng, 10_000 * s, 10_000 * (s + 1), 40) for s in range(7)]
    chunks[0]["t"][0] = 0  # windows from t = 0: packets 0-2, 3-5, 6-8
    packets = [encode_packet(s, 16, 12, chunk) for s, chunk in enumerate(chunks)]
    bad_event = packet_events(rng, 0, 10, 1)
    bad_event["x"] = 16
    order = [0, 1, 2, 4, 3, 6]  # 3 arrives after 4 (reordered), 5 never (a gap)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for i, s in enumerate(order):
        sender.sendto(packets[s], source.address)
        if i == 1:
            for junk in (b"garbage", packets[2][:-5], encode_packet(99, 16, 12, bad_event),
                         b"XXXX" + packets[2][4:]):
                sender.sendto(junk, source.address)
    sender.close()
    wait_for(results, 2, stop, worker)
    counters = report["r"].source
    assert counters == {"packets": 6, "malformed_packets": 4, "sequence_gaps": 2,
                        "missing_packets": 2, "reordered_packets": 1}
    assert len(results) >= 2  # 0-30 ms and 30-60 ms closed; the loop kept running
    assert results[0].n_events == 3 * 40 and results[1].n_events == 2 * 40  # packet 5 lost
    assert report["r"].late_events == 0


def steps_of(events: np.ndarray, height: int, n_steps: int) -> list[Step]:
    from snncompiler.ir.event_map import input_address
    step = events["t"] // 1000
    return [Step(k, np.unique(input_address(events["x"][step == k], events["y"][step == k],
                                            events["p"][step == k], height)),
                 events[step == k], None, 0.0) for k in range(n_steps)]


def test_overload_drops_oldest_whole_steps_and_counts_them(build):
    queue = StepQueue(max_steps=3)
    rng = np.random.default_rng(4)
    ev = make_events(np.arange(50) * 100, rng.integers(0, 8, 50), rng.integers(0, 8, 50),
                     rng.integers(0, 2, 50))
    steps = steps_of(ev, 8, 5)
    for step in steps:
        queue.put(step)
    queue.end()
    kept = []
    while (step := queue.get()) is not None:
        kept.append(step)
    assert [s.index for s in kept] == [2, 3, 4]
    assert (queue.dropped_steps, queue.dropped_events) == (2, 20)
    # The network runs dropped steps empty: same counts as feeding them without input.
    with_gap, with_empty = Runtime(build, window_ms=5), Runtime(build, window_ms=5)
    with_gap.runner.t0_us = with_empty.runner.t0_us = 0
    blank = [Step(s.index, np.zeros(0, np.int64), np.empty(0, EVENT_DTYPE), None, 0.0)
             for s in steps[:2]]
    a = [r for s in kept for r in with_gap.runner.feed(s)]
    b = [r for s in blank + kept for r in with_empty.runner.feed(s)]
    assert len(a) == len(b) == 1 and a[0].counts == b[0].counts


def test_python_api_fed_in_chunks_equals_simulate(build, recording, capsys):
    expected = simulate_cli(capsys, build, recording, "--window-ms", "30")
    with np.load(recording) as data:
        events = make_events(data["t"], data["x"], data["y"], data["p"])
    runtime = Runtime(build, window_ms=30)
    results = []
    for chunk in np.array_split(events, [100, 101, 700, 1200]):
        results += runtime.feed(chunk, width=16, height=12)
    results += runtime.finish()
    assert [list(r.counts) for r in results] == expected["output_counts"]
    assert [r.action for r in results] == expected["actions"]


class FakeStore:
    def __init__(self, events):
        self.events = events

    def numpy(self):
        raw = np.empty(len(self.events), [("timestamp", "<i8"), ("x", "<i2"), ("y", "<i2"),
                                          ("polarity", "i1")])
        raw["timestamp"], raw["x"], raw["y"], raw["polarity"] = (
            self.events["t"], self.events["x"], self.events["y"], self.events["p"])
        return raw


class FakeCapture:
    """dv-processing's camera as far as the loop uses it: the first one unplugs after three
    batches of 10 ms, the next one delivers the rest."""

    opened: list[FakeCapture] = []

    def __init__(self, name):
        rng = np.random.default_rng(len(self.opened))
        first = 30_000 * len(self.opened)
        self.batches = [packet_events(rng, first + 10_000 * k, first + 10_000 * (k + 1), 30)
                        for k in range(3)]
        self.batches[0]["t"][0] = first
        self.opened.append(self)

    def isRunning(self):
        return bool(self.batches) or len(self.opened) > 1

    def getNextEventBatch(self):
        return FakeStore(self.batches.pop(0)) if self.batches else None

    def getEventResolution(self):
        return (16, 12)


def test_camera_disconnect_is_counted_and_the_loop_goes_on(build, monkeypatch):
    import types
    from snncompiler.runtime import CameraSource
    fake = types.SimpleNamespace(io=types.SimpleNamespace(CameraCapture=FakeCapture))
    monkeypatch.setitem(__import__("sys").modules, "dv_processing", fake)
    FakeCapture.opened.clear()
    results, stop, report = [], threading.Event(), {}
    camera = CameraSource(slack_ms=500)  # a busy machine may stall the reconnection
    wait_for(results, 2, stop, start_loop(camera, Runtime(build, window_ms=30), results, stop, report))
    assert report["r"].source == {"disconnects": 1, "reconnect_failures": 0}
    assert len(FakeCapture.opened) == 2
    assert [r.n_events for r in results[:2]] == [90, 90]  # both cameras' events, in windows


def test_camera_without_dv_processing_is_a_clear_error(build, recording, capsys):
    try:
        import dv_processing  # noqa: F401
        pytest.skip("dv-processing is installed: the missing-extra message cannot show")
    except ImportError:
        pass
    capsys.readouterr()
    assert main(["run", str(build), "--source", "camera"]) == 2
    assert "needs dv-processing" in capsys.readouterr().err


@pytest.mark.parametrize("spec", ["udp://127.0.0.1:99999", "udp://127.0.0.1:x", "udp://256.1.1.1:5005"])
def test_a_bad_udp_address_is_a_clear_error(build, capsys, spec):
    capsys.readouterr()
    assert main(["run", str(build), "--source", spec]) == 2
    assert spec in capsys.readouterr().err


def test_late_events_are_counted_not_fed(build):
    runtime = Runtime(build, window_ms=5)
    events = make_events(np.arange(0, 9000, 100), np.zeros(90), np.zeros(90), np.ones(90))
    assert len(runtime.feed(events, width=8, height=8)) == 1  # 0-5 ms closed at t = 8.9 ms
    runtime.feed(events[:20], width=8, height=8, clock_us=8900)  # t < 2 ms: step long closed
    assert runtime.assembler.late_events == 20


@pytest.mark.parametrize("name", ["davis346_cars_dvs_msgs.bag", "prophesee_evt3_event_camera_msgs.bag"])
def test_run_replays_ros_bags_like_simulate(build, shared_data, capsys, name):
    expected = simulate_cli(capsys, build, shared_data / name, "--window-ms", "100")
    status, lines = run_cli(capsys, build, "--source", shared_data / name, "--window-ms", 100,
                            "--speed", 0)
    assert status == 0 and len(lines) - 1 == len(expected["output_counts"]) >= 20
    assert [w["counts"] for w in lines[:-1]] == expected["output_counts"]
    # The topic named explicitly: the same; a topic the bag lacks: a clear error.
    if name.startswith("davis"):
        _, named = run_cli(capsys, build, "--source", shared_data / name, "--window-ms", 100,
                           "--speed", 0, "--topic", "/dvs/events")
        assert [w["counts"] for w in named[:-1]] == expected["output_counts"]
        assert main(["run", str(build), "--source", str(shared_data / name), "--topic", "/nope"]) == 2
        assert "has no event topic '/nope'" in capsys.readouterr().err

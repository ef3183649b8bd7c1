"""The dodging data set of the paper's Table 1, made by the synthetic event camera.

Nine sets: the training set (indoor normal-light balls) and eight test sets, ball and human
under the four lighting conditions (indoor 1200 / 15 lux, outdoor 10000 / 25 lux). Each set
holds ``n`` samples (800 by default, as in the paper) of :data:`SAMPLE_MS` = 100 ms of events
at 128x128 (the DAVIS346 events after :func:`~snncompiler.events.prepare.resize_events`),
half approaching from the left and half from the right (in seeded random pairs). The scene is
the camera's ``crossing`` scenario by default (the object moves across the view; its position
says nothing about the label) or ``looming`` (the earlier scene, whose position gives the
label away); the manifest records which.

**Labels**: class 0 = the object comes from the left, class 1 = from the right (the robot
dodges the other way, :mod:`snncompiler.dodging.actions`).

**Seeds**: sample ``i`` of set ``k`` is rendered from ``numpy.random.default_rng([seed, k, i])``,
so a set of ``n`` samples is the first ``n`` of a bigger one, whatever order they are made in,
and rendering on ``jobs`` processes (:func:`~snncompiler.parallel.ordered_map`) gives the
same bytes as on one.

**Files** (in the output directory):

``<set>.npz``
    Columns ``t`` (int64 us, from 0 in each sample), ``x``, ``y``, ``p`` of all samples one
    after the other, ``offsets`` (int64 ``[n + 1]``: sample ``i`` is
    ``offsets[i]:offsets[i+1]``), ``labels`` (int64 ``[n]``), ``n_object_events`` and
    ``n_noise_events`` (per sample, before resizing; the camera's own count), ``width``,
    ``height``, ``format_version``. Read with ``allow_pickle=False``.
``manifest.json``
    Format version, seed, sample count, duration, geometry, label names, the sensor model, and
    per set its file, object, lighting, lux, role and event statistics.
``labels.csv``
    ``set,index,label,n_events`` for every sample.

A window of ``W`` ms is the last ``W`` ms of a sample (the moment the robot decides), binned
into 1 ms steps by :func:`~snncompiler.events.prepare.bin_events`.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from snncompiler.errors import ConfigError, EventFormatError
from snncompiler.events.prepare import DEFAULT_STEP_US, PAPER_SIZE, bin_events
from snncompiler.events.synthetic import LIGHTINGS, SCENARIOS, SENSOR, draw_scene, render_resized
from snncompiler.events.synthetic_scene import DAVIS346_SIZE
from snncompiler.events.types import EventStream, make_events
from snncompiler.parallel import check_jobs, ordered_map

FORMAT_VERSION = 1
SAMPLE_MS = 100.0
DEFAULT_N_PER_SET = 800
LABEL_NAMES = ("left", "right")
TRAIN_SET = "train_ball_indoor_normal"


@dataclass(frozen=True)
class SetSpec:
    """One set of Table 1: what object, under which light, for what."""

    name: str
    kind: str
    lighting: str
    role: str  # "train" or "test"


SETS = (SetSpec(TRAIN_SET, "ball", "indoor_normal", "train"),) + tuple(
    SetSpec(f"{kind}_{light}", kind, light, "test")
    for kind in ("ball", "human") for light in LIGHTINGS)
SET_NAMES = tuple(spec.name for spec in SETS)


@dataclass(frozen=True)
class SampleSet:
    """The samples of one set, held as concatenated event columns (see module docstring)."""

    name: str
    events: np.ndarray
    offsets: np.ndarray
    labels: np.ndarray
    n_object_events: np.ndarray
    n_noise_events: np.ndarray
    width: int = PAPER_SIZE[0]
    height: int = PAPER_SIZE[1]

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    def stream(self, index: int) -> EventStream:
        """Sample ``index`` as an event stream."""
        a, b = self.offsets[index], self.offsets[index + 1]
        return EventStream(self.events[a:b], self.width, self.height, f"{self.name}[{index}]")

    def n_events(self) -> np.ndarray:
        """Events per sample."""
        return np.diff(self.offsets)

    def subset(self, indices: np.ndarray) -> SampleSet:
        """The samples at ``indices``, in that order."""
        indices = np.asarray(indices, np.int64)
        parts = [self.events[self.offsets[i]:self.offsets[i + 1]] for i in indices]
        sizes = np.array([len(p) for p in parts], np.int64)
        return SampleSet(self.name, np.concatenate(parts) if parts else self.events[:0],
                         np.concatenate([[0], np.cumsum(sizes)]), self.labels[indices],
                         self.n_object_events[indices], self.n_noise_events[indices],
                         self.width, self.height)


def _spec(name: str) -> tuple[int, SetSpec]:
    for index, spec in enumerate(SETS):
        if spec.name == name:
            return index, spec
    raise ConfigError(f"unknown data set {name!r}", [f"the sets are: {', '.join(SET_NAMES)}"])


def balanced_labels(n: int, seed: int, set_index: int) -> np.ndarray:
    """``n`` labels in seeded random pairs ``(0, 1)`` or ``(1, 0)``: balanced (to one sample
    when ``n`` is odd), and the first ``n`` labels of any longer set of the same seed."""
    n_pairs = (n + 1) // 2
    flips = np.array([np.random.default_rng([seed, set_index, pair, 1 << 20]).integers(2)
                      for pair in range(n_pairs)], np.int64)
    pairs = np.stack([flips, 1 - flips], axis=1).reshape(-1)
    return pairs[:n]


#: One sample to render: ``(seed, set index, sample index, label, duration_ms, scenario)``.
SampleJob = tuple[int, int, int, int, float, str]


def _render(job: SampleJob) -> tuple[np.ndarray, int, int]:
    """Events, object and noise event counts of one sample (module docstring, Seeds)."""
    seed, set_index, index, label, duration_ms, scenario = job
    spec = SETS[set_index]
    sample = render_resized(np.random.default_rng([seed, set_index, index]), spec.kind,
                            _side(label), LIGHTINGS[spec.lighting], duration_ms,
                            scenario=scenario)
    return sample.stream.events, sample.n_object_events, sample.n_noise_events


def lateral_speeds(name: str, n: int, seed: int) -> np.ndarray:
    """The main object's signed lateral image speed (DAVIS346 px/s; positive is left to
    right) of each of the first ``n`` ``crossing`` samples of set ``name``: the scene each
    sample's generator draws first (module docstring, Seeds), without rendering its events."""
    set_index, spec = _spec(name)
    outdoor = LIGHTINGS[spec.lighting].outdoor
    return np.array([draw_scene(np.random.default_rng([seed, set_index, i]), spec.kind,
                                _side(label), outdoor).speed_px_s
                     for i, label in enumerate(balanced_labels(n, seed, set_index))])


def _side(label: int) -> int:
    """The renderer's ``side`` of a label: -1 (from the left) for 0, +1 for 1."""
    return -1 if label == 0 else 1


def _set_jobs(name: str, n: int, seed: int, duration_ms: float,
              scenario: str) -> tuple[np.ndarray, list[SampleJob]]:
    set_index, _ = _spec(name)
    if n < 1:
        raise ConfigError(f"--n {n}: a set needs at least one sample")
    if scenario not in SCENARIOS:
        raise ConfigError(f"scenario {scenario!r} is not one of {', '.join(SCENARIOS)}")
    labels = balanced_labels(n, seed, set_index)
    return labels, [(seed, set_index, i, int(label), duration_ms, scenario)
                    for i, label in enumerate(labels)]


def _assemble(name: str, labels: np.ndarray, rendered: list[tuple[np.ndarray, int, int]]) -> SampleSet:
    parts = [events for events, _, _ in rendered]
    sizes = np.array([len(p) for p in parts], np.int64)
    return SampleSet(name, np.concatenate(parts), np.concatenate([[0], np.cumsum(sizes)]), labels,
                     np.array([r[1] for r in rendered], np.int64),
                     np.array([r[2] for r in rendered], np.int64))


def synthesize_set(name: str, n: int, seed: int, duration_ms: float = SAMPLE_MS,
                   progress: Callable[[int], None] | None = None, jobs: int = 1,
                   scenario: str = SCENARIOS[0], indices: range | None = None) -> SampleSet:
    """Render the ``n`` samples of set ``name`` in ``scenario`` (see the module docstring for
    seeds; :data:`~snncompiler.events.synthetic.SCENARIOS`) on ``jobs`` processes;
    ``progress`` is called after each sample when ``jobs`` is 1. ``indices``: render only
    those samples of the ``n`` (each is the same as in the whole set)."""
    labels, jobs_list = _set_jobs(name, n, seed, duration_ms, scenario)
    if indices is not None:
        labels, jobs_list = labels[indices.start:indices.stop], jobs_list[indices.start:indices.stop]
    if check_jobs(jobs) > 1:
        return _assemble(name, labels, ordered_map(_render, jobs_list, jobs))
    rendered = []
    for job in jobs_list:
        rendered.append(_render(job))
        if progress is not None:
            progress(len(rendered))
    return _assemble(name, labels, rendered)


def synthesize_sets(names: tuple[str, ...], n: int, seed: int, jobs: int,
                    duration_ms: float = SAMPLE_MS,
                    scenario: str = SCENARIOS[0]) -> list[SampleSet]:
    """Every set of ``names``, all samples on one pool of ``jobs`` processes."""
    planned = [(name, *_set_jobs(name, n, seed, duration_ms, scenario)) for name in names]
    rendered = ordered_map(_render, [job for _, _, jobs_list in planned for job in jobs_list], jobs)
    return [_assemble(name, labels, rendered[k * n:(k + 1) * n])
            for k, (name, labels, _) in enumerate(planned)]


def write_set(path: str | Path, samples: SampleSet) -> Path:
    """Write one set as a compressed npz (columns, no pickled objects)."""
    path = Path(path)
    ev = samples.events
    np.savez_compressed(path, t=ev["t"], x=ev["x"], y=ev["y"], p=ev["p"],
                        offsets=samples.offsets, labels=samples.labels,
                        n_object_events=samples.n_object_events,
                        n_noise_events=samples.n_noise_events, width=samples.width,
                        height=samples.height, format_version=FORMAT_VERSION)
    return path


def read_set(path: str | Path, name: str | None = None) -> SampleSet:
    """Read a set written by :func:`write_set` (never unpickles)."""
    path = Path(path)
    cols = _read_columns(path, ("t", "x", "y", "p", "offsets", "labels", "n_object_events",
                                "n_noise_events", "width", "height", "format_version"))
    if int(cols["format_version"]) != FORMAT_VERSION:
        raise EventFormatError(f"{path}: format version {int(cols['format_version'])}, "
                               f"this snnc reads {FORMAT_VERSION}",
                               ["regenerate it with `snnc dataset synth -o DIR`"])
    events = make_events(cols["t"], cols["x"], cols["y"], cols["p"])
    return SampleSet(name or path.stem, events, cols["offsets"], cols["labels"],
                     cols["n_object_events"], cols["n_noise_events"], int(cols["width"]),
                     int(cols["height"]))


def _read_columns(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The named arrays of a set file (only those are decompressed)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in keys}
    except (OSError, KeyError, ValueError) as exc:
        raise EventFormatError(f"{path}: not a dodging data set file ({exc})",
                               ["regenerate it with `snnc dataset synth -o DIR`"]) from exc


def load_manifest(data_dir: str | Path) -> dict:
    """The manifest of a data set directory."""
    path = Path(data_dir) / "manifest.json"
    if not path.is_file():
        raise ConfigError(f"{data_dir}: no manifest.json, so not a dodging data set",
                          ["make one with `snnc dataset synth -o DIR`"])
    return json.loads(path.read_text())


def load_set(data_dir: str | Path, name: str) -> SampleSet:
    """Set ``name`` of a data set directory written by :func:`synthesize_dataset`."""
    return read_set(_set_file(data_dir, name), name)


def set_size(data_dir: str | Path, name: str) -> int:
    """How many samples set ``name`` of a data set directory holds (only its labels are read)."""
    return len(_read_columns(_set_file(data_dir, name), ("labels",))["labels"])


def _set_file(data_dir: str | Path, name: str) -> Path:
    manifest = load_manifest(data_dir)
    if name not in manifest["sets"]:
        raise ConfigError(f"{data_dir}: no set {name!r}",
                          [f"the directory holds: {', '.join(sorted(manifest['sets']))}"])
    return Path(data_dir) / manifest["sets"][name]["file"]


def _set_summary(spec: SetSpec, samples: SampleSet) -> dict:
    lighting = LIGHTINGS[spec.lighting]
    n_events = samples.n_events()
    return {"file": f"{spec.name}.npz", "kind": spec.kind, "lighting": spec.lighting,
            "place": lighting.place, "lux": lighting.lux, "role": spec.role,
            "n_samples": len(samples), "n_left": int((samples.labels == 0).sum()),
            "n_right": int((samples.labels == 1).sum()),
            "mean_events": float(n_events.mean()),
            "mean_object_events": float(samples.n_object_events.mean()),
            "mean_noise_events": float(samples.n_noise_events.mean())}


def synthesize_dataset(out_dir: str | Path, n: int = DEFAULT_N_PER_SET, seed: int = 0,
                       sets: tuple[str, ...] = SET_NAMES, verbose: bool = True, jobs: int = 1,
                       scenario: str = SCENARIOS[0]) -> dict:
    """Render and write every set, the manifest and the labels; returns the manifest.

    With ``jobs > 1`` every sample of every set is rendered on one pool of ``jobs``
    processes first (identical files: module docstring, Seeds)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = {"format_version": FORMAT_VERSION, "generator": "snncompiler synthetic event "
                "camera", "scenario": scenario, "seed": seed, "n_per_set": n,
                "sample_ms": SAMPLE_MS,
                "size": list(PAPER_SIZE), "sensor_size": list(DAVIS346_SIZE),
                "step_us": DEFAULT_STEP_US, "label_names": list(LABEL_NAMES),
                "sensor_model": asdict(SENSOR), "sets": {}}
    rows = ["set,index,label,n_events"]
    rendered = (dict(zip(sets, synthesize_sets(sets, n, seed, jobs, scenario=scenario)))
                if check_jobs(jobs) > 1 else {})
    for name in sets:
        start = time.perf_counter()
        samples = rendered[name] if name in rendered else synthesize_set(
            name, n, seed, progress=_progress_printer(name, n, verbose), scenario=scenario)
        write_set(out_dir / f"{name}.npz", samples)
        manifest["sets"][name] = _set_summary(_spec(name)[1], samples)
        rows += [f"{name},{i},{lab},{cnt}"
                 for i, (lab, cnt) in enumerate(zip(samples.labels, samples.n_events()))]
        if verbose:
            print(f"\r{name}: {n} samples, {manifest['sets'][name]['mean_events']:.0f} events "
                  f"per sample, {time.perf_counter() - start:.1f} s", file=sys.stderr)
    (out_dir / "labels.csv").write_text("\n".join(rows) + "\n")
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


def _progress_printer(name: str, n: int, verbose: bool) -> Callable[[int], None] | None:
    if not verbose:
        return None

    def show(done: int) -> None:
        if done % 50 == 0 or done == n:
            print(f"\r{name}: {done}/{n}", end="", file=sys.stderr, flush=True)
    return show


def window_spikes(samples: SampleSet, index: int, window_ms: float,
                  sample_ms: float = SAMPLE_MS, step_us: int = DEFAULT_STEP_US) -> np.ndarray:
    """Spikes ``[T, 2, H, W]`` (uint8) of the last ``window_ms`` of sample ``index``."""
    window_us, sample_us = int(round(window_ms * 1000)), int(round(sample_ms * 1000))
    if window_us <= 0 or window_us > sample_us or window_us % step_us:
        raise ConfigError(f"window {window_ms} ms must be a whole number of {step_us} us "
                          f"steps in (0, {sample_ms}] ms (the sample length)")
    start_us = sample_us - window_us
    stream = samples.stream(index)
    t = stream.events["t"]
    stream = stream.with_events(stream.events[np.searchsorted(t, start_us):
                                              np.searchsorted(t, sample_us)])
    return bin_events(stream, window_us // step_us, step_us=step_us, start_us=start_us)

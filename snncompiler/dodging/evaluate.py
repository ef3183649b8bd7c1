"""Success rates of the dodging network on the chip (reference simulator) and in float.

For one data set, window ``W`` and KEP choice (DESIGN section 5, paper section IV):

1. every sample is cut to its last ``W`` ms (the moment the robot decides) and, with KEP, reduced
   to its key events (:func:`~snncompiler.events.kep.extract_key_events`, seeded by the sample);
2. the window is binned into 1 ms steps exactly as in training (at most one spike per step,
   pixel and polarity: :func:`~snncompiler.dodging.dataset.window_spikes`);
3. **on the chip**: each binned spike becomes an input address (paper Eq. 3) replayed at its
   step through the build's event map, the reference simulator runs the emitted tables for
   ``W`` + drain steps, and the output spike counts are decoded by Eq. 21;
4. **in float**: the same binned windows through the trained torch model.

A sample succeeds when the decoded approach direction equals its label; a tie (no decision)
is a failure. The energy estimate uses the reference simulator's counters. With a fitted
:class:`~snncompiler.dodging.shortcut.PositionClassifier`, the set's raw windows are also
scored by the position-only shortcut check (above 60%: the set leaks position).

Many evaluations (:class:`EvalTask`: set x window x KEP) run on ``jobs`` processes with
:func:`evaluate_tasks`. Each task is cut into chunks of :data:`CHUNK_SAMPLES` samples, the
unit a process takes (so sets of unequal cost spread evenly), and the chunks' results are
merged (:func:`merge_results`: success rates and event means from their integer totals). A
chunk is seeded by the global index of its samples (KEP seed ``seed + index``), the chunks are
the same for every ``jobs`` and torch runs on one thread in every process, so the results are
bit for bit those of ``jobs = 1``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from snncompiler.artifact import Build, load

from snncompiler.dodging.dataset import SampleSet, load_set, set_size, synthesize_set
from snncompiler.dodging.inputs import spike_encoding, window_events
from snncompiler.dodging.shortcut import PositionClassifier
from snncompiler.shipped import shipped_dir
from snncompiler.sim.compare import decide
from snncompiler.errors import ConfigError
from snncompiler.ir.event_map import input_address
from snncompiler.events.kep import extract_key_events
from snncompiler.parallel import ordered_map
from snncompiler.sim.energy import EnergyEstimate, estimate
from snncompiler.recipe import resolve_recipe
from snncompiler.sim.reference import ReferenceProgram, load_program, simulate_addresses

if TYPE_CHECKING:  # torch is imported only where a float model or a compile is asked for, so a
    from torch import nn  # worker that runs the chip alone starts without it


@dataclass(frozen=True)
class SetResult:
    """One (set, window, KEP) evaluation."""

    set_name: str
    window_ms: int
    kep: bool
    n_samples: int
    chip_success: float
    float_success: float | None
    chip_float_agreement: float | None
    """Share of samples on which chip and float decide the same (ties included)."""
    mean_events_raw: float
    mean_events_used: float
    energy_uj: float
    chip_counts: np.ndarray
    position_only_success: float | None = None
    """Accuracy of the position-only classifier on the raw windows (None: not checked)."""
    drain_steps: int | None = None
    """Steps run after each window before the output counts are read (None: not recorded)."""

    def as_dict(self) -> dict:
        data = {k: v for k, v in self.__dict__.items() if k != "chip_counts"}
        data["chip_counts"] = self.chip_counts.tolist()
        return data


def window_set(samples: SampleSet, window_ms: float, use_kep: bool, seed: int = 0) -> SampleSet:
    """``samples`` cut to their last ``window_ms`` (timestamps kept), key events only with KEP."""
    parts = []
    for index in range(len(samples)):
        stream = window_events(samples, index, window_ms)
        if use_kep and len(stream.events):
            stream, _ = extract_key_events(stream, seed=seed + index)
        parts.append(stream.events)
    sizes = np.array([len(p) for p in parts], np.int64)
    return SampleSet(samples.name, np.concatenate(parts) if parts else samples.events[:0],
                     np.concatenate([[0], np.cumsum(sizes)]), samples.labels,
                     samples.n_object_events, samples.n_noise_events, samples.width, samples.height)


def window_addresses(samples: SampleSet, index: int, window_ms: float,
                     encoding: str = "events") -> tuple[np.ndarray, np.ndarray]:
    """``(step, address)`` of every input spike of one window (Eq. 3 addresses), the window
    spike-encoded by ``encoding`` (:mod:`snncompiler.dodging.inputs`; default: binned events)."""
    spikes = spike_encoding(encoding)(samples, index, window_ms)
    step, polarity, y, x = np.nonzero(spikes)
    return step.astype(np.int64), input_address(x, y, polarity, samples.height)


@dataclass
class ChipRun:
    """Output counts of a set on the chip and the simulator's counters summed over it."""

    counts: np.ndarray
    counters: dict[str, int]
    energy: list[tuple[EnergyEstimate, int]]
    """Per simulated batch: the estimate per inference and the batch's sample count."""

    def mean(self, value) -> float:
        """Sample-weighted mean over the batches of ``value(estimate)``."""
        total = sum(n for _, n in self.energy)
        return sum(value(e) * n for e, n in self.energy) / max(1, total)


def chip_run(program: ReferenceProgram, samples: SampleSet, window_ms: float, n_drain: int,
             batch: int = 16, encoding: str = "events", progress=None) -> ChipRun:
    """Every sample of ``samples`` through the chip (module docstring); ``progress(done)``
    after each batch."""
    n_steps = int(round(window_ms)) + n_drain
    counts, energy, counters = [], [], {}
    sizes = np.diff(program.comp_offset)
    for start in range(0, len(samples), batch):
        stimuli = [window_addresses(samples, i, window_ms, encoding)
                   for i in range(start, min(start + batch, len(samples)))]
        run = simulate_addresses(program, n_steps, stimuli)
        counts.append(run.output_counts())
        energy.append((estimate(run.counters, run.core_work, sizes, program.target), len(stimuli)))
        counters = {k: counters.get(k, 0) + v for k, v in run.counters.items()}
        if progress is not None:
            progress(start + len(stimuli))
    return ChipRun(np.concatenate(counts), counters, energy)


def chip_counts(program: ReferenceProgram, samples: SampleSet, window_ms: float,
                n_drain: int, batch: int = 16) -> tuple[np.ndarray, float]:
    """Output counts ``[n, 2]`` on the chip and the mean energy estimate per inference (uJ)."""
    run = chip_run(program, samples, window_ms, n_drain, batch)
    return run.counts, run.mean(lambda e: e.total_pj / 1e6)


def evaluate_set(program: ReferenceProgram, model: nn.Module | None, samples: SampleSet,
                 window_ms: int, use_kep: bool, seed: int = 0,
                 shortcut: PositionClassifier | None = None,
                 drain_steps: int | None = None) -> SetResult:
    """Chip (and float, when ``model`` is given; position-only, when ``shortcut`` is given)
    success on one set (module docstring); ``drain_steps`` after each window (the build's
    recipe's, :attr:`CompiledNetwork.drain_steps`; None: the tables' latency, one step per
    layer plus each layer's longest delay)."""
    windowed = window_set(samples, window_ms, use_kep, seed)
    raw = window_set(samples, window_ms, False) if use_kep else windowed
    n_layers = len(program.tables.layers)
    n_drain = program.tables.latency_steps() if drain_steps is None else drain_steps
    counts, energy_uj = chip_counts(program, windowed, window_ms, n_drain)
    labels = samples.labels
    chip_decision = decide(counts)
    float_success = agreement = None
    if model is not None:
        from snncompiler.dodging.train import count_spiking_layers, output_counts
        if count_spiking_layers(model) != n_layers:
            raise ConfigError(f"the float model has {count_spiking_layers(model)} spiking layers, "
                              f"the build {n_layers}",
                              ["give the weights the build was compiled from"])
        float_decision = decide(output_counts(model, windowed, window_ms, n_drain=n_drain))
        float_success = float((float_decision == labels).mean())
        agreement = float((float_decision == chip_decision).mean())
    return SetResult(set_name=samples.name, window_ms=int(window_ms), kep=use_kep,
                     n_samples=len(samples), drain_steps=n_drain,
                     chip_success=float((chip_decision == labels).mean()),
                     float_success=float_success, chip_float_agreement=agreement,
                     mean_events_raw=float(raw.n_events().mean()),
                     mean_events_used=float(windowed.n_events().mean()),
                     energy_uj=energy_uj, chip_counts=counts,
                     position_only_success=None if shortcut is None else shortcut.accuracy(raw))


#: The project's DodgeNet definition and its shipped weights.
MODELS_DIR = shipped_dir("models")
DEFINITION = MODELS_DIR / "dodgenet.py"


#: The synthetic scene the shipped ``models/dodgenet*.pt`` were made for: the motion pathway
#: of :mod:`~snncompiler.dodging.motion_init`, validated on ``crossing`` balls
#: (``models/dodgenet_training.md``).
SHIPPED_SCENARIO = "crossing"


def shipped_weights(window_ms: int) -> Path:
    """The shipped weights for a window: ``models/dodgenet_w<W>.pt`` when present, else the
    default ``models/dodgenet.pt`` (trained at W = 100 ms)."""
    specific = MODELS_DIR / f"dodgenet_w{int(window_ms)}.pt"
    return specific if specific.is_file() else MODELS_DIR / "dodgenet.pt"


@dataclass(frozen=True, eq=False)
class CompiledNetwork:
    """A written and re-loaded (validated) build, its reference program and the float model."""

    build: Build
    program: ReferenceProgram
    model: nn.Module | None

    @property
    def drain_steps(self) -> int:
        """The drain steps the build's recipe asks for after each window."""
        return self.build.manifest.recipe.time.drain_steps_for(self.build.tables.latency_steps())


def network_files(weights: Path) -> dict[str, str]:
    """The recipe's model keys for ``weights``: a self-describing checkpoint (``snnc pack``,
    ``save_checkpoint``: a DodgeNet variant such as one with synaptic delays) is the network
    itself; a plain state_dict goes with DodgeNet's definition."""
    from snncompiler.frontends.checkpoint import is_checkpoint_file
    if is_checkpoint_file(weights):
        return {"model": str(weights)}
    return {"model": str(DEFINITION), "weights": str(weights)}


def load_float_model(weights: Path) -> nn.Module:
    """The torch model of ``weights`` (see :func:`network_files`)."""
    from snncompiler.dodging.schemes import load_model
    return load_model("ours", weights)


def compile_dodgenet(weights: Path, target: str, output: Path,
                     progress=lambda message: None, drain_steps: int | None = None) -> CompiledNetwork:
    """Compile DodgeNet with ``weights`` (see :func:`network_files`) for ``target`` into
    ``output`` and load it back; its recipe asks for ``drain_steps`` after each window
    (None: the network's latency, one per layer plus each layer's longest delay)."""
    if not weights.is_file():
        raise ConfigError(f"no trained weights at {weights}",
                          ["train them with `snnc train` or pass --weights"])
    from snncompiler.pipeline import compile_recipe
    recipe = resolve_recipe(None, {**network_files(weights), "target": target, "output": str(output),
                                   "time.drain_steps": drain_steps})
    outcome = compile_recipe(recipe, progress=progress)
    build = load(outcome.build_dir)
    return CompiledNetwork(build, load_program(build.tables, build.target), outcome.loaded.module)


@dataclass(frozen=True)
class EvalTask:
    """One evaluation: a build (and its weights, for the float model), a set, a window and
    KEP. Samples come from ``data`` (a ``snnc dataset synth`` folder; its first ``n`` when
    given) or are rendered: ``n_synth`` samples seeded by ``seed``. ``shortcut``: the
    position-only classifier to score the set with (None: not checked)."""

    build_dir: Path
    weights: Path
    set_name: str
    window_ms: int
    kep: bool
    with_float: bool
    data: Path | None
    n: int | None
    n_synth: int
    seed: int
    shortcut: PositionClassifier | None = None
    start: int = 0
    stop: int | None = None
    """Evaluate only samples ``[start, stop)`` of the set (None: to its end): one chunk."""


#: Samples per chunk of a task (a multiple of the chip batch of :func:`chip_run`).
CHUNK_SAMPLES = 64

#: Per process: build folder -> its network (the float model only when asked for), loaded once.
_NETWORKS: dict[Path, CompiledNetwork] = {}
#: Per process: (data folder, set) -> the set as read, so a process reads each file once.
_SETS: dict[tuple[Path, str], SampleSet] = {}


def _worker_setup(networks: dict[Path, CompiledNetwork]) -> None:
    """Worker set-up: the networks the parent already holds (empty in a fresh worker), and
    torch on one thread if it is loaded (so float results do not depend on ``jobs``)."""
    _NETWORKS.update(networks)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _network(task: EvalTask) -> CompiledNetwork:
    """The task's network, loaded once per process; its float model is added the first time
    a task asks for it (a network cached by a chip-only task has none)."""
    network = _NETWORKS.get(task.build_dir)
    if network is None:
        build = load(task.build_dir)
        network = CompiledNetwork(build, load_program(build.tables, build.target), None)
    if task.with_float and network.model is None:
        import torch
        torch.set_num_threads(1)
        network = replace(network, model=load_float_model(task.weights))
    _NETWORKS[task.build_dir] = network
    return network


def _read_set(data: Path, name: str) -> SampleSet:
    if (data, name) not in _SETS:
        _SETS[(data, name)] = load_set(data, name)
    return _SETS[(data, name)]


def task_size(task: EvalTask) -> int:
    """How many samples the whole task (all its chunks) evaluates."""
    if task.data is None:
        return task.n_synth
    available = set_size(task.data, task.set_name)  # the parent cuts chunks without the events
    return min(task.n, available) if task.n else available


def task_samples(task: EvalTask) -> SampleSet:
    """The samples a task evaluates (see :class:`EvalTask`), only ``[start, stop)``."""
    chunk = range(task.start, task_size(task) if task.stop is None else task.stop)
    if task.data is not None:
        return _read_set(task.data, task.set_name).subset(np.arange(chunk.start, chunk.stop))
    return synthesize_set(task.set_name, task.n_synth, task.seed, indices=chunk)


def run_task(task: EvalTask) -> SetResult:
    """Evaluate one task or chunk (in whichever process holds it); KEP is seeded by each
    sample's index in the whole set."""
    network = _network(task)
    return evaluate_set(network.program, network.model if task.with_float else None,
                        task_samples(task), task.window_ms, task.kep, task.seed + task.start,
                        task.shortcut, drain_steps=network.drain_steps)


def chunks(task: EvalTask) -> list[EvalTask]:
    """``task`` cut into consecutive chunks of at most :data:`CHUNK_SAMPLES` samples."""
    size = task_size(task)
    return [replace(task, start=start, stop=min(start + CHUNK_SAMPLES, size))
            for start in range(0, size, CHUNK_SAMPLES)] or [task]


def _total(parts: list[SetResult], rate) -> float | None:
    """Sample-weighted mean of ``rate(part)`` over the parts; a rate that is a share of samples
    (or a mean of integers) is summed as the integer total it stands for."""
    values = [rate(part) for part in parts]
    if any(value is None for value in values):
        return None
    return sum(round(v * p.n_samples) for v, p in zip(values, parts)) / sum(p.n_samples for p in parts)


def merge_results(parts: list[SetResult]) -> SetResult:
    """One :class:`SetResult` of the consecutive chunks ``parts`` of a set."""
    if len(parts) == 1:
        return parts[0]
    n = sum(part.n_samples for part in parts)
    energy = sum(part.energy_uj * part.n_samples for part in parts) / n
    return replace(parts[0], n_samples=n,
                   chip_success=_total(parts, lambda r: r.chip_success),
                   float_success=_total(parts, lambda r: r.float_success),
                   chip_float_agreement=_total(parts, lambda r: r.chip_float_agreement),
                   mean_events_raw=_total(parts, lambda r: r.mean_events_raw),
                   mean_events_used=_total(parts, lambda r: r.mean_events_used),
                   energy_uj=energy, chip_counts=np.concatenate([p.chip_counts for p in parts]),
                   position_only_success=_total(parts, lambda r: r.position_only_success))


def evaluate_tasks(tasks: list[EvalTask], jobs: int,
                   compiled: dict[Path, CompiledNetwork] | None = None,
                   progress=None) -> list[SetResult]:
    """Every task's result, in task order, on ``jobs`` processes (module docstring).

    ``compiled`` (build folder -> network) saves this process from re-loading builds it
    has just made; workers load each build once from its folder. ``progress(done, total)``
    after each chunk.
    """
    pieces = [chunks(task) for task in tasks]
    results = ordered_map(run_task, [chunk for chunk_list in pieces for chunk in chunk_list], jobs,
                          initializer=_worker_setup,
                          initargs=(dict(compiled or {}) if jobs == 1 else {},), progress=progress)
    merged, start = [], 0
    for chunk_list in pieces:
        merged.append(merge_results(results[start:start + len(chunk_list)]))
        start += len(chunk_list)
    return merged

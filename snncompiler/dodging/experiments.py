r"""The paper's comparison (section IV): Fig. 6 and Tables 4, 5 and 6, as data.

Every experiment is a list of **evaluations**, one per (scheme, window W, set, KEP), kept in
``OUT/evaluations.json`` as they finish so that the experiments share them (``all`` runs each
once) and an interrupted run resumes. One evaluation:

* the set's first ``n`` samples (all by default) through the scheme's **float** network
  (:func:`~snncompiler.dodging.schemes.float_decisions`);
* for a spiking scheme (ours, EF-SNN) also through its **compiled** network in the reference
  simulator (:func:`~snncompiler.dodging.evaluate.chip_run`), on a seeded subset of
  ``chip_n[scheme]`` of those samples (all when not limited):
  ``default_rng([seed, set index]).permutation(n)[:chip_n]``, sorted. The chip figures are the
  scheme's headline, as in the paper; the float ones on all ``n`` stand beside them;
* counted: successes, wrong decisions, ties (equal non-zero outputs) and silent outputs (no
  output spike at all); a tie or silence is a failure (no dodge).

The experiments:

* ``fig6``: every scheme at W = 30, 50, 100 (``Runner.windows``) on indoor normal-light balls;
* ``table4``: every scheme at its best window (the highest fig6 success, the shorter window on
  a tie) on the eight test sets;
* ``table5``: ours at its best window on the eight test sets without and with KEP, and the
  mean events per sample;
* ``table6``: per inference on indoor normal-light balls at each scheme's best window: for ours
  and EF-SNN the compiled network's counted synaptic ops, compartment updates, spikes and
  input spikes, through :func:`~snncompiler.sim.energy.estimate`; for EF-ANN and EST-ANN
  their multiply-accumulates and the measured inferences/s of the float network on this CPU
  (batch 1, one torch thread).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from snncompiler.dodging.ann_train import ann_logits
from snncompiler.dodging.baselines import EST_BINS, cnn_macs, kernel_macs
from snncompiler.dodging.dataset import SET_NAMES, load_manifest, load_set
from snncompiler.dodging.evaluate import (CompiledNetwork, chip_run, compile_dodgenet,
                                          shipped_weights, window_set)
from snncompiler.dodging.schemes import (SCHEMES, SPIKE_INPUT, float_decisions, is_spiking,
                                         load_model)
from snncompiler.errors import ConfigError
from snncompiler.sim.compare import decide

EXPERIMENTS = ("fig6", "table4", "table5", "table6")
WINDOWS = (30, 50, 100)
FIG6_SET = "ball_indoor_normal"
TEST_SETS = SET_NAMES[1:]


def model_path(models_dir: Path, scheme: str, window: int) -> Path:
    """``MODELS/<scheme>_w<W>.pt``; for ours, the shipped weights when that file is absent."""
    path = Path(models_dir) / f"{scheme}_w{window}.pt"
    return path if scheme != "ours" or path.is_file() else shipped_weights(window)


def chip_subset(n: int, chip_n: int | None, seed: int, set_name: str) -> np.ndarray:
    """The seeded, sorted indices of the samples run on the chip (module docstring)."""
    if chip_n is None or chip_n >= n:
        return np.arange(n)
    order = np.random.default_rng([seed, SET_NAMES.index(set_name)]).permutation(n)
    return np.sort(order[:chip_n])


def outcome(decisions: np.ndarray, outputs: np.ndarray, labels: np.ndarray) -> dict:
    """Success and the failures by kind; ``outputs`` are counts or logits ``[n, 2]``."""
    silent = (outputs == 0).all(axis=1)
    tie = (decisions < 0) & ~silent
    right = decisions == labels
    n = len(labels)
    return {"n_samples": int(n), "success": float(right.mean()) if n else 0.0,
            "n_success": int(right.sum()), "n_wrong": int(((decisions >= 0) & ~right).sum()),
            "n_ties": int(tie.sum()), "n_silent": int(silent.sum())}


@dataclass
class Runner:
    """Runs and caches evaluations (module docstring)."""

    data: Path
    models: Path
    out: Path
    n: int | None = None
    chip_n: dict[str, int | None] = field(default_factory=dict)
    seed: int = 0
    target: str = "kapoho-bay"
    windows: tuple[int, ...] = WINDOWS
    progress: Callable[[str], None] = lambda message: print(message, file=sys.stderr)

    def __post_init__(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        self._cache_path = self.out / "evaluations.json"
        self.cache: dict[str, dict] = (json.loads(self._cache_path.read_text())
                                       if self._cache_path.is_file() else {})
        self._compiled: dict[Path, CompiledNetwork] = {}
        self._samples: dict[str, object] = {}

    def samples(self, name: str):
        if name not in self._samples:
            samples = load_set(self.data, name)
            n = len(samples) if self.n is None else min(self.n, len(samples))
            self._samples[name] = samples.subset(np.arange(n))
        return self._samples[name]

    def compiled(self, scheme: str, window: int) -> CompiledNetwork:
        weights = model_path(self.models, scheme, window)
        if weights not in self._compiled:
            self.progress(f"[experiment] compiling {scheme} W={window} ({weights})")
            self._compiled[weights] = compile_dodgenet(
                weights, self.target, self.out / "builds" / f"{scheme}_w{window}")
        return self._compiled[weights]

    def evaluate(self, scheme: str, window: int, set_name: str, kep: bool = False) -> dict:
        """One evaluation (module docstring), cached by its key."""
        key = f"{scheme}/{window}/{set_name}/{'kep' if kep else 'raw'}"
        expected = len(self.samples(set_name))
        if key in self.cache and self.cache[key]["float"]["n_samples"] == expected:
            return self.cache[key]
        start = time.perf_counter()
        samples = self.samples(set_name)
        windowed = window_set(samples, window, use_kep=kep, seed=self.seed) if kep else samples
        weights = model_path(self.models, scheme, window)
        model = (self.compiled(scheme, window).model if is_spiking(scheme)
                 else load_model(scheme, weights))
        decisions, outputs = float_decisions(scheme, model, windowed, window)
        record = {"scheme": scheme, "window_ms": window, "set": set_name, "kep": kep,
                  "weights": str(weights), "float": outcome(decisions, outputs, samples.labels),
                  "mean_events": float(window_set(windowed, window, False).n_events().mean())}
        if is_spiking(scheme):
            record["chip"] = self._chip(scheme, window, windowed, decisions)
        record["seconds"] = round(time.perf_counter() - start, 1)
        self.cache[key] = record
        self._cache_path.write_text(json.dumps(self.cache, indent=1, sort_keys=True) + "\n")
        head = record.get("chip", record["float"])
        self.progress(f"[experiment] {key}: {100 * head['success']:.1f}% of "
                      f"{head['n_samples']} ({record['seconds']:.0f} s)")
        return record

    def _chip(self, scheme: str, window: int, samples, float_decided: np.ndarray) -> dict:
        compiled = self.compiled(scheme, window)
        subset = chip_subset(len(samples), self.chip_n.get(scheme), self.seed, samples.name)
        chosen = samples.subset(subset)
        run = chip_run(compiled.program, chosen, window, compiled.drain_steps,
                       encoding=SPIKE_INPUT[scheme],
                       progress=lambda done: self.progress(f"  chip {done}/{len(subset)}"))
        decided = decide(run.counts)
        per = {k: v / max(1, len(subset)) for k, v in run.counters.items()}
        return outcome(decided, run.counts, chosen.labels) | {
            "subset_seed": self.seed, "indices": subset.tolist() if len(subset) < len(samples) else "all",
            "agreement_with_float": float((decided == float_decided[subset]).mean()),
            "per_inference": per, "energy_mj": run.mean(lambda e: e.total_mj),
            "latency_s": [run.mean(lambda e: e.latency.per_inference_s[i]) for i in (0, 1)]}


def headline(record: dict) -> dict:
    """The figures a table shows: the chip's for a spiking scheme, else the float ones."""
    return record.get("chip", record["float"])


def best_window(runner: Runner, scheme: str) -> int:
    """The window of the highest fig6 success (the shorter one on a tie)."""
    rates = [(headline(runner.evaluate(scheme, w, FIG6_SET))["success"], -w)
             for w in runner.windows]
    return -max(rates)[1]


def fig6(runner: Runner) -> dict:
    return {"rows": [runner.evaluate(s, w, FIG6_SET) for s in SCHEMES for w in runner.windows]}


def table4(runner: Runner) -> dict:
    best = {s: best_window(runner, s) for s in SCHEMES}
    return {"best_window": best,
            "rows": [runner.evaluate(s, best[s], name) for s in SCHEMES for name in TEST_SETS]}


def table5(runner: Runner) -> dict:
    window = best_window(runner, "ours")
    return {"window_ms": window, "rows": [runner.evaluate("ours", window, name, kep)
                                          for name in TEST_SETS for kep in (False, True)]}


def measured_rate(model, samples, window: int, n: int = 50) -> float:
    """Inferences per second of a float network, one sample at a time, after one warm-up."""
    model.eval()
    n = min(n, len(samples))
    with torch.no_grad():
        ann_logits(model, samples, np.arange(1), window)
        start = time.perf_counter()
        for i in range(n):
            ann_logits(model, samples, np.array([i]), window)
    return n / (time.perf_counter() - start)


def table6(runner: Runner) -> dict:
    rows = []
    for scheme in SCHEMES:
        window = best_window(runner, scheme)
        record = runner.evaluate(scheme, window, FIG6_SET)
        row = {"scheme": scheme, "window_ms": window}
        if is_spiking(scheme):
            chip = record["chip"]
            row |= {"per_inference": chip["per_inference"], "energy_mj": chip["energy_mj"],
                    "latency_s": chip["latency_s"], "n_samples": chip["n_samples"]}
        else:
            model = load_model(scheme, model_path(runner.models, scheme, window))
            macs = cnn_macs(model.cnn if scheme == "est-ann" else model)
            if scheme == "est-ann":
                macs += kernel_macs(record["mean_events"], EST_BINS)
            row |= {"macs": float(macs), "inferences_per_s":
                    measured_rate(model, runner.samples(FIG6_SET), window),
                    "device": f"{platform.processor() or platform.machine()}, "
                              f"{torch.get_num_threads()} torch thread(s), {os.cpu_count()} cores"}
        rows.append(row)
    by = {row["scheme"]: row for row in rows}
    return {"rows": rows,
            "ours_vs_ef_snn_energy": by["ours"]["energy_mj"] / by["ef-snn"]["energy_mj"] - 1.0}


RUNNERS = {"fig6": fig6, "table4": table4, "table5": table5, "table6": table6}


def run_experiment(name: str, runner: Runner) -> dict:
    """The data of experiment ``name`` with the settings it ran under."""
    if name not in RUNNERS:
        raise ConfigError(f"unknown experiment {name!r}",
                          [f"the experiments are: {', '.join(EXPERIMENTS)}, all"])
    manifest = load_manifest(runner.data)
    start = time.perf_counter()
    data = RUNNERS[name](runner)
    return {"experiment": name, **data, "settings": {
        "data": str(runner.data), "models": str(runner.models), "n": runner.n,
        "chip_n": runner.chip_n, "windows": list(runner.windows), "seed": runner.seed, "target": runner.target,
        "dataset": {k: manifest.get(k) for k in ("generator", "format_version", "scenario",
                                                 "seed", "n_per_set")}},
        "seconds": round(time.perf_counter() - start, 1)}

"""Comparing two runs: the first divergence, and agreement figures.

Runs are per-layer spike arrays ``uint8 [T, B, N]`` keyed by layer name (the reference
simulator's, the quantized-graph simulator's, a float model's). The *first divergence* is
the earliest step at which any layer differs anywhere, and at that step the first layer in
layer order, then the first sample and neuron; with a
:class:`~snncompiler.sim.reference.ReferenceProgram` it also names where that neuron lives
(chip, core, compartment), so a wrong table entry can be looked up.

The decoded class of a sample is the output channel with the most spikes; ties go to the
lowest channel index (``numpy.argmax``), and a sample whose maximum is shared (all zero
included) is counted as a tie.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from snncompiler.sim.reference import ReferenceProgram


@dataclass(frozen=True)
class Divergence:
    """Where two runs first differ, and the two values there (``expected`` = the oracle's)."""

    step: int
    layer: str
    sample: int
    neuron: int
    expected: int
    got: int
    chip: int | None = None
    core: int | None = None
    compartment: int | None = None

    def describe(self) -> str:
        where = ("" if self.chip is None else
                 f" (chip {self.chip}, core {self.core}, compartment {self.compartment})")
        return (f"first divergence at step {self.step}, layer {self.layer}, sample {self.sample}, "
                f"neuron {self.neuron}{where}: expected {self.expected} spike(s), got {self.got}")

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def first_divergence(expected: dict[str, np.ndarray], got: dict[str, np.ndarray],
                     program: ReferenceProgram | None = None) -> Divergence | None:
    """The first difference between two runs (module docstring), or None if they are equal."""
    best: tuple[int, int] | None = None
    found = None
    for order, (name, want) in enumerate(expected.items()):
        diff = np.argwhere(got[name] != want)
        if diff.size == 0:
            continue
        step, sample, neuron = (int(i) for i in diff[0])
        if best is None or (step, order) < best:
            best = (step, order)
            found = (name, step, sample, neuron, int(want[step, sample, neuron]),
                     int(got[name][step, sample, neuron]))
    if found is None:
        return None
    name, step, sample, neuron, want_value, got_value = found
    place: dict[str, int] = {}
    if program is not None:
        index = program.tables.layer_index(name)
        chip, core, comp = program.locate(int(program.layer_compartments[index][neuron]))
        place = {"chip": chip, "core": core, "compartment": comp}
    return Divergence(step, name, sample, neuron, want_value, got_value, **place)


def decide(counts: np.ndarray) -> np.ndarray:
    """Decoded class per sample of output spike counts ``[..., C]``: the channel with most spikes.

    Tie rule: when two or more channels share the largest count (all-zero counts included)
    there is no decision and the class is ``-1``; an evaluation counts it as wrong and the
    dodging action (paper Eq. 21) stays put.
    """
    counts = np.asarray(counts)
    winner = np.argmax(counts, axis=-1)
    tie = (counts == counts.max(axis=-1, keepdims=True)).sum(axis=-1) > 1
    return np.where(tie, -1, winner)


def agreement(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> dict[str, Any]:
    """Agreement of two runs over the layers they share, the last one being the output.

    Returns per layer the fraction of equal ``(step, sample, neuron)`` entries and whether the
    layer is identical; for the output the largest and mean absolute spike-count difference
    per channel, and the fraction of samples with the same decoded class.
    """
    shared = [name for name in a if name in b]
    layers = {name: {"equal_fraction": float(np.mean(a[name] == b[name])),
                     "identical": bool(np.array_equal(a[name], b[name]))} for name in shared}
    out = shared[-1]
    count_a = a[out].sum(axis=0, dtype=np.int64)
    count_b = b[out].sum(axis=0, dtype=np.int64)
    diff = np.abs(count_a - count_b)
    dec_a, dec_b = decide(count_a), decide(count_b)
    return {"layers": layers, "output": out, "output_count_diff_max": int(diff.max(initial=0)),
            "output_count_diff_mean": float(diff.mean()) if diff.size else 0.0,
            "decision_agreement": float(np.mean(dec_a == dec_b)),
            "identical": all(v["identical"] for v in layers.values())}

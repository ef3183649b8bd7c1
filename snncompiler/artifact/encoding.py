r"""The two exactly invertible encodings a build stores tables in (schema version 2).

* Weight field: a legal mixed-sign mantissa :math:`W` (a multiple of the target's step
  :math:`s`, 2 on Loihi 1) is stored as the chip's weight field :math:`W / s`
  (8 bits: -128..127), and read back as :math:`s \cdot \text{field}`.
* Counts: a CSR ``ptr`` (``ptr[0] = 0``, non-decreasing) is stored as its entry counts
  ``diff(ptr)`` and read back as ``ptr = [0, cumsum(counts)]``.
* Runs: an integer array made of ranges of consecutive values (a dense synapse list's
  offsets) is stored as ``(start, length)`` per maximal range,
  :math:`v = \mathrm{concat}_r\,[\mathrm{start}_r, \mathrm{start}_r + \mathrm{length}_r)`.
"""

from __future__ import annotations

import numpy as np

from snncompiler.errors import ArtifactError
from snncompiler.ir.tables import expand_ranges


def weight_field(weight: np.ndarray, step: int) -> np.ndarray:
    """The chip's weight field ``W / step`` of legal mantissas (multiples of ``step``).

    Raises
    ------
    ValueError
        When a mantissa is not a multiple of ``step`` (an internal error: a build holds only
        legal weights).
    """
    weight = np.asarray(weight, np.int64)
    if np.any(weight % step):
        raise ValueError(f"weight mantissas must be multiples of the weight step {step}")
    return weight // step


def check_weight_step(stored: int, expected: int, where: str) -> None:
    """Refuse a file whose weight fields were stored with another step than the target's."""
    if stored != expected:
        raise ArtifactError(f"{where}: weight_step {stored}, the target's mixed-sign weight "
                            f"step is {expected}", ["rebuild it with snnc compile"])


def encode_runs(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Maximal runs of consecutive integers: ``(start, length)`` such that
    ``decode_runs(start, length) == values``."""
    values = np.asarray(values, np.int64)
    if values.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    first = np.concatenate([[0], np.flatnonzero(np.diff(values) != 1) + 1])
    return values[first], np.diff(np.append(first, values.size))


def decode_runs(start: np.ndarray, length: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + n) for s, n in zip(start, length)])`` (``length > 0``)."""
    return expand_ranges(start, length)


def decode_counts(counts: np.ndarray, name: str) -> np.ndarray:
    """The CSR ``ptr`` ``[0, cumsum(counts)]`` of non-negative entry counts."""
    if np.any(counts < 0):
        raise ArtifactError(f"{name}: negative entry counts", ["rebuild it with snnc compile"])
    return np.concatenate(([0], np.cumsum(counts))).astype(np.int64)

"""The compact build encodings: narrowest dtypes, weight fields, runs, CSR counts."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.artifact.dtypes import dtype_problem, narrowest_dtype
from snncompiler.artifact.encoding import decode_counts, decode_runs, encode_runs, weight_field
from snncompiler.errors import ArtifactError


@pytest.mark.parametrize("values, expected", [
    ([], "uint8"), ([0, 255], "uint8"), ([-1, 127], "int8"), ([-128, 0], "int8"),
    ([0, 256], "uint16"), ([-1, 128], "int16"), ([0, 65535], "uint16"), ([-32769, 0], "int32"),
    ([0, 2**32 - 1], "uint32"), ([-1, 2**31 - 1], "int32"), ([-1, 2**31], "int64"),
])
def test_narrowest_dtype_holds_the_range_and_nothing_narrower(values, expected):
    assert narrowest_dtype(np.array(values, np.int64)) == expected


def test_narrowest_dtype_refuses_floats():
    with pytest.raises(TypeError):
        narrowest_dtype(np.array([0.5]))


def test_a_stored_type_other_than_the_declared_one_is_a_problem():
    assert dtype_problem("a.npy", np.zeros(3, np.uint8), "uint8") is None
    assert "stored as int16, the manifest declares uint8" in dtype_problem(
        "a.npy", np.zeros(3, np.int16), "uint8")
    assert "declares no dtype" in dtype_problem("a.npy", np.zeros(3, np.uint8), None)


def test_runs_round_trip_random_offsets():
    rng = np.random.default_rng(5)
    pieces = [np.arange(s, s + n) for s, n in zip(rng.integers(0, 1000, 200), rng.integers(1, 70, 200))]
    values = np.concatenate(pieces + [rng.integers(0, 1000, 50)])
    start, length = encode_runs(values)
    assert np.array_equal(decode_runs(start, length), values)
    assert np.all(length > 0) and start.size <= 250
    # an obvious oracle: a run breaks exactly where the next value is not the previous + 1
    assert start.size == 1 + sum(int(b != a + 1) for a, b in zip(values[:-1], values[1:]))


def test_runs_of_nothing():
    start, length = encode_runs(np.zeros(0, np.int64))
    assert start.size == length.size == 0 and decode_runs(start, length).size == 0


def test_weight_field_halves_even_mantissas_into_eight_bits():
    weight = np.array([-256, -2, 0, 2, 254])
    assert np.array_equal(weight_field(weight, 2), [-128, -1, 0, 1, 127])
    with pytest.raises(ValueError, match="multiples of the weight step 2"):
        weight_field(np.array([3]), 2)


def test_counts_rebuild_the_csr_pointer_and_refuse_negative_counts():
    assert np.array_equal(decode_counts(np.array([2, 0, 3]), "x"), [0, 2, 2, 5])
    with pytest.raises(ArtifactError, match="negative entry counts"):
        decode_counts(np.array([1, -1]), "x")

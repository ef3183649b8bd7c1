"""Array helpers of the partition stage against numpy's row-sorting oracles."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.passes.layout import lex_groups, unique_pairs


@pytest.mark.parametrize("high", [5, 3000, 2**40])  # counting path, and the sorting paths
def test_lex_groups_equals_unique_rows(high):
    rng = np.random.default_rng(high % 97)
    keys = [rng.integers(0, high, 4000), rng.integers(0, 7, 4000)]
    ids, first = lex_groups(*keys)
    rows, first_oracle, inverse = np.unique(np.stack(keys, axis=1), axis=0, return_index=True,
                                            return_inverse=True)
    assert np.array_equal(ids, inverse.ravel())
    assert np.array_equal(first, first_oracle)


def test_unique_pairs_equals_unique_rows_with_negative_values():
    rng = np.random.default_rng(1)
    a, b = rng.integers(-3, 50, 5000), rng.integers(-1, 9, 5000)
    pairs, inverse = unique_pairs(a, b)
    oracle, oracle_inverse = np.unique(np.stack([a, b], axis=1), axis=0, return_inverse=True)
    assert np.array_equal(pairs, oracle) and np.array_equal(inverse, oracle_inverse.ravel())

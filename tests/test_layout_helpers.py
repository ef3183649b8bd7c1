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


@pytest.mark.parametrize("seed", range(6))
def test_conv_tile_costs_equal_those_of_the_full_layout(seed):
    """The class-based costs (one tile per block-class combination) against the layout of
    every tile, on random conv and pool layers, grids and axon base limits (small limits
    split lists into windows)."""
    from synthetic_nets import ConvSpec, PoolSpec, build_qgraph

    from snncompiler.costs import SynapseFormat
    from snncompiler.ir.partitioning import Tiling, even_edges
    from snncompiler.passes.patterns import TileCosts, conv_layout, conv_tile_costs
    from snncompiler.target import load_target

    rng = np.random.default_rng(seed)
    fmt = SynapseFormat.of(load_target("kapoho-bay"))
    kernel = int(rng.integers(1, 6))
    specs = [ConvSpec(int(rng.integers(1, 5)), kernel, stride=int(rng.integers(1, 3)),
                      padding=int(rng.integers(0, kernel))), PoolSpec(int(rng.integers(2, 4)))]
    qgraph = build_qgraph((int(rng.integers(1, 4)), 61, 45), specs, seed=seed, density=0.7)
    for layer in qgraph.layers:
        c, h, w = layer.out_shape
        for _ in range(4):
            tiling = Tiling(*(even_edges(size, int(rng.integers(1, size + 1))) for size in (c, h, w)))
            base_max = int(rng.choice([3, 40, 4095]))
            full = TileCosts.of_layout(conv_layout(layer, tiling, fmt, base_max), int(np.prod(layer.in_shape)))
            fast = conv_tile_costs(layer, tiling, fmt, base_max)
            assert np.array_equal(fast.tile_axons, full.tile_axons)
            assert np.array_equal(fast.tile_words, full.tile_words)
            assert np.array_equal(fast.source_fanout, full.source_fanout)
            assert fast.n_entries == full.n_entries


@pytest.mark.parametrize("high", [9, 2**20, 2**40])  # combined key, and lexsort's fallback
def test_lex_order_equals_lexsort(high):
    from snncompiler.passes.layout import lex_order

    rng = np.random.default_rng(high % 89)
    keys = [rng.integers(0, high, 5000), rng.integers(0, 5, 5000), rng.integers(0, 300, 5000)]
    assert np.array_equal(lex_order(*keys), np.lexsort(keys[::-1]))

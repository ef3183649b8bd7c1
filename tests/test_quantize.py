"""The quantize stage on tiny hand-built graphs."""

from __future__ import annotations

import numpy as np
import pytest

from snncompiler.ir import graph as ir
from snncompiler.errors import QuantizationError
from snncompiler.passes.quantize import quantize
from snncompiler.ir.qgraph import dense_matrix


def dense_graph(weight, *, threshold=0.8, current_decay=0.75, voltage_decay=0.96875, bias=0.0,
                refractory=1):
    neuron = ir.CubaLIF(current_decay, voltage_decay, threshold, bias, refractory)
    return ir.Graph({"input": ir.Input((weight.shape[1],)), "fc": ir.Linear(weight), "lif": neuron},
                    [("input", "fc"), ("fc", "lif")])


def test_paper_defaults_map_to_the_documented_registers(kapoho):
    rng = np.random.default_rng(0)
    result = quantize(dense_graph(rng.normal(0, 0.3, (8, 12))), kapoho)
    params = result.qgraph.layers[0].compartment
    assert (params.decay_u, params.decay_v) == (1023, 128)  # DESIGN section 4
    report = result.report[0]
    assert report.decay_error == 0.0


def test_weights_are_even_legal_and_within_half_a_step(kapoho):
    rng = np.random.default_rng(1)
    for trial in range(20):
        weight = rng.normal(0, rng.uniform(0.01, 3), (int(rng.integers(1, 30)), int(rng.integers(1, 30))))
        result = quantize(dense_graph(weight, threshold=float(rng.uniform(0.1, 2))), kapoho)
        layer, report = result.qgraph.layers[0], result.report[0]
        w = layer.weight
        assert np.all(w % 2 == 0) and w.min() >= -256 and w.max() <= 254
        assert np.max(np.abs(weight - w / layer.scale)) <= 1 / layer.scale + 1e-12  # half of step 2/S
        assert report.n_clipped == 0
        assert np.max(np.abs(w)) == 254  # the largest weight uses the whole range


def test_weights_on_the_grid_are_reproduced_exactly(kapoho):
    rng = np.random.default_rng(2)
    w_int = 2 * rng.integers(-127, 128, (6, 9))
    w_int[0, 0] = 254
    scale = 320.0
    result = quantize(dense_graph(w_int / scale, threshold=256 / scale), kapoho)
    layer = result.qgraph.layers[0]
    assert np.array_equal(layer.weight, w_int)
    assert layer.compartment.vth_mant == 256
    assert result.report[0].worst_weight_error < 1e-12
    assert np.array_equal(dense_matrix(layer), w_int)


def test_average_pool_is_exact(kapoho):
    graph = ir.Graph({"input": ir.Input((2, 8, 8)), "pool": ir.AvgPool2d((4, 4), (4, 4)),
                      "lif": ir.CubaLIF(0.75, 0.96875, 0.8)}, [("input", "pool"), ("pool", "lif")])
    result = quantize(graph, kapoho)
    layer = result.qgraph.layers[0]
    assert layer.kind == "conv" and layer.groups == 2
    w0 = int(layer.weight.flat[0])
    assert np.all(layer.weight == w0) and w0 % 2 == 0
    # 1/16 exactly, and theta * S an integer: the pool is represented without error.
    assert w0 / layer.scale == 1 / 16
    assert layer.compartment.vth_mant == 0.8 * layer.scale
    assert result.report[0].threshold_error < 1e-12


def test_bias_becomes_mantissa_and_exponent(kapoho):
    weight = np.full((3, 4), 0.5)
    bias = np.array([0.0, 0.2, -0.35])
    result = quantize(dense_graph(weight, bias=bias), kapoho)
    layer = result.qgraph.layers[0]
    p = layer.compartment
    state_scale = layer.scale * 2**6
    recovered = p.bias_mant * 2.0**p.bias_exp / state_scale
    assert np.all(np.abs(p.bias_mant) <= 4095) and 0 <= p.bias_exp <= 7
    assert np.max(np.abs(recovered - bias)) <= 2.0**p.bias_exp / state_scale


def test_unrepresentable_values_are_all_reported(kapoho):
    weight = np.ones((2, 3))
    weight[1, 2] = np.nan
    graph = dense_graph(weight, current_decay=1.0, voltage_decay=0.0, refractory=100)
    with pytest.raises(QuantizationError) as info:
        quantize(graph, kapoho)
    message = str(info.value)
    assert "fc (Linear): 1 weights are NaN or Inf" in message
    assert "lif: current decay 1.0 is outside" in message
    assert "lif: voltage decay 0.0 is outside" in message
    assert "refractory period 100 steps is outside 1..63" in message


def test_threshold_limited_layer_is_reported(kapoho):
    # Tiny weights against a big threshold: S would overflow vthMant, so it is lowered.
    result = quantize(dense_graph(np.full((2, 2), 1e-4), threshold=5.0), kapoho)
    report = result.report[0]
    assert report.limited_by == "threshold"
    assert report.vth_mant <= 131071


def test_huge_bias_is_refused(kapoho):
    with pytest.raises(QuantizationError, match="lif: bias"):
        quantize(dense_graph(np.full((2, 2), 0.01), bias=np.array([50.0, 0.0])), kapoho)

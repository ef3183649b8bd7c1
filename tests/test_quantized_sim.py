"""The quantized-graph simulator against the float model on the quantization grid."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from conftest import active_dodgenet
from snncompiler.errors import SimulationInputError
from snncompiler.frontends.torch_fx import trace
from snncompiler.nn.fixed_point import chip_equivalent
from snncompiler.passes.quantize import quantize
from snncompiler.sim.quantized import simulate_quantized, with_drain


def layer_outputs(model: nn.Sequential, x: torch.Tensor) -> dict[str, np.ndarray]:
    outputs = {}
    with torch.no_grad():
        for name, module in model.named_children():
            x = module(x)
            outputs[name] = x.numpy()
    return outputs


def assert_same_spikes(model, result, regs, run, x):
    """Every layer, step and neuron of the chip-equivalent float model equals the simulator."""
    float_out = layer_outputs(chip_equivalent(model, result.qgraph, regs), torch.from_numpy(x).double())
    total = 0
    for layer in result.qgraph.layers:
        chip = run.spikes[layer.name]
        ref = float_out[layer.neuron_name].reshape(chip.shape)
        mismatch = np.argwhere(chip != ref)
        assert mismatch.size == 0, f"{layer.name}: first difference at (step, sample, neuron) {mismatch[0]}"
        total += int(chip.sum())
    return total


def test_two_layer_dense_net_spikes_exactly_like_float(kapoho):
    torch.manual_seed(3)
    model = nn.Sequential(snn.Linear(40, 30), snn.CubaLIF(bias_shape=(30,)), snn.Linear(30, 4), snn.CubaLIF())
    with torch.no_grad():
        model[0].weight.mul_(3.0)
        model[1].bias.uniform_(-0.05, 0.1)
        model[2].weight.mul_(4.0)
    result = quantize(trace(model, (40,)), kapoho)
    rng = np.random.default_rng(0)
    x = with_drain((rng.random((60, 5, 40)) < 0.2).astype(np.int64), 2)
    run = simulate_quantized(result.qgraph, kapoho, x)
    total = assert_same_spikes(model, result, kapoho.chip.registers, run, x)
    assert run.spikes["2"].sum() > 0 and total > 100


def test_dodgenet_random_weights_sparse_input_exact(kapoho, dodgenet):
    model = active_dodgenet(dodgenet)
    result = quantize(trace(model, dodgenet.INPUT_SHAPE), kapoho)
    x = with_drain(dodgenet.example_input(steps=25, batch=2, rate=0.08, seed=1).numpy().astype(np.int64), 7)
    run = simulate_quantized(result.qgraph, kapoho, x)
    assert_same_spikes(model, result, kapoho.chip.registers, run, x)
    assert all(run.spikes[layer.name].sum() > 0 for layer in result.qgraph.layers)


def test_input_is_integrated_one_step_later(kapoho):
    model = nn.Sequential(snn.Linear(1, 1), snn.CubaLIF(current_decay=0.0, voltage_decay=0.5, threshold=0.5))
    with torch.no_grad():
        model[0].weight.fill_(1.0)
    result = quantize(trace(model, (1,)), kapoho)
    x = np.zeros((5, 1, 1), np.int64)
    x[1] = 1
    # Injected at step 1: integrated at step 2, seen by the compartment that spikes at step 2.
    assert simulate_quantized(result.qgraph, kapoho, x).spikes["0"][:, 0, 0].tolist() == [0, 0, 1, 0, 0]


def test_bad_input_is_a_typed_error(kapoho):
    model = nn.Sequential(snn.Linear(3, 2), snn.CubaLIF())
    qgraph = quantize(trace(model, (3,)), kapoho).qgraph
    with pytest.raises(SimulationInputError, match="has 4 values per step"):
        simulate_quantized(qgraph, kapoho, np.zeros((2, 1, 4)))
    with pytest.raises(SimulationInputError, match="negative"):
        simulate_quantized(qgraph, kapoho, -np.ones((2, 1, 3)))
    with pytest.raises(SimulationInputError, match="whole numbers"):
        simulate_quantized(qgraph, kapoho, np.full((2, 1, 3), 0.5))


def test_strided_conv_sum_pool_and_bias_are_exact(kapoho):
    torch.manual_seed(5)
    model = nn.Sequential(snn.Conv2d(2, 6, 3, stride=2, padding=1), snn.CubaLIF(bias_shape=(6, 1, 1)),
                          snn.SumPool2d(2), snn.CubaLIF(threshold=1.5, refractory_steps=3),
                          snn.Flatten(), snn.Linear(6 * 3 * 3, 3), snn.CubaLIF())
    with torch.no_grad():
        model[0].weight.mul_(2.0)
        model[1].bias.uniform_(0.0, 0.08)
        model[5].weight.mul_(5.0)
    result = quantize(trace(model, (2, 12, 12)), kapoho)
    rng = np.random.default_rng(4)
    x = with_drain((rng.random((40, 3, 2, 12, 12)) < 0.15).astype(np.int64), 3)
    run = simulate_quantized(result.qgraph, kapoho, x)
    total = assert_same_spikes(model, result, kapoho.chip.registers, run, x)
    assert run.spikes["5"].sum() > 0 and total > 100

"""Synaptic delays end to end: the float layers, the quantized graph, the tables, the reference
simulator (an accumulator ring), the build files, the memory cost and the refusals.

A synapse of delay ``d`` delivers a spike emitted at step ``t`` at ``t + 1 + d``; every stage
must agree on that to the bit, and each test here fails if one stage drops or shifts a delay.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from torch import nn

import snncompiler
import snncompiler.nn as snn
from naive_tables import naive_tables
from test_reference_sim import assert_bit_exact, random_model, small_target
from snncompiler.cli import main
from snncompiler.dodging.train import drain_steps
from snncompiler.errors import ExportError, QuantizationError, UnsupportedLayerError
from snncompiler.export.netx import write_netx
from snncompiler.export.nir_export import graph_to_nir
from snncompiler.frontends.sequential import build_module, describe_module
from snncompiler.frontends.torch_fx import trace
from snncompiler.ir.qgraph import connections
from snncompiler.passes.partition import partition
from snncompiler.passes.place import place
from snncompiler.passes.quantize import quantize
from snncompiler.passes.readback import connections_from_tables
from snncompiler.passes.table_checks import table_problems
from snncompiler.passes.tables_build import build_tables
from snncompiler.sim.quantized import simulate_quantized, with_drain
from snncompiler.sim.reference import load_program, simulate_addresses, simulate_tables
from snncompiler.sim.session import ReferenceSession
from snncompiler.target import load_target


@pytest.fixture(scope="module")
def kapoho():
    return load_target("kapoho-bay")


def with_random_delays(model: nn.Sequential, rng, most: int) -> nn.Sequential:
    """``model`` with a random delay in ``0..most`` on every synapse of its conv and dense layers."""
    for module in model:
        if isinstance(module, (snn.Conv2d, snn.Linear)):
            module.delay = torch.as_tensor(rng.integers(0, most + 1, module.weight.shape), dtype=torch.int64)
    return model


def compiled_tables(qgraph, target):
    return build_tables(qgraph, place(partition(qgraph, target), target), target)


# -- the float layers ------------------------------------------------------------------------

def test_linear_delays_shift_each_synapse_by_its_own_delay():
    torch.manual_seed(0)
    layer = snn.Linear(5, 3, delays=True).double()
    layer.delay.copy_(torch.randint(0, 5, (3, 5)))
    x = (torch.rand(12, 2, 5) < 0.4).double()
    y = layer(x)
    expected = torch.zeros(12, 2, 3, dtype=torch.float64)
    for t in range(12):
        for o in range(3):
            for i in range(5):
                d = int(layer.delay[o, i])
                if t - d >= 0:
                    expected[t, :, o] += layer.weight[o, i] * x[t - d, :, i]
    torch.testing.assert_close(y, expected, rtol=0, atol=1e-12)


def test_conv_delays_are_the_sum_of_shifted_single_tap_convolutions():
    torch.manual_seed(1)
    layer = snn.Conv2d(2, 3, 3, padding=1, delays=True).double()
    layer.delay.copy_(torch.randint(0, 4, layer.weight.shape))
    x = (torch.rand(9, 2, 2, 6, 6) < 0.3).double()
    expected = torch.zeros(9, 2, 3, 6, 6, dtype=torch.float64)
    for index in np.ndindex(*layer.weight.shape):
        tap = torch.zeros_like(layer.weight)
        tap[index] = layer.weight[index]
        d = int(layer.delay[index])
        part = nn.functional.conv2d(x.flatten(0, 1), tap, padding=1).reshape(9, 2, 3, 6, 6)
        expected[d:] += part[:9 - d]
    torch.testing.assert_close(layer(x), expected, rtol=0, atol=1e-12)


def test_zero_delays_are_no_delays():
    torch.manual_seed(2)
    plain, delayed = snn.Conv2d(2, 4, 3), snn.Conv2d(2, 4, 3, delays=True)
    delayed.weight.data.copy_(plain.weight.data)
    x = (torch.rand(6, 3, 2, 8, 8) < 0.3).float()
    torch.testing.assert_close(delayed(x), plain(x), rtol=0, atol=0)
    assert "delay" in delayed.state_dict() and "delay" not in plain.state_dict()


def test_a_description_keeps_the_delays_and_the_state_dict_their_values():
    torch.manual_seed(3)
    model = nn.Sequential(snn.Conv2d(2, 3, 3, delays=True), snn.CubaLIF(), snn.Flatten(),
                          snn.Linear(3 * 6 * 6, 2), snn.CubaLIF())
    model[0].delay.fill_(7)
    described = describe_module(model, (2, 8, 8))
    rebuilt = build_module(described)
    rebuilt.load_state_dict(model.state_dict())
    assert rebuilt[0].delay is not None and int(rebuilt[0].delay.max()) == 7
    assert rebuilt[3].delay is None


# -- one delay, one spike, every simulator ----------------------------------------------------

@pytest.mark.parametrize("delay", [0, 1, 5, 62])
def test_a_spike_through_a_delay_of_d_arrives_at_step_1_plus_d(delay, kapoho):
    """An input spike at step 0 through a weight strong enough to fire at once: the output
    neuron spikes at step ``1 + d`` in the quantized graph, the compiled tables and the float
    model."""
    model = nn.Sequential(snn.Linear(2, 2, delays=True), snn.CubaLIF(current_decay=0.0, voltage_decay=0.5))
    with torch.no_grad():
        model[0].weight.copy_(torch.eye(2) * 2.0)
        model[0].delay.copy_(torch.tensor([[delay, 0], [0, 3]]))
    qgraph = quantize(trace(model, (2,)), kapoho).qgraph
    x = np.zeros((delay + 8, 1, 2), np.int64)
    x[0, 0, 0] = 1
    want = np.zeros((delay + 8, 1, 2), np.uint8)
    want[1 + delay, 0, 0] = 1
    quantized = simulate_quantized(qgraph, kapoho, x)
    np.testing.assert_array_equal(quantized.spikes["0"], want)
    run = simulate_tables(load_program(compiled_tables(qgraph, kapoho), kapoho), x)
    np.testing.assert_array_equal(run.spikes["0"], want)
    with torch.no_grad():
        np.testing.assert_array_equal(model(torch.as_tensor(x, dtype=torch.float32)).numpy(), want)


def test_the_default_drain_is_one_step_per_layer_plus_each_layers_longest_delay(kapoho):
    """A spike on a one-step window's only step, through delays 5 and 3 of a two-layer chain,
    reaches the output on the last of ``2 + 5 + 3`` drain steps: the tables' latency and the
    float model's drain agree, and one step fewer would miss it."""
    lif = dict(current_decay=0.0, voltage_decay=0.5)
    model = nn.Sequential(snn.Linear(1, 1, delays=True), snn.CubaLIF(**lif),
                          snn.Linear(1, 1, delays=True), snn.CubaLIF(**lif))
    with torch.no_grad():
        for layer, delay in ((model[0], 5), (model[2], 3)):
            layer.weight.fill_(2.0)
            layer.delay.fill_(delay)
    tables = compiled_tables(quantize(trace(model, (1,)), kapoho).qgraph, kapoho)
    assert tables.layer_max_delays() == [5, 3]
    assert tables.latency_steps() == drain_steps(model) == 10
    program = load_program(tables, kapoho)
    window = np.ones((1, 1, 1), np.int64)
    assert simulate_tables(program, with_drain(window, 10)).spikes["2"].sum() == 1
    assert simulate_tables(program, with_drain(window, 9)).spikes["2"].sum() == 0
    with torch.no_grad():
        model[2].weight.zero_()                   # a zero weight's delay does not count
    assert drain_steps(model) == 7


# -- random networks: float, quantized graph, naive and compiled tables ------------------------

@pytest.mark.parametrize("seed", range(16))
def test_random_delayed_networks_bit_exact(seed, tmp_path):
    rng = np.random.default_rng(100 + seed)
    model, input_shape = random_model(rng)
    while not any(isinstance(m, (snn.Conv2d, snn.Linear)) for m in model):  # a pool-only chain
        model, input_shape = random_model(rng)
    model = with_random_delays(model, rng, int(rng.choice([1, 3, 8, 62])))
    target = (small_target(tmp_path, int(rng.integers(8, 40)), 4, (2, 2)) if seed % 2 else
              load_target("kapoho-bay"))
    qgraph = quantize(trace(model, input_shape), target).qgraph
    assert any(layer.delay is not None for layer in qgraph.layers)
    counts = rng.integers(0, 2, (20, 2, int(np.prod(input_shape))))
    x = with_drain(counts * (rng.random(counts.shape) < 0.3), len(qgraph.layers) + 70)
    expected = simulate_quantized(qgraph, target, x)
    tables = compiled_tables(qgraph, target)
    assert table_problems(tables, target) == []
    for layer in qgraph.layers:
        got = connections_from_tables(tables, layer.name, with_delay=True)
        for g, w in zip(got, connections(layer, with_delay=True)):
            np.testing.assert_array_equal(g, w)
    for built in (tables, naive_tables(qgraph, target, cap=int(rng.integers(5, 40)), seed=seed)):
        run = simulate_tables(load_program(built, target), x)
        total = assert_bit_exact(run, expected)
        assert run.counters["spikes"] == total


def test_delays_change_what_the_network_does(kapoho):
    """The same weights without their delays spike otherwise: the tests above would catch a
    stage that dropped them."""
    rng = np.random.default_rng(7)
    model = nn.Sequential(snn.Conv2d(2, 4, 3, padding=1, delays=True), snn.CubaLIF(threshold=0.3),
                          snn.Flatten(), snn.Linear(4 * 6 * 6, 5, delays=True), snn.CubaLIF(threshold=0.3))
    with torch.no_grad():
        model[0].weight.mul_(4.0)
        model[3].weight.mul_(4.0)
    with_random_delays(model, rng, 6)
    qgraph = quantize(trace(model, (2, 6, 6)), kapoho).qgraph
    x = with_drain((rng.random((15, 3, 72)) < 0.3).astype(np.int64), 10)
    delayed = simulate_quantized(qgraph, kapoho, x)
    undelayed = simulate_quantized(dataclasses.replace(qgraph, layers=tuple(
        dataclasses.replace(layer, delay=None) for layer in qgraph.layers)), kapoho, x)
    assert delayed.spikes["0"].sum() > 0
    assert not np.array_equal(delayed.spikes["0"], undelayed.spikes["0"])
    run = simulate_tables(load_program(compiled_tables(qgraph, kapoho), kapoho), x)
    assert_bit_exact(run, delayed)


# -- the build, the API, the stepping session -------------------------------------------------

def delayed_event_net(seed: int) -> nn.Sequential:
    torch.manual_seed(seed)
    model = nn.Sequential(snn.AvgPool2d(2), snn.CubaLIF(threshold=0.2),
                          snn.Conv2d(2, 4, 3, padding=1, delays=True), snn.CubaLIF(threshold=0.5),
                          snn.Flatten(), snn.Linear(4 * 8 * 8, 2, delays=True), snn.CubaLIF(threshold=0.5))
    with torch.no_grad():
        model[2].weight.mul_(3.0)
        model[2].delay.copy_(torch.randint(0, 9, model[2].weight.shape))
        model[5].delay.copy_(torch.randint(0, 4, model[5].weight.shape))
    return model


def test_a_build_keeps_the_delays_and_verifies(tmp_path):
    model = delayed_event_net(0)
    build = snncompiler.compile(model, (2, 16, 16), output=tmp_path / "build", steps=20)
    assert (tmp_path / "build" / "cores" / "synapses_delay.npy").exists()
    assert (tmp_path / "build" / "qgraph" / "layer001_delay.npy").exists()
    conv = build.qgraph.layer("2")
    np.testing.assert_array_equal(conv.delay, model[2].delay.numpy() * (conv.weight != 0))
    assert build.qgraph.layer("0").delay is None
    delay_bits = {int(b) for core in build.tables.cores for b in core.synapses.delay_bits}
    assert delay_bits >= {0, 4}  # the pool's lists have none, the conv's need 4 bits (up to 8)
    report = build.verify(model)
    assert report["ok"], report
    assert report["reference_vs_chip_equivalent"]["identical"], report
    longest = (int(model[2].delay[model[2].weight != 0].max()), int(model[5].delay.max()))
    assert build.tables.latency_steps() == 3 + sum(longest)


def test_inspect_shows_the_run_with_its_latency_and_each_layers_longest_delay(tmp_path, capsys):
    snncompiler.compile(delayed_event_net(0), (2, 16, 16), output=tmp_path / "build", steps=20)
    assert main(["inspect", str(tmp_path / "build"), "--format", "json"]) == 0
    run = json.loads(capsys.readouterr().out)["run"]
    assert run["longest_delay"] == {"0": 0, "2": 8, "5": 3}
    assert run["latency_steps"] == run["drain_steps"] == 3 + 8 + 3 and run["steps"] == 20
    assert main(["inspect", str(tmp_path / "build")]) == 0
    assert ("then 14 drain steps (latency 14 steps: one per layer, plus the longest synaptic "
            "delays 2 8, 5 3)") in capsys.readouterr().out


def test_a_build_without_delays_stores_none(tmp_path):
    torch.manual_seed(0)
    model = nn.Sequential(snn.Conv2d(2, 3, 3), snn.CubaLIF(), snn.Flatten(), snn.Linear(3 * 6 * 6, 2),
                          snn.CubaLIF())
    build = snncompiler.compile(model, (2, 8, 8), output=tmp_path / "build", steps=10)
    assert not (tmp_path / "build" / "cores" / "synapses_delay.npy").exists()
    assert not list((tmp_path / "build" / "qgraph").glob("*_delay.npy"))
    assert all(not core.synapses.delay.any() and not core.synapses.delay_bits.any()
               for core in build.tables.cores)


def test_the_session_steps_as_the_whole_window_with_delays(kapoho):
    model = delayed_event_net(1)
    qgraph = quantize(trace(model, (2, 16, 16)), kapoho).qgraph
    program = load_program(compiled_tables(qgraph, kapoho), kapoho)
    rng = np.random.default_rng(4)
    steps = 30
    step = np.sort(rng.integers(0, 20, 300))
    address = rng.integers(0, 2 * 16 * 16, 300)
    whole = simulate_addresses(program, steps, [(step, address)])
    session = ReferenceSession(program)
    outputs = np.stack([session.step(address[step == t]) for t in range(steps)])
    np.testing.assert_array_equal(outputs, whole.spikes["5"][:, 0])
    assert session.counters == whole.counters
    routes = program.tables.event_map.offsets
    assert whole.counters["input_messages"] == int(np.diff(routes)[address].sum())


# -- memory and refusals ---------------------------------------------------------------------

def test_delay_bits_cost_synapse_memory_and_are_checked(kapoho):
    model = delayed_event_net(2)
    qgraph = quantize(trace(model, (2, 16, 16)), kapoho).qgraph
    plain = dataclasses.replace(qgraph, layers=tuple(dataclasses.replace(l, delay=None) for l in qgraph.layers))
    delayed_tables, plain_tables = compiled_tables(qgraph, kapoho), compiled_tables(plain, kapoho)

    def words(tables):
        return sum(int(core.synapses.words.sum()) for core in tables.cores)
    assert words(delayed_tables) > words(plain_tables)
    core = next(c for c in delayed_tables.cores if c.synapses.delay.any())
    short = dataclasses.replace(core.synapses, delay_bits=np.minimum(core.synapses.delay_bits, 1))
    broken = dataclasses.replace(delayed_tables, cores=tuple(
        dataclasses.replace(c, synapses=short) if c is core else c for c in delayed_tables.cores))
    problems = table_problems(broken, kapoho)
    assert any("do not fit their list's delay bits" in p for p in problems), problems
    assert any("stored list words differ" in p for p in problems), problems


@pytest.mark.parametrize("delay, message", [(63, "outside 0..62"), (-1, "outside 0..62")])
def test_quantize_refuses_delays_the_chip_cannot_hold(delay, message, kapoho):
    model = nn.Sequential(snn.Linear(3, 2, delays=True), snn.CubaLIF())
    model[0].delay[0, 1] = delay
    with pytest.raises(QuantizationError) as err:
        quantize(trace(model, (3,)), kapoho)
    assert any(message in p and p.startswith("0 (Linear)") for p in err.value.problems), err.value.problems


def test_a_float_delay_buffer_is_rejected_when_traced():
    model = nn.Sequential(snn.Linear(3, 2, delays=True), snn.CubaLIF())
    model[0].delay = torch.full((2, 3), 1.5)
    with pytest.raises(UnsupportedLayerError, match="integer per weight"):
        trace(model, (3,))


def test_the_exporters_refuse_delays(kapoho, tmp_path):
    model = delayed_event_net(3)
    graph = trace(model, (2, 16, 16))
    with pytest.raises(UnsupportedLayerError, match="per-synapse delays have no NIR node"):
        graph_to_nir(graph)
    qgraph = quantize(graph, kapoho).qgraph
    with pytest.raises(ExportError) as err:
        write_netx(qgraph, tmp_path / "net.h5")
    assert any("synaptic delays up to 8 steps" in p for p in err.value.problems), err.value.problems
    assert not (tmp_path / "net.h5").exists()

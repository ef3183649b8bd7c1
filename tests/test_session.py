"""The incremental session (one step per call) against the whole-window path, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from conftest import active_dodgenet
from naive_tables import naive_tables
from snncompiler.errors import SimulationInputError
from snncompiler.frontends.torch_fx import trace
from snncompiler.passes.quantize import quantize
from snncompiler.sim.reference import load_program, simulate_addresses
from snncompiler.sim.session import ReferenceSession
from test_reference_sim import compiled_tables


def event_model(seed: int) -> tuple[nn.Sequential, tuple[int, int, int]]:
    """Conv -> pool -> dense on a (2, 8, 8) event input, weights scaled so every layer spikes."""
    torch.manual_seed(seed)
    model = nn.Sequential(snn.Conv2d(2, 3, 3, padding=1), snn.CubaLIF(threshold=0.3),
                          snn.AvgPool2d(2), snn.CubaLIF(threshold=0.2, bias_shape=(3, 4, 4)),
                          snn.Flatten(), snn.Linear(48, 4), snn.CubaLIF(threshold=0.4))
    with torch.no_grad():
        model[0].weight.mul_(4.0)
        model[5].weight.abs_().mul_(10.0)
    return model, (2, 8, 8)


def random_samples(rng, n_samples: int, n_steps: int, n_addresses: int, repeats: int):
    """Per sample ``(step, address)`` pairs, some addresses repeated within a step."""
    samples = []
    for _ in range(n_samples):
        n = int(rng.integers(n_steps, 6 * n_steps))
        step = rng.integers(0, n_steps - 4, n)  # the last steps drain
        samples.append((step, rng.integers(0, n_addresses, n)))
        if repeats:
            samples[-1] = (np.concatenate([step, step[:repeats]]),
                           np.concatenate([samples[-1][1], samples[-1][1][:repeats]]))
    return samples


def step_through(session: ReferenceSession, n_steps: int, step: np.ndarray,
                 address: np.ndarray) -> np.ndarray:
    """Every layer's spikes ``[T, all neurons]`` from one session call per step."""
    n_neurons = sum(layer.n_neurons for layer in session.program.tables.layers)
    spiked = np.zeros((n_steps, n_neurons), np.uint8)
    for t in range(n_steps):
        out = session.step(address[step == t])
        spiked[t, session.spiked_neurons] = 1
        assert np.array_equal(out, spiked[t, n_neurons - session.n_outputs:])
    return spiked


def assert_session_equals_window(program, n_steps: int, samples) -> int:
    """Each sample stepped by a session (reset between samples) equals
    :func:`simulate_addresses` of all samples; returns the spike total."""
    whole = simulate_addresses(program, n_steps, samples)
    all_layers = np.concatenate(list(whole.spikes.values()), axis=2)
    session = ReferenceSession(program)
    totals = {k: 0 for k in whole.counters}
    for b, (step, address) in enumerate(samples):
        session.reset()
        got = step_through(session, n_steps, step, address)
        diff = np.argwhere(got != all_layers[:, b])
        assert diff.size == 0, f"sample {b}: first difference at (step, neuron) {diff[0]}"
        for k, v in session.counters.items():
            totals[k] += v
    assert totals == whole.counters
    return int(all_layers.sum())


@pytest.mark.parametrize("seed", range(4))
def test_session_steps_equal_the_whole_window_on_the_compilers_tables(seed, kapoho):
    rng = np.random.default_rng(seed)
    model, shape = event_model(seed)
    qgraph = quantize(trace(model, shape), kapoho).qgraph
    program = load_program(compiled_tables(qgraph, kapoho), kapoho)
    samples = random_samples(rng, 3, 30, 2 * shape[1] * shape[2], repeats=5 * seed)
    total = assert_session_equals_window(program, 30, samples)
    out = program.tables.layers[-1].name
    assert total > 0 and simulate_addresses(program, 30, samples).spikes[out].sum() > 0


def test_session_steps_equal_the_whole_window_on_dodgenet(dodgenet, kapoho):
    qgraph = quantize(trace(active_dodgenet(dodgenet), dodgenet.INPUT_SHAPE), kapoho).qgraph
    program = load_program(naive_tables(qgraph, kapoho, seed=3), kapoho)
    rng = np.random.default_rng(7)
    samples = [(rng.integers(0, 20, 3000), rng.integers(0, program.event_routes.n_sources, 3000))]
    assert assert_session_equals_window(program, 27, samples) > 0


def test_session_refuses_bad_addresses_and_builds_without_an_event_map(kapoho):
    model, shape = event_model(0)
    qgraph = quantize(trace(model, shape), kapoho).qgraph
    session = ReferenceSession(load_program(compiled_tables(qgraph, kapoho), kapoho))
    with pytest.raises(SimulationInputError, match="outside 0..127"):
        session.step([3, 128])
    dense = nn.Sequential(snn.Linear(6, 3), snn.CubaLIF())
    flat = load_program(compiled_tables(quantize(trace(dense, (6,)), kapoho).qgraph, kapoho), kapoho)
    with pytest.raises(SimulationInputError, match="no event map"):
        ReferenceSession(flat)

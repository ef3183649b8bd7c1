"""NIR files written by snnTorch's and Norse's own exporters (``export_to_nir``, ``to_nir``),
compiled for Kapoho Bay with the exporter's flavor and run by the reference simulator over the
emitted tables, against the peer's own forward pass on the same input spikes.

Our layers add one step each (a spike hop), the peers none, so our output at step ``t + L`` is
theirs at ``t`` for ``L`` layers. Agreement is measured on output spikes at that lag:
matched spikes / max(our spikes, their spikes). The rest comes from quantization (weights
rounded to even integers at scale 254 / max|W|, thresholds to integers): a voltage within one
rounding step of the threshold crosses on one side and not on the other, and the reset then
shifts the neuron's later spikes by a step.
"""

from __future__ import annotations

import json
import warnings

import nir
import numpy as np
import pytest
import torch

from snncompiler.errors import UnsupportedLayerError
from snncompiler.frontends.nir_neurons import ApproximationWarning
from snncompiler.pipeline import compile_recipe
from snncompiler.recipe import resolve_recipe
from snncompiler.sim.compare import decide
from snncompiler.sim.quantized import with_drain
from snncompiler.sim.reference import load_program, simulate_tables
from snncompiler.target import load_target

snn = pytest.importorskip("snntorch")
norse = pytest.importorskip("norse.torch")
from norse.torch.utils.export_nir import to_nir  # noqa: E402
from snntorch.export_nir import export_to_nir  # noqa: E402

T_STEPS, N_SAMPLES = 50, 12


def _run_compiled(path, flavor: str, spikes: np.ndarray, dt_s: float | None = None) -> tuple[np.ndarray, int]:
    """Output spikes ``[T + L, B, N]`` of the build's tables in the reference simulator, and L."""
    recipe = resolve_recipe(None, {"model": str(path), "target": "kapoho-bay", "nir.flavor": flavor,
                                   "nir.dt_s": dt_s})
    with warnings.catch_warnings():
        warnings.simplefilter("error", ApproximationWarning)  # every decay here is on Loihi's grid
        tables = compile_recipe(recipe, until="place").tables
    n_layers = len(tables.layers)
    run = simulate_tables(load_program(tables, load_target("kapoho-bay")), with_drain(spikes, n_layers))
    return run.spikes[run.output_name].astype(np.int64), n_layers


def _agreement(ours: np.ndarray, theirs: np.ndarray, n_layers: int) -> dict:
    """Decisions and output spikes of ours (lagged by ``n_layers``) against theirs."""
    lagged = ours[n_layers:n_layers + theirs.shape[0]].reshape(theirs.shape).astype(bool)
    theirs_on = theirs.astype(bool)
    matched = int(np.sum(lagged & theirs_on))
    total = max(int(lagged.sum()), int(theirs.sum()))
    dec_ours, dec_theirs = decide(ours.sum(axis=0)), decide(theirs.sum(axis=0))
    decided = dec_theirs >= 0  # a sample whose counts tie in the peer's run has no decision (-1)
    return {"decisions_equal": bool(np.all(dec_ours[decided] == dec_theirs[decided])),
            "decided_samples": int(decided.sum()),
            "spike_agreement": matched / total, "their_spikes": int(theirs.sum()),
            "only_ours": int(np.sum(lagged & ~theirs_on)), "only_theirs": int(np.sum(theirs_on & ~lagged)),
            "after_their_run": int(ours[n_layers + theirs.shape[0]:].sum())}


def _check(stats: dict) -> None:
    print(stats)  # shown with pytest -s: the figures the closing note quotes
    assert stats["their_spikes"] > 5 * N_SAMPLES, f"too few output spikes to compare: {stats}"
    assert stats["decided_samples"] >= 8, f"too few samples with a decision: {stats}"
    assert stats["decisions_equal"], stats
    assert stats["spike_agreement"] >= 0.95, stats


def _input_spikes(shape: tuple[int, ...], rate: float, seed: int) -> np.ndarray:
    """Seeded input spikes; each sample and input has its own rate in [rate / 4, 2 rate]."""
    rng = np.random.default_rng(seed)
    rates = rng.uniform(rate / 4, 2 * rate, (N_SAMPLES, *shape))
    return (rng.random((T_STEPS, N_SAMPLES, *shape)) < rates).astype(np.int64)


def _snntorch_forward(net: torch.nn.Module, spikes: np.ndarray) -> np.ndarray:
    """snnTorch's own forward pass, step by step (hidden state kept in the modules)."""
    from snntorch import utils
    utils.reset(net)
    with torch.no_grad():
        out = [net(torch.from_numpy(spikes[t]).float()) for t in range(spikes.shape[0])]
    return torch.stack(out).reshape(spikes.shape[0], spikes.shape[1], -1).numpy().astype(np.int64)


def _full(shape, value) -> torch.Tensor:
    """Per-neuron parameters: snnTorch's exporter needs them shaped like the layer (nir 1.0.8's
    type check rejects scalar ones)."""
    return torch.full(shape, float(value))


def _leaky(shape, beta) -> torch.nn.Module:
    return snn.Leaky(beta=_full(shape, beta), threshold=_full(shape, 1.0), init_hidden=True,
                     reset_mechanism="zero")


def _synaptic(shape, alpha, beta) -> torch.nn.Module:
    return snn.Synaptic(alpha=_full(shape, alpha), beta=_full(shape, beta), threshold=_full(shape, 1.0),
                        init_hidden=True, reset_mechanism="zero")


def _snntorch_case(net: torch.nn.Module, in_shape, tmp_path, rate: float, seed: int) -> dict:
    torch.manual_seed(seed)
    path = tmp_path / "snntorch.nir"
    nir.write(path, export_to_nir(net, torch.zeros(1, *in_shape), ignore_dims=[0]))
    spikes = _input_spikes(in_shape, rate, seed)
    ours, n_layers = _run_compiled(path, "snntorch", spikes)
    return _agreement(ours, _snntorch_forward(net, spikes), n_layers)


def _dense(n_in: int, n_out: int, gain: float, shift: float = 0.0) -> torch.nn.Linear:
    layer = torch.nn.Linear(n_in, n_out, bias=False)
    with torch.no_grad():
        layer.weight.mul_(gain).add_(shift)
    return layer


def _leaky_net() -> torch.nn.Module:
    torch.manual_seed(0)
    return torch.nn.Sequential(_dense(20, 12, 3.0, 0.15), _leaky((12,), 0.875),
                               _dense(12, 4, 2.0, 0.2), _leaky((4,), 0.875))


def test_snntorch_leaky(tmp_path):
    _check(_snntorch_case(_leaky_net(), (20,), tmp_path, 0.3, 0))


def test_the_rest_is_quantization_snntorch_with_our_integers_spikes_as_the_chip(tmp_path):
    # snnTorch's forward pass with the weights and thresholds put back from the quantized layers
    # (W_int / S, vthMant / S) reproduces the reference simulator up to float32 rounding.
    net = _leaky_net()
    path = tmp_path / "leaky.nir"
    nir.write(path, export_to_nir(net, torch.zeros(1, 20), ignore_dims=[0]))
    spikes = _input_spikes((20,), 0.3, 0)
    ours, n_layers = _run_compiled(path, "snntorch", spikes)
    recipe = resolve_recipe(None, {"model": str(path), "target": "kapoho-bay", "nir.flavor": "snntorch"})
    layers = compile_recipe(recipe, until="quantize").quantized.qgraph.layers
    with torch.no_grad():
        for synapse, neuron, layer in zip(net[0::2], net[1::2], layers):
            assert layer.wgt_exp == 0 and layer.compartment.decay_v == 512  # beta 0.875 exactly
            synapse.weight.copy_(torch.from_numpy(layer.weight / layer.scale))
            neuron.threshold.fill_(layer.compartment.vth_mant / layer.scale)
    stats = _agreement(ours, _snntorch_forward(net, spikes), n_layers)
    assert stats["decisions_equal"] and stats["spike_agreement"] >= 0.998, stats


def _synaptic_net() -> torch.nn.Module:
    torch.manual_seed(1)
    return torch.nn.Sequential(_dense(20, 12, 1.2, 0.05), _synaptic((12,), 0.75, 0.875),
                               _dense(12, 4, 0.4, 0.06), _synaptic((4,), 0.75, 0.875))


def test_snntorch_synaptic(tmp_path):
    _check(_snntorch_case(_synaptic_net(), (20,), tmp_path, 0.3, 1))


def test_without_the_flavor_snntorch_synaptic_spikes_differently_and_norse_is_refused(tmp_path):
    net = _synaptic_net()
    nir.write(tmp_path / "s.nir", export_to_nir(net, torch.zeros(1, 20), ignore_dims=[0]))
    spikes = _input_spikes((20,), 0.3, 1)
    ours, n_layers = _run_compiled(tmp_path / "s.nir", "spec", spikes, dt_s=1e-4)  # refractory 1
    stats = _agreement(ours, _snntorch_forward(net, spikes), n_layers)
    assert stats["spike_agreement"] < 0.6 and stats["only_ours"] > stats["their_spikes"] / 2, stats
    torch.manual_seed(4)
    model = norse.SequentialState(_dense(20, 4, 3.0, 0.3), _lif(4))
    nir.write(tmp_path / "n.nir", to_nir(model, torch.zeros(1, 20), dt=1e-3))
    with pytest.raises(UnsupportedLayerError, match="current decay -249 .* try --nir-flavor norse"):
        _run_compiled(tmp_path / "n.nir", "spec", spikes, dt_s=1e-3)


def test_snntorch_conv_net_with_a_bare_pool(tmp_path):
    torch.manual_seed(2)
    conv = torch.nn.Conv2d(2, 4, 3, padding=1, bias=False)
    with torch.no_grad():
        conv.weight.mul_(2.0).add_(0.2)
    net = torch.nn.Sequential(conv, _leaky((4, 8, 8), 0.875), torch.nn.AvgPool2d(2), torch.nn.Flatten(),
                              _dense(64, 4, 3.0, 0.05), _leaky((4,), 0.875))
    _check(_snntorch_case(net, (2, 8, 8), tmp_path, 0.3, 2))


def _norse_forward(model: torch.nn.Module, spikes: np.ndarray) -> np.ndarray:
    """Norse's own forward pass, step by step, with its state threaded through."""
    state, out = None, []
    with torch.no_grad():
        for t in range(spikes.shape[0]):
            z, state = model(torch.from_numpy(spikes[t]).float(), state)
            out.append(z)
    return torch.stack(out).numpy().astype(np.int64)


def _norse_case(cell, tmp_path, seed: int, gains: tuple[float, float]) -> dict:
    torch.manual_seed(seed)
    model = norse.SequentialState(_dense(20, 12, *gains), cell(12), _dense(12, 4, *gains), cell(4))
    path = tmp_path / "norse.nir"
    nir.write(path, to_nir(model, torch.zeros(1, 20), dt=1e-3))
    spikes = _input_spikes((20,), 0.3, seed)
    ours, n_layers = _run_compiled(path, "norse", spikes, dt_s=1e-3)
    return _agreement(ours, _norse_forward(model, spikes), n_layers)


def _lif_box(n: int) -> torch.nn.Module:
    """tau_mem_inv = 125 /s with dt = 1 ms: d_v = 0.875 (per-neuron parameters: nir.write cannot
    store Norse's scalar ones)."""
    return norse.LIFBoxCell(norse.LIFBoxParameters(tau_mem_inv=_full((n,), 125.0), v_th=_full((n,), 1.0),
                                                   v_leak=_full((n,), 0.0), v_reset=_full((n,), 0.0)))


def _lif(n: int) -> torch.nn.Module:
    """tau_syn_inv = 250 /s, tau_mem_inv = 125 /s with dt = 1 ms: d_c = 0.75, d_v = 0.875."""
    return norse.LIFCell(norse.LIFParameters(tau_syn_inv=_full((n,), 250.0), tau_mem_inv=_full((n,), 125.0),
                                             v_th=_full((n,), 1.0), v_leak=_full((n,), 0.0),
                                             v_reset=_full((n,), 0.0)))


def test_norse_lif_box_cell(tmp_path):
    _check(_norse_case(_lif_box, tmp_path, 3, (6.0, 1.0)))


def test_norse_lif_cell(tmp_path):
    _check(_norse_case(_lif, tmp_path, 4, (3.0, 0.3)))


def test_cli_refuses_an_snntorch_file_without_dt_and_compiles_it_with_the_flavor(tmp_path, capsys):
    from snncompiler.cli import main
    torch.manual_seed(0)
    net = torch.nn.Sequential(_dense(6, 3, 2.0), _leaky((3,), 0.96875))
    path = tmp_path / "leaky.nir"
    nir.write(path, export_to_nir(net, torch.zeros(1, 6), ignore_dims=[0]))
    args = ["compile", str(path), "--target", "kapoho-bay", "--until", "quantize", "--format", "json"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "no time step" in err and "snnTorch (fixed in its exporter): 0.0001 s" in err
    assert main([*args, "--nir-flavor", "snntorch"]) == 0
    layers = json.loads(capsys.readouterr().out)["layers"]
    assert [row["decay_v"] for row in layers] == [128]  # 4096 (1 - 0.96875), not 1280 as under 1 ms

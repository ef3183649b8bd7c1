"""Lava netx HDF5 export: the layout netx's reader expects (keys from lava-dl netx README.md and
hdf5.py, written out here, not taken from the writer), a read-back with netx's own unit
conventions that must spike exactly like the original, refusals, and DodgeNet."""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest

from snncompiler.cli import main
from snncompiler.errors import ExportError
from snncompiler.export.netx import write_netx
from snncompiler.ir.qgraph import CompartmentParams, QuantizedGraph, QuantizedLayer
from snncompiler.sim.quantized import simulate_quantized, with_drain
from snncompiler.target import load_target

ROOT = Path(__file__).resolve().parents[1]
# netx README "Supported layer types" + hdf5.py create_conv/create_dense/get_neuron_params.
CONV_KEYS = {"shape", "type", "neuron", "inChannels", "outChannels", "kernelSize", "stride",
             "padding", "dilation", "groups", "weight"}
DENSE_KEYS = {"shape", "type", "neuron", "inFeatures", "outFeatures", "weight"}
NEURON_KEYS = {"type", "iDecay", "vDecay", "vThMant", "refDelay"}


def _params(vth: int, decay_u=1023, decay_v=128, bias=None, bias_exp=0, refract=1) -> CompartmentParams:
    bias = np.array([], np.int64) if bias is None else np.asarray(bias, np.int64)
    return CompartmentParams(decay_u, decay_v, vth, refract, bias, bias_exp)


def _small_qgraph() -> QuantizedGraph:
    rng = np.random.default_rng(0)
    conv = QuantizedLayer("conv", "conv_lif", "Conv2d", "conv", "x", (2, 6, 6), (3, 6, 6),
                          2 * rng.integers(-60, 100, (3, 2, 3, 3)), 0, _params(300), 1.0,
                          padding=(1, 1))
    pool = QuantizedLayer("pool", "pool_lif", "AvgPool2d", "conv", "conv", (3, 6, 6), (3, 3, 3),
                          np.full((3, 1, 2, 2), 128), 0, _params(200, decay_u=4095, decay_v=0), 1.0,
                          stride=(2, 2), groups=3)
    bias = 64 * rng.integers(-3, 4, 5)  # whole multiples of 2^6
    fc = QuantizedLayer("fc", "fc_lif", "Linear", "dense", "pool", (27,), (5,),
                        2 * rng.integers(-127, 128, (5, 27)), -1, _params(150, bias=bias), 1.0)
    return QuantizedGraph("x", (2, 6, 6), (conv, pool, fc), -(2**23) + 1, 2**23 - 1)


def _netx_type(group) -> str:
    value = group["type"]
    return (value[0] if value.shape else value[()]).decode("ascii")  # as netx NetDict reads it


def _read_as_netx(path: Path, like: QuantizedGraph) -> QuantizedGraph:
    """Rebuild a quantized graph from the file with netx's conventions (hdf5.py): du = iDecay - 1,
    dv = vDecay, bias_mant = bias with bias_exp = 6, weights already effective (exponent 0), and
    refDelay ignored (netx's CUBA neuron has no refractory period: 1 step)."""
    layers, source = [], like.input_name
    with h5py.File(path, "r") as f:
        groups = [f["layer"][str(i)] for i in range(len(f["layer"]))]
        assert _netx_type(groups[0]) == "input"
        compute = [g for g in groups if _netx_type(g) in ("conv", "dense")]
        for group, orig in zip(compute, like.layers):
            n = group["neuron"]
            bias = group["bias"][()] if "bias" in group else None
            if bias is not None and _netx_type(group) == "conv":
                bias = bias.transpose(2, 1, 0)
            params = CompartmentParams(int(n["iDecay"][()]) - 1, int(n["vDecay"][()]), int(n["vThMant"][()]), 1,
                                       np.array([], np.int64) if bias is None else bias.ravel(), 6)
            kind = "conv" if _netx_type(group) == "conv" else "dense"
            extra = {}
            if kind == "conv":
                extra = dict(stride=tuple(group["stride"][()]), padding=tuple(group["padding"][()]),
                             groups=int(group["groups"][()]))
            layers.append(QuantizedLayer(orig.name, orig.neuron_name, orig.op, kind, source, orig.in_shape,
                                         tuple(group["shape"][()]) if kind == "conv" else orig.out_shape,
                                         group["weight"][()].astype(np.int64), 0, params, 1.0, **extra))
            source = orig.name
    return replace(like, layers=tuple(layers))


def test_layout_matches_the_documented_netx_structure(tmp_path):
    qgraph = _small_qgraph()
    path = write_netx(qgraph, tmp_path / "net.h5")
    with h5py.File(path, "r") as f:
        assert list(f.keys()) == ["layer"]
        groups = [f["layer"][str(i)] for i in range(len(f["layer"]))]
        assert [_netx_type(g) for g in groups] == ["input", "conv", "conv", "flatten", "dense"]
        assert tuple(groups[0]["shape"][()]) == (2, 6, 6)
        for group, keys in ((groups[1], CONV_KEYS), (groups[2], CONV_KEYS), (groups[4], DENSE_KEYS)):
            assert keys <= set(group.keys())
            assert NEURON_KEYS <= set(group["neuron"].keys())
            assert group["neuron"]["type"][()].decode() == "CUBA"
            assert np.issubdtype(group["weight"].dtype, np.integer)
        assert groups[2]["groups"][()] == 3 and groups[2]["op"][()].decode() == "AvgPool2d"
        assert tuple(groups[3]["shape"][()]) == (27,)
        assert groups[1]["neuron"]["iDecay"][()] == 1024 and groups[1]["neuron"]["vDecay"][()] == 128
        assert groups[1]["neuron"]["refDelay"][()] == 1
        # dense layer with wgtExp = -1: the chip floors W / 2 (even weights: exactly W / 2)
        np.testing.assert_array_equal(groups[4]["weight"][()], qgraph.layers[2].weight // 2)
        assert groups[4]["neuron"]["wgtExp"][()] == -1
        np.testing.assert_array_equal(groups[4]["bias"][()] * 64, qgraph.layers[2].compartment.bias_mant)


def test_netx_reading_of_the_file_spikes_exactly_like_the_original(tmp_path):
    target = load_target("kapoho-bay")
    qgraph = _small_qgraph()
    path = write_netx(qgraph, tmp_path / "net.h5")
    reread = _read_as_netx(path, qgraph)
    spikes = with_drain((np.random.default_rng(5).random((30, 3, 2, 6, 6)) < 0.4).astype(np.int64), 3)
    original = simulate_quantized(qgraph, target, spikes)
    via_file = simulate_quantized(reread, target, spikes)
    for name in original.spikes:
        assert original.spikes[name].sum() > 0, f"{name} never spiked"
        np.testing.assert_array_equal(via_file.spikes[name], original.spikes[name], err_msg=name)


def test_refuses_every_layer_netx_cannot_load_exactly(tmp_path):
    qgraph = _small_qgraph()
    conv, pool, fc = qgraph.layers
    bad = replace(qgraph, layers=(replace(conv, wgt_exp=1),  # 2 * 198 > 254
                                  replace(pool, compartment=_params(200, 4095, 0, refract=2)),
                                  replace(fc, compartment=_params(150, bias=[1, 0, 0, 0, 0]))))
    with pytest.raises(ExportError) as info:
        write_netx(bad, tmp_path / "bad.h5")
    assert len(info.value.problems) == 3
    assert "conv (Conv2d): effective weights" in info.value.message
    assert "pool (AvgPool2d): refractory period 2 steps, but netx ignores refDelay" in info.value.message
    assert "fc: bias" in info.value.message
    assert not (tmp_path / "bad.h5").exists()


def test_a_refractory_2_net_is_refused_because_lava_would_run_it_differently(tmp_path, capsys):
    target = load_target("kapoho-bay")
    qgraph = _small_qgraph()
    conv = replace(qgraph.layers[0], compartment=_params(300, refract=2))
    refractory = replace(qgraph, layers=(conv, *qgraph.layers[1:]))
    spikes = with_drain((np.random.default_rng(5).random((30, 3, 2, 6, 6)) < 0.4).astype(np.int64), 3)
    on_chip = simulate_quantized(refractory, target, spikes).spikes["conv"]
    # What netx would run from the same file: the same registers with refDelay ignored (1).
    in_lava = simulate_quantized(qgraph, target, spikes).spikes["conv"]
    assert on_chip.sum() < in_lava.sum(), "the refractory period must matter for this net"
    with pytest.raises(ExportError, match="conv \\(Conv2d\\): refractory period 2"):
        write_netx(refractory, tmp_path / "r.h5")
    assert not (tmp_path / "r.h5").exists()


def _biased_graph():
    """Linear 12 -> 6 -> 3 with CUBA neurons and per-neuron biases (float)."""
    from snncompiler.ir import graph as ir
    rng = np.random.default_rng(7)
    nodes = {"x": ir.Input((12,)), "fc1": ir.Linear(rng.normal(0, 0.6, (6, 12))),
             "lif1": ir.CubaLIF(0.75, 0.875, 1.0, bias=rng.uniform(-0.05, 0.1, 6)),
             "fc2": ir.Linear(rng.normal(0.2, 0.6, (3, 6))),
             "lif2": ir.CubaLIF(0.5, 0.9375, 0.8, bias=np.array([0.02, -0.03, 0.05]))}
    return ir.Graph(nodes, [("x", "fc1"), ("fc1", "lif1"), ("lif1", "fc2"), ("fc2", "lif2")])


def test_a_biased_net_quantized_with_bias_exponent_6_round_trips(tmp_path):
    from snncompiler.passes.quantize import QuantizeOptions, quantize
    target = load_target("kapoho-bay")
    graph = _biased_graph()
    with pytest.raises(ExportError, match="--bias-exponent 6"):
        write_netx(quantize(graph, target).qgraph, tmp_path / "default.h5")
    qgraph = quantize(graph, target, QuantizeOptions(bias_exponent=6)).qgraph
    assert [layer.compartment.bias_exp for layer in qgraph.layers] == [6, 6]
    path = write_netx(qgraph, tmp_path / "biased.h5")
    with h5py.File(path, "r") as f:
        for i, layer in zip((1, 2), qgraph.layers):  # netx: bias * 2^6 is the chip's bias
            np.testing.assert_array_equal(f["layer"][str(i)]["bias"][()] * 64,
                                          layer.compartment.bias_mant.astype(np.int64) << 6)
    spikes = with_drain((np.random.default_rng(8).random((40, 4, 12)) < 0.3).astype(np.int64), 2)
    original = simulate_quantized(qgraph, target, spikes)
    via_file = simulate_quantized(_read_as_netx(path, qgraph), target, spikes)
    for name in original.spikes:
        assert original.spikes[name].sum() > 0, f"{name} never spiked"
        np.testing.assert_array_equal(via_file.spikes[name], original.spikes[name], err_msg=name)


def _dodgenet_qgraph():
    import torch

    from snncompiler.frontends.torch_fx import trace
    from snncompiler.passes.quantize import quantize
    spec = importlib.util.spec_from_file_location("dodgenet", ROOT / "models" / "dodgenet.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    torch.manual_seed(0)
    graph = trace(module.build(), module.INPUT_SHAPE)
    return quantize(graph, load_target("kapoho-bay")).qgraph


def test_dodgenet_export_carries_every_layers_integers(tmp_path):
    qgraph = _dodgenet_qgraph()
    path = write_netx(qgraph, tmp_path / "dodgenet.h5")
    with h5py.File(path, "r") as f:
        groups = [f["layer"][str(i)] for i in range(len(f["layer"]))]
        compute = [g for g in groups if _netx_type(g) in ("conv", "dense")]
        assert len(compute) == len(qgraph.layers) == 7
        for group, layer in zip(compute, qgraph.layers):
            expected = layer.weight * 2**layer.wgt_exp if layer.wgt_exp >= 0 else layer.weight >> -layer.wgt_exp
            np.testing.assert_array_equal(group["weight"][()], expected, err_msg=layer.name)
            n = group["neuron"]
            c = layer.compartment
            assert (n["iDecay"][()] - 1, n["vDecay"][()], n["vThMant"][()], n["refDelay"][()]) == \
                (c.decay_u, c.decay_v, c.vth_mant, c.refract_delay), layer.name
            assert group["name"][()].decode() == layer.name
        assert [_netx_type(g) for g in groups].count("flatten") == 1


def test_cli_refuses_a_refractory_net_with_exit_2_naming_the_layer(tmp_path, capsys):
    from snncompiler.export.nir_export import write_nir
    graph = _biased_graph()
    graph.nodes["lif1"] = replace(graph.nodes["lif1"], bias=0.0, refractory_steps=2)
    graph.nodes["lif2"] = replace(graph.nodes["lif2"], bias=0.0)
    source = write_nir(graph, tmp_path / "refr.nir")
    assert main(["export", str(source), "--format", "netx", "-o", str(tmp_path / "r.h5")]) == 2
    err = capsys.readouterr().err
    assert "fc1 (Linear): refractory period 2 steps" in err and "fc2" not in err
    assert not (tmp_path / "r.h5").exists()


def test_cli_exports_netx_from_a_model_file(tmp_path, capsys):
    """DodgeNet's definition without its weights (random, no delays) exports; with the shipped
    weights, whose detectors use synaptic delays, netx cannot hold it and nothing is written."""
    definition = tmp_path / "dodgenet.py"
    definition.write_text((ROOT / "models" / "dodgenet.py").read_text())
    out = tmp_path / "d.h5"
    assert main(["export", str(definition), "--format", "netx", "-o", str(out)]) == 0
    assert "written as grouped conv layers" in capsys.readouterr().out
    with h5py.File(out, "r") as f:
        assert len(f["layer"]) == 9
    shipped = tmp_path / "shipped.h5"
    assert main(["export", str(ROOT / "models" / "dodgenet.py"), "--format", "netx", "-o", str(shipped)]) == 2
    assert "conv1 (Conv2d): synaptic delays up to 32 steps" in capsys.readouterr().err
    assert not shipped.exists()


def test_cli_exports_a_biased_model_with_bias_exponent_6_and_refuses_it_without(tmp_path, capsys):
    model_file = tmp_path / "biased.py"
    model_file.write_text("import torch\nimport snncompiler.nn as snn\nfrom torch import nn\nINPUT_SHAPE = (4,)\n"
                          "def build():\n    torch.manual_seed(0)\n    lif = snn.CubaLIF(bias_shape=(3,))\n"
                          "    with torch.no_grad():\n        lif.bias.copy_(torch.tensor([0.05, -0.02, 0.1]))\n"
                          "    return nn.Sequential(snn.Linear(4, 3), lif)\n")
    out = tmp_path / "b.h5"
    assert main(["export", str(model_file), "--format", "netx", "-o", str(out)]) == 2
    assert "--bias-exponent 6" in capsys.readouterr().err and not out.exists()
    assert main(["export", str(model_file), "--format", "netx", "--bias-exponent", "6", "-o", str(out)]) == 0
    with h5py.File(out, "r") as f:
        assert np.count_nonzero(f["layer"]["1"]["bias"][()]) == 3

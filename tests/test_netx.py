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
                          2 * rng.integers(-60, 100, (3, 2, 3, 3)), 0, _params(300, refract=2), 1.0,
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
    dv = vDecay, bias_mant = bias with bias_exp = 6, weights already effective (exponent 0)."""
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
            params = CompartmentParams(int(n["iDecay"][()]) - 1, int(n["vDecay"][()]), int(n["vThMant"][()]),
                                       int(n["refDelay"][()]),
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
        assert groups[1]["neuron"]["refDelay"][()] == 2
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
                                  pool, replace(fc, compartment=_params(150, bias=[1, 0, 0, 0, 0]))))
    with pytest.raises(ExportError) as info:
        write_netx(bad, tmp_path / "bad.h5")
    assert len(info.value.problems) == 2
    assert "conv (Conv2d): effective weights" in info.value.message
    assert "fc: bias" in info.value.message
    assert not (tmp_path / "bad.h5").exists()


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


def test_cli_exports_netx_from_a_model_file(tmp_path, capsys):
    out = tmp_path / "d.h5"
    assert main(["export", str(ROOT / "models" / "dodgenet.py"), "--format", "netx", "-o", str(out)]) == 0
    assert "written as grouped conv layers" in capsys.readouterr().out
    with h5py.File(out, "r") as f:
        assert len(f["layer"]) == 9

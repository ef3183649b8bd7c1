"""Self-describing checkpoints: the architecture as plain data beside the state_dict."""

from __future__ import annotations

import argparse
import json
import re
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from torch import nn

import snncompiler.nn as snn
from snncompiler.ir import graph as ir
from snncompiler.frontends.architecture import TimeSpec
from snncompiler.cli import main
from snncompiler.errors import ModelFormatError
from snncompiler.frontends import load_model, save_checkpoint, trace
from snncompiler.frontends.checkpoint import checkpoint_data, write_checkpoint
from snncompiler.frontends.model_files import load_state_dict
from snncompiler.frontends.sequential import build_module, describe_module
from snncompiler.recipe import resolve_recipe

INPUT_SHAPE = (2, 8, 8)


def _network() -> nn.Sequential:
    """Every layer type, a nested block, names that are not indices; seeded, with a bias."""
    torch.manual_seed(5)
    block = nn.Sequential(OrderedDict(pool=snn.SumPool2d(2), lif=snn.CubaLIF(threshold=1.25)))
    net = nn.Sequential(OrderedDict(
        pool1=snn.AvgPool2d(2, stride=1), lif1=snn.CubaLIF(),
        conv1=snn.Conv2d(2, 4, 3, stride=1, padding=1),
        lif2=snn.CubaLIF(current_decay=0.5, voltage_decay=0.875, bias_shape=(4, 7, 7), refractory_steps=2),
        block=block, flat=snn.Flatten(), fc1=snn.Linear(36, 3), lif3=snn.CubaLIF(tau_n=0.5, tau_d=2.0)))
    with torch.no_grad():
        net.lif2.bias.uniform_(-0.5, 0.5)
    return net


def _graphs_equal(a: ir.Graph, b: ir.Graph) -> None:
    assert list(a.nodes) == list(b.nodes) and a.edges == b.edges
    for name, node in a.nodes.items():
        other = b.nodes[name]
        assert type(node) is type(other), name
        for key, value in vars(node).items():
            np.testing.assert_array_equal(np.asarray(value), np.asarray(vars(other)[key]), err_msg=name)


@pytest.fixture()
def packed(tmp_path):
    net = _network().train()
    path = save_checkpoint(tmp_path / "m.pt", net, INPUT_SHAPE, TimeSpec(steps=30, step_us=1000))
    assert net.training   # describing checks the network in eval mode and puts it back
    return net, path


def test_checkpoint_is_plain_data_and_compiles_to_the_same_graph(packed):
    net, path = packed
    data = torch.load(path, weights_only=True)
    assert (data["format"], data["version"]) == ("snnc-checkpoint", 1)
    assert data["architecture"]["time"] == {"steps": 30, "step_us": 1000}
    layers = data["architecture"]["layers"]
    assert [layer["name"] for layer in layers] == list(net._modules)
    assert layers[4]["layers"][1] == {"name": "lif", "type": "cuba_lif", "current_decay": 0.75,
                                      "voltage_decay": 0.96875, "threshold": 1.25, "bias_shape": None,
                                      "refractory_steps": 1, "tau_n": 1.0, "tau_d": 1.25}
    loaded = load_model(path)
    assert loaded.source.startswith(f"self-describing checkpoint {path}") and loaded.input_shape == INPUT_SHAPE
    _graphs_equal(loaded.graph, trace(net, INPUT_SHAPE))
    assert "block.pool" in loaded.graph.nodes
    x = (torch.rand(6, 2, *INPUT_SHAPE, generator=torch.Generator().manual_seed(1)) < 0.3).float()
    with torch.no_grad():
        assert torch.equal(loaded.module(x), net.eval()(x))
    assert loaded.module.lif3.tau_n == 0.5 and loaded.module.lif3.tau_d == 2.0


def test_checkpoint_serves_as_weights_of_its_definition(packed):
    net, path = packed
    state = load_state_dict(path)
    assert state.keys() == net.state_dict().keys()
    assert all(torch.equal(state[k], v) for k, v in net.state_dict().items())


def test_describe_refuses_what_plain_data_cannot_hold():
    with pytest.raises(ModelFormatError, match=r"1 \(torch.nn.modules.activation.ReLU\): no declarative"):
        describe_module(nn.Sequential(snn.Linear(4, 4), nn.ReLU(), snn.CubaLIF()), (4,))
    with pytest.raises(ModelFormatError, match="nn.Sequential"):
        describe_module(snn.Linear(4, 4), (4,))
    conv = snn.Conv2d(2, 2, 3, padding=2)
    conv.dilation = (2, 2)  # a setting snn.Conv2d's constructor (and the description) lacks
    with pytest.raises(ModelFormatError, match="layer 0: outputs differ"):
        describe_module(nn.Sequential(conv, snn.CubaLIF()), INPUT_SHAPE)


def _tamper(path, edit) -> None:
    data = torch.load(path, weights_only=True)
    edit(data)
    torch.save(data, path)


def _layer(data, name):
    return next(layer for layer in data["architecture"]["layers"] if layer["name"] == name)


@pytest.mark.parametrize("edit, message", [
    (lambda d: _layer(d, "conv1").update(out_channels=5),
     r"does not match its architecture description(.|\n)*'conv1.weight': checkpoint shape \(4, 2, 3, 3\), "
     r"model shape \(5, 2, 3, 3\)"),
    (lambda d: _layer(d, "lif2").update(bias_shape=[4, 8, 8]), r"'lif2.bias': checkpoint shape"),
    (lambda d: _layer(d, "fc1").update(type="lstm"), r"layers.6: Input tag 'lstm'(.|\n)*does not match"),
    (lambda d: _layer(d, "fc1").update(units=3), r"layers.6.linear.units: unknown key"),
    (lambda d: d.update(version=2), r"snnc-checkpoint version 2 is not supported \(this snnc reads version 1\)"),
    (lambda d: d["architecture"].update(version=7), r"architecture description version 7 is not supported"),
    (lambda d: d.pop("state_dict"), r"not a well-formed snnc-checkpoint(.|\n)*missing key 'state_dict'"),
    (lambda d: d["architecture"].update(input_shape=[2, 9]), r"does not run on time-major input \[T, B, 2, 9\]"),
    (lambda d: d["state_dict"].update({"fc1.weight": d["state_dict"]["fc1.weight"].to(torch.complex64)}),
     r"holds tensors snnc cannot take as weights(.|\n)*'fc1.weight': dtype torch.complex64"),
])
def test_bad_checkpoints_exit_2_naming_the_problem(packed, capsys, edit, message):
    _, path = packed
    _tamper(path, edit)
    assert main(["compile", str(path), "--target", "kapoho-bay", "--until", "quantize"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "Traceback" not in err
    assert re.search(message, err), err


def test_a_pickled_object_inside_a_checkpoint_exits_2(packed, capsys):
    net, path = packed
    data = checkpoint_data(describe_module(net, INPUT_SHAPE), net.state_dict())
    data["architecture"]["time"] = argparse.Namespace(steps=30)  # any object that only unpickles
    torch.save(data, path)
    assert main(["compile", str(path), "--target", "kapoho-bay", "--until", "quantize"]) == 2
    err = capsys.readouterr().err
    assert f"{path} holds pickled Python objects" in err and "Traceback" not in err


def test_compile_names_what_it_found(packed, tmp_path, capsys):
    net, path = packed
    assert main(["compile", str(path), "--target", "kapoho-bay", "--until", "quantize"]) == 0
    assert f"model self-describing checkpoint {path}" in capsys.readouterr().out
    archive = tmp_path / "exported.pt"   # a torch.export archive under the suffix .pt
    small = nn.Sequential(snn.Linear(4, 3), snn.CubaLIF()).eval()
    torch.export.save(torch.export.export(small, (torch.zeros(2, 1, 4),)), archive)
    assert main(["compile", str(archive), "--target", "kapoho-bay", "--until", "quantize"]) == 0
    assert f"model torch.export archive {archive}, read as one under the suffix .pt" in capsys.readouterr().out
    bare = tmp_path / "bare.pt"
    torch.save(net.state_dict(), bare)
    assert main(["compile", str(bare), "--target", "kapoho-bay", "--until", "quantize"]) == 2
    err = capsys.readouterr().err
    assert f"{bare} is a bare state_dict, which holds weights but no architecture" in err
    assert f"snnc pack models/dodgenet.py --weights {bare}" in err


def test_compile_without_output_writes_build_model_target(packed, tmp_path, monkeypatch, capsys):
    _, path = packed
    monkeypatch.chdir(tmp_path)
    assert main(["compile", str(path), "--target", "wolf-mountain"]) == 0
    assert "build written to build/m-wolf-mountain" in capsys.readouterr().out
    assert (tmp_path / "build" / "m-wolf-mountain" / "manifest.json").is_file()


def test_pack_makes_a_checkpoint_of_a_definition(tmp_path, capsys):
    definition = tmp_path / "net.py"
    definition.write_text("import snncompiler.nn as snn\nfrom torch import nn\nINPUT_SHAPE = (4,)\n"
                          "def build():\n    return nn.Sequential(snn.Linear(4, 3), snn.CubaLIF(bias_shape=(3,)))\n")
    torch.manual_seed(2)
    weights = tmp_path / "w.pt"
    state = {"0.weight": torch.randn(3, 4), "1.bias": torch.randn(3)}
    torch.save(state, weights)
    out = tmp_path / "packed.pt"
    assert main(["pack", str(definition), "--weights", str(weights), "-o", str(out), "--steps", "50"]) == 0
    assert f"-> {out}: snnc-checkpoint, 2 modules, input 4, window 50 steps" in capsys.readouterr().out
    data = torch.load(out, weights_only=True)
    assert data["architecture"]["layers"][1]["bias_shape"] == [3]
    assert all(torch.equal(data["state_dict"][k], v) for k, v in state.items())
    repacked = tmp_path / "repacked.pt"   # a checkpoint re-packs to the same contents
    assert main(["pack", str(out), "-o", str(repacked)]) == 0
    again = torch.load(repacked, weights_only=True)
    assert again["architecture"] == data["architecture"]
    assert main(["pack", str(weights), "-o", str(tmp_path / "x.pt")]) == 2
    assert "bare state_dict" in capsys.readouterr().err


def test_build_module_names_children_as_described():
    net = _network()
    rebuilt = build_module(describe_module(net, INPUT_SHAPE))
    assert [name for name, _ in rebuilt.named_modules()] == [name for name, _ in net.named_modules()]
    assert {k: v.shape for k, v in rebuilt.state_dict().items()} == {k: v.shape for k, v in net.state_dict().items()}


# --- the shipped models and the whole user path --------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


def _build_files(build: Path) -> dict[str, bytes]:
    return {str(p.relative_to(build)): p.read_bytes() for p in sorted(build.rglob("*")) if p.is_file()}


@pytest.mark.slow
@pytest.mark.parametrize("weights, steps", [("dodgenet.pt", 100), ("dodgenet_w30.pt", 30), ("dodgenet_w50.pt", 50)])
def test_shipped_models_compile_alone_as_their_definition_does(tmp_path, capsys, weights, steps):
    shipped = ROOT / "models" / weights
    data = torch.load(shipped, weights_only=True)
    assert data["format"] == "snnc-checkpoint" and data["architecture"]["time"]["steps"] == steps
    alone, defined = tmp_path / "alone", tmp_path / "defined"
    assert main(["compile", str(shipped), "--target", "kapoho-bay", "-o", str(alone)]) == 0
    assert main(["compile", str(ROOT / "models" / "dodgenet.py"), "--weights", str(shipped),
                 "--target", "kapoho-bay", "-o", str(defined), "--steps", str(steps)]) == 0
    manifest_alone, manifest_defined = _assert_same_build(alone, defined)
    assert manifest_alone["recipe"]["time"]["steps"] == steps   # the window the checkpoint records
    assert set(manifest_defined["inputs"]) == {str(ROOT / "models" / "dodgenet.py"), str(shipped)}
    assert list(manifest_alone["inputs"]) == [str(shipped)]


def test_the_recipe_declares_the_network_of_the_python_definition(dodgenet):
    declared = resolve_recipe(ROOT / "models" / "dodgenet.yaml", {}).network
    assert declared == describe_module(dodgenet.build(), dodgenet.INPUT_SHAPE)


@pytest.mark.slow
def test_a_declared_network_compiles_without_python(tmp_path, capsys):
    recipe = ROOT / "models" / "dodgenet.yaml"
    declared, defined = tmp_path / "declared", tmp_path / "defined"
    assert main(["compile", "--config", str(recipe), "-o", str(declared)]) == 0
    assert "model network declared in the recipe's network: section" in capsys.readouterr().out
    assert main(["compile", "--config", str(recipe), str(ROOT / "models" / "dodgenet.py"), "-o", str(defined)]) == 0
    manifest_declared, _ = _assert_same_build(declared, defined)
    assert [Path(p).name for p in manifest_declared["inputs"]] == ["dodgenet.pt"]


def test_a_declared_network_refuses_weights_that_do_not_fit(packed, tmp_path, capsys):
    net, path = packed
    recipe = tmp_path / "r.yaml"
    network = describe_module(net, INPUT_SHAPE).to_data()
    network["layers"][2]["in_channels"] = 3
    recipe.write_text(yaml.safe_dump({"network": network, "weights": str(path), "target": "kapoho-bay"}))
    assert main(["compile", "--config", str(recipe), "--until", "quantize"]) == 2
    err = capsys.readouterr().err
    assert f"the weights in {path} do not match the network declared in the recipe" in err
    assert "'conv1.weight': checkpoint shape (4, 2, 3, 3), model shape (4, 3, 3, 3)" in err


def test_a_declared_network_without_weights_is_seeded(packed, tmp_path, capsys):
    net, _ = packed
    recipe = tmp_path / "r.yaml"
    recipe.write_text(yaml.safe_dump({"network": describe_module(net, INPUT_SHAPE).to_data(),
                                      "target": "kapoho-bay"}))
    runs = []
    for _ in range(2):
        assert main(["compile", "--config", str(recipe), "--until", "quantize", "--format", "json"]) == 0
        runs.append(json.loads(capsys.readouterr().out))
    assert "network declared in the recipe's network: section with random weights seeded 0" in runs[0]["model"]
    assert runs[0]["layers"] == runs[1]["layers"]
    assert main(["compile", "--config", str(recipe), "-o", str(tmp_path / "B")]) == 0
    capsys.readouterr()
    assert main(["inspect", str(tmp_path / "B")]) == 0
    assert "model network declared in the recipe, random weights)" in capsys.readouterr().out


def test_write_checkpoint_refuses_weights_that_do_not_fit(tmp_path):
    net = _network()
    state = net.state_dict() | {"fc1.weight": torch.zeros(3, 35)}
    with pytest.raises(ModelFormatError, match=r"'fc1.weight': checkpoint shape \(3, 35\), model shape \(3, 36\)"):
        write_checkpoint(tmp_path / "m.pt", describe_module(net, INPUT_SHAPE), state)
    assert not list(tmp_path.iterdir())


def _assert_same_build(a: Path, b: Path) -> tuple[dict, dict]:
    """Every file byte-identical but the manifests, which differ only in the model files named."""
    files_a, files_b = _build_files(a), _build_files(b)
    assert files_a.keys() == files_b.keys()
    assert [name for name in files_a if files_a[name] != files_b[name]] == ["manifest.json"]
    manifest_a, manifest_b = json.loads(files_a["manifest.json"]), json.loads(files_b["manifest.json"])
    assert manifest_a["files"] == manifest_b["files"]
    named = {"model": None, "weights": None, "network": None}
    assert manifest_a["recipe"] | named == manifest_b["recipe"] | named
    return manifest_a, manifest_b


@pytest.mark.slow
def test_train_compile_verify_on_a_tiny_data_set(tmp_path, capsys):
    data, model, build = tmp_path / "data", tmp_path / "m.pt", tmp_path / "B"
    assert main(["dataset", "synth", "-o", str(data), "--n", "8", "--sets", "train_ball_indoor_normal"]) == 0
    assert main(["train", "--data", str(data), "--window", "100", "-o", str(model), "--epochs", "1",
                 "--batch", "4", "--threads", "1"]) == 0
    assert main(["compile", str(model), "--target", "kapoho-bay", "-o", str(build)]) == 0
    assert f"model self-describing checkpoint {model}" in capsys.readouterr().out
    assert main(["verify", str(build), "--model", str(model), "--samples", "2", "--format", "json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["divergence"] is None
    assert report["steps"] == 100 + 7   # the trained window (recorded in m.pt), then one drain step per layer
    chip_equivalent = report["reference_vs_chip_equivalent"]
    assert all(layer["identical"] for layer in chip_equivalent["layers"].values())

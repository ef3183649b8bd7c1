"""The torch frontend: tracing into the IR and reading model files safely."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from snncompiler.ir import graph as ir
from snncompiler.errors import GraphError, ModelFormatError, UnsupportedLayerError
from snncompiler.frontends import load_model, trace

ROOT = Path(__file__).resolve().parents[1]
DODGENET = ROOT / "models" / "dodgenet.py"
sys.path.insert(0, str(ROOT / "models"))
import dodgenet  # noqa: E402

SMALL_DEFINITION = '''
import snncompiler.nn as snn
from torch import nn
INPUT_SHAPE = (2, 8, 8)
def build():
    return nn.Sequential(snn.Conv2d(2, 4, 3, stride=2, padding=1), snn.CubaLIF(threshold=1.5),
                         snn.Flatten(), snn.Linear(64, 3),
                         snn.CubaLIF(current_decay=0.5, voltage_decay=0.875, bias_shape=(3,), refractory_steps=2))
'''


def _torch_output_shapes(model: nn.Module, x: torch.Tensor) -> dict[str, tuple[int, ...]]:
    """Per-sample output shape of every child, from torch's own forward (the oracle)."""
    shapes = {}
    hooks = [child.register_forward_hook(lambda m, i, o, name=name: shapes.__setitem__(name, tuple(o.shape[2:])))
             for name, child in model.named_children()]
    with torch.no_grad():
        model(x)
    for h in hooks:
        h.remove()
    return shapes


def _assert_weights_match(graph: ir.Graph, module: nn.Module) -> None:
    checked = 0
    for name, node in graph.nodes.items():
        if isinstance(node, (ir.Conv2d, ir.Linear)):
            expected = module.get_submodule(name).weight.detach().double().numpy()
            assert node.weight.dtype == np.float64
            np.testing.assert_array_equal(node.weight, expected)
            checked += 1
    assert checked > 0


def _small_model_file(tmp_path: Path) -> Path:
    path = tmp_path / "small.py"
    path.write_text(SMALL_DEFINITION)
    return path


# --- tracing ----------------------------------------------------------------------------------

def test_dodgenet_traces_to_the_chain_torch_runs():
    torch.manual_seed(0)
    model = dodgenet.build()
    graph = trace(model, dodgenet.INPUT_SHAPE)
    synapses = ["pool1", "conv1", "pool2", "conv2", "pool3", "fc1", "fc2"]
    assert list(graph.nodes) == ["input", "pool1", "pool1_lif", "conv1", "conv1_lif", "pool2",
                                 "pool2_lif", "conv2", "conv2_lif", "pool3", "pool3_lif", "flatten",
                                 "fc1", "fc1_lif", "fc2", "fc2_lif"]
    assert graph.edges == list(zip(list(graph.nodes)[:-1], list(graph.nodes)[1:]))
    expected_types = {snn.AvgPool2d: ir.AvgPool2d, snn.CubaLIF: ir.CubaLIF, snn.Conv2d: ir.Conv2d,
                      snn.Flatten: ir.Flatten, snn.Linear: ir.Linear}
    for name, child in model.named_children():
        assert type(graph.nodes[name]) is expected_types[type(child)], name
    torch_shapes = _torch_output_shapes(model, dodgenet.example_input(steps=2))
    inferred = graph.infer_shapes()
    assert inferred["input"] == (2, 128, 128)
    assert {n: inferred[n] for n in torch_shapes} == torch_shapes
    _assert_weights_match(graph, model)
    layers = graph.spiking_layers()
    assert [(l.synapse_name, l.neuron_name) for l in layers] == [(n, f"{n}_lif") for n in synapses]
    assert sum(l.n_neurons for l in layers) == 33282   # DESIGN section 5: ~33k neurons
    conv = graph.nodes["conv1"]
    assert conv.stride == (1, 1) and conv.padding == (1, 1)
    pool = graph.nodes["pool1"]
    assert pool.kernel == (4, 4) and pool.stride == (4, 4)


def test_pool_stride_and_same_padding_follow_torch():
    model = nn.Sequential(snn.AvgPool2d(3, stride=1), snn.CubaLIF(), snn.Conv2d(2, 4, 5, padding="same"), snn.CubaLIF(),
                          snn.Conv2d(4, 4, 3, stride=2), snn.CubaLIF())
    graph = trace(model, (2, 11, 11))
    torch_shapes = _torch_output_shapes(model, torch.zeros(2, 1, 2, 11, 11))
    assert {n: graph.infer_shapes()[n] for n in torch_shapes} == torch_shapes
    assert graph.nodes["0"].stride == (1, 1) and graph.nodes["2"].padding == (2, 2)
    with pytest.raises(UnsupportedLayerError, match="even kernel"):
        trace(nn.Sequential(snn.Conv2d(2, 2, 4, padding="same"), snn.CubaLIF()), (2, 8, 8))


def test_neuron_parameters_and_bias_are_carried():
    lif = snn.CubaLIF(current_decay=0.5, voltage_decay=0.875, threshold=1.25, bias_shape=(3,), refractory_steps=4)
    with torch.no_grad():
        lif.bias.copy_(torch.tensor([0.1, -0.2, 0.3]))
    graph = trace(nn.Sequential(snn.Linear(5, 3), lif), (5,))
    node = graph.nodes["1"]
    assert (node.current_decay, node.voltage_decay, node.threshold, node.refractory_steps) == (0.5, 0.875, 1.25, 4)
    np.testing.assert_allclose(node.bias, [0.1, -0.2, 0.3], rtol=1e-7)
    assert trace(nn.Sequential(snn.Linear(5, 3), snn.CubaLIF()), (5,)).nodes["1"].bias == 0.0


class _PerStepSumPool(nn.LPPool2d):
    """LPPool2d(norm_type=1) applied per time step (a subclass: converters match through the MRO)."""

    def forward(self, x):
        y = super().forward(x.flatten(0, 1))
        return y.reshape(*x.shape[:2], *y.shape[1:])


def test_sum_pooling_and_nested_names_and_functional_flatten():
    class Block(nn.Module):
        def __init__(self):
            super().__init__()
            self.pool, self.lif = _PerStepSumPool(1, 2), snn.CubaLIF()
            self.drop, self.fc, self.out = nn.Dropout(0.5), snn.Linear(2 * 2 * 2, 3), snn.CubaLIF()

        def forward(self, x):
            y = self.drop(self.lif(self.pool(x)))
            return self.out(self.fc(y.reshape(y.shape[0], y.shape[1], -1)))

    model = nn.Sequential()
    model.add_module("features", Block())
    graph = trace(model, (2, 4, 4))
    kinds = {n: type(v) for n, v in graph.nodes.items()}
    assert kinds == {"input": ir.Input, "features.pool": ir.SumPool2d, "features.lif": ir.CubaLIF,
                     "reshape": ir.Flatten, "features.fc": ir.Linear, "features.out": ir.CubaLIF}
    # the oracle for "sum pooling": LPPool2d with p=1 is k*k times the average
    x = torch.rand(3, 2, 4, 4)
    torch.testing.assert_close(nn.LPPool2d(1, 2)(x), 4 * nn.functional.avg_pool2d(x, 2))
    assert len(graph.spiking_layers()) == 2


def test_all_unsupported_layers_in_one_error():
    model = nn.Sequential(snn.Conv2d(2, 4, 3), nn.ReLU(), nn.MaxPool2d(2), snn.CubaLIF())
    with pytest.raises(UnsupportedLayerError, match="2 part") as err:
        trace(model, (2, 8, 8))
    problems = err.value.problems
    assert any(p.startswith("1 (torch.nn.modules.activation.ReLU)") for p in problems)
    assert any(p.startswith("2 (torch.nn.modules.pooling.MaxPool2d)") for p in problems)


def test_synapse_bias_is_rejected_with_the_fix():
    with pytest.raises(UnsupportedLayerError, match=r"0 \(torch.nn.modules.linear.Linear\).*bias_shape"):
        trace(nn.Sequential(nn.Linear(4, 3), snn.CubaLIF()), (4,))


def test_conv_options_are_each_reported():
    conv = nn.Conv2d(4, 4, 3, dilation=2, groups=2, bias=False)
    with pytest.raises(UnsupportedLayerError, match=r"dilation=\(2, 2\).*groups=2"):
        trace(nn.Sequential(conv), (4, 9, 9))


def test_flatten_that_mixes_time_or_batch_is_rejected():
    with pytest.raises(UnsupportedLayerError, match="start_dim=2"):
        trace(nn.Sequential(snn.AvgPool2d(2), snn.CubaLIF(), nn.Flatten(), snn.Linear(8, 2), snn.CubaLIF()), (2, 4, 4))


def test_functions_and_branches_are_reported():
    class Branchy(nn.Module):
        def __init__(self):
            super().__init__()
            self.a, self.b, self.lif = snn.Linear(4, 4), snn.Linear(4, 4), snn.CubaLIF()

        def forward(self, x):
            return self.lif(torch.tanh(self.a(x) + self.b(x)))

    with pytest.raises(UnsupportedLayerError) as err:
        trace(Branchy(), (4,))
    text = str(err.value)
    assert "3 part(s)" in text and "add (function _operator.add): no Loihi mapping" in text
    assert "tanh (function torch.tanh): no Loihi mapping" in text
    assert "input: its output feeds 2 layers (a, b)" in text


def test_wrong_input_shape_is_a_graph_error():
    with pytest.raises(GraphError, match=r"\[T, B, 2, 64, 64\](.|\n)*fc1: RuntimeError"):
        trace(dodgenet.build(), (2, 64, 64))


# --- model files ------------------------------------------------------------------------------

def test_definition_without_weights_says_random(tmp_path):
    loaded = load_model(_small_model_file(tmp_path))
    assert loaded.input_shape == (2, 8, 8)
    assert "random" in loaded.source
    assert list(loaded.sha256) == [str(tmp_path / "small.py")]
    _assert_weights_match(loaded.graph, loaded.module)
    assert loaded.graph.nodes["1"].threshold == 1.5 and loaded.graph.nodes["4"].refractory_steps == 2


def test_dodgenet_state_dict_round_trip(tmp_path):
    torch.manual_seed(1)
    saved = dodgenet.build()
    weights = tmp_path / "trained.pt"
    torch.save(saved.state_dict(), weights)
    loaded = load_model(DODGENET, weights=weights)
    assert str(weights) in loaded.source and set(loaded.sha256) == {str(DODGENET), str(weights)}
    _assert_weights_match(loaded.graph, saved)   # the saved module, not the loaded one


def test_weights_beside_the_definition_are_used(tmp_path):
    definition = _small_model_file(tmp_path)
    torch.manual_seed(2)
    namespace: dict = {}
    exec(SMALL_DEFINITION, namespace)
    saved = namespace["build"]()
    with torch.no_grad():
        saved[4].bias.copy_(torch.tensor([0.5, -0.25, 0.125]))
    torch.save(saved.state_dict(), tmp_path / "small.pt")
    loaded = load_model(definition)
    _assert_weights_match(loaded.graph, saved)
    np.testing.assert_array_equal(loaded.graph.nodes["4"].bias, [0.5, -0.25, 0.125])


def test_state_dict_keys_are_matched_strictly(tmp_path):
    definition = _small_model_file(tmp_path)
    state = load_model(definition).module.state_dict()
    state["extra.weight"] = state.pop("3.weight")
    state["0.weight"] = torch.zeros(4, 2, 5, 5)
    torch.save(state, tmp_path / "bad.pt")
    with pytest.raises(ModelFormatError, match="do not match") as err:
        load_model(definition, weights=tmp_path / "bad.pt")
    text = str(err.value)
    assert "missing key '3.weight'" in text and "unexpected key 'extra.weight'" in text
    assert "'0.weight': checkpoint shape (4, 2, 5, 5), model shape (4, 2, 3, 3)" in text


def test_export_archive_round_trip(tmp_path):
    namespace: dict = {}
    exec(SMALL_DEFINITION, namespace)
    torch.manual_seed(3)
    model = namespace["build"]().eval()
    with torch.no_grad():
        model[4].bias.copy_(torch.tensor([0.5, -0.25, 0.125]))
    path = tmp_path / "small.pt2"
    torch.export.save(torch.export.export(model, (torch.zeros(2, 1, 2, 8, 8),)), path)
    loaded = load_model(path)
    assert loaded.module is None and loaded.input_shape == (2, 8, 8) and "torch.export" in loaded.source
    expected = trace(model, (2, 8, 8))
    assert list(loaded.graph.nodes) == list(expected.nodes) and loaded.graph.edges == expected.edges
    assert loaded.graph.infer_shapes() == expected.infer_shapes()
    _assert_weights_match(loaded.graph, model)
    lif = loaded.graph.nodes["4"]
    assert (lif.current_decay, lif.voltage_decay, lif.threshold, lif.refractory_steps) == (0.5, 0.875, 0.8, 2)
    np.testing.assert_array_equal(lif.bias, [0.5, -0.25, 0.125])
    assert loaded.graph.nodes["1"].threshold == 1.5
    assert loaded.graph.nodes["0"].stride == (2, 2) and loaded.graph.nodes["0"].padding == (1, 1)


def test_export_archive_with_unsupported_ops_lists_them(tmp_path):
    model = nn.Sequential(snn.Linear(4, 4), nn.ReLU(), snn.CubaLIF()).eval()
    path = tmp_path / "relu.pt2"
    torch.export.save(torch.export.export(model, (torch.zeros(2, 1, 4),)), path)
    with pytest.raises(UnsupportedLayerError, match=r"1 \(torch.nn.modules.activation.ReLU\): no Loihi mapping for aten.relu"):
        load_model(path)


def test_pickled_module_is_refused_with_how_to_save(tmp_path):
    path = tmp_path / "model.pt"
    torch.save(nn.Sequential(snn.Linear(4, 2), snn.CubaLIF()), path)
    with pytest.raises(ModelFormatError, match=r"pickled(.|\n)*state_dict\(\)(.|\n)*torch.export"):
        load_model(path)
    with pytest.raises(ModelFormatError, match="pickled"):
        load_model(_small_model_file(tmp_path), weights=path)


def test_state_dict_alone_asks_for_the_definition(tmp_path):
    path = tmp_path / "weights.pt"
    torch.save(dodgenet.build().state_dict(), path)
    with pytest.raises(ModelFormatError, match="no architecture(.|\n)*definition"):
        load_model(path)


def test_torchscript_is_refused(tmp_path):
    path = tmp_path / "scripted.pt"
    torch.jit.save(torch.jit.script(nn.Linear(2, 2)), path)
    with pytest.raises(ModelFormatError, match="TorchScript"):
        load_model(path)


@pytest.mark.parametrize("make", ["missing", "folder", "text", "no_build"])
def test_bad_paths_name_the_file(tmp_path, make):
    path = {"missing": tmp_path / "nope.pt", "folder": tmp_path, "text": tmp_path / "notes.pt",
            "no_build": tmp_path / "empty.py"}[make]
    if make == "text":
        path.write_text("not a model\n")
    if make == "no_build":
        path.write_text("X = 1\n")
    with pytest.raises(ModelFormatError, match=str(path)):
        load_model(path)


def test_nir_files_go_to_the_nir_reader(tmp_path, monkeypatch):
    path = tmp_path / "net.nir"
    path.write_bytes(b"stand-in")
    graph = ir.Graph({"input": ir.Input((3,)), "fc": ir.Linear(np.ones((2, 3)))}, [("input", "fc")])
    fake = types.ModuleType("snncompiler.frontends.nir_import")
    fake.read_nir = lambda p, options=None: graph if Path(p) == path else None
    monkeypatch.setitem(sys.modules, "snncompiler.frontends.nir_import", fake)
    loaded = load_model(path)
    assert loaded.graph is graph and loaded.input_shape == (3,) and loaded.module is None


def test_index_keyed_weights_load_into_named_layers_with_a_note(tmp_path, capsys):
    """A state_dict saved before DodgeNet's layers had names ("2.weight", ...) and before its
    first layer had synaptic delays loads by position, with delays 0 and a note for each."""
    torch.manual_seed(3)
    trained = dodgenet.build()
    by_position = {f"{i}.{key}": value for i, child in enumerate(trained.children())
                   for key, value in child.state_dict().items() if key != "delay"}
    assert sorted(by_position) == ["11.weight", "13.weight", "2.weight", "6.weight"]
    torch.save(by_position, tmp_path / "old.pt")
    loaded = load_model(ROOT / "models" / "dodgenet.py", weights=tmp_path / "old.pt")
    err = capsys.readouterr().err
    assert "keyed by layer position" in err and "no synaptic delays for conv1" in err
    for name in ("conv1", "conv2", "fc1", "fc2"):
        assert torch.equal(loaded.module.get_submodule(name).weight, trained.get_submodule(name).weight)
    assert not loaded.module.conv1.delay.any()
    torch.save({"2.weight": by_position["2.weight"]}, tmp_path / "partial.pt")
    with pytest.raises(ModelFormatError, match="do not match the model definition"):
        load_model(ROOT / "models" / "dodgenet.py", weights=tmp_path / "partial.pt")


def test_graph_order_is_networkx_lexicographic_order_by_insertion():
    """``Graph.order`` (stdlib graphlib, so a compile need not import networkx) equals
    networkx's lexicographical topological sort keyed by insertion order, on random DAGs."""
    import networkx as nx

    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(1, 12))
        names = [f"n{i}" for i in rng.permutation(n)]
        edges = [(names[a], names[b]) for a in range(n) for b in range(a + 1, n) if rng.random() < 0.3]
        shuffled = [names[i] for i in rng.permutation(n)]
        graph = ir.Graph({name: ir.Flatten() for name in shuffled}, edges)
        reference = nx.DiGraph()
        reference.add_nodes_from(shuffled)
        reference.add_edges_from(edges)
        assert graph.order() == list(nx.lexicographical_topological_sort(reference, key=shuffled.index))


def test_a_cycle_is_named():
    graph = ir.Graph({"in": ir.Input((4,)), "a": ir.Flatten(), "b": ir.Flatten()},
                     [("in", "a"), ("a", "b"), ("b", "a")])
    with pytest.raises(GraphError, match="cycle") as caught:
        graph.validate()
    (cycle,) = caught.value.problems
    assert set(cycle.split(" -> ")) == {"a", "b"}

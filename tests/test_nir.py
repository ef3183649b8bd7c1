"""NIR import and export: parameter mapping against hand arithmetic, unsupported nodes reported
together, a file round trip, and a NIR-built CUBA network that spikes like our traced one."""

from __future__ import annotations

import math

import nir
import numpy as np
import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from snncompiler.ir import graph as ir
from snncompiler.cli import main
from snncompiler.errors import ConfigError, GraphError, ModelFormatError, UnsupportedLayerError
from snncompiler.export.nir_export import graph_to_nir, write_nir
from snncompiler.frontends.nir_import import ApproximationWarning, NirOptions, graph_from_nir, read_nir
from snncompiler.frontends.torch_fx import trace

DT = 1e-3


def _cuba(n_or_shape, tau_syn=4e-3, tau_mem=32e-3, theta=0.8, v_leak=0.0, **kw):
    """A snnTorch-style CubaLIF (r = tau_mem/dt, w_in = tau_syn/dt: per-step gains of 1)."""
    shape = n_or_shape if isinstance(n_or_shape, tuple) else (n_or_shape,)
    full = lambda v: np.broadcast_to(np.asarray(v, float), shape).copy()  # noqa: E731
    return nir.CubaLIF(tau_syn=full(tau_syn), tau_mem=full(tau_mem), r=full(tau_mem / DT),
                       v_leak=full(v_leak), v_threshold=full(theta), w_in=full(tau_syn / DT), **kw)


def _chain(*nodes, metadata=None, type_check=True):
    """A NIR chain n0 -> n1 -> ...; its metadata says dt = 1 ms unless given."""
    names = [f"n{i}" for i in range(len(nodes))]
    return nir.NIRGraph(nodes=dict(zip(names, nodes)), edges=list(zip(names, names[1:])),
                        metadata={"dt": DT} if metadata is None else metadata, type_check=type_check)


def _neuron(graph: ir.Graph) -> ir.CubaLIF:
    return next(n for n in graph.nodes.values() if isinstance(n, ir.CubaLIF))


def test_euler_cuba_lif_maps_to_the_papers_decays_exactly():
    # 1 - 1/4 = 0.75 and 1 - 1/32 = 0.96875 are on the 12-bit grid; gains are 1.
    g = graph_from_nir(_chain(nir.Input(np.array([3])), nir.Linear(np.eye(3)), _cuba(3),
                              nir.Output(np.array([3]))))
    neuron = _neuron(g)
    assert (neuron.current_decay, neuron.voltage_decay) == (0.75, 0.96875)
    assert neuron.threshold == pytest.approx(0.8, rel=1e-12)
    assert neuron.bias == 0.0 and isinstance(neuron.bias, float)
    assert list(g.nodes) == ["n0", "n1", "n2"] and g.edges == [("n0", "n1"), ("n1", "n2")]


def test_exp_discretization_and_threshold_scaled_by_gain():
    tau_syn, tau_mem = -DT / math.log(0.75), -DT / math.log(0.96875)
    node = nir.CubaLIF(tau_syn=np.full(2, tau_syn), tau_mem=np.full(2, tau_mem), r=np.full(2, 3.0),
                       v_leak=np.full(2, 0.5), v_threshold=np.full(2, 2.0), w_in=np.full(2, 5.0))
    g = graph_from_nir(_chain(nir.Input(np.array([2])), nir.Linear(np.ones((2, 2))), node),
                       NirOptions(discretization="exp"))
    neuron = _neuron(g)
    gain = 0.25 * 5.0 * 0.03125 * 3.0  # (1 - d_c) w_in (1 - d_v) r
    assert neuron.current_decay == pytest.approx(0.75, abs=1e-12)
    assert neuron.threshold == pytest.approx(2.0 / gain, rel=1e-9)
    assert neuron.bias == pytest.approx(0.03125 * 0.5 / gain, rel=1e-9)


def test_off_grid_decay_is_snapped_with_a_warning_and_dt_comes_from_metadata():
    beta = 0.9  # snnTorch Leaky(beta=0.9) exported with its fixed dt = 1e-4
    lif = nir.LIF(tau=np.full(2, 1e-4 / (1 - beta)), r=np.full(2, 1 / (1 - beta)),
                  v_leak=np.zeros(2), v_threshold=np.ones(2))
    graph = _chain(nir.Input(np.array([2])), nir.Linear(np.eye(2)), lif, metadata={"dt": 1e-4})
    with pytest.warns(ApproximationWarning, match="n2: voltage decay 0.9 -> 0.89990234"):
        neuron = _neuron(graph_from_nir(graph))
    assert neuron.voltage_decay == round(0.9 * 4096) / 4096
    assert abs(neuron.voltage_decay - beta) <= 2.0 ** -13
    assert neuron.current_decay == 0.0 and neuron.threshold == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="says dt = 0.0001 s but dt_s .* says dt = 0.001"):
        graph_from_nir(graph, NirOptions(dt_s=1e-3))


def test_affine_bias_becomes_neuron_bias_where_current_does_not_decay():
    lif = nir.LIF(tau=np.full(2, 4e-3), r=np.full(2, 4.0), v_leak=np.array([1.0, 2.0]),
                  v_threshold=np.ones(2))
    g = graph_from_nir(_chain(nir.Input(np.array([3])), nir.Affine(np.ones((2, 3)), np.array([0.1, 0.3])), lif))
    neuron = _neuron(g)
    # g = (1 - 0.75) * 4 = 1; bias = b + (1 - d_v) v_leak / g
    np.testing.assert_allclose(neuron.bias, [0.1 + 0.25 * 1.0, 0.3 + 0.25 * 2.0])
    if_node = nir.IF(r=np.full(2, 2.0), v_threshold=np.full(2, 0.5))
    neuron = _neuron(graph_from_nir(_chain(nir.Input(np.array([2])), nir.Linear(np.eye(2)), if_node)))
    assert (neuron.current_decay, neuron.voltage_decay) == (0.0, 1.0)
    assert neuron.threshold == pytest.approx(0.5 / (DT * 2.0))


def test_unsupported_nodes_are_reported_together_with_names_and_reasons():
    nodes = {
        "inp": nir.Input(np.array([4])),
        "fc_bias": nir.Affine(np.ones((4, 4)), np.ones(4)),
        "cuba_decaying": _cuba(4),
        "delay": nir.Delay(np.full(4, 2.0)),
        "fc2": nir.Linear(np.ones((4, 4))),
        "varying_tau": _cuba(4, tau_mem=np.array([0.01, 0.02, 0.03, 0.04])),
        "leaky_integrator": nir.LI(tau=np.ones(4), r=np.ones(4), v_leak=np.zeros(4)),
        "fc3": nir.Linear(np.ones((4, 4))),
        "reset_minus_one": _cuba(4, v_reset=np.full(4, -1.0)),
    }
    names = list(nodes)
    graph = nir.NIRGraph(nodes=nodes, edges=list(zip(names, names[1:])), type_check=False,
                         metadata={"dt": DT})
    with pytest.raises(UnsupportedLayerError) as info:
        graph_from_nir(graph)
    message = info.value.message
    for name, why in [("fc_bias", "steady state"), ("delay", "non-zero delays"),
                      ("varying_tau", "varies across the layer"),
                      ("leaky_integrator", "non-spiking"), ("reset_minus_one", "v_reset must be 0")]:
        assert f"{name} (" in message and why in message, name
    assert len(info.value.problems) == 5


def test_conv_pool_flatten_and_same_padding():
    w = np.random.default_rng(0).normal(size=(4, 2, 3, 3))
    graph = _chain(nir.Input(np.array([2, 8, 8])),
                   nir.Conv2d(None, w, 1, "same", 1, 1, np.zeros(4)), _cuba((4, 8, 8)),
                   nir.SumPool2d(np.array([2, 2]), np.array([2, 2]), np.array([0, 0])), _cuba((4, 4, 4)),
                   nir.Flatten({"input": np.array([4, 4, 4])}, start_dim=0),
                   nir.Linear(np.ones((3, 64))), _cuba(3))
    g = graph_from_nir(graph)
    assert [type(layer.synapse).__name__ for layer in g.spiking_layers()] == ["Conv2d", "SumPool2d", "Linear"]
    assert g.nodes["n1"].padding == (1, 1)
    np.testing.assert_array_equal(g.nodes["n1"].weight, w)


class _Small(nn.Module):
    """Conv, pool and dense CUBA layers (our own modules), as the NIR test builds them."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(
            snn.Conv2d(2, 4, 3, padding=1), snn.CubaLIF(),
            snn.AvgPool2d(2), snn.CubaLIF(),
            snn.Flatten(), snn.Linear(4 * 4 * 4, 3), snn.CubaLIF())

    def forward(self, x):
        return self.net(x)


def _small_model(seed: int = 0) -> nn.Module:
    torch.manual_seed(seed)
    model = _Small()
    with torch.no_grad():
        model.net[0].weight.mul_(3.0)
        model.net[5].weight.mul_(4.0)
    return model


def _nir_of(model: nn.Module) -> nir.NIRGraph:
    """The same network written directly with the NIR API (snnTorch's conventions, dt = 1 ms)."""
    conv_w = model.net[0].weight.detach().numpy().astype(float)
    fc_w = model.net[5].weight.detach().numpy().astype(float)
    return _chain(nir.Input(np.array([2, 8, 8])),
                  nir.Conv2d((8, 8), conv_w, 1, 1, 1, 1, np.zeros(4)), _cuba((4, 8, 8)),
                  nir.AvgPool2d(np.array([2, 2]), np.array([2, 2]), np.array([0, 0])), _cuba((4, 4, 4)),
                  nir.Flatten({"input": np.array([4, 4, 4])}, start_dim=0),
                  nir.Linear(fc_w), _cuba(3), nir.Output(np.array([3])))


def test_nir_built_cuba_network_compiles_and_spikes_like_our_traced_version(tmp_path):
    quantize = pytest.importorskip("snncompiler.passes.quantize").quantize
    simulate = pytest.importorskip("snncompiler.sim.quantized")
    from snncompiler.target import load_target
    target = load_target("kapoho-bay")
    model = _small_model()
    nir.write(tmp_path / "small.nir", _nir_of(model))
    ours = quantize(trace(model, (2, 8, 8)), target).qgraph
    theirs = quantize(read_nir(tmp_path / "small.nir"), target).qgraph
    spikes_in = (np.random.default_rng(1).random((40, 2, 2, 8, 8)) < 0.3).astype(np.int64)
    spikes_in = simulate.with_drain(spikes_in, len(ours.layers))
    run_ours = simulate.simulate_quantized(ours, target, spikes_in)
    run_theirs = simulate.simulate_quantized(theirs, target, spikes_in)
    for a, b in zip(ours.layers, theirs.layers):
        np.testing.assert_array_equal(a.weight, b.weight)
        assert a.compartment.vth_mant == b.compartment.vth_mant
    for (name_a, s_a), (name_b, s_b) in zip(run_ours.spikes.items(), run_theirs.spikes.items()):
        assert s_a.sum() > 0, f"layer {name_a} never spiked: the comparison would be empty"
        np.testing.assert_array_equal(s_a, s_b, err_msg=f"{name_a} vs {name_b}")


def test_round_trip_graph_to_nir_file_and_back(tmp_path):
    model = _small_model(seed=3)
    graph = trace(model, (2, 8, 8))
    neuron_name = next(n for n, node in graph.nodes.items() if isinstance(node, ir.CubaLIF))
    bias = np.random.default_rng(2).normal(size=(4, 8, 8))
    graph.nodes[neuron_name] = ir.CubaLIF(0.5, 0.875, 1.25, bias=bias, refractory_steps=3)
    last = list(graph.nodes)[-1]
    graph.nodes[last] = ir.CubaLIF(0.0, 1.0, 0.6)  # an IF neuron
    path = write_nir(graph, tmp_path / "g.nir")
    read_back = nir.read(path)
    assert isinstance(read_back.nodes[neuron_name], nir.CubaLIF)
    assert isinstance(read_back.nodes[last], nir.IF)
    again = read_nir(path)
    assert sorted(again.edges) == sorted(graph.edges)
    assert set(again.nodes) == set(graph.nodes)
    for name, node in graph.nodes.items():
        other = again.nodes[name]
        assert type(other) is type(node), name
        for field in ("weight", "stride", "padding", "groups", "kernel", "shape"):
            if hasattr(node, field):
                np.testing.assert_array_equal(getattr(other, field), getattr(node, field), err_msg=name)
        if isinstance(node, ir.CubaLIF):
            assert (other.current_decay, other.voltage_decay) == (node.current_decay, node.voltage_decay)
            assert other.threshold == pytest.approx(node.threshold, rel=1e-12)
            assert other.refractory_steps == node.refractory_steps
            np.testing.assert_allclose(other.bias, node.bias, rtol=1e-12, atol=1e-15)


def test_export_refuses_what_nir_cannot_express():
    graph = ir.Graph({"x": ir.Input((2,)), "fc": ir.Linear(np.eye(2)), "lif": ir.CubaLIF(0.5, 1.0, 1.0)},
                     [("x", "fc"), ("fc", "lif")])
    with pytest.raises(UnsupportedLayerError, match="lif \\(CubaLIF\\): .*tau_mem = inf"):
        graph_to_nir(graph)


def test_bad_files_are_model_format_errors(tmp_path):
    with pytest.raises(ModelFormatError, match="does not exist"):
        read_nir(tmp_path / "missing.nir")
    junk = tmp_path / "junk.nir"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(ModelFormatError, match="not a NIR file"):
        read_nir(junk)


def test_cli_exports_nir_from_a_model_file_and_refuses_a_build_directory(tmp_path, capsys):
    model_file = tmp_path / "tiny.py"
    model_file.write_text("import snncompiler.nn as snn\nfrom torch import nn\nINPUT_SHAPE = (4,)\n"
                          "def build():\n    return nn.Sequential(snn.Linear(4, 3), snn.CubaLIF())\n")
    out = tmp_path / "tiny.nir"
    assert main(["export", str(model_file), "--format", "nir", "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert isinstance(nir.read(out), nir.NIRGraph)
    assert main(["export", str(tmp_path), "--format", "nir", "-o", str(out)]) == 2
    assert "holds only the quantized integers" in capsys.readouterr().err


def _pooled_then(pool: ir.Node, synapse: ir.Node, in_shape) -> ir.Graph:
    nodes = {"x": ir.Input(in_shape), "pool": pool}
    edges = [("x", "pool")]
    if isinstance(synapse, ir.Linear):
        nodes["flat"] = ir.Flatten()
        edges.append(("pool", "flat"))
    nodes["syn"], nodes["lif"] = synapse, ir.CubaLIF(0.5, 0.5, 1.0)
    edges += [(edges[-1][1], "syn"), ("syn", "lif")]
    return ir.Graph(nodes, edges)


@pytest.mark.parametrize("pool_cls", [ir.AvgPool2d, ir.SumPool2d])
def test_bare_pools_fold_into_the_next_linear_and_conv_exactly(pool_cls):
    from snncompiler.frontends.fold import fold_bare_pools
    rng = np.random.default_rng(4)
    x = torch.from_numpy(rng.normal(size=(5, 3, 8, 8)))
    torch_pool = {ir.AvgPool2d: torch.nn.functional.avg_pool2d,
                  ir.SumPool2d: lambda t, k, s: torch.nn.functional.avg_pool2d(t, k, s) * k * k}[pool_cls]
    w_fc = rng.normal(size=(4, 3 * 4 * 4))
    folded = fold_bare_pools(_pooled_then(pool_cls((2, 2), (2, 2)), ir.Linear(w_fc), (3, 8, 8)))
    assert "pool" not in folded.nodes and [type(layer.synapse) for layer in folded.spiking_layers()] == [ir.Linear]
    want = torch_pool(x, 2, 2).flatten(1) @ torch.from_numpy(w_fc).T
    got = x.flatten(1) @ torch.from_numpy(folded.nodes["syn"].weight).T
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    w_conv = rng.normal(size=(6, 3, 3, 3))
    conv = ir.Conv2d(w_conv, stride=(1, 1), padding=(1, 1))
    folded = fold_bare_pools(_pooled_then(pool_cls((2, 2), (2, 2)), conv, (3, 8, 8)))
    syn = folded.nodes["syn"]
    want = torch.nn.functional.conv2d(torch_pool(x, 2, 2), torch.from_numpy(w_conv), padding=1)
    got = torch.nn.functional.conv2d(x, torch.from_numpy(syn.weight), stride=syn.stride, padding=syn.padding)
    assert "pool" not in folded.nodes and got.shape == want.shape
    torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-12)
    # 9 rows pooled by 2 drop the last row; the conv's padding would read it: left in place.
    kept = fold_bare_pools(_pooled_then(pool_cls((2, 2), (2, 2)), conv, (3, 9, 9)))
    assert "pool" in kept.nodes
    with pytest.raises(GraphError, match="without a neuron in between"):
        kept.spiking_layers()


def test_a_graph_without_dt_is_refused_naming_the_usual_time_steps_unless_the_flavor_fixes_it():
    beta = 0.875  # snnTorch Leaky(beta) as its exporter writes it: tau = 1e-4 / (1 - beta), r = tau / 1e-4
    lif = nir.LIF(tau=np.full(2, 1e-4 / (1 - beta)), r=np.full(2, 1 / (1 - beta)),
                  v_leak=np.zeros(2), v_threshold=np.ones(2))
    graph = _chain(nir.Input(np.array([2])), nir.Linear(np.eye(2)), lif, metadata={})
    with pytest.raises(ConfigError, match="no time step") as info:
        graph_from_nir(graph)
    assert all(text in info.value.message for text in ("snnTorch", "0.0001", "Norse", "0.001", "lava-dl"))
    assert _neuron(graph_from_nir(graph, NirOptions(flavor="snntorch"))).voltage_decay == beta
    with pytest.raises(UnsupportedLayerError, match="voltage decay -0.25 .* maps under dt = 0.0001 s"):
        graph_from_nir(graph, NirOptions(dt_s=1e-3))
    with pytest.raises(ConfigError, match="dt_s .* says dt = 0.001 s but the snntorch exporter says dt = 0.0001"):
        graph_from_nir(graph, NirOptions(dt_s=1e-3, flavor="snntorch"))


def test_lava_dl_flavor_reads_the_bridges_registers_back_exactly():
    # lava-dl's netx-to-NIR bridge (netx/nir.py read_cuba_lif): tau = 1 / register, w_in = tau_syn,
    # r = 1, v_threshold = vThMant, weights = netx's integer weights; lava-dl itself needs Python < 3.11.
    i_decay, v_decay, vth = 1024, 128, 300
    weight = 2 * np.random.default_rng(3).integers(-127, 128, (4, 6))
    weight[0, 0] = 254
    cuba = nir.CubaLIF(tau_syn=np.full(4, 1 / i_decay), tau_mem=np.full(4, 1 / v_decay), r=np.ones(4),
                       v_leak=np.zeros(4), v_threshold=np.full(4, float(vth)), w_in=np.full(4, 1 / i_decay))
    graph = _chain(nir.Input(np.array([6])), nir.Linear(weight.astype(float)), cuba, metadata={})
    from snncompiler.passes.quantize import quantize
    from snncompiler.target import load_target
    layer = quantize(graph_from_nir(graph, NirOptions(flavor="lava-dl")), load_target("kapoho-bay")).qgraph.layers[0]
    c = layer.compartment
    assert (c.decay_u + 1, c.decay_v, c.vth_mant) == (i_decay, v_decay, vth)
    np.testing.assert_array_equal(layer.weight, weight)


def test_the_recipe_and_the_nir_reader_do_not_import_torch():
    import subprocess
    import sys
    code = ("import sys, snncompiler.recipe, snncompiler.frontends.nir_import; "
            "print(sorted(m for m in ('torch', 'matplotlib') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"

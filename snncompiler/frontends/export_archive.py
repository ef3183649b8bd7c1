"""Read a ``torch.export.save`` archive (``.pt2``) into an IR graph without unpickling.

Why this format: ``snncompiler.nn`` cannot be saved as TorchScript (``torch.jit.script`` fails
on the per-step layers, ``torch.jit.trace`` cannot save the neuron's autograd.Function), while
``torch.export`` handles it. ``torch.export.load`` itself unpickles (it calls
``torch.load(weights_only=False)`` and ``pickle.loads``), so it is never called here. Instead
the archive (a zip, as written by torch 2.13, export schema major 8) is read directly:

* ``<name>/models/<model>.json``: the serialized graph. Every node carries its
  ``nn_module_stack`` (torch qualified name and type of the module that ran it), its aten
  target with arguments, and ``tensor_values`` gives every tensor's shape;
* ``<name>/data/weights/<model>_weights_config.json`` plus raw little-endian tensor bytes:
  the parameters (entries stored pickled are refused).

Consecutive nodes run by the same leaf module form one *unit*, converted from its aten ops:
``aten.conv2d`` -> Conv2d, ``aten.linear`` -> Linear, ``aten.avg_pool2d`` -> AvgPool2d, a
reshape of ``[T, B, d1..dn]`` to ``[T, B, d1*...*dn]`` -> Flatten. ``snncompiler.nn.CubaLIF``
is recognised by its recorded type; its parameters are recovered from the unrolled time loop
(see :func:`_cuba_lif`).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from snncompiler.ir import graph as ir
from snncompiler.errors import ModelFormatError, UnsupportedLayerError
from snncompiler.frontends.converters import BIAS_FIX, FLATTEN_FIX
from snncompiler.frontends.torch_fx import INPUT_NAME
from snncompiler.nn import CubaLIF

SCHEMA_MAJOR = 8
_CUBA_LIF_TYPE = f"{CubaLIF.__module__}.{CubaLIF.__qualname__}"
_DTYPES = {6: torch.float16, 7: torch.float32, 8: torch.float64, 13: torch.bfloat16}
_A = "torch.ops.aten."
_LAYOUT_OPS = {_A + op for op in ("reshape.default", "view.default", "_unsafe_view.default",
                                  "flatten.using_ints", "contiguous.default", "clone.default")}
_IDENTITY_OPS = {_A + "_assert_tensor_metadata.default", _A + "alias.default", _A + "detach.default"}


@dataclass
class _Unit:
    """Consecutive graph nodes run by one leaf module (or one root-level op)."""

    name: str
    type: str
    nodes: list[dict] = field(default_factory=list)

    def ops(self) -> list[dict]:
        return [n for n in self.nodes if n["target"] not in _IDENTITY_OPS]


def _args(node: dict) -> dict[str, dict]:
    return {i["name"]: i["arg"] for i in node["inputs"]}


def _scalar(arg: dict):
    for key in ("as_float", "as_int", "as_bool"):
        if key in arg:
            return arg[key]
    return None


def _tensor_names(arg: dict) -> list[str]:
    if "as_tensor" in arg:
        return [arg["as_tensor"]["name"]]
    return [t["name"] for t in arg.get("as_tensors", [])]


def _outputs(node: dict) -> list[str]:
    return [name for out in node["outputs"] for name in _tensor_names(out)]


def is_export_archive(path: Path) -> bool:
    """Is ``path`` a zip written by ``torch.export.save``?"""
    with zipfile.ZipFile(path) as archive:
        return any(n.endswith("/archive_format") and archive.read(n).strip() == b"pt2"
                   for n in archive.namelist())


class _Archive:
    """The parts of a .pt2 archive this reader uses."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.zip = zipfile.ZipFile(path)
        names = self.zip.namelist()
        models = [n for n in names if "/models/" in n and n.endswith(".json")]
        if len(models) != 1:
            raise ModelFormatError(f"{path} holds {len(models)} exported programs; save exactly one")
        self.prefix, model = models[0].split("/models/")
        self.program = json.loads(self.zip.read(models[0]))
        major = self.program["schema_version"]["major"]
        if major != SCHEMA_MAJOR:
            raise ModelFormatError(f"{path} uses torch.export schema {major} (torch "
                                   f"{self.program.get('torch_version')}); this reader knows schema {SCHEMA_MAJOR}",
                                   ["export it with torch 2.13, or hand over a state_dict and definition"])
        config = f"{self.prefix}/data/weights/{model.removesuffix('.json')}_weights_config.json"
        self.weights_config = json.loads(self.zip.read(config))["config"] if config in names else {}
        module = self.program["graph_module"]
        self.graph = module["graph"]
        self.parameter_of = {}   # placeholder name -> parameter fqn
        self.user_inputs = []
        for spec in module["signature"]["input_specs"]:
            kind, body = next(iter(spec.items()))
            if kind in ("parameter", "buffer"):
                self.parameter_of[body["arg"]["name"]] = body.get("parameter_name") or body.get("buffer_name")
            elif kind == "user_input":
                self.user_inputs.extend(_tensor_names(body["arg"]))
        self.user_outputs = [n for spec in module["signature"]["output_specs"]
                             for kind, body in spec.items() if kind == "user_output" for n in _tensor_names(body["arg"])]

    def shape(self, tensor: str) -> tuple[int, ...]:
        sizes = self.graph["tensor_values"][tensor]["sizes"]
        if not all("as_int" in s for s in sizes):
            raise ModelFormatError(f"{self.path}: tensor {tensor} has a dynamic shape; export with static shapes")
        return tuple(s["as_int"] for s in sizes)

    def weight(self, placeholder: str) -> np.ndarray:
        """A parameter as float64, rebuilt from raw bytes, sizes, strides and offset."""
        fqn = self.parameter_of[placeholder]
        entry = self.weights_config.get(fqn)
        if entry is None or entry["use_pickle"]:
            raise ModelFormatError(f"{self.path}: parameter {fqn} is missing or stored pickled; it is not read",
                                   ["export float parameters only (float32/float64)"])
        meta = entry["tensor_meta"]
        dtype = _DTYPES.get(meta["dtype"])
        if dtype is None:
            raise ModelFormatError(f"{self.path}: parameter {fqn} has unsupported dtype code {meta['dtype']}")
        raw = bytearray(self.zip.read(f"{self.prefix}/data/weights/{entry['path_name']}"))
        flat = torch.frombuffer(raw, dtype=dtype) if raw else torch.zeros(0, dtype=dtype)
        tensor = flat.as_strided([s["as_int"] for s in meta["sizes"]], [s["as_int"] for s in meta["strides"]],
                                 meta["storage_offset"]["as_int"])
        return tensor.to(torch.float64).numpy().copy()


def _units(graph: dict) -> list[_Unit]:
    """Group nodes by the innermost module of their nn_module_stack; root-level ops alone."""
    units: list[_Unit] = []
    for node in graph["nodes"]:
        stack = node["metadata"].get("nn_module_stack", "").split(";")
        _, path, kind = (stack[-1].split(",") + ["", "", ""])[:3]
        if len(stack) == 1:   # run by the root module's own forward
            path, kind = node["name"], node["target"].removeprefix("torch.ops.")
        if units and units[-1].name == path:
            units[-1].nodes.append(node)
        else:
            units.append(_Unit(path, kind, [node]))
    return units


def _cuba_lif(unit: _Unit, archive: _Archive) -> ir.CubaLIF:
    """Recover CubaLIF's parameters from its unrolled loop (per step, in order):

    ``mul(C, d_c)``, ``mul(V, d_v)``, ``add(., bias)``, ``gt(where(refractory, 0, V), theta)``,
    ``where(spike, refractory_steps, counter)``; a neuron with ``refractory_steps = 1`` holds
    no step and records neither ``where``: ``gt(V, theta)`` is then its only comparison.
    """
    ops = unit.ops()
    if any(n["target"] in (_A + "trunc.default", _A + "round.default") for n in ops):
        raise _Problem("fixed-point mode (state_quantum) was on when exported; export with state_quantum=None")
    decays = [_scalar(_args(n)["other"]) for n in ops if n["target"] == _A + "mul.Tensor"
              and _scalar(_args(n)["other"]) is not None]
    produced_by_where = {o for n in ops if n["target"] == _A + "where.self" for o in _outputs(n)}
    refractory = {_scalar(_args(n)["self"]) for n in ops if n["target"] == _A + "where.ScalarSelf"}
    thresholds = {_scalar(_args(n)["other"]) for n in ops if n["target"] == _A + "gt.Scalar"
                  and (not refractory or _tensor_names(_args(n)["self"])[0] in produced_by_where)}
    refractory = refractory or {1}
    steps = len(decays) // 2
    if steps == 0 or decays != decays[:2] * steps or len(thresholds) != 1 or len(refractory) != 1:
        raise _Problem("the neuron's exported graph is not the one snncompiler.nn.CubaLIF records "
                       f"(decays {decays[:4]}, thresholds {sorted(thresholds)}, refractory {sorted(refractory)})")
    biases = [t for n in ops for t in _tensor_names(_args(n).get("other", {}))
              if archive.parameter_of.get(t) == f"{unit.name}.bias"]
    bias = archive.weight(biases[0]) if biases else 0.0
    return ir.CubaLIF(current_decay=float(decays[0]), voltage_decay=float(decays[1]),
                      threshold=float(thresholds.pop()), bias=bias, refractory_steps=int(refractory.pop()))


class _Problem(Exception):
    """One unit that cannot be converted; collected into an UnsupportedLayerError."""


def _pair(arg: dict | None, default: tuple[int, int]) -> tuple[int, int]:
    values = (arg or {}).get("as_ints") or list(default)
    return (values[0], values[0]) if len(values) == 1 else (values[0], values[1])


def _synapse(op: dict, archive: _Archive) -> ir.Node:
    args, target = _args(op), op["target"]
    has_bias = "as_tensor" in args.get("bias", {})
    if target == _A + "conv2d.default":
        problems = [f"{k}={_pair(args.get(k), (1, 1))}" for k in ("dilation",) if _pair(args.get(k), (1, 1)) != (1, 1)]
        if _scalar(args.get("groups", {"as_int": 1})) != 1:
            problems.append(f"groups={_scalar(args['groups'])}")
        if problems or has_bias:
            raise _Problem("; ".join([f"{p} is not supported" for p in problems]
                                     + ([f"a synapse bias is not supported; fix: {BIAS_FIX}"] if has_bias else [])))
        return ir.Conv2d(weight=archive.weight(_tensor_names(args["weight"])[0]),
                         stride=_pair(args.get("stride"), (1, 1)), padding=_pair(args.get("padding"), (0, 0)))
    if target == _A + "linear.default":
        if has_bias:
            raise _Problem(f"a synapse bias is not supported; fix: {BIAS_FIX}")
        return ir.Linear(weight=archive.weight(_tensor_names(args["weight"])[0]))
    kernel = _pair(args.get("kernel_size"), (1, 1))
    if (_pair(args.get("padding"), (0, 0)) != (0, 0) or _scalar(args.get("ceil_mode", {"as_bool": False}))
            or _scalar(args.get("divisor_override", {})) is not None):
        raise _Problem("average pooling needs padding 0, ceil_mode False and no divisor_override")
    return ir.AvgPool2d(kernel=kernel, stride=_pair(args.get("stride"), kernel))


_SYNAPSE_OPS = {_A + "conv2d.default", _A + "linear.default", _A + "avg_pool2d.default"}


def _convert(unit: _Unit, archive: _Archive, in_shape, out_shape) -> ir.Node | None:
    """The IR node of one unit (None: the identity), or :class:`_Problem`."""
    if unit.type == _CUBA_LIF_TYPE:
        return _cuba_lif(unit, archive)
    ops = unit.ops()
    core = [n for n in ops if n["target"] not in _LAYOUT_OPS]
    if len(core) == 1 and core[0]["target"] in _SYNAPSE_OPS:
        return _synapse(core[0], archive)
    if core:
        raise _Problem(f"no Loihi mapping for {', '.join(sorted({n['target'].removeprefix('torch.ops.') for n in core}))}")
    if in_shape == out_shape:
        return None
    if out_shape == (*in_shape[:2], int(np.prod(in_shape[2:]))):
        return ir.Flatten()
    raise _Problem(f"reshapes {in_shape} to {out_shape}; fix: {FLATTEN_FIX}")


def read_export_archive(path) -> ir.Graph:
    """Read a ``torch.export.save`` archive into a validated graph (see module docstring).

    Raises
    ------
    ModelFormatError
        Not a readable archive of this torch's export schema.
    UnsupportedLayerError
        Every unit without a Loihi mapping, and every branch, in one error.
    """
    archive = _Archive(Path(path))
    if len(archive.user_inputs) != 1 or len(archive.user_outputs) != 1:
        raise UnsupportedLayerError(f"{path}: the model takes {len(archive.user_inputs)} inputs and returns "
                                    f"{len(archive.user_outputs)} outputs; only one of each is supported")
    source_of = {archive.user_inputs[0]: INPUT_NAME}   # tensor -> IR node carrying it
    nodes: dict[str, ir.Node] = {INPUT_NAME: ir.Input(archive.shape(archive.user_inputs[0])[2:])}
    edges, problems, torch_shapes = [], [], {}
    units = _units(archive.graph)
    consumed = [[t for n in u.nodes for arg in _args(n).values() for t in _tensor_names(arg)] for u in units]
    consumers: dict[str, set[int]] = {}
    for i, tensors in enumerate(consumed):
        for t in tensors:
            consumers.setdefault(t, set()).add(i)
    for i, unit in enumerate(units):
        produced = [o for n in unit.nodes for o in _outputs(n)]
        inputs = [t for t in consumed[i] if t in source_of and t not in produced]
        sources = sorted({source_of[t] for t in inputs})
        label = f"{unit.name} ({unit.type})"
        if len(sources) != 1:
            problems.append(f"{label}: takes {len(sources)} inputs ({', '.join(sources)}); only chains are supported")
            continue
        outs = [t for t in produced if t in archive.user_outputs or consumers.get(t, set()) - {i}]
        if not outs:
            continue  # nothing downstream uses it (e.g. a dangling shape check)
        try:
            node = _convert(unit, archive, archive.shape(inputs[0]), archive.shape(outs[0]))
        except _Problem as exc:
            problems.append(f"{label}: {exc}")
            continue
        name = sources[0] if node is None else unit.name
        if node is not None:
            nodes[name], torch_shapes[name] = node, archive.shape(outs[0])[2:]
            edges.append((sources[0], name))
        source_of.update({t: name for t in outs})
    problems += [f"{a}: its output feeds several layers; branching graphs are not supported"
                 for a in {a for a, _ in edges} if sum(e[0] == a for e in edges) > 1]
    if problems:
        raise UnsupportedLayerError(f"{path}: {len(problems)} part(s) of the model have no Loihi mapping", problems)
    graph = ir.Graph(nodes, edges)
    graph.validate()
    mismatched = [f"{n}: graph {s}, archive {torch_shapes[n]}" for n, s in graph.infer_shapes().items()
                  if n in torch_shapes and s != torch_shapes[n]]
    if mismatched:
        raise ModelFormatError(f"{path}: the reconstructed graph's shapes disagree with the archive", mismatched)
    return graph

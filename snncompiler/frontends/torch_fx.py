"""Trace a torch module into an :class:`~snncompiler.ir.graph.Graph` with torch.fx.

The tracer keeps as leaves every module with a registered converter (see
:mod:`snncompiler.frontends.converters`; ``snncompiler.nn.CubaLIF``, whose forward loops over
time in Python, is one) and torch's own built-in modules; user-defined containers are traced
through, so their children keep their torch qualified names (``"0"``, ``"features.conv1"``).

The fx graph is run once on zeros of shape ``[T, B, *input_shape]`` (an fx ``Interpreter``
that records each node's output shape; fx's own ``ShapeProp`` would import sympy) so that
functions can be judged by what they do to shapes: ``flatten`` / ``reshape`` / ``view`` that
turn ``[T, B, d1, ..., dn]`` into ``[T, B, d1*...*dn]`` become :class:`ir.Flatten`; dropout in
eval and ``contiguous`` are skipped; anything else, each unregistered module, and each place
where the data flow branches (a node with two tensor inputs, or a tensor feeding two nodes) is
collected, and all are reported together in one :class:`UnsupportedLayerError`.
"""

from __future__ import annotations

import operator

import numpy as np
import torch
import torch.nn.functional as F
from torch import fx, nn

from snncompiler.ir import graph as ir
from snncompiler.errors import GraphError, UnsupportedLayerError
from snncompiler.frontends.converters import FLATTEN_FIX, SKIP, Rejected, find_converter, type_name

INPUT_NAME = "input"
#: Time steps and batch of the probe run; distinct from each other and from typical sizes.
_PROBE_STEPS, _PROBE_BATCH = 3, 2
_FLATTEN_FUNCTIONS = {torch.flatten, torch.reshape}
_FLATTEN_METHODS = {"flatten", "reshape", "view"}
_INT_OPERATORS = {operator.getitem, operator.mul, operator.add, operator.sub, operator.floordiv}
_DROPOUT_FUNCTIONS = {F.dropout, F.dropout1d, F.dropout2d, F.dropout3d, F.alpha_dropout}


class _Tracer(fx.Tracer):
    """Leaves: modules with a converter, plus torch's built-ins (fx's default rule)."""

    def is_leaf_module(self, m: nn.Module, module_qualified_name: str) -> bool:
        return find_converter(m) is not None or super().is_leaf_module(m, module_qualified_name)


#: Where the probe run leaves a node's output shape in ``node.meta``.
_SHAPE_KEY = "snnc_shape"


def _shape(node: fx.Node) -> tuple[int, ...] | None:
    """Output shape from the probe run (None for non-tensors, or past a failed probe)."""
    return node.meta.get(_SHAPE_KEY)


def _is_shape_arithmetic(node: fx.Node) -> bool:
    """``x.shape``, ``x.size(0)``, ``x.dim()`` and integer arithmetic on them (no tensor)."""
    if node.op == "call_method" and node.target in ("size", "dim"):
        return True
    if node.op == "call_function" and node.target is getattr:
        return node.args[1] in ("shape", "ndim")
    return (node.op == "call_function" and node.target in _INT_OPERATORS
            and all(_is_shape_arithmetic(n) for n in node.all_input_nodes))


def _tensor_inputs(node: fx.Node) -> list[fx.Node]:
    """Data-carrying fx nodes among ``node``'s arguments (not parameters, not shape arithmetic)."""
    return [n for n in node.all_input_nodes if n.op != "get_attr" and not _is_shape_arithmetic(n)]


def _is_reshape(node: fx.Node) -> bool:
    return ((node.op == "call_function" and node.target in _FLATTEN_FUNCTIONS)
            or (node.op == "call_method" and node.target in _FLATTEN_METHODS))


def _is_flatten(node: fx.Node) -> bool:
    """Does this reshape keep the time and batch dims and flatten all the others?"""
    in_shape, out_shape = _shape(node.all_input_nodes[0]), _shape(node)
    return (in_shape is not None and out_shape is not None and in_shape[:2] == out_shape[:2]
            and out_shape == (*in_shape[:2], int(np.prod(in_shape[2:]))))


def _is_identity(node: fx.Node) -> bool:
    if node.op == "call_method" and node.target == "contiguous":
        return True
    return (node.op == "call_function" and node.target in _DROPOUT_FUNCTIONS
            and node.kwargs.get("training", True) is False)


def _describe_call(node: fx.Node) -> str:
    if node.op == "call_method":
        return f"{node.name} (method Tensor.{node.target})"
    target = getattr(node.target, "__name__", str(node.target))
    module = getattr(node.target, "__module__", None) or type_name(node.target).rsplit(".", 1)[0]
    return f"{node.name} (function {module}.{target})"


class _Converter:
    """Walks the fx graph once, building IR nodes and collecting every problem."""

    def __init__(self, root: nn.Module, graph: fx.Graph, input_shape: tuple[int, ...]) -> None:
        self.root, self.fx_graph = root, graph
        self.nodes: dict[str, ir.Node] = {}
        self.edges: list[tuple[str, str]] = []
        self.ir_name: dict[fx.Node, str] = {}   # fx node -> IR node carrying its value
        self.problems: list[str] = []
        self.input_shape = input_shape

    def run(self) -> ir.Graph:
        for node in self.fx_graph.nodes:
            if node.op == "placeholder":
                self._add_input(node)
            elif node.op == "call_module":
                self._add_module(node)
            elif node.op in ("call_function", "call_method"):
                self._add_call(node)
            elif node.op == "output":
                self._check_output(node)
        self._check_fan_out()
        if self.problems:
            raise UnsupportedLayerError(
                f"{len(self.problems)} part(s) of the model have no Loihi mapping", self.problems)
        return ir.Graph(self.nodes, self.edges)

    def _add_input(self, node: fx.Node) -> None:
        if INPUT_NAME in self.nodes:
            self.problems.append(f"{node.name} (extra forward argument): only one input is supported")
            return
        self.nodes[INPUT_NAME] = ir.Input(shape=tuple(self.input_shape))
        self.ir_name[node] = INPUT_NAME

    def _source(self, node: fx.Node, label: str) -> str | None:
        """IR name of the single tensor feeding ``node``; a problem when there is not one."""
        sources = _tensor_inputs(node)
        if len(sources) != 1:
            names = ", ".join(n.name for n in sources) or "nothing"
            self.problems.append(f"{label}: takes {len(sources)} tensor inputs ({names}); "
                                 "only chains of single-input layers map onto Loihi")
            return None
        return self.ir_name.get(sources[0])

    def _add_module(self, node: fx.Node) -> None:
        module = self.root.get_submodule(node.target)
        label = f"{node.target} ({type_name(module)})"
        source = self._source(node, label)
        converter = find_converter(module)
        if converter is None:
            self.problems.append(f"{label}: no converter for this module type")
            return
        try:
            converted = converter(module)
        except Rejected as exc:
            self.problems.append(f"{label}: {exc.describe()}")
            return
        self._emit(node, node.target, converted, source)

    def _add_call(self, node: fx.Node) -> None:
        if _is_shape_arithmetic(node):
            return  # judged with the reshape it feeds
        label = _describe_call(node)
        if _is_identity(node):
            self._emit(node, node.name, SKIP, self._source(node, label))
        elif _is_reshape(node) and (_is_flatten(node) or _shape(node) is None):
            # no shape past a failed probe run: that failure is reported instead
            self._emit(node, node.name, ir.Flatten(), self._source(node, label))
        elif _is_reshape(node):
            self.problems.append(f"{label}: reshapes {_shape(node.all_input_nodes[0])} to "
                                 f"{_shape(node)}, not a flatten of the per-sample dims; fix: {FLATTEN_FIX}")
        else:
            self.problems.append(f"{label}: no Loihi mapping; use one of the supported modules "
                                 "(Conv2d, Linear, AvgPool2d, LPPool2d(1, ...), Flatten, CubaLIF)")

    def _emit(self, node: fx.Node, name: str, converted, source: str | None) -> None:
        if converted is SKIP:
            if source is not None:
                self.ir_name[node] = source
            return
        self.nodes[name] = converted
        self.ir_name[node] = name
        if source is not None:
            self.edges.append((source, name))

    def _check_output(self, node: fx.Node) -> None:
        outputs = _tensor_inputs(node)
        if len(outputs) != 1:
            self.problems.append(f"output: the model returns {len(outputs)} tensors; return one")

    def _check_fan_out(self) -> None:
        for source in list(self.nodes):
            users = [b for a, b in self.edges if a == source]
            if len(users) > 1:
                self.problems.append(f"{source}: its output feeds {len(users)} layers ({', '.join(users)}); "
                                     "branching graphs are not supported, only chains")


class _ShapeProbe(fx.Interpreter):
    """Runs the graph, recording each tensor node's output shape in ``node.meta`` and the
    node it is running (to name a failure)."""

    current: fx.Node | None = None

    def run_node(self, n: fx.Node):
        self.current = n
        result = super().run_node(n)
        if isinstance(result, torch.Tensor):
            n.meta[_SHAPE_KEY] = tuple(result.shape)
        return result


def _probe(graph_module: fx.GraphModule, input_shape: tuple[int, ...]) -> GraphError | None:
    """Run the fx graph once on zeros, annotating each node with its output shape.

    Returns the failure (nodes after it keep no shape) instead of raising it, so that the
    unsupported layers that usually cause it are reported first.
    """
    probe = torch.zeros((_PROBE_STEPS, _PROBE_BATCH, *input_shape))
    runner = _ShapeProbe(graph_module)
    runner.extra_traceback = False  # keep the error message as torch raised it
    try:
        with torch.no_grad():
            runner.run(probe)
    except Exception as exc:  # the user's model on the user's input shape: any failure is theirs
        where = runner.current.target if runner.current.op == "call_module" else runner.current.name
        return GraphError(f"the model does not run on time-major input [T, B, {', '.join(map(str, input_shape))}]",
                          [f"{where}: {type(exc).__name__}: {(str(exc).splitlines() or [''])[0]}",
                           "give the per-sample input shape, channels first, e.g. (2, 128, 128)"])
    return None


def _check_shapes(graph: ir.Graph, graph_module: fx.GraphModule) -> None:
    """The IR's inferred shapes must equal what torch computed, layer by layer."""
    shapes = graph.infer_shapes()
    torch_shapes = {n.target if n.op == "call_module" else n.name: _shape(n) for n in graph_module.graph.nodes}
    problems = [f"{name}: the graph infers {shapes[name]}, torch computes {torch_shapes[name][2:]}"
                for name in graph.nodes if name in torch_shapes and name != INPUT_NAME
                and torch_shapes[name] is not None and tuple(torch_shapes[name][2:]) != shapes[name]]
    if problems:
        raise GraphError("the traced graph's shapes disagree with torch's", problems)


def trace(module: nn.Module, input_shape: tuple[int, ...]) -> ir.Graph:
    """Trace ``module`` (time-major ``[T, B, *input_shape]`` in, spikes out) into a graph.

    Parameters
    ----------
    module
        The network; it is put in eval mode for the probe run and left in eval mode.
    input_shape
        Per-sample input shape, channels first, e.g. ``(2, 128, 128)``.

    Returns
    -------
    ir.Graph
        Validated graph: node ``"input"`` then one node per layer, named by torch qualified name.

    Raises
    ------
    UnsupportedLayerError
        Every module, function and branch without a Loihi mapping, all in one error.
    GraphError
        The model does not run on ``input_shape``, or the graph is not well formed.
    """
    module.eval()
    try:
        fx_graph = _Tracer().trace(module)
    except Exception as exc:  # fx cannot trace data-dependent Python control flow
        raise UnsupportedLayerError("torch.fx cannot trace the model's forward",
                                    [f"{type(exc).__name__}: {exc}",
                                     "move data-dependent Python control flow into a leaf module"]) from exc
    graph_module = fx.GraphModule(module, fx_graph)
    probe_failure = _probe(graph_module, tuple(input_shape))
    graph = _Converter(module, fx_graph, tuple(input_shape)).run()
    if probe_failure is not None:
        raise probe_failure
    graph.validate()
    _check_shapes(graph, graph_module)
    return graph

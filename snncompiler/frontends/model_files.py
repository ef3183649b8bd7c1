"""Read the model files a user hands over, safely, into an :class:`~snncompiler.ir.graph.Graph`.

Formats, chosen by what the file is:

``model.pt`` (a self-describing checkpoint, ``snnc train`` / ``snnc pack``)
    A state_dict with its architecture as plain data, read with ``torch.load(weights_only=True)``
    and built from the description (:mod:`snncompiler.frontends.checkpoint`). It also serves
    as the weights of a definition.
``model.py`` (a model definition)
    Python defining ``build() -> nn.Module`` and optionally ``INPUT_SHAPE`` (per sample,
    channels first) and ``example_input()`` (time-major ``[T, B, ...]``). It is *imported*,
    i.e. its code runs: hand over only definitions you trust, as with any Python file. Weights
    come from ``weights=`` (a state_dict ``.pt``), else from ``<stem>.pt`` beside the file, else
    the freshly built (random) weights are used and the description says so.
``weights.pt`` (a state_dict) with a definition
    Loaded only with ``torch.load(weights_only=True)``; keys and shapes must match the built
    module exactly (every missing, unexpected or mis-shaped key is listed).
``model.pt2`` (``torch.export.save``, under any suffix)
    Self-contained; read without unpickling by :mod:`snncompiler.frontends.export_archive`.
``model.nir``
    Read by :func:`snncompiler.frontends.nir_import.read_nir`.

Refused, with how to save the model instead: a pickled module (``torch.save(model)``: it only
loads by running pickled code), a TorchScript archive (``snncompiler.nn`` cannot be scripted)
and a bare state_dict without a definition.
"""

from __future__ import annotations

import hashlib
import importlib.util
import pickle
import sys
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from snncompiler.frontends.architecture import Architecture
from snncompiler.ir import graph as ir
from snncompiler.errors import ModelFormatError
from snncompiler.frontends.model_checks import (call_user, check_checkpoint, check_tensors,
                                                check_zip_records, checked_input_shape)
from snncompiler.frontends.torch_fx import trace
from snncompiler.safe_files import check_input

HOW_TO_SAVE = ("save a self-describing checkpoint (an nn.Sequential of snncompiler.nn modules): "
               "snncompiler.frontends.save_checkpoint('model.pt', model, input_shape), or "
               "save the weights with torch.save(model.state_dict(), 'model.pt') and pass them "
               "with the model definition file (e.g. models/dodgenet.py, defining build()), or save a "
               "self-contained torch.export archive: torch.export.save(torch.export.export(model, "
               "(example_input,)), 'model.pt2')")
_STATE_DICT_WRAPPERS = ("state_dict", "model_state_dict", "model")


@dataclass(frozen=True)
class LoadedModel:
    """A model file read into a graph.

    ``module`` is the torch module when the format has one (a definition file, a
    self-describing checkpoint), else None; ``architecture`` its plain-data description when
    the file holds one. ``sha256`` maps every file read to its hex digest; ``source`` says
    what was read.
    """

    graph: ir.Graph
    module: nn.Module | None
    input_shape: tuple[int, ...]
    source: str
    sha256: dict[str, str] = field(default_factory=dict)
    architecture: Architecture | None = None


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _check_file(path: Path, what: str) -> Path:
    return check_input(path, what, ModelFormatError)


def _is_torchscript(path: Path) -> bool:
    with zipfile.ZipFile(path) as archive:
        return any(n.endswith("constants.pkl") or "/code/" in n for n in archive.namelist())


def read_torch_file(path: Path):
    """What ``torch.load(path, weights_only=True)`` gives (never unpickles code).

    Raises
    ------
    ModelFormatError
        The file holds pickled Python objects or is not a torch file.
    """
    check_checkpoint(path, HOW_TO_SAVE)  # zip records sized, bare pickles and junk told apart
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        raise ModelFormatError(f"{path} holds pickled Python objects (a torch.save(model) of the whole "
                               "module?); it is refused because loading it would run arbitrary code",
                               [f"fix: {HOW_TO_SAVE}"]) from exc
    except Exception as exc:  # not a torch file at all: torch raises assorted errors
        raise ModelFormatError(f"{path} is not a torch checkpoint", [f"{type(exc).__name__}: {exc}"]) from exc


def load_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """A state_dict read with ``torch.load(weights_only=True)`` (never unpickles code); from a
    self-describing checkpoint (:mod:`.checkpoint`), its validated state_dict.

    Raises
    ------
    ModelFormatError
        The file holds a pickled module or anything but a dict of tensors.
    """
    path = _check_file(Path(path), "weights file")
    return _state_dict_of(path, read_torch_file(path))


def _state_dict_of(path: Path, data) -> dict[str, torch.Tensor]:
    """The state_dict in ``data`` (``torch.load`` of ``path``), or why it is none."""
    from snncompiler.frontends.checkpoint import is_checkpoint, parse_checkpoint  # it imports this module
    if is_checkpoint(data):
        return parse_checkpoint(path, data).state_dict  # its tensors checked there
    if isinstance(data, dict) and len(data) == 1 and next(iter(data)) in _STATE_DICT_WRAPPERS:
        data = next(iter(data.values()))
    if not isinstance(data, dict) or not all(isinstance(v, torch.Tensor) for v in data.values()):
        raise ModelFormatError(f"{path} is not a state_dict (a dict of tensor names to tensors)",
                               [f"it holds a {type(data).__name__}", f"fix: {HOW_TO_SAVE}"])
    check_tensors(path, data)
    return data


def keyed_for(module: nn.Module, state: dict[str, torch.Tensor], source: str) -> dict[str, torch.Tensor]:
    """``state`` with the keys ``module`` expects: as given when they match; an index-keyed
    state_dict (``"2.weight"``: an ``nn.Sequential`` saved before its children had names) of an
    ``nn.Sequential`` with named children is mapped by position, child ``i``'s keys to the
    ``i``-th child's name (``"2.weight"`` -> ``"conv1.weight"``), with a note on stderr. A
    layer with synaptic delays whose ``delay`` the state_dict lacks (saved before the layer had
    them) gets delays of 0, with a note. Anything else is returned as it is, for
    :func:`check_keys` to report."""
    state = _with_zero_delays(module, state, source)
    expected = module.state_dict()
    if set(state) == set(expected) or not isinstance(module, nn.Sequential):
        return state
    names = [name for name, _ in module.named_children()]

    def renamed(key: str) -> str:
        head, dot, rest = key.partition(".")
        return f"{names[int(head)]}{dot}{rest}" if head.isdigit() and int(head) < len(names) else key

    mapped = {renamed(key): value for key, value in state.items()}
    if set(mapped) != set(expected):
        return state
    print(f"note: {source} is keyed by layer position (an unnamed nn.Sequential); loaded into the "
          f"named layers by position ({', '.join(sorted({k.split('.')[0] for k in mapped}, key=names.index))})",
          file=sys.stderr)
    return mapped


def _with_zero_delays(module: nn.Module, state: dict[str, torch.Tensor], source: str) -> dict[str, torch.Tensor]:
    """``state`` plus zero ``<layer>.delay`` for every layer of ``module`` with delays whose
    delays it lacks but whose weights it has (by name or by position)."""
    position = {name: str(i) for i, (name, _) in enumerate(module.named_children())}

    def has_weight(name: str) -> bool:
        head, dot, rest = name.partition(".")
        return f"{name}.weight" in state or f"{position.get(head, head)}{dot}{rest}.weight" in state
    missing = [name for name, layer in module.named_modules()
               if isinstance(getattr(layer, "delay", None), torch.Tensor)
               and f"{name}.delay" not in state and has_weight(name)]
    if not missing:
        return state
    print(f"note: {source} holds no synaptic delays for {', '.join(missing)} (saved before the "
          "layer had them): their delays are 0", file=sys.stderr)
    return {**state, **{f"{name}.delay": torch.zeros_like(module.get_submodule(name).delay)
                        for name in missing}}


def check_keys(state: dict[str, torch.Tensor], module: nn.Module, summary: str) -> None:
    """Strict matching: raise ``ModelFormatError(summary)`` listing every missing, unexpected
    and mis-shaped key."""
    expected = module.state_dict()
    problems = [f"missing key {k!r} (shape {tuple(v.shape)})" for k, v in expected.items() if k not in state]
    problems += [f"unexpected key {k!r}" for k in state if k not in expected]
    problems += [f"{k!r}: checkpoint shape {tuple(state[k].shape)}, model shape {tuple(v.shape)}"
                 for k, v in expected.items() if k in state and state[k].shape != v.shape]
    if problems:
        raise ModelFormatError(summary, problems)


def import_definition(path: Path):
    """Import a model definition file (defining ``build()``) under a private module name.

    Raises
    ------
    ModelFormatError
        When the file fails to import or defines no ``build()``.
    """
    name = f"_snnc_model_{hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]}"
    spec = importlib.util.spec_from_file_location(name, path)
    definition = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(definition)
    except (Exception, SystemExit) as exc:  # the user's code: any failure (even sys.exit) is theirs
        raise ModelFormatError(f"the model definition {path} fails to import",
                               [f"{type(exc).__name__}: {exc}"]) from exc
    finally:
        sys.modules.pop(name, None)
    if not callable(getattr(definition, "build", None)):
        raise ModelFormatError(f"the model definition {path} has no build() function",
                               ["define build() returning the torch module (see models/dodgenet.py)"])
    return definition


def _definition_input_shape(path: Path, definition, input_shape) -> tuple[int, ...]:
    if input_shape is not None:
        return checked_input_shape(path, input_shape, "input_shape")
    if hasattr(definition, "INPUT_SHAPE"):
        return checked_input_shape(path, definition.INPUT_SHAPE, "INPUT_SHAPE")
    if callable(getattr(definition, "example_input", None)):
        example = call_user(path, "example_input()", definition.example_input)
        shape = tuple(example.shape[2:]) if isinstance(example, torch.Tensor) and example.ndim > 2 else example
        return checked_input_shape(path, shape, "example_input()[T, B, ...] shape")
    raise ModelFormatError(f"the input shape of {path} is unknown",
                           ["define INPUT_SHAPE (per sample, channels first) or example_input(), "
                            "or pass input_shape"])


def _load_definition(path: Path, weights: Path | None, input_shape) -> LoadedModel:
    definition = import_definition(path)
    with torch.random.fork_rng():
        torch.manual_seed(0)  # a definition without weights builds the same network every time
        module = call_user(path, "build()", definition.build)
    if not isinstance(module, nn.Module):
        raise ModelFormatError(f"build() in {path} returned a {type(module).__name__}, not a torch.nn.Module")
    digests = {str(path): sha256_file(path)}
    beside = path.with_suffix(".pt")
    weights = weights if weights is not None else (beside if beside.is_file() else None)
    if weights is None:
        source = f"model definition {path} with random weights seeded 0 (no {beside.name} beside it)"
    else:
        state = keyed_for(module, load_state_dict(weights), str(weights))
        check_keys(state, module, f"the weights in {weights} do not match the model definition")
        module.load_state_dict(state, strict=True)
        digests[str(weights)] = sha256_file(weights)
        source = f"model definition {path} with the state_dict {weights}"
    shape = _definition_input_shape(path, definition, input_shape)
    graph = call_user(path, "the module's forward (traced)", lambda: trace(module, shape))
    return LoadedModel(graph, module, shape, source, digests)


def _input_shape_of(graph: ir.Graph) -> tuple[int, ...]:
    inputs = [n for n in graph.nodes.values() if isinstance(n, ir.Input)]
    return tuple(inputs[0].shape) if inputs else ()


def _load_other(path: Path, input_shape, nir_options) -> LoadedModel:
    """A .nir, a .pt2 or any other file given alone."""
    digests = {str(path): sha256_file(path)}
    if path.suffix == ".nir":
        from snncompiler.frontends.nir_import import read_nir  # imports nir only when needed
        graph = read_nir(path, nir_options)
        return LoadedModel(graph, None, _input_shape_of(graph), f"NIR graph {path}", digests)
    if zipfile.is_zipfile(path):
        from snncompiler.frontends.export_archive import is_export_archive, read_export_archive
        check_zip_records(path)
        if is_export_archive(path):
            graph = call_user(path, "reading the torch.export archive", lambda: read_export_archive(path))
            suffix = "" if path.suffix == ".pt2" else f", read as one under the suffix {path.suffix or '(none)'}"
            return LoadedModel(graph, None, _input_shape_of(graph), f"torch.export archive {path}{suffix}", digests)
        if _is_torchscript(path):
            raise ModelFormatError(f"{path} is a TorchScript archive, which is not supported "
                                   "(snncompiler.nn modules cannot be scripted)", [f"fix: {HOW_TO_SAVE}"])
    data = read_torch_file(path)
    from snncompiler.frontends.checkpoint import is_checkpoint, load_checkpoint  # it imports this module
    if is_checkpoint(data):
        return load_checkpoint(path, data)
    _state_dict_of(path, data)  # refuses what is not a state_dict with its own message
    raise ModelFormatError(f"{path} is a bare state_dict, which holds weights but no architecture",
                           [f"fix: make it self-describing with snnc pack models/dodgenet.py --weights {path} "
                            f"-o model.pt (with the model's definition), or pass the definition with the "
                            f"weights: snnc compile models/dodgenet.py --weights {path}, "
                            f"load_model('models/dodgenet.py', weights='{path}')"])


def load_model(path, *, weights=None, input_shape=None, nir_options=None) -> LoadedModel:
    """Read a model file (see the module docstring for the formats) into a traced graph.

    Parameters
    ----------
    path
        A ``.py`` model definition, a self-describing checkpoint, a torch.export archive or a
        ``.nir`` graph.
    weights
        A state_dict checkpoint for a ``.py`` definition (default: ``<stem>.pt`` beside it).
    input_shape
        Per-sample input shape, channels first; overrides the definition's ``INPUT_SHAPE``.
    nir_options
        How to read a ``.nir`` graph (:class:`~snncompiler.frontends.nir_options.NirOptions`:
        time step, exporter flavor); None: the defaults.

    Raises
    ------
    ModelFormatError
        Missing file, folder, unreadable or pickled file, weights that do not match.
    UnsupportedLayerError
        Layers without a Loihi mapping (all of them in one error).
    """
    path = _check_file(Path(path), "model file")
    weights = None if weights is None else _check_file(Path(weights), "weights file")
    if path.suffix == ".py":
        return _check_not_empty(path, _load_definition(path, weights, input_shape))
    if weights is not None:
        raise ModelFormatError(f"weights= is for a Python model definition, but {path} is not a .py file",
                               ["pass the definition file as the model and the state_dict as weights"])
    loaded = call_user(path, "reading it", lambda: _load_other(path, input_shape, nir_options))
    if input_shape is not None and tuple(input_shape) != loaded.input_shape:
        raise ModelFormatError(f"{path} was saved for input shape {loaded.input_shape}, not {tuple(input_shape)}")
    return _check_not_empty(path, loaded)


_SYNAPSES = (ir.Conv2d, ir.Linear, ir.AvgPool2d, ir.SumPool2d)


def _check_not_empty(path: Path, loaded: LoadedModel) -> LoadedModel:
    if not any(isinstance(node, _SYNAPSES) for node in loaded.graph.nodes.values()):
        raise ModelFormatError(f"{path} has no synapse layer (an empty Sequential?): there is "
                               "nothing to put on the chip", ["give a network with at least one "
                                                              "synapse layer and a spiking neuron"])
    return loaded

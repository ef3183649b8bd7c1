"""Self-describing checkpoints: a state_dict and the architecture it belongs to, as plain data.

Format ``snnc-checkpoint``, version :data:`CHECKPOINT_VERSION`, one dict saved with
``torch.save``::

    {"format": "snnc-checkpoint",
     "version": 1,
     "architecture": {...},      # snncompiler.frontends.architecture.Architecture as plain data
     "state_dict": {"conv1.weight": tensor, ...}}

It holds only dicts, lists, strings, numbers, None and tensors, so it loads with
``torch.load(weights_only=True)`` and needs no Python from the file (nor from anywhere but
this package): the network is built from the description
(:func:`~snncompiler.frontends.sequential.build_module`) and the state_dict must match it key
for key and shape for shape. ``snnc train`` writes this format and ``snnc pack`` converts a
Python definition with its state_dict into it.

Refused, each with a :class:`~snncompiler.errors.ModelFormatError` naming the file: another
format version, missing or unknown top-level keys, an invalid description (unknown layer type,
bad parameter: named by dotted key), a state_dict that disagrees with its description or
holds sparse, complex or quantized tensors, and (by ``torch.load`` itself) any pickled
object.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from snncompiler.frontends.architecture import ARCHITECTURE_VERSION, Architecture, TimeSpec
from snncompiler.errors import GraphError, ModelFormatError
from snncompiler.frontends.model_checks import check_tensors
from snncompiler.frontends.model_files import (LoadedModel, check_keys, keyed_for, load_state_dict,
                                               read_torch_file, sha256_file)
from snncompiler.frontends.sequential import build_module, describe_module
from snncompiler.frontends.torch_fx import trace
from snncompiler.safe_files import write_file_atomically
from snncompiler.schema import validate_model

CHECKPOINT_FORMAT = "snnc-checkpoint"
CHECKPOINT_VERSION = 1
_KEYS = ("format", "version", "architecture", "state_dict")
_REPACK = "re-create it with `snnc pack MODEL.py --weights WEIGHTS -o OUT.pt` or `snnc train`"


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint's validated contents."""

    architecture: Architecture
    state_dict: dict[str, torch.Tensor]


def is_checkpoint(data: Any) -> bool:
    """Whether ``torch.load``'s result claims to be a self-describing checkpoint."""
    return isinstance(data, dict) and isinstance(data.get("format"), str) and data["format"] == CHECKPOINT_FORMAT


def is_checkpoint_file(path: str | Path) -> bool:
    """Whether the torch file at ``path`` (read with ``weights_only=True``) is a
    self-describing checkpoint, rather than a bare state_dict."""
    return is_checkpoint(read_torch_file(Path(path)))


def _check_version(path: Path, what: str, version: Any, supported: int) -> None:
    if type(version) is not int or version != supported:
        raise ModelFormatError(f"{path}: {what} version {version!r} is not supported "
                               f"(this snnc reads version {supported})",
                               [f"open it with the snnc that wrote it, or {_REPACK}"])


def parse_architecture(path: Path, data: Any) -> Architecture:
    """Validate a plain-data description (its version first, then every key)."""
    if not isinstance(data, dict):
        raise ModelFormatError(f"{path}: the architecture description is a {type(data).__name__}, not a mapping")
    _check_version(path, "architecture description", data.get("version"), ARCHITECTURE_VERSION)
    return validate_model(Architecture, data, ModelFormatError,
                          f"the architecture description in {path} is invalid",
                          "see snncompiler/frontends/architecture.py for the layer types and their keys")


def parse_checkpoint(path: Path, data: dict) -> Checkpoint:
    """The validated :class:`Checkpoint` in ``data`` (``torch.load`` of ``path``).

    Raises
    ------
    ModelFormatError
        Another version, wrong top-level keys, an invalid description, non-tensor weights.
    """
    _check_version(path, CHECKPOINT_FORMAT, data.get("version"), CHECKPOINT_VERSION)
    problems = [f"missing key {k!r}" for k in _KEYS if k not in data]
    problems += [f"unknown key {k!r}" for k in data if k not in _KEYS]
    if problems:
        raise ModelFormatError(f"{path} is not a well-formed {CHECKPOINT_FORMAT}", [*problems, _REPACK])
    architecture = parse_architecture(path, data["architecture"])
    state = data["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise ModelFormatError(f"{path}: its state_dict is not a mapping of names to tensors", [_REPACK])
    check_tensors(path, state)  # dense, real: a complex weight is refused, not truncated
    return Checkpoint(architecture, state)


def checkpoint_data(architecture: Architecture, state_dict: dict[str, torch.Tensor]) -> dict[str, Any]:
    """The dict that :func:`write_checkpoint` saves (tensors detached, on the CPU)."""
    return {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
            "architecture": architecture.to_data(),
            "state_dict": {k: v.detach().cpu().clone() for k, v in state_dict.items()}}


def write_checkpoint(path: str | Path, architecture: Architecture,
                     state_dict: dict[str, torch.Tensor]) -> Path:
    """Save a self-describing checkpoint atomically (a temporary file, then renamed).

    The state_dict must fit the description (checked before anything is written).
    """
    path = Path(path)
    check_keys(state_dict, build_module(architecture), f"the state_dict does not fit the description of {path}")
    data = checkpoint_data(architecture, state_dict)
    return write_file_atomically(path, "the checkpoint", lambda handle: torch.save(data, handle))


def save_checkpoint(path: str | Path, module: nn.Module, input_shape: tuple[int, ...],
                    time: TimeSpec | None = None) -> Path:
    """Describe ``module`` (:func:`~snncompiler.frontends.sequential.describe_module`) and
    save it with its weights as a self-describing checkpoint: what ``snnc compile`` reads alone.

    Parameters
    ----------
    path
        The checkpoint to write (``.pt``).
    module
        An ``nn.Sequential`` of :mod:`snncompiler.nn` modules.
    input_shape
        Per-sample input shape, channels first, e.g. ``(2, 128, 128)``.
    time
        The window it was trained for (``TimeSpec(steps=100, step_us=1000)``), or None.
    """
    return write_checkpoint(path, describe_module(module, input_shape, time), module.state_dict())


def _loaded(architecture: Architecture, state: dict | None, source: str, digests: dict[str, str],
            summary: str, where: str, weights_file: str | None = None) -> LoadedModel:
    """Build the described network, load ``state`` (None: random weights seeded 0), trace.

    A description whose layers do not chain on its input shape is a :class:`GraphError`
    naming ``where`` the description came from.
    """
    with torch.random.fork_rng():
        torch.manual_seed(0)  # as for a definition without weights: the same network every time
        module = build_module(architecture)
    if state is not None:
        state = keyed_for(module, state, weights_file or where)
        check_keys(state, module, summary)
        module.load_state_dict(state, strict=True)
    shape = tuple(architecture.input_shape)
    try:
        graph = trace(module, shape)
    except GraphError as exc:
        raise GraphError(f"the network described in {where}: {exc.summary}", exc.problems) from None
    return LoadedModel(graph, module, shape, source, digests, architecture)


def load_checkpoint(path: Path, data: dict) -> LoadedModel:
    """A self-describing checkpoint (``data`` is ``torch.load`` of ``path``) as a traced model."""
    checkpoint = parse_checkpoint(path, data)
    source = f"self-describing checkpoint {path} ({checkpoint.architecture.describe()})"
    return _loaded(checkpoint.architecture, checkpoint.state_dict, source, {str(path): sha256_file(path)},
                   f"the state_dict in {path} does not match its architecture description (tampered?)",
                   str(path))


def load_declared(architecture: Architecture, weights: Path | None, where: str) -> LoadedModel:
    """A network declared as data (a recipe's ``network:``) with a state_dict (or checkpoint).

    Without ``weights`` the network keeps its random weights, seeded 0, and the source says so.
    """
    if weights is None:
        return _loaded(architecture, None, f"network declared in {where} with random weights seeded 0", {}, "", where)
    state = load_state_dict(weights)
    return _loaded(architecture, state, f"network declared in {where} with the state_dict {weights}",
                   {str(weights): sha256_file(weights)},
                   f"the weights in {weights} do not match the network declared in {where}", where,
                   str(weights))

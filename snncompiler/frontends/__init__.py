"""Frontends: torch modules and model files into the IR (:mod:`snncompiler.ir.graph`).

* :func:`trace` (torch.fx, :mod:`.torch_fx`), with converters registered by type in
  :mod:`.converters` (``@converts(nn.Conv2d)``);
* :func:`save_checkpoint` (:mod:`.checkpoint`): a module and its weights as a self-describing
  checkpoint;
* :func:`load_model` (:mod:`.model_files`): a self-describing checkpoint (:mod:`.checkpoint`,
  built by :mod:`.sequential` from its plain-data architecture), a ``.py`` definition
  (+ state_dict), a ``torch.export`` archive (:mod:`.export_archive`, read without
  unpickling), ``.nir``.
"""

import importlib

#: Names this package exports and the submodule each lives in, imported on first use (PEP 562),
#: so that the torch-free readers here (NIR: the recipe takes its options) do not import torch.
_EXPORTS = {"converts": "converters", "LoadedModel": "model_files", "load_model": "model_files",
            "save_checkpoint": "checkpoint", "trace": "torch_fx"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)

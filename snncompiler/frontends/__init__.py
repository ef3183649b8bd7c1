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

from snncompiler.frontends.checkpoint import save_checkpoint
from snncompiler.frontends.converters import converts
from snncompiler.frontends.model_files import LoadedModel, load_model
from snncompiler.frontends.torch_fx import trace

__all__ = ["LoadedModel", "converts", "load_model", "save_checkpoint", "trace"]

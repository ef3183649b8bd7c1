"""Declarative compile recipes: everything ``snnc compile`` takes by flags, as YAML.

A recipe (``models/dodgenet.yaml`` is the shipped example)::

    model: dodgenet.py            # model file; paths are relative to the recipe file
    weights: dodgenet.pt          # optional trained weights (a state_dict or checkpoint)
    # network: {...}              # instead of model: the network declared as data
    target: kapoho-bay            # a target name, or a path to a board YAML
    output: ../build/dodgenet     # the build directory
    time:
      steps: 30                   # input steps T of one run (the paper's window W ms); null:
                                  # the window the model records (snnc train), else 30
      drain_steps: null           # steps after the input; null = the number of layers
      step_us: 1000               # event time per step: one step per millisecond
    nir:                          # only for a .nir model file
      dt_s: null                  # seconds per step; null: the file's or the flavor's (else refused)
      flavor: spec                # exporter conventions: spec, snntorch, norse, lava-dl
      discretization: euler       # decay from tau: euler (1 - dt/tau) or exp (e^(-dt/tau))
    quantization:
      weight_exponent: 0          # wgtExp of every layer (>= 0 keeps every bit)
      bias_exponent: null         # biasExp of every biased layer; null: the smallest that fits
    partition:
      headroom: [1.0, 0.9, 0.8]   # fractions of the non-compartment limits a layer's tiles may fill
      granularity: [0, 1, 2, 3]   # how many times a layer's tiles may be halved to fill gaps
      tolerance: 0.02             # a finer tiling is kept within this score of the layer's best

The network comes from ``model`` (a file, as ``snnc compile FILE`` takes it) or, with no Python
and no model file, from ``network``: an
:class:`~snncompiler.frontends.architecture.Architecture` (layer list, input shape) declared
in the recipe, whose weights are ``weights``. A model given on the command line replaces the
recipe's network.

Validation is as strict as the targets': an unknown key, a missing key or a wrong type is a
:class:`~snncompiler.errors.ConfigError` naming the file and the dotted key. Flags override the
recipe (:func:`resolve_recipe`); their paths are relative to the working directory. The
resolved recipe is what the build's manifest records.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pydantic import Field, ValidationInfo, field_validator

from snncompiler.frontends.architecture import Architecture, TimeSpec
from snncompiler.errors import ConfigError
from snncompiler.frontends.nir_options import NirOptions
from snncompiler.passes.partition import PartitionOptions
from snncompiler.passes.quantize import QuantizeOptions
from snncompiler.schema import StrictOptions, read_yaml_mapping, validate_model

#: Input steps of a run when neither the recipe nor the model says (the paper's W = 30 ms).
DEFAULT_STEPS = 30
#: Keys whose values are file paths, resolved against the recipe file's folder.
PATH_KEYS = ("model", "weights", "output")


#: Most input steps (and drain steps) of one run: the paper's windows are 30..100 steps; a
#: run of this many already takes minutes in the reference simulator.
MAX_STEPS = 10_000
#: Longest event time per step, in microseconds (one second).
MAX_STEP_US = 1_000_000


class TimeOptions(StrictOptions):
    """The run a build is meant for: ``steps`` input steps, then ``drain_steps`` more.

    ``steps`` None (not given) is resolved when the model is loaded
    (:meth:`with_model_window`): the window a self-describing model records, else
    :data:`DEFAULT_STEPS`.
    """

    steps: int | None = Field(default=None, gt=0, le=MAX_STEPS)
    drain_steps: int | None = Field(default=None, ge=0, le=MAX_STEPS)
    step_us: int = Field(default=1000, gt=0, le=MAX_STEP_US)

    def with_model_window(self, window: TimeSpec | None) -> TimeOptions:
        """These options with ``steps`` resolved: as given, else the model's ``window``,
        else :data:`DEFAULT_STEPS`."""
        if self.steps is not None:
            return self
        return self.model_copy(update={"steps": DEFAULT_STEPS if window is None else window.steps})

    def drain_steps_for(self, latency_steps: int) -> int:
        """Drain steps of a run: as given, or the network's latency (one step per layer plus
        each layer's longest synaptic delay, :meth:`~snncompiler.ir.tables.Tables.latency_steps`),
        so the last input step's spikes reach the outputs."""
        return latency_steps if self.drain_steps is None else self.drain_steps


class Recipe(StrictOptions):
    """A resolved compile recipe (paths already joined to the recipe's folder); the network
    is ``model`` or ``network``, exactly one of them."""

    network: Architecture | None = None
    model: str | None = Field(default=None, validate_default=True)
    weights: str | None = None
    target: str
    output: str | None = None
    time: TimeOptions = TimeOptions()
    nir: NirOptions = NirOptions()
    quantization: QuantizeOptions = QuantizeOptions()
    partition: PartitionOptions = PartitionOptions()

    @field_validator("model")
    @classmethod
    def _one_network(cls, model: str | None, info: ValidationInfo) -> str | None:
        if "network" in info.data and (model is None) == (info.data["network"] is None):
            raise ValueError("give the network as a model file (model:, or the MODEL argument) or "
                             "declared as data (network:), " + ("not both" if model else "one of them"))
        return model

    @property
    def model_path(self) -> Path | None:
        return None if self.model is None else Path(self.model)

    @property
    def weights_path(self) -> Path | None:
        return None if self.weights is None else Path(self.weights)

    @property
    def output_path(self) -> Path | None:
        return None if self.output is None else Path(self.output)

    def to_manifest(self) -> dict[str, Any]:
        """The recipe as plain JSON data, as the manifest records it."""
        return self.model_dump(mode="json")


def _is_target_path(value: str) -> bool:
    """Whether a ``target`` value names a file rather than a shipped target."""
    return Path(value).suffix in (".yaml", ".yml") or Path(value).parent != Path(".")


def _join_paths(data: dict[str, Any], folder: Path) -> dict[str, Any]:
    """``data`` with its path values joined to ``folder`` (absolute paths are kept)."""
    joined = dict(data)
    for key in PATH_KEYS + ("target",):
        value = joined.get(key)
        if not isinstance(value, str) or (key == "target" and not _is_target_path(value)):
            continue
        joined[key] = value if Path(value).is_absolute() else os.path.normpath(folder / value)
    return joined


def _apply_override(data: dict[str, Any], dotted_key: str, value: Any) -> None:
    """Set ``data[a][b] = value`` for ``dotted_key = "a.b"``, making sections as needed."""
    *sections, key = dotted_key.split(".")
    node = data
    for section in sections:
        child = node.get(section)
        node[section] = dict(child) if isinstance(child, dict) else {}
        node = node[section]
    node[key] = str(value) if isinstance(value, Path) else value


def _explain(problem: str, given: dict[str, Any]) -> str:
    """A validation problem, saying where its key came from or how to supply it."""
    if problem.split(":")[0] in given:
        return f"{problem} (from the command line)"
    if problem.endswith(": missing key"):
        return f"{problem} (set it in the recipe or with its flag)"
    return problem


def resolve_recipe(config_path: str | Path | None, overrides: dict[str, Any]) -> Recipe:
    """The recipe from ``config_path`` (if any) with command-line ``overrides`` applied.

    Parameters
    ----------
    config_path
        A recipe YAML, or None to build the recipe from ``overrides`` alone.
    overrides
        Flag values by dotted key (``"target"``, ``"output"``, ``"time.steps"``,
        ``"partition.tolerance"``); None values are flags not given and are skipped.

    Raises
    ------
    ConfigError
        Naming the recipe file and every bad key (keys that came from flags say so).
    """
    data: dict[str, Any] = {}
    source = "command-line flags"
    if config_path is not None:
        path = Path(config_path)
        data = _join_paths(read_yaml_mapping(path, ConfigError, "recipe"), path.parent)
        source = f"recipe {path}"
    given = {key: value for key, value in overrides.items() if value is not None}
    if "model" in given:
        data.pop("network", None)  # the model on the command line replaces a declared network
    for dotted_key, value in sorted(given.items()):
        _apply_override(data, dotted_key, value)
    try:
        return validate_model(Recipe, data, ConfigError, f"invalid compile options ({source})",
                              "check its spelling against models/dodgenet.yaml")
    except ConfigError as exc:
        problems = [_explain(problem, given) for problem in exc.problems]
        raise ConfigError(exc.summary, problems) from None

"""The schema of every JSON file in a build directory: one strict pydantic model per file.

Models are strict and reject unknown keys, so a file that does not follow the format is
refused on load with the file and key named (see :mod:`snncompiler.artifact`, whose docstring
lists the files). Arrays live beside the JSON as ``.npy`` files; the JSON names their shapes
and meanings, and the manifest each array's integer type (:mod:`snncompiler.artifact.dtypes`).

Schema version 2 stores every array in the narrowest integer type that holds its values,
synapse weights as the chip's weight field ``W / weight_step`` (``weight_step`` = the
target's mixed-sign weight step, 2: the 8-bit field of mixed-sign mode) and the synapse
offsets as runs of consecutive offsets (see :mod:`snncompiler.artifact.tables_io`). Version 1
(every array ``int64``) is refused with a message saying to recompile.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from snncompiler.recipe import Recipe

#: Bumped whenever a file's meaning changes; :func:`snncompiler.artifact.load` refuses others.
SCHEMA_VERSION = 2

#: The integer types an array of a build may be stored in.
IntegerDType = Literal["uint8", "int8", "uint16", "int16", "uint32", "int32", "int64"]

Sha256 = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]
NonNegative = Annotated[int, Field(ge=0)]
Shape = tuple[Annotated[int, Field(gt=0)], ...]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class FileEntry(_Strict):
    """A file's fingerprint: sha256 of its bytes and its size in bytes."""

    sha256: Sha256
    size: NonNegative


class TargetRecord(_Strict):
    """The target a build is for, and the YAML files (by file name) it was read from."""

    name: str
    files: dict[str, FileEntry]


class Manifest(_Strict):
    """``manifest.json``: what the build is, what made it, and every other file's fingerprint.

    ``inputs`` are the model files (by the path the recipe gave); ``files`` every file of the
    build but the manifest itself, by path relative to the build directory; ``arrays`` the
    integer type each ``.npy`` file of ``files`` is stored in.
    """

    format: Literal["snncompiler-build"] = "snncompiler-build"
    schema_version: int
    compiler_version: str
    target: TargetRecord
    inputs: dict[str, FileEntry]
    recipe: Recipe
    files: dict[str, FileEntry]
    arrays: dict[str, IntegerDType]


class CompartmentDoc(_Strict):
    """A layer's shared compartment registers (its per-compartment bias is an array)."""

    decay_u: int
    decay_v: int
    vth_mant: int
    refract_delay: int
    bias_exp: int
    has_bias: bool


class LayerDoc(_Strict):
    """One :class:`~snncompiler.ir.qgraph.QuantizedLayer`; arrays in ``qgraph/``.

    ``qgraph/layer{index:03d}_weight.npy`` (the weight field ``W / weight_step`` of
    :class:`QGraphDoc`, ``weight_shape``), when ``has_bias``
    ``qgraph/layer{index:03d}_bias_mant.npy`` (one per neuron) and, when ``has_delay``,
    ``qgraph/layer{index:03d}_delay.npy`` (the synaptic delays, ``weight_shape``; absent in
    builds of networks without delays, which then read as all 0).
    """

    index: NonNegative
    name: str
    neuron_name: str
    op: str
    kind: Literal["conv", "dense"]
    source: str
    in_shape: Shape
    out_shape: Shape
    weight_shape: Shape
    wgt_exp: int
    scale: float
    stride: tuple[int, int]
    padding: tuple[int, int]
    groups: int = Field(gt=0)
    compartment: CompartmentDoc
    has_delay: bool = False


class QGraphDoc(_Strict):
    """``qgraph.json``: the quantized network, layers in order; weights are stored divided by
    ``weight_step`` (the target's mixed-sign step)."""

    weight_step: int = Field(gt=0)
    input_name: str
    input_shape: Shape
    vmin: int
    vmax: int
    layers: tuple[LayerDoc, ...]


class ResourceUse(_Strict):
    """One resource of one core: how much is used of how much there is."""

    used: NonNegative
    limit: NonNegative


class PieceDoc(_Strict):
    """One layer piece on one core: neurons ``neurons`` of the layer in compartments
    ``compartment_start .. compartment_stop - 1``."""

    layer: str
    piece: NonNegative
    chip: NonNegative
    core: NonNegative
    compartment_start: NonNegative
    compartment_stop: NonNegative
    n_neurons: NonNegative
    tile: str
    """The piece's share of the layer, e.g. ``"c0:16 y0:8 x0:32"`` or ``"out 0:256"``."""


class CoreDoc(_Strict):
    """Per core: every resource's use (keys are the resource names of ``PlacementDoc``)."""

    chip: NonNegative
    core: NonNegative
    resources: dict[str, ResourceUse]


class LayerPlacementDoc(_Strict):
    """Per layer: its cores, tiles and the resource that bound the tile size."""

    layer: str
    n_neurons: NonNegative
    n_cores: NonNegative
    n_pieces: NonNegative
    tile: str
    binding: str


class PlacementDoc(_Strict):
    """``placement.json``: pieces -> (chip, core, compartments), per-core use, per layer.

    ``status`` is ``placed`` in a build and ``failed`` in a failure report, where ``error``
    holds the :class:`~snncompiler.errors.ResourceLimitError` message and ``cores`` what was
    tried.
    """

    status: Literal["placed", "failed"]
    error: str | None = None
    target: str
    n_chips: NonNegative
    cores_per_chip: NonNegative
    resources: tuple[str, ...]
    cores_used: NonNegative
    lower_bound_cores: NonNegative
    lower_bound_resource: str
    pieces: tuple[PieceDoc, ...]
    cores: tuple[CoreDoc, ...]
    layers: tuple[LayerPlacementDoc, ...]


class LayerInfoDoc(_Strict):
    """A layer as the tables know it (:class:`~snncompiler.ir.tables.LayerInfo`)."""

    name: str
    neuron_name: str
    source: str
    n_neurons: NonNegative
    n_inputs: NonNegative
    out_shape: Shape


class CoreCountsDoc(_Strict):
    """One core's voltage range and the entry counts of its arrays in ``cores/``.

    ``n_output_axons`` counts route entries: one output-axon slot each.
    """

    chip_id: NonNegative
    core_id: NonNegative
    vmin: int
    vmax: int
    n_compartments: NonNegative
    n_profiles: NonNegative
    n_thresholds: NonNegative
    n_lists: NonNegative
    n_synapses: NonNegative
    n_input_axons: NonNegative
    n_output_axons: NonNegative


class TablesDoc(_Strict):
    """``tables.json``: the tables' global facts, their layers and every core's counts.

    ``event_map_height``/``event_map_width`` are set when the build has an event map
    (a ``(2, H, W)`` input), else None. Synapse weights are stored divided by
    ``weight_step`` (the target's mixed-sign step). ``has_delays``: whether the synapses'
    delays are stored (``cores/synapses_delay.npy``); without, every delay is 0.
    """

    target_name: str
    weight_step: int = Field(gt=0)
    weight_shift: NonNegative
    threshold_shift: NonNegative
    input_name: str
    input_shape: Shape
    layers: tuple[LayerInfoDoc, ...]
    cores: tuple[CoreCountsDoc, ...]
    event_map_height: Annotated[int, Field(gt=0)] | None = None
    event_map_width: Annotated[int, Field(gt=0)] | None = None
    has_delays: bool = False

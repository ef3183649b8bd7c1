"""A network's architecture as plain data: the layer list, the input shape, the time base.

This is what a self-describing checkpoint (:mod:`snncompiler.frontends.checkpoint`) stores
beside its state_dict, and what a recipe's ``network:`` section declares, so that a network
compiles with no Python definition. It holds no weights and imports no torch; the torch side
(building the ``nn.Sequential``, describing one) is :mod:`snncompiler.frontends.sequential`.

Version :data:`ARCHITECTURE_VERSION`, as YAML (a JSON-like dict in a checkpoint)::

    version: 1
    input_shape: [2, 128, 128]      # per sample, channels first
    time: {steps: 100, step_us: 1000}   # the window it was trained for: T steps of step_us
    layers:                         # an nn.Sequential; names are its children's names
      - {name: pool1, type: avg_pool2d, kernel_size: [4, 4], stride: [4, 4]}
      - {name: lif1, type: cuba_lif, current_decay: 0.75, voltage_decay: 0.96875,
         threshold: 0.8, bias_shape: null, refractory_steps: 1, tau_n: 1.0, tau_d: 1.25}
      - {name: conv1, type: conv2d, in_channels: 2, out_channels: 16, kernel_size: [3, 3],
         stride: [1, 1], padding: [1, 1], delays: false}
      - {name: block, type: sequential, layers: [...]}   # nested: children named block.<name>
      - {name: flat, type: flatten}
      - {name: fc1, type: linear, in_features: 2048, out_features: 512, delays: true}
      - {name: pool, type: sum_pool2d, kernel_size: [2, 2], stride: [2, 2]}

Every parameter is spelled out (no defaults), so a description means the same to every
version of the code that reads it; the one exception is ``delays`` of conv2d and linear
layers (per-synapse delays, whose values are a ``delay`` buffer of the state_dict), which came
later and is false when absent. Validation is strict (unknown keys, wrong types, an unknown
``type``, duplicate names are refused, each named by its dotted key). The layer types are the
modules of :mod:`snncompiler.nn`; their equations are in their docstrings
(:class:`~snncompiler.nn.CubaLIF`: the paper's Eq. 8).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

#: The description format this code reads and writes.
ARCHITECTURE_VERSION = 1

Positive = Annotated[int, Field(gt=0)]
NonNegative = Annotated[int, Field(ge=0)]
PositivePair = Annotated[list[Positive], Field(min_length=2, max_length=2)]
NonNegativePair = Annotated[list[NonNegative], Field(min_length=2, max_length=2)]
#: A torch child-module name: not empty, no dot (nesting is a ``sequential`` layer).
LayerName = Annotated[str, Field(min_length=1, pattern=r"^[^.]+$")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class Conv2dSpec(_Strict):
    """:class:`snncompiler.nn.Conv2d` (no bias): ``[T, B, C_in, H, W] -> [T, B, C_out, H', W']``,
    :math:`H' = \\lfloor (H + 2 p_h - k_h) / s_h \\rfloor + 1`."""

    name: LayerName
    type: Literal["conv2d"]
    in_channels: Positive
    out_channels: Positive
    kernel_size: PositivePair
    stride: PositivePair
    padding: NonNegativePair
    delays: bool = False


class LinearSpec(_Strict):
    """:class:`snncompiler.nn.Linear` (no bias): :math:`y = W x`, ``W`` of shape
    ``[out_features, in_features]``."""

    name: LayerName
    type: Literal["linear"]
    in_features: Positive
    out_features: Positive
    delays: bool = False


class AvgPool2dSpec(_Strict):
    """:class:`snncompiler.nn.AvgPool2d`: the mean of each ``kernel_size`` window (no padding)."""

    name: LayerName
    type: Literal["avg_pool2d"]
    kernel_size: PositivePair
    stride: PositivePair


class SumPool2dSpec(_Strict):
    """:class:`snncompiler.nn.SumPool2d`: the sum of each ``kernel_size`` window."""

    name: LayerName
    type: Literal["sum_pool2d"]
    kernel_size: PositivePair
    stride: PositivePair


class FlattenSpec(_Strict):
    """:class:`snncompiler.nn.Flatten`: ``[T, B, C, H, W] -> [T, B, C*H*W]``."""

    name: LayerName
    type: Literal["flatten"]


class CubaLIFSpec(_Strict):
    """:class:`snncompiler.nn.CubaLIF` (Eq. 8): :math:`C[t] = d_c C[t-1] + I[t-1]`,
    :math:`V[t] = d_v V[t-1] (1 - O[t-1]) + C[t] + b`, :math:`O[t] = V[t] > \\theta`;
    ``tau_n``, ``tau_d`` are the surrogate gradient's (Eq. 19)."""

    name: LayerName
    type: Literal["cuba_lif"]
    current_decay: Annotated[float, Field(ge=0, le=1)]
    voltage_decay: Annotated[float, Field(ge=0, le=1)]
    threshold: Annotated[float, Field(gt=0)]
    bias_shape: list[Positive] | None
    refractory_steps: Positive
    tau_n: Annotated[float, Field(gt=0)]
    tau_d: Annotated[float, Field(gt=0)]


def _unique_names(layers: list[Any]) -> None:
    seen: set[str] = set()
    for layer in layers:
        if layer.name in seen:
            raise ValueError(f"two layers are named {layer.name!r}; names must be unique")
        seen.add(layer.name)


class SequentialSpec(_Strict):
    """An ``nn.Sequential`` of ``layers``, applied in order."""

    name: LayerName
    type: Literal["sequential"]
    layers: Annotated[list[LayerSpec], Field(min_length=1)]

    @model_validator(mode="after")
    def _check_names(self) -> SequentialSpec:
        _unique_names(self.layers)
        return self


LayerSpec = Annotated[Union[Conv2dSpec, LinearSpec, AvgPool2dSpec, SumPool2dSpec, FlattenSpec,
                            CubaLIFSpec, SequentialSpec], Field(discriminator="type")]
SequentialSpec.model_rebuild()


class TimeSpec(_Strict):
    """The run the network was trained for: ``steps`` input steps of ``step_us`` each
    (the window is ``steps * step_us`` microseconds)."""

    steps: Positive
    step_us: Positive


class Architecture(_Strict):
    """A whole network: an ``nn.Sequential`` of ``layers`` on ``[T, B, *input_shape]``."""

    version: Literal[1]
    input_shape: Annotated[list[Positive], Field(min_length=1)]
    time: TimeSpec | None
    layers: Annotated[list[LayerSpec], Field(min_length=1)]

    @model_validator(mode="after")
    def _check_names(self) -> Architecture:
        _unique_names(self.layers)
        return self

    def to_data(self) -> dict[str, Any]:
        """The description as plain data (dicts, lists, str, int, float, None)."""
        return self.model_dump(mode="json")

    def describe(self) -> str:
        """One line: leaf module count, input shape and window."""
        n_layers = sum(1 for _ in iter_layers(self.layers))
        window = "" if self.time is None else f", window {self.time.steps} steps of {self.time.step_us} us"
        return f"{n_layers} modules, input {'x'.join(map(str, self.input_shape))}{window}"


def iter_layers(layers: list[Any], prefix: str = ""):
    """``(qualified_name, spec)`` of every leaf layer, nested ``sequential`` layers flattened."""
    for layer in layers:
        name = prefix + layer.name
        if isinstance(layer, SequentialSpec):
            yield from iter_layers(layer.layers, name + ".")
        else:
            yield name, layer

"""An :class:`~snncompiler.frontends.architecture.Architecture` to an ``nn.Sequential`` and back.

A registry keyed by Python types (``@layer_type(snn.Conv2d, Conv2dSpec)``) pairs each module
type of :mod:`snncompiler.nn` with its description: ``describe`` reads every parameter off a
module, ``build`` makes a fresh module (weights uninitialised in meaning: load a state_dict).
Lookup is by the module's exact type, since a subclass may compute something else.

:func:`describe_module` checks its own work: the network built back from the description,
given the module's state_dict, must compute exactly what the module computes, layer by layer
(on one seeded random input), or the module is refused, naming the first layer that differs.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import torch
from torch import nn

import snncompiler.nn as snn
from snncompiler.frontends.architecture import (
    ARCHITECTURE_VERSION, Architecture, AvgPool2dSpec, Conv2dSpec, CubaLIFSpec, FlattenSpec,
    LinearSpec, SequentialSpec, SumPool2dSpec, TimeSpec)
from snncompiler.errors import ModelFormatError

_DESCRIBE: dict[type[nn.Module], Callable] = {}
_BUILD: dict[type, Callable] = {}
#: Time steps and batch of the input :func:`describe_module` checks the rebuilt network on.
_CHECK_STEPS, _CHECK_BATCH = 3, 1


def layer_type(module_type: type[nn.Module], spec_type: type):
    """Register a class with static ``describe(name, module)`` and ``build(spec)``."""
    def register(cls):
        _DESCRIBE[module_type] = cls.describe
        _BUILD[spec_type] = cls.build
        return cls
    return register


def _pair(value) -> list[int]:
    return [int(value), int(value)] if isinstance(value, int) else [int(v) for v in value]


class _Unrepresentable(Exception):
    """A module of a registered type with a setting its description cannot hold."""


def _conv_padding(module: nn.Conv2d) -> list[int]:
    if module.padding == "valid":
        return [0, 0]
    if module.padding == "same" and all(k % 2 for k in module.kernel_size):
        return [k // 2 for k in module.kernel_size]
    if isinstance(module.padding, str):
        raise _Unrepresentable(f"padding={module.padding!r} with kernel {module.kernel_size} pads asymmetrically")
    return _pair(module.padding)


@layer_type(snn.Conv2d, Conv2dSpec)
class _Conv2d:
    @staticmethod
    def describe(name: str, module: snn.Conv2d) -> Conv2dSpec:
        return Conv2dSpec(name=name, type="conv2d", in_channels=module.in_channels,
                          out_channels=module.out_channels, kernel_size=_pair(module.kernel_size),
                          stride=_pair(module.stride), padding=_conv_padding(module),
                          delays=module.delay is not None)

    @staticmethod
    def build(spec: Conv2dSpec) -> snn.Conv2d:
        return snn.Conv2d(spec.in_channels, spec.out_channels, tuple(spec.kernel_size),
                          stride=tuple(spec.stride), padding=tuple(spec.padding), delays=spec.delays)


@layer_type(snn.Linear, LinearSpec)
class _Linear:
    @staticmethod
    def describe(name: str, module: snn.Linear) -> LinearSpec:
        return LinearSpec(name=name, type="linear", in_features=module.in_features,
                          out_features=module.out_features, delays=module.delay is not None)

    @staticmethod
    def build(spec: LinearSpec) -> snn.Linear:
        return snn.Linear(spec.in_features, spec.out_features, delays=spec.delays)


class _Pool:
    """Average and sum pooling: a window and a stride, every other setting at its default."""

    module_type: type[nn.Module]
    spec_type: type
    type_name: str

    @classmethod
    def describe(cls, name: str, module):
        if (module.ceil_mode or _pair(getattr(module, "padding", 0)) != [0, 0]
                or getattr(module, "divisor_override", None) is not None):
            raise _Unrepresentable("padding, ceil_mode and divisor_override must keep their defaults")
        stride = module.kernel_size if module.stride is None else module.stride
        return cls.spec_type(name=name, type=cls.type_name, kernel_size=_pair(module.kernel_size),
                             stride=_pair(stride))

    @classmethod
    def build(cls, spec):
        return cls.module_type(tuple(spec.kernel_size), stride=tuple(spec.stride))


@layer_type(snn.AvgPool2d, AvgPool2dSpec)
class _AvgPool2d(_Pool):
    module_type, spec_type, type_name = snn.AvgPool2d, AvgPool2dSpec, "avg_pool2d"


@layer_type(snn.SumPool2d, SumPool2dSpec)
class _SumPool2d(_Pool):
    module_type, spec_type, type_name = snn.SumPool2d, SumPool2dSpec, "sum_pool2d"


@layer_type(snn.Flatten, FlattenSpec)
class _Flatten:
    @staticmethod
    def describe(name: str, module: snn.Flatten) -> FlattenSpec:
        return FlattenSpec(name=name, type="flatten")

    @staticmethod
    def build(spec: FlattenSpec) -> snn.Flatten:
        return snn.Flatten()


@layer_type(snn.CubaLIF, CubaLIFSpec)
class _CubaLIF:
    @staticmethod
    def describe(name: str, module: snn.CubaLIF) -> CubaLIFSpec:
        if module.state_quantum is not None:
            raise _Unrepresentable("it runs in fixed-point mode (state_quantum set); describe the float model")
        bias_shape = None if module.bias is None else [int(s) for s in module.bias.shape]
        return CubaLIFSpec(name=name, type="cuba_lif", current_decay=module.current_decay,
                           voltage_decay=module.voltage_decay, threshold=module.threshold,
                           bias_shape=bias_shape, refractory_steps=module.refractory_steps,
                           tau_n=module.tau_n, tau_d=module.tau_d)

    @staticmethod
    def build(spec: CubaLIFSpec) -> snn.CubaLIF:
        return snn.CubaLIF(spec.current_decay, spec.voltage_decay, spec.threshold,
                           bias_shape=None if spec.bias_shape is None else tuple(spec.bias_shape),
                           refractory_steps=spec.refractory_steps, tau_n=spec.tau_n, tau_d=spec.tau_d)


@layer_type(nn.Sequential, SequentialSpec)
class _Sequential:
    @staticmethod
    def describe(name: str, module: nn.Sequential) -> SequentialSpec:
        return SequentialSpec(name=name, type="sequential", layers=_describe_children(module, name + "."))

    @staticmethod
    def build(spec: SequentialSpec) -> nn.Sequential:
        return build_layers(spec.layers)


def _describe_children(module: nn.Sequential, prefix: str = "") -> list:
    """Descriptions of ``module``'s children; every child that has none, in one error."""
    layers, problems = [], []
    for name, child in module.named_children():
        describe = _DESCRIBE.get(type(child))
        label = f"{prefix}{name} ({type(child).__module__}.{type(child).__qualname__})"
        if describe is None:
            problems.append(f"{label}: no declarative layer type; use the modules of snncompiler.nn "
                            "(Conv2d, Linear, AvgPool2d, SumPool2d, Flatten, CubaLIF) in nn.Sequential")
            continue
        try:
            layers.append(describe(name, child))
        except _Unrepresentable as exc:
            problems.append(f"{label}: {exc}")
        except ModelFormatError as exc:
            problems.extend(exc.problems)
    if problems:
        raise ModelFormatError("the model cannot be described as plain data", problems)
    return layers


def build_layers(layers: list) -> nn.Sequential:
    """A fresh ``nn.Sequential`` of the described layers, children named as described."""
    return nn.Sequential(OrderedDict((spec.name, _BUILD[type(spec)](spec)) for spec in layers))


def build_module(architecture: Architecture) -> nn.Sequential:
    """The network an architecture describes, freshly initialised (load its state_dict)."""
    return build_layers(architecture.layers)


def _first_difference(original: nn.Sequential, rebuilt: nn.Sequential, x: torch.Tensor,
                      prefix: str = "") -> str | None:
    """Qualified name of the first child whose output differs between the two networks."""
    for (name, a), b in zip(original.named_children(), rebuilt.children(), strict=True):
        if isinstance(a, nn.Sequential):
            inner = _first_difference(a, b, x, f"{prefix}{name}.")
            if inner is not None:
                return inner
        y_a, y_b = a(x), b(x)
        if y_a.shape != y_b.shape or not torch.equal(y_a, y_b):
            return prefix + name
        x = y_a
    return None


def describe_module(module: nn.Module, input_shape: tuple[int, ...],
                    time: TimeSpec | None = None) -> Architecture:
    """The :class:`Architecture` of an ``nn.Sequential`` of :mod:`snncompiler.nn` modules.

    Raises
    ------
    ModelFormatError
        The module is not an ``nn.Sequential``, holds modules without a description (all
        listed), or the network built back from the description computes something else.
    """
    if type(module) is not nn.Sequential:
        raise ModelFormatError(f"a {type(module).__qualname__} cannot be described as plain data",
                               ["build the network as an nn.Sequential of snncompiler.nn modules"])
    architecture = Architecture(version=ARCHITECTURE_VERSION, input_shape=[int(s) for s in input_shape],
                                time=time, layers=_describe_children(module))
    rebuilt = build_module(architecture)
    try:
        rebuilt.load_state_dict(module.state_dict(), strict=True)
    except RuntimeError as exc:  # a parameter or buffer the description does not make
        raise ModelFormatError("the model holds state its plain-data description does not",
                               [str(exc).splitlines()[0]]) from None
    generator = torch.Generator().manual_seed(0)
    x = torch.rand((_CHECK_STEPS, _CHECK_BATCH, *input_shape), generator=generator)
    was_training = module.training
    with torch.no_grad():
        differs = _first_difference(module.eval(), rebuilt.eval(), x)
    module.train(was_training)
    if differs is not None:
        raise ModelFormatError("the model computes something its plain-data description does not",
                               [f"layer {differs}: outputs differ (a setting the description cannot "
                                "hold?); save a torch.export archive instead"])
    return architecture

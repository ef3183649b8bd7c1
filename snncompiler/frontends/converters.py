"""Torch modules to IR nodes: a registry keyed by Python types (``@converts(nn.Conv2d)``).

A converter takes the module and returns an IR node, or :data:`SKIP` for a module that is the
identity at inference (``nn.Identity``, dropout in eval mode). What has no Loihi mapping raises
:class:`Rejected` with the reason and the fix; the tracer collects every rejection into one
:class:`~snncompiler.errors.UnsupportedLayerError`.

Lookup walks the module type's MRO, so subclasses (``snncompiler.nn.Conv2d`` is a
``torch.nn.Conv2d``) use their base's converter unless they register their own.

Mappings (all on time-major ``[T, B, ...]`` tensors; the IR holds per-sample shapes):

* ``nn.Conv2d`` -> :class:`ir.Conv2d` (stride, integer or ``'valid'``/``'same'`` padding);
  dilation, groups, a non-``'zeros'`` padding mode and a bias are rejected.
* ``nn.Linear`` -> :class:`ir.Linear`; a bias is rejected.
* ``nn.AvgPool2d`` -> :class:`ir.AvgPool2d` (padding 0, ``ceil_mode=False``, no divisor override).
* ``nn.LPPool2d`` with ``norm_type=1`` -> :class:`ir.SumPool2d`: torch computes
  :math:`(\\sum x^p)^{1/p}`, which for :math:`p = 1` is the plain window sum.
* ``nn.Flatten`` with ``start_dim=2, end_dim=-1`` -> :class:`ir.Flatten`.
* ``snncompiler.nn.CubaLIF`` -> :class:`ir.CubaLIF`.
* ``snncompiler.nn.Conv2d`` / ``Linear`` built with ``delays=True``: as their torch base, with
  the ``delay`` buffer as the node's per-synapse delays (integers; range-checked by the
  quantize stage against the target).

Weights become float64 numpy arrays (copies: the graph never aliases the module).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from snncompiler import nn as snn
from snncompiler.ir import graph as ir
from snncompiler.nn import CubaLIF

BIAS_FIX = ("build it with bias=False and give the bias to snncompiler.nn.CubaLIF(bias_shape=...), "
            "since Loihi adds bias to the voltage")
FLATTEN_FIX = ("flatten everything after the time and batch dims: nn.Flatten(start_dim=2) "
               "or snncompiler.nn.Flatten() on [T, B, C, H, W]")


class Rejected(Exception):
    """A module that has no Loihi mapping: ``reason`` says why, ``fix`` what to do."""

    def __init__(self, reason: str, fix: str = "") -> None:
        super().__init__(reason)
        self.reason, self.fix = reason, fix

    def describe(self) -> str:
        return f"{self.reason}; fix: {self.fix}" if self.fix else self.reason


class _Skip:
    """Marker returned by converters of modules that are the identity at inference."""

    def __repr__(self) -> str:
        return "SKIP"


SKIP = _Skip()
Converter = Callable[[nn.Module], "ir.Node | _Skip"]
_CONVERTERS: dict[type, Converter] = {}


def converts(*types: type) -> Callable[[Converter], Converter]:
    """Register the decorated function as the converter of ``types`` (and their subclasses)."""
    def register(fn: Converter) -> Converter:
        for t in types:
            _CONVERTERS[t] = fn
        return fn
    return register


def find_converter(module: nn.Module) -> Converter | None:
    """The converter registered for the closest type in ``type(module).__mro__``, if any."""
    for t in type(module).__mro__:
        if t in _CONVERTERS:
            return _CONVERTERS[t]
    return None


def type_name(obj: object) -> str:
    """``module.QualName`` of an object's type, as reports print it."""
    t = type(obj)
    return f"{t.__module__}.{t.__qualname__}"


def to_numpy(tensor: torch.Tensor) -> np.ndarray:
    """A float64 copy of a tensor's values."""
    return tensor.detach().cpu().to(torch.float64).numpy().copy()


def _pair(value) -> tuple[int, int]:
    return (int(value), int(value)) if isinstance(value, int) else tuple(int(v) for v in value)


def _conv_padding(module: nn.Conv2d) -> tuple[int, int]:
    """Integer padding; ``'same'`` needs an odd kernel (symmetric padding on Loihi)."""
    if module.padding == "valid":
        return (0, 0)
    if module.padding == "same":
        kh, kw = module.kernel_size
        if kh % 2 == 0 or kw % 2 == 0:
            raise Rejected(f"padding='same' with the even kernel {module.kernel_size} pads asymmetrically",
                           "use an odd kernel or integer padding")
        return (kh // 2, kw // 2)
    return _pair(module.padding)


@converts(nn.Conv2d)
def convert_conv2d(module: nn.Conv2d) -> ir.Conv2d:
    problems = []
    if _pair(module.dilation) != (1, 1):
        problems.append(Rejected(f"dilation={module.dilation} is not supported", "use dilation=1"))
    if module.groups != 1:
        problems.append(Rejected(f"groups={module.groups} is not supported", "use groups=1"))
    if module.padding_mode != "zeros":
        problems.append(Rejected(f"padding_mode={module.padding_mode!r} is not supported",
                                 "use padding_mode='zeros'"))
    if module.bias is not None:
        problems.append(Rejected("a synapse bias is not supported", BIAS_FIX))
    if problems:
        raise Rejected("; ".join(p.describe() for p in problems))
    return ir.Conv2d(weight=to_numpy(module.weight), stride=_pair(module.stride),
                     padding=_conv_padding(module))


@converts(nn.Linear)
def convert_linear(module: nn.Linear) -> ir.Linear:
    if module.bias is not None:
        raise Rejected("a synapse bias is not supported", BIAS_FIX)
    return ir.Linear(weight=to_numpy(module.weight))


@converts(snn.Conv2d, snn.Linear)
def convert_delayed(module: snn.Conv2d | snn.Linear) -> ir.Conv2d | ir.Linear:
    base = convert_conv2d(module) if isinstance(module, nn.Conv2d) else convert_linear(module)
    if module.delay is None:
        return base
    delay = module.delay.detach().cpu()
    if delay.is_floating_point() or delay.is_complex() or delay.shape != module.weight.shape:
        raise Rejected(f"the delay buffer ({delay.dtype}, shape {tuple(delay.shape)}) must hold one "
                       f"integer per weight (shape {tuple(module.weight.shape)})",
                       "set it with layer.delay.copy_(...) from an integer tensor")
    return replace(base, delay=delay.to(torch.int64).numpy().copy())


def _pool_window(module) -> tuple[tuple[int, int], tuple[int, int]]:
    kernel = _pair(module.kernel_size)
    stride = kernel if module.stride is None else _pair(module.stride)
    return kernel, stride


@converts(nn.AvgPool2d)
def convert_avg_pool2d(module: nn.AvgPool2d) -> ir.AvgPool2d:
    problems = []
    if _pair(module.padding) != (0, 0):
        problems.append(f"padding={module.padding} (must be 0)")
    if module.ceil_mode:
        problems.append("ceil_mode=True (must be False)")
    if module.divisor_override is not None:
        problems.append(f"divisor_override={module.divisor_override} (must be None)")
    if problems:
        raise Rejected("pooling windows must lie inside the input with weight 1/k^2: "
                       + ", ".join(problems), "use AvgPool2d(k, stride) with the defaults")
    kernel, stride = _pool_window(module)
    return ir.AvgPool2d(kernel=kernel, stride=stride)


@converts(nn.LPPool2d)
def convert_sum_pool2d(module: nn.LPPool2d) -> ir.SumPool2d:
    if float(module.norm_type) != 1.0:
        raise Rejected(f"LPPool2d with norm_type={module.norm_type} is not linear",
                       "use norm_type=1 (sum pooling) or AvgPool2d")
    if module.ceil_mode:
        raise Rejected("ceil_mode=True is not supported", "use ceil_mode=False")
    kernel, stride = _pool_window(module)
    return ir.SumPool2d(kernel=kernel, stride=stride)


@converts(nn.Flatten)
def convert_flatten(module: nn.Flatten) -> ir.Flatten:
    if module.start_dim != 2 or module.end_dim != -1:
        raise Rejected(f"Flatten(start_dim={module.start_dim}, end_dim={module.end_dim}) does not "
                       "keep [T, B] and flatten the rest", FLATTEN_FIX)
    return ir.Flatten()


@converts(CubaLIF)
def convert_cuba_lif(module: CubaLIF) -> ir.CubaLIF:
    bias = 0.0 if module.bias is None else to_numpy(module.bias)
    return ir.CubaLIF(current_decay=module.current_decay, voltage_decay=module.voltage_decay,
                      threshold=module.threshold, bias=bias, refractory_steps=module.refractory_steps)


@converts(nn.Identity)
def convert_identity(module: nn.Module) -> _Skip:
    return SKIP


@converts(nn.Dropout, nn.Dropout1d, nn.Dropout2d, nn.Dropout3d, nn.AlphaDropout)
def convert_dropout(module: nn.Module) -> _Skip:
    if module.training:
        raise Rejected("dropout in training mode is random", "call model.eval() before compiling")
    return SKIP

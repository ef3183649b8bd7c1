"""Synapse layers applied independently at every time step of a ``[T, B, ...]`` tensor.

They are the torch layers themselves (subclasses), so a state_dict is the plain torch one and
the frontend's converters, keyed by the torch types, take them as they are. Loihi adds bias at
the neuron, not the synapse, so Conv2d and Linear are built without bias: give the bias to
:class:`~snncompiler.nn.CubaLIF` (``bias_shape``) instead.

Synaptic delays (Loihi 1: 0..62 steps per synapse): Conv2d and Linear built with
``delays=True`` hold an integer buffer ``delay`` of the weight's shape (zeros until set; it is
part of the state_dict), and the term of weight ``W[k]`` arrives ``delay[k]`` steps late
(:func:`delayed`). The delays are not learned: set them (``layer.delay.copy_(...)``).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn
from torch.nn import functional


def _per_step(module_forward, x: torch.Tensor) -> torch.Tensor:
    """Fold time into batch, apply, unfold: ``[T, B, ...] -> [T, B, ...']``."""
    steps, batch = x.shape[:2]
    y = module_forward(x.reshape(steps * batch, *x.shape[2:]))
    return y.reshape(steps, batch, *y.shape[1:])


def delayed(synapse: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], x: torch.Tensor,
            weight: torch.Tensor, delay: torch.Tensor) -> torch.Tensor:
    r"""A linear synapse map on time-major ``x`` ``[T, B, ...]`` whose weight ``W[k]`` delivers
    ``delay[k]`` steps late:

    .. math:: y[t] = \sum_d f\big(x[t - d];\ W \odot [D = d]\big), \qquad x[t < 0] = 0

    with ``f(x, W) = synapse(x, W)`` applied per step. One call of ``synapse`` per distinct delay.
    """
    steps, batch = x.shape[:2]
    flat = x.reshape(steps * batch, *x.shape[2:])
    out = None
    for d in torch.unique(delay).tolist():
        part = synapse(flat, weight * (delay == d))
        part = part.reshape(steps, batch, *part.shape[1:])
        if d:
            part = torch.cat([torch.zeros_like(part[:d]), part[:-d]]) if d < steps else torch.zeros_like(part)
        out = part if out is None else out + part
    return out


class Conv2d(nn.Conv2d):
    """:class:`torch.nn.Conv2d` (no bias) on time-major input; ``delays=True``: per-synapse
    delays (module docstring)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size, stride=1, padding=0,
                 delays: bool = False) -> None:
        super().__init__(in_channels, out_channels, kernel_size, stride=stride, padding=padding, bias=False)
        self.register_buffer("delay", torch.zeros_like(self.weight, dtype=torch.int64) if delays else None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.delay is None:
            return _per_step(super().forward, x)
        return delayed(lambda z, w: self._conv_forward(z, w, None), x, self.weight, self.delay)


class Linear(nn.Linear):
    """:class:`torch.nn.Linear` (no bias) on time-major input; ``delays=True``: per-synapse
    delays (module docstring)."""

    def __init__(self, in_features: int, out_features: int, delays: bool = False) -> None:
        super().__init__(in_features, out_features, bias=False)
        self.register_buffer("delay", torch.zeros_like(self.weight, dtype=torch.int64) if delays else None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.delay is None:
            return _per_step(super().forward, x)
        return delayed(functional.linear, x, self.weight, self.delay)


class AvgPool2d(nn.AvgPool2d):
    """:class:`torch.nn.AvgPool2d` on time-major input (on the chip: uniform weights 1/k^2)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _per_step(super().forward, x)


class Flatten(nn.Flatten):
    """Flatten all but the time and batch dimensions: ``[T, B, C, H, W] -> [T, B, C*H*W]``."""

    def __init__(self) -> None:
        super().__init__(start_dim=2)


class SumPool2d(nn.LPPool2d):
    """Sum pooling on time-major input: :class:`torch.nn.LPPool2d` with ``norm_type=1``
    (on the chip: uniform weights 1). Spikes are non-negative, so the 1-norm is the sum."""

    def __init__(self, kernel_size, stride=None) -> None:
        super().__init__(1, kernel_size, stride=stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _per_step(super().forward, x)

r"""Direction-selective start for DodgeNet's first convolution (Barlow-Levick detectors).

In the ``crossing`` scene an object is brighter or darker than the background with equal
odds, so neither where its events are nor their polarity layout tells its direction; only
the *order* in which neighbouring pixels fire does. From a random start, gradient descent
on Eq. 9 does not find that: the network settles where both output channels fire alike
(the loss' symmetric point, e.g. 15 and 15 spikes against 25/5 at W = 30) and stays there.

The dual-state LIF can compute the order by itself (Barlow & Levick's null-direction
inhibition): a kernel that excites from one side and inhibits from the other,

.. math:: K_{\rightarrow}[c, r, 0] = +b, \qquad K_{\rightarrow}[c, r, k-1] = -a,

for both polarity channels ``c`` and a kernel row ``r``, and its mirror
:math:`K_{\leftarrow}`. An object moving right crosses the excitatory column first: the
neuron fires before the inhibition arrives. Moving left, the inhibitory column comes first;
the voltage (decay 0.96875 per step, about 32 ms) is still pushed down when the excitation
follows, so the neuron stays silent. A pair of such opponent channels on the pooled input
alone decides 81% (W = 50) and 91% (W = 100) of the crossing balls, untrained.

:func:`initialise_motion` gives each pair of output channels ``(2j, 2j + 1)`` of the first
convolution such an opponent pair (rows and gains cycling through :data:`DETECTORS`) on top
of a ``noise``-scaled copy of its random initialisation; training then adapts everything.
The other layers keep their random start.

**What it buys, measured** (crossing data, 400 training and 400 test windows of indoor
balls, a logistic regression on each layer's per-channel spike totals of the untrained
network): conv1 decides 77% (W = 50) and 87% (W = 100) of the test windows from this start,
74% and 81.5% from the random one. The fixed average pools lose much of it on the way up
(W = 50, this start: pool2 68%, conv2 67.5%, pool3 64%; fc1's 512 counts 54%). In runs of
up to 20 epochs on 800-4,000 samples, training from either start ended at 45-60% validation
accuracy (models/dodgenet_training.md). So it is an option (``snnc train --init motion``),
not the default.
"""

from __future__ import annotations

import torch
from torch import nn

from snncompiler.errors import ConfigError

#: Per opponent pair: (kernel rows, excitatory gain b, inhibitory gain a); pairs cycle
#: through this list.
DETECTORS = (((1,), 1.0, 2.0), ((0,), 1.0, 2.0), ((2,), 1.0, 2.0),
             ((1,), 0.5, 1.0), ((0,), 0.5, 1.0), ((2,), 0.5, 1.0),
             ((0, 1, 2), 0.35, 0.7), ((0, 1, 2), 0.7, 1.4))

#: Training start of the spiking schemes: ``random`` (torch's) or ``motion`` (this module).
INITS = ("random", "motion")


def check_init(init: str) -> str:
    """``init`` if it is one of :data:`INITS`, else a :class:`ConfigError`."""
    if init not in INITS:
        raise ConfigError(f"unknown start {init!r}", [f"the starts are: {', '.join(INITS)}"])
    return init


def first_convolution(model: nn.Module) -> nn.Conv2d:
    """The model's first :class:`torch.nn.Conv2d`."""
    for module in model.modules():
        if isinstance(module, nn.Conv2d):
            return module
    raise ConfigError("the network has no convolution to start as motion detectors",
                      ["train it with --init random"])


def motion_kernels(out_channels: int, in_channels: int, kernel: tuple[int, int]) -> torch.Tensor:
    """The opponent kernels ``[out, in, kh, kw]`` of the module docstring (an odd last
    channel, if any, stays zero)."""
    kh, kw = kernel
    if kw < 2:
        raise ConfigError(f"a {kh}x{kw} kernel has no two columns to compare",
                          ["train it with --init random"])
    weights = torch.zeros(out_channels, in_channels, kh, kw)
    for pair in range(out_channels // 2):
        rows, excite, inhibit = DETECTORS[pair % len(DETECTORS)]
        rows = [r for r in rows if r < kh] or [kh // 2]
        for channel, (first, last) in ((2 * pair, (0, kw - 1)), (2 * pair + 1, (kw - 1, 0))):
            weights[channel, :, rows, first] = excite
            weights[channel, :, rows, last] = -inhibit
    return weights


def initialise_motion(model: nn.Module, noise: float = 0.25) -> nn.Module:
    """Start ``model``'s first convolution as opponent motion detectors (module docstring):
    :math:`W \\leftarrow K + \\text{noise} \\cdot W_{random}`; returns ``model``."""
    conv = first_convolution(model)
    with torch.no_grad():
        kernels = motion_kernels(conv.out_channels, conv.in_channels // conv.groups,
                                 conv.kernel_size)
        conv.weight.copy_(kernels + noise * conv.weight)
    return model

r"""Direction-selective start for DodgeNet: a hand-built motion pathway through every layer.

In the ``crossing`` scene an object is brighter or darker than the background with equal
odds, so neither where its events are nor their polarity layout tells its direction; only
the *order* in which neighbouring pixels fire does. From a random start, gradient descent
on Eq. 9 does not find that (``models/dodgenet_training.md``: up to 20 epochs, 45-60%).
This module sets all four synapse layers of a DodgeNet-shaped network (conv, conv, linear,
linear; the average pools are fixed) so that the network computes the direction itself:

1. **Opponent motion detectors** (first convolution, Barlow & Levick's null-direction
   inhibition). A kernel that excites at its centre column ``c`` and inhibits from the
   column to its right, on every row and both polarity channels,

   .. math:: K_{\rightarrow}[:, :, c] = +g_1 b, \qquad K_{\rightarrow}[:, :, c + 1] = -g_1 a,

   is channel ``2j`` of pair ``j``; its mirror :math:`K_{\leftarrow}` (inhibition from the
   left) is channel ``2j + 1``; the pairs cycle through the gains :data:`DETECTORS`. An
   object moving right reaches the centre first: the neuron fires before the inhibition
   arrives. Moving left, the inhibitory column comes first; the voltage (decay 0.96875 per
   step, about 32 ms) is still pushed down when the excitation follows, so the neuron stays
   silent. Neighbouring columns of the pooled map are 4 pixels apart, which a slow ball
   (1-3 px in 30 ms) crosses within the voltage's memory; the outer columns, 8 px apart,
   were measured worse (W = 100: 90.8% against 94.4% of the windows below). With
   ``snnc train --detector-lags D1,...,D8`` (:func:`delay_detectors`) pair ``j``'s inhibition
   arrives :math:`D_j` steps late through Loihi's synaptic delays, so the detector compares
   the centre now with its neighbour :math:`D_j` steps ago and slow motion, which crosses a
   column in more steps than the voltage remembers, is still told apart.
2. **Opponent stage** (second convolution): channel ``c`` of the first half is pair
   ``j = c mod P``'s rightward detector minus its leftward one over the whole 3x3
   neighbourhood, :math:`W_2[c, 2j, :, :] = +g_2,\; W_2[c, 2j+1, :, :] = -g_2`; the second
   half is the mirror (leftward minus rightward). Subtracting before the next pool keeps
   the difference that the pool's threshold would otherwise flatten.
3. **Global sums** (first linear layer): neuron ``n`` sums channel ``n mod C_2`` of the
   second convolution over every position, in the channel-major order of ``Flatten``.
   The ``k``-th of the K neurons that read one channel has the weight
   :math:`g_3 \cdot 2^{-1 + 2k / (K - 1)}`: a ladder of thresholds, so that weak motion
   still passes the high-gain neurons and strong motion still grades the low-gain ones.
4. **Readout** (last linear layer): output 0 (the object comes from the left, i.e. moves
   left to right) takes :math:`+g_4` from the neurons that sum a rightward channel and
   :math:`-g_4` from the leftward ones; output 1 the mirror.

The gains :data:`GAINS` keep every layer below saturation: a layer that fires at every step
where it is active passes the same count for weak and strong motion, and the difference is
lost (measured: with :math:`g_2 = 0.6` the second pool decides 75.5% of the windows below,
with 0.05 86%). They were set by hand at W = 100; :mod:`snncompiler.dodging.motion_fit`
fits them to a window on training samples (``snnc train --init motion --fit-gains N``), which
the shipped weights use.

**What it reaches, untrained** (float model; the training balls of the crossing data,
``models/dodgenet_training.md`` has the runs): see there for the per-layer shares and
the end-to-end success rates at W = 30, 50 and 100. The first layer's detectors set the
ceiling: a delay-and-compare (Reichardt) correlation of the first pool's spikes,
:math:`\sum a[t, x]\, a[t + d, x + 1] - a[t, x + 1]\, a[t + d, x]` over lags d = 1..16,
decides 96.4% of the W = 100 windows.
"""

from __future__ import annotations

import torch
from torch import nn

from snncompiler import nn as snn
from snncompiler.errors import ConfigError

#: Per opponent pair: (excitatory gain b, inhibitory gain a); pairs cycle through this list.
DETECTORS = ((0.5, 1.0), (0.7, 1.4), (1.0, 2.0), (1.4, 2.8))

#: :math:`(g_1, g_2, g_3, g_4)` of the module docstring.
GAINS = (0.25, 0.05, 0.04, 0.3)

#: The global sums' ladder spans gains :math:`g_3 2^{-L} .. g_3 2^{+L}` (step 3).
LADDER_OCTAVES = 1.0

#: Delays (steps) of each opponent pair's inhibition that ``--detector-lags`` takes by default
#: (the twelfth session's: ``models/dodgenet_training.md``).
DETECTOR_LAGS = (0, 2, 4, 8, 12, 16, 24, 32)

#: Training start of the spiking schemes: ``random`` (torch's) or ``motion`` (this module).
INITS = ("random", "motion")


def check_init(init: str) -> str:
    """``init`` if it is one of :data:`INITS`, else a :class:`ConfigError`."""
    if init not in INITS:
        raise ConfigError(f"unknown start {init!r}", [f"the starts are: {', '.join(INITS)}"])
    return init


def synapse_layers(model: nn.Module) -> tuple[nn.Conv2d, nn.Conv2d, nn.Linear, nn.Linear]:
    """The model's two convolutions and its first and last linear layers, in order; a
    :class:`ConfigError` unless it has that shape (as DodgeNet has)."""
    convs = [m for m in model.modules() if isinstance(m, nn.Conv2d)]
    linears = [m for m in model.modules() if isinstance(m, nn.Linear)]
    if len(convs) != 2 or len(linears) != 2:
        raise ConfigError(f"the motion start needs two convolutions and two linear layers "
                          f"(DodgeNet's shape); this network has {len(convs)} and {len(linears)}",
                          ["train it with --init random"])
    return convs[0], convs[1], linears[0], linears[1]


def motion_kernels(out_channels: int, in_channels: int, kernel: tuple[int, int]) -> torch.Tensor:
    """The opponent kernels ``[out, in, kh, kw]`` of step 1 at :math:`g_1 = 1` (an odd last
    channel, if any, stays zero)."""
    kh, kw = kernel
    if kw < 3:
        raise ConfigError(f"a {kh}x{kw} kernel has no centre column with a neighbour on "
                          f"either side", ["train it with --init random"])
    centre = (kw - 1) // 2
    weights = torch.zeros(out_channels, in_channels, kh, kw)
    for pair in range(out_channels // 2):
        excite, inhibit = DETECTORS[pair % len(DETECTORS)]
        weights[2 * pair, :, :, centre] = excite
        weights[2 * pair, :, :, centre + 1] = -inhibit
        weights[2 * pair + 1] = weights[2 * pair].flip(-1)
    return weights


def detector_delays(lags: tuple[int, ...], out_channels: int, in_channels: int,
                    kernel: tuple[int, int]) -> torch.Tensor:
    r"""Synaptic delays ``[out, in, kh, kw]`` (int64) for step 1's kernels: pair ``j``'s
    inhibition, the column beside the centre of its rightward detector and the mirror column
    of its leftward one, arrives ``lags[j]`` steps late; the excitation at once. With a lag
    the detector compares the centre *now* with its neighbour :math:`d_j` steps ago, a
    delay-and-compare correlation like Reichardt's (the twelfth session's experiment)."""
    pairs = out_channels // 2
    if len(lags) != pairs or any(int(lag) != lag or lag < 0 for lag in lags):
        raise ConfigError(f"the detector lags {list(lags)} must be {pairs} whole numbers of steps "
                          f">= 0, one per opponent pair of the {out_channels} detectors",
                          [f"give {pairs} comma-separated lags, e.g. "
                           f"{','.join(map(str, DETECTOR_LAGS[:pairs]))}"])
    kh, kw = kernel
    centre = (kw - 1) // 2
    delay = torch.zeros(out_channels, in_channels, kh, kw, dtype=torch.int64)
    for pair, lag in enumerate(lags):
        delay[2 * pair, :, :, centre + 1] = int(lag)
        delay[2 * pair + 1] = delay[2 * pair].flip(-1)
    return delay


def delay_detectors(model: nn.Module, lags: tuple[int, ...]) -> nn.Module:
    """Replace ``model``'s first convolution by a :class:`snncompiler.nn.Conv2d` with
    synaptic delays, its weights and geometry kept, its delays :func:`detector_delays`;
    returns ``model``."""
    conv1 = synapse_layers(model)[0]
    name = next(n for n, m in model.named_modules() if m is conv1)
    delayed = snn.Conv2d(conv1.in_channels, conv1.out_channels, conv1.kernel_size,
                         stride=conv1.stride, padding=conv1.padding, delays=True)
    with torch.no_grad():
        delayed.weight.copy_(conv1.weight)
        delayed.delay.copy_(detector_delays(tuple(lags), conv1.out_channels,
                                            conv1.in_channels // conv1.groups, conv1.kernel_size))
    parent, _, leaf = name.rpartition(".")
    setattr(model.get_submodule(parent) if parent else model, leaf, delayed)
    return model


def opponent_kernels(out_channels: int, in_channels: int, kernel: tuple[int, int]) -> torch.Tensor:
    """Step 2's weights ``[out, in, kh, kw]`` at gain 1: rightward minus leftward detectors
    in the first half of the outputs, the mirror in the second."""
    if out_channels % 2 or in_channels % 2 or in_channels < 2:
        raise ConfigError(f"the opponent stage needs even channel counts (got {in_channels} -> "
                          f"{out_channels})", ["train it with --init random"])
    weights = torch.zeros(out_channels, in_channels, *kernel)
    half, pairs = out_channels // 2, in_channels // 2
    for channel in range(out_channels):
        pair, sign = channel % pairs, (1.0 if channel < half else -1.0)
        weights[channel, 2 * pair] = sign
        weights[channel, 2 * pair + 1] = -sign
    return weights


def channel_sums(out_features: int, in_features: int, channels: int,
                 octaves: float = LADDER_OCTAVES) -> torch.Tensor:
    """Step 3's weights ``[out, in]`` at :math:`g_3 = 1`: neuron ``n`` sums channel
    ``n mod channels`` of a channel-major flattened map, with its rung of the ladder."""
    if in_features % channels:
        raise ConfigError(f"{in_features} inputs are not a whole map of {channels} channels",
                          ["train it with --init random"])
    neuron = torch.arange(out_features)
    copies = -(-out_features // channels)
    rung = (neuron // channels).float() / max(copies - 1, 1)
    weights = torch.zeros(out_features, channels, in_features // channels)
    weights[neuron, neuron % channels] = (2.0 ** (octaves * (2 * rung - 1)))[:, None]
    return weights.reshape(out_features, in_features)


def direction_readout(out_features: int, in_features: int, channels: int) -> torch.Tensor:
    """Step 4's weights ``[out, in]`` at gain 1: output 0 for the rightward sums, output 1
    for the leftward ones."""
    if out_features != 2:
        raise ConfigError(f"the readout needs two outputs (from left, from right), not "
                          f"{out_features}", ["train it with --init random"])
    rightward = (torch.arange(in_features) % channels) < channels // 2
    sign = torch.where(rightward, 1.0, -1.0)
    return torch.stack([sign, -sign])


def unit_weights(model: nn.Module, layer: int) -> torch.Tensor:
    """The weights of synapse layer ``layer`` (0-3: steps 1-4 of the module docstring) of
    the motion pathway at gain 1."""
    conv1, conv2, fc1, fc2 = synapse_layers(model)
    if layer == 0:
        return motion_kernels(conv1.out_channels, conv1.in_channels // conv1.groups, conv1.kernel_size)
    if layer == 1:
        return opponent_kernels(conv2.out_channels, conv2.in_channels // conv2.groups, conv2.kernel_size)
    if layer == 2:
        return channel_sums(fc1.out_features, fc1.in_features, conv2.out_channels)
    return direction_readout(fc2.out_features, fc2.in_features, conv2.out_channels)


def set_layer_gain(model: nn.Module, layer: int, gain: float) -> None:
    """Set synapse layer ``layer`` of ``model`` to the motion pathway's weights at ``gain``."""
    weight = unit_weights(model, layer)
    with torch.no_grad():
        synapse_layers(model)[layer].weight.copy_(gain * weight)


def initialise_motion(model: nn.Module, gains: tuple[float, float, float, float] = GAINS) -> nn.Module:
    """Set ``model``'s synapse layers to the motion pathway of the module docstring (every
    weight replaced; ``torch``'s random start is not kept); returns ``model``."""
    for layer, gain in enumerate(gains):
        set_layer_gain(model, layer, gain)
    return model

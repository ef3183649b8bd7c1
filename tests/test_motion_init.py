"""The motion pathway start of the spiking schemes (dodging/motion_init.py)."""

from __future__ import annotations

from collections import OrderedDict

import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from snncompiler.dodging.dataset import synthesize_set
from snncompiler.dodging.motion_init import (GAINS, INITS, channel_sums, direction_readout,
                                             initialise_motion, motion_kernels, opponent_kernels,
                                             synapse_layers)
from snncompiler.dodging.train import accuracy, output_counts
from snncompiler.errors import ConfigError


def test_opponent_channels_are_mirror_images():
    kernels = motion_kernels(16, 2, (3, 3))
    assert torch.equal(kernels[1::2], kernels[0::2].flip(-1))
    # rightward detectors: excite at the centre column, inhibit from the right one
    assert torch.all(kernels[0::2, :, :, 1] > 0) and torch.all(kernels[0::2, :, :, 2] < 0)
    assert torch.all(kernels[0::2, :, :, 0] == 0)
    assert torch.all(-kernels[0::2, :, :, 2] == 2 * kernels[0::2, :, :, 1])


def _moving_bar(steps_per_px: int, rightward: bool, width: int = 12) -> torch.Tensor:
    """ON spikes ``[T, 1, 2, 5, width]`` of a vertical bar crossing the view one column every
    ``steps_per_px`` steps (an edge as the event camera sees it)."""
    columns = range(width) if rightward else range(width - 1, -1, -1)
    frames = []
    for column in columns:
        for _ in range(steps_per_px):
            frame = torch.zeros(1, 2, 5, width)
            frame[0, 0, :, column] = 1.0
            frames.append(frame)
    return torch.stack(frames + [torch.zeros(1, 2, 5, width)] * 8)


@pytest.mark.parametrize("steps_per_px", [3, 6, 10])
def test_each_channel_of_a_pair_fires_more_for_its_direction(steps_per_px):
    """On the first pool's 32 x 32 map a column is 4 pixels: the fastest crossing balls
    (about 0.4 px/ms) take about 10 steps a column, the slow ones over 40."""
    conv = snn.Conv2d(2, 2, 3, padding=1)
    with torch.no_grad():
        conv.weight.copy_(GAINS[0] * motion_kernels(2, 2, (3, 3)))
    net = nn.Sequential(OrderedDict([("conv", conv), ("lif", snn.CubaLIF())]))
    with torch.no_grad():
        right = net(_moving_bar(steps_per_px, True)).sum(dim=(0, 1, 3, 4))
        left = net(_moving_bar(steps_per_px, False)).sum(dim=(0, 1, 3, 4))
    # channel 0 prefers rightward motion, channel 1 leftward
    assert right[0] > 2 * right[1] and left[1] > 2 * left[0]
    assert torch.equal(right, left.flip(0))


def test_the_later_stages_compare_the_directions():
    stage = opponent_kernels(4, 4, (3, 3))  # pairs (0, 1), (2, 3)
    assert stage[0, 0].eq(1).all() and stage[0, 1].eq(-1).all() and stage[0, 2:].eq(0).all()
    assert torch.equal(stage[2:], -stage[:2])
    sums = channel_sums(8, 4 * 6, 4)  # 2 neurons a channel, 6 positions
    assert torch.equal(sums.reshape(8, 4, 6).ne(0).sum(dim=(1, 2)), torch.full((8,), 6))
    assert sums[0].max() == 0.5 and sums[4].max() == 2.0  # the ladder: 2^-1 .. 2^+1
    readout = direction_readout(2, 8, 4)  # neuron n reads channel n mod 4; 0, 1 rightward
    assert readout[0].tolist() == [1, 1, -1, -1, 1, 1, -1, -1] and torch.equal(readout[1], -readout[0])


def test_the_dodgenet_start_is_mirror_symmetric(dodgenet):
    """Mirroring the input left-right swaps the two outputs' counts exactly."""
    net = initialise_motion(dodgenet.build()).eval()
    gen = torch.Generator().manual_seed(3)
    x = (torch.rand(40, 2, 2, 128, 128, generator=gen) < 0.01).float()
    with torch.no_grad():
        counts, mirrored = net(x).sum(0), net(x.flip(-1)).sum(0)
    assert counts.sum() > 0
    assert torch.equal(counts, mirrored.flip(-1))


def test_the_dodgenet_start_decides_crossing_balls_untrained(dodgenet):
    """Seeded crossing balls, W = 100: the start decides most of them (87% of 400 training
    balls in float, models/dodgenet_training.md); a start without the opponent stage fails."""
    samples = synthesize_set("ball_indoor_normal", 32, seed=7)
    net = initialise_motion(dodgenet.build())
    rate = accuracy(output_counts(net, samples, 100), samples.labels)
    assert rate >= 0.75
    with torch.no_grad():
        synapse_layers(net)[1].weight.abs_()  # no subtraction: both directions add up
    assert accuracy(output_counts(net, samples, 100), samples.labels) < rate - 0.15


def test_a_network_of_another_shape_is_refused():
    with pytest.raises(ConfigError, match="two convolutions and two linear"):
        initialise_motion(nn.Sequential(nn.Conv2d(2, 4, 3), nn.Linear(3, 2)))
    with pytest.raises(ConfigError, match="centre column"):
        motion_kernels(2, 1, (3, 2))
    with pytest.raises(ConfigError, match="even channel counts"):
        opponent_kernels(4, 3, (3, 3))
    with pytest.raises(ConfigError, match="whole map"):
        channel_sums(8, 10, 4)
    with pytest.raises(ConfigError, match="two outputs"):
        direction_readout(3, 8, 4)
    assert INITS == ("random", "motion")

"""The direction-selective start of the spiking schemes (dodging/motion_init.py)."""

from __future__ import annotations

from collections import OrderedDict

import pytest
import torch
from torch import nn

import snncompiler.nn as snn
from snncompiler.dodging.motion_init import INITS, first_convolution, initialise_motion, motion_kernels
from snncompiler.errors import ConfigError


def test_opponent_channels_are_mirror_images():
    kernels = motion_kernels(16, 2, (3, 3))
    assert torch.equal(kernels[1::2], kernels[0::2].flip(-1))
    assert torch.all(kernels[0::2, :, :, 0] >= 0) and torch.all(kernels[0::2, :, :, 2] <= 0)
    assert torch.all(kernels[:, :, :, 1] == 0)
    assert torch.all(kernels.abs().sum(dim=(1, 2, 3)) > 0)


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


@pytest.mark.parametrize("steps_per_px", [1, 3, 6])
def test_each_channel_of_a_pair_fires_more_for_its_direction(steps_per_px):
    torch.manual_seed(0)
    net = initialise_motion(nn.Sequential(OrderedDict([
        ("conv", snn.Conv2d(2, 2, 3, padding=1)), ("lif", snn.CubaLIF())])), noise=0.0)
    with torch.no_grad():
        right = net(_moving_bar(steps_per_px, True)).sum(dim=(0, 1, 3, 4))
        left = net(_moving_bar(steps_per_px, False)).sum(dim=(0, 1, 3, 4))
    # channel 0 prefers rightward motion, channel 1 leftward
    assert right[0] > 2 * right[1] and left[1] > 2 * left[0]
    assert torch.equal(right, left.flip(0))


def test_the_random_part_is_kept_at_the_noise_scale():
    torch.manual_seed(1)
    conv = nn.Conv2d(2, 4, 3, padding=1)
    random_part = conv.weight.detach().clone()
    initialise_motion(nn.Sequential(conv), noise=0.25)
    assert torch.allclose(conv.weight, motion_kernels(4, 2, (3, 3)) + 0.25 * random_part)


def test_a_network_without_a_convolution_is_refused():
    with pytest.raises(ConfigError, match="no convolution"):
        first_convolution(nn.Sequential(nn.Linear(3, 2)))
    with pytest.raises(ConfigError, match="two columns"):
        motion_kernels(2, 1, (3, 1))
    assert INITS == ("random", "motion")

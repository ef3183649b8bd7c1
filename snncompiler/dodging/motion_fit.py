r"""Fitting the motion start's four gains to a time window, by grid search on training data.

The motion pathway (:mod:`snncompiler.dodging.motion_init`) has four free numbers, the gains
:math:`(g_1, g_2, g_3, g_4)` of its four synapse layers. They decide how much of the first
layer's direction evidence survives the thresholds that follow: a layer driven too weakly
stays silent at short windows (at W = 30 the default gains leave 31% of the training windows
undecided), one driven too hard fires at every active step and passes the
same count for weak and strong motion. The best gains differ by window, so they are fitted
per window, on training samples only:

.. math:: \hat g = \arg\max_{g \in G_1 \times G_2 \times G_3 \times G_4}
          \frac{1}{N} \sum_{i=1}^{N} [\,\text{decide}(O_i(g)) = y_i\,]

over the grid :data:`GAIN_GRID` (a tie or two silent outputs is a wrong decision), ties
broken towards the grid point nearest the default :data:`~snncompiler.dodging.motion_init.GAINS`
in log distance. The search is exhaustive but cheap because the network is a chain: the
spikes after the first pool do not depend on any gain, those after the second pool only on
:math:`g_1`, the third pool's channel totals only on :math:`(g_1, g_2)`, so each prefix is
computed once per value of the gains it depends on (``|G_1|`` first-layer runs,
``|G_1||G_2|`` second-layer runs, and the two linear layers for every grid point on
per-channel spike totals; the first linear layer's weights are constant over positions,
so it reads the totals exactly). Every stage runs the model's own modules, with the weights
:func:`~snncompiler.dodging.motion_init.set_layer_gain` sets.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from snncompiler.dodging.dataset import SampleSet
from snncompiler.dodging.motion_init import GAINS, initialise_motion, set_layer_gain, synapse_layers
from snncompiler.dodging.train import accuracy, batch_input, drain_steps
from snncompiler.errors import ConfigError

#: The grid searched per gain: the default times these factors.
GAIN_FACTORS = (0.5, 0.7, 1.0, 1.4, 2.0)
GAIN_GRID = tuple(tuple(round(g * f, 6) for f in GAIN_FACTORS) for g in GAINS)
#: A refit's factors for the later gains (:func:`refit_grid`).
REFIT_FACTORS = (0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8)


def refit_grid(g1: float) -> tuple[tuple[float, ...], ...]:
    """The grid of a refit after the first layer changed (its detectors delayed:
    ``snnc train --detector-lags``): :math:`g_1` kept, each later gain over its default times
    :data:`REFIT_FACTORS`, wider than :data:`GAIN_GRID` because the later layers now see more
    spikes (the twelfth session's experiment, ``models/dodgenet_training.md``)."""
    return ((g1,),) + tuple(tuple(round(g * f, 6) for f in REFIT_FACTORS) for g in GAINS[1:])


@dataclass(frozen=True)
class GainFit:
    """The fitted gains, their success on the fitting samples, and every grid point's."""

    gains: tuple[float, float, float, float]
    success: float
    n_samples: int
    table: tuple[tuple[tuple[float, float, float, float], float], ...]


def _stages(model: nn.Module) -> tuple[nn.Sequential, ...]:
    """The model cut after the first, second and third pools' neurons and after the
    flatten: ``(prefix, conv1 stage, conv2 stage, linear stage)``."""
    names = [name for name, _ in model.named_children()]
    conv1, conv2, fc1, _ = synapse_layers(model)
    index = {id(m): i for i, m in enumerate(model.children())}
    cut = [index[id(conv1)], index[id(conv2)], index[id(fc1)]]
    if not (0 < cut[0] < cut[1] < cut[2]) or "flatten" not in names:
        raise ConfigError("the gain fit needs DodgeNet's layer order (pool, conv, pool, conv, "
                          "pool, flatten, linear, linear)", ["fit the gains of a DodgeNet"])
    children = list(model.children())
    flatten = names.index("flatten")
    return (nn.Sequential(*children[:cut[0]]), nn.Sequential(*children[cut[0]:cut[1]]),
            nn.Sequential(*children[cut[1]:flatten]), nn.Sequential(*children[cut[2]:]))


def _channel_totals(spikes: torch.Tensor) -> torch.Tensor:
    """``[T, B, C, H, W]`` spikes -> ``[T, B, C]`` totals over positions."""
    return spikes.sum(dim=(-1, -2))


def _first_linear(linear_stage: nn.Sequential, totals: torch.Tensor) -> torch.Tensor:
    """The first linear layer's neurons' spikes ``[T, B, N]`` fed with per-channel totals: its
    weight, constant over the positions of a channel, is applied to the totals (exact)."""
    fc1, fc1_neuron = linear_stage[0], linear_stage[1]
    channels = totals.shape[-1]
    weight = fc1.weight.reshape(fc1.out_features, channels, -1)
    if not torch.equal(weight, weight[..., :1].expand_as(weight)):
        raise ConfigError("the first linear layer is not a sum over positions (not the motion start)",
                          ["fit the gains of a network set by --init motion"])
    current = totals @ weight[..., 0].T
    return fc1_neuron(current if fc1.bias is None else current + fc1.bias)


def fit_gains(model: nn.Module, samples: SampleSet, indices: np.ndarray, window_ms: float,
              grid: tuple[tuple[float, ...], ...] = GAIN_GRID, batch: int = 64,
              progress: Callable[[str], None] | None = None) -> GainFit:
    """The grid point of ``grid`` whose motion pathway decides most of ``samples[indices]``
    at ``window_ms`` (module docstring); ``model`` is left set to it."""
    if len(grid) != 4 or any(len(g) == 0 or min(g) <= 0 for g in grid):
        raise ConfigError("the gain grid needs four non-empty lists of positive gains")
    indices = np.asarray(indices)
    prefix, conv1_stage, conv2_stage, linear_stage = _stages(model)
    labels = samples.labels[indices]
    model.eval()
    with torch.no_grad():
        initialise_motion(model)
        n_drain = drain_steps(model)
        first = [prefix(batch_input(samples, indices[s:s + batch], window_ms, n_drain)).to(torch.uint8)
                 for s in range(0, indices.size, batch)]
        scores: dict[tuple[float, ...], float] = {}
        for g1 in grid[0]:
            set_layer_gain(model, 0, g1)
            second = [conv1_stage(x.float()).to(torch.uint8) for x in first]
            for g2 in grid[1]:
                set_layer_gain(model, 1, g2)
                totals = torch.cat([_channel_totals(conv2_stage(x.float())) for x in second], dim=1)
                for g3 in grid[2]:
                    set_layer_gain(model, 2, g3)
                    fc1_spikes = _first_linear(linear_stage, totals)
                    for g4 in grid[3]:
                        set_layer_gain(model, 3, g4)
                        counts = linear_stage[2:](fc1_spikes).sum(dim=0).numpy().astype(np.int64)
                        scores[(g1, g2, g3, g4)] = accuracy(counts, labels)
                if progress:
                    best = max(scores.values())
                    progress(f"[fit-gains] g1 {g1:g} g2 {g2:g}: best so far {100 * best:.1f}%")

    def distance(gains: tuple[float, ...]) -> float:
        return sum(abs(math.log(g / d)) for g, d in zip(gains, GAINS))
    gains = max(scores, key=lambda g: (scores[g], -distance(g)))
    initialise_motion(model, gains)
    return GainFit(tuple(gains), scores[gains], int(indices.size),
                   tuple(sorted(scores.items(), key=lambda kv: -kv[1])))

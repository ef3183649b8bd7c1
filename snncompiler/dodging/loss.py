"""The spike-count loss of the paper's Eq. 9.

The paper trains with SLAYER's spike-count loss; DESIGN.md does not spell Eq. 9 out, so this
is SLAYER's standard form (``slayer.loss.SpikeCount``): for a sample with output spike
counts :math:`N_i = \\sum_t O_i[t]` over the whole run (input and drain steps),

.. math:: E = \\frac{1}{2} \\sum_i (N_i - \\hat N_i)^2, \\qquad
          \\hat N_i = N_{DT} \\text{ for the true class}, \\; N_{DF} \\text{ otherwise},

averaged over the batch, with the desired counts of Table 3
(:func:`snncompiler.dodging.actions.desired_counts`).
"""

from __future__ import annotations

import torch


def target_counts(labels: torch.Tensor, n_classes: int, n_true: float,
                  n_false: float) -> torch.Tensor:
    """Desired counts ``[B, n_classes]``: ``n_true`` at each label, ``n_false`` elsewhere."""
    target = torch.full((labels.shape[0], n_classes), float(n_false))
    target[torch.arange(labels.shape[0]), labels] = float(n_true)
    return target


def spike_count_loss(counts: torch.Tensor, labels: torch.Tensor, n_true: float,
                     n_false: float) -> torch.Tensor:
    """Eq. 9 averaged over the batch: ``mean_b 1/2 sum_i (counts[b, i] - target[b, i])^2``.

    Parameters
    ----------
    counts
        Output spike counts ``[B, n_classes]`` (differentiable).
    labels
        True classes ``[B]`` (int64).
    n_true, n_false
        :math:`N_{DT}, N_{DF}`.
    """
    target = target_counts(labels, counts.shape[1], n_true, n_false).to(counts)
    return 0.5 * ((counts - target) ** 2).sum(dim=1).mean()

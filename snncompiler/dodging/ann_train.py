r"""Training and scoring of the float baselines, EF-ANN and EST-ANN.

The same policy as DodgeNet's training (:mod:`snncompiler.dodging.train`), so the comparison
is fair: the same training set (indoor normal-light balls), the same seeded split into
training and validation samples, the same epochs, batch size, Adam with learning rate 0.001,
the same seeded batch order, and the best epoch picked by validation accuracy (then training
loss). What differs is what the paper's baselines are: float networks with a softmax
**cross-entropy** loss on the two logits,

.. math:: E = -\log \frac{e^{z_y}}{e^{z_0} + e^{z_1}},

averaged over the batch, and their inputs (:mod:`snncompiler.dodging.inputs`). A sample's
decision is the larger logit; equal logits are a tie (no decision), as for spike counts.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from snncompiler.dodging.baselines import ESTNet
from snncompiler.dodging.dataset import SampleSet
from snncompiler.dodging.inputs import standardised_frame, window_points
from snncompiler.sim.compare import decide
from snncompiler.dodging.train import (TrainConfig, TrainResult, prepare_run, run_epochs,
                                       show_progress)


def ann_logits(model: nn.Module, samples: SampleSet, indices: np.ndarray,
               window_ms: float) -> torch.Tensor:
    """Logits ``[len(indices), 2]`` of an EF-ANN (frames) or an EST-ANN (event points)."""
    indices = np.asarray(indices)
    if isinstance(model, ESTNet):
        parts = []
        for k, i in enumerate(indices):
            points = window_points(samples, int(i), window_ms)
            parts.append(np.concatenate([points, np.full((len(points), 1), k, np.float32)], 1))
        points = torch.from_numpy(np.concatenate(parts) if parts else np.zeros((0, 5), np.float32))
        return model(points, len(indices))
    frames = np.stack([standardised_frame(samples, int(i), window_ms) for i in indices])
    return model(torch.from_numpy(frames))


def ann_scores(model: nn.Module, samples: SampleSet, window_ms: float, batch: int = 32,
               indices: np.ndarray | None = None) -> np.ndarray:
    """Logits ``[n, 2]`` (float64) of the given samples, no gradient."""
    indices = np.arange(len(samples)) if indices is None else np.asarray(indices)
    model.eval()
    out = []
    with torch.no_grad():
        for start in range(0, len(indices), batch):
            out.append(ann_logits(model, samples, indices[start:start + batch],
                                  window_ms).double().numpy())
    return np.concatenate(out) if out else np.zeros((0, 2))


def ann_epoch(model: nn.Module, optimizer: torch.optim.Optimizer, samples: SampleSet,
              indices: np.ndarray, config: TrainConfig, epoch: int, verbose: bool) -> float:
    """One pass in the seeded order of :func:`~snncompiler.dodging.train.train_epoch`."""
    order = np.random.default_rng([config.seed, epoch]).permutation(indices)
    n_steps = (len(order) + config.batch - 1) // config.batch
    losses, start = [], time.perf_counter()
    model.train()
    for step in range(n_steps):
        chunk = order[step * config.batch:(step + 1) * config.batch]
        logits = ann_logits(model, samples, chunk, config.window_ms)
        loss = nn.functional.cross_entropy(logits, torch.from_numpy(samples.labels[chunk]))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
        if verbose:
            show_progress(epoch, step + 1, n_steps, float(np.mean(losses)),
                          time.perf_counter() - start)
    if verbose:
        print(file=sys.stderr)
    return float(np.mean(losses))


def train_ann(model: nn.Module, samples: SampleSet, config: TrainConfig,
              checkpoint_dir: str | Path | None = None, verbose: bool = True,
              save_state: Callable[[dict, Path], None] = torch.save) -> TrainResult:
    """Train an EF-ANN or EST-ANN in place (module docstring); KEP augmentation is not used."""
    train_idx, val_idx = prepare_run(samples, config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)

    def epoch_fn(epoch: int) -> dict:
        loss = ann_epoch(model, optimizer, samples, train_idx, config, epoch, verbose)
        row = {"epoch": epoch, "train_loss": round(loss, 4)}
        if len(val_idx):
            scores = ann_scores(model, samples, config.window_ms, config.batch, val_idx)
            acc = float((decide(scores) == samples.labels[val_idx]).mean())
            row |= {"val_accuracy": acc, "val_score": acc}
        return row
    return run_epochs(model, config, epoch_fn, checkpoint_dir, verbose, save_state)


r"""Train the readout alone: a spiking network's last synapse layer, on the cached spikes of
the frozen layers before it (``snnc train --train readout``).

A spiking :class:`torch.nn.Sequential` splits (:func:`split_readout`) into a *prefix*, every
child before its last synapse layer :math:`L_k` (a :class:`torch.nn.Linear` or
:class:`torch.nn.Conv2d`), and a *readout*, :math:`L_k` and the children after it. With the
prefix frozen, the spikes it passes on, :math:`s[t] \in \{0, 1\}^F` over the window's ``W``
steps and the drain, are the same in every epoch: they are computed once per sample
(:func:`prefix_spikes`, uint8 ``[W + drain, n, F]``; DodgeNet at W = 100: 139 x 512 bytes per
sample) and each epoch runs only the readout,

.. math:: N_i = \sum_t O_i[t], \qquad O = \mathrm{LIF}(W_k\, s[t]),

with the loss of Eq. 9 on the counts, Adam and the surrogate of Eq. 19 through the last
neuron alone. An epoch then costs what the last layer costs, not the whole network's
forward and backward pass. The split into training and validation samples, the validation
of the start as epoch 0, the choice of the best epoch and the per-epoch checkpoints are
those of :func:`snncompiler.dodging.train.train`, and the batch order is its seeded one.

Key-event (KEP) augmentation (``kep_fraction`` = F > 0) is ``train``'s too: every sample's
key events are cached beside its raw window, sample ``i`` of epoch ``e`` trains on its key
events when :func:`~snncompiler.dodging.train.kep_mask` says so, and the validation score
is :math:`(1 - F)\,acc_{raw} + F\,acc_{KEP}`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from snncompiler.dodging.actions import desired_counts
from snncompiler.dodging.dataset import SampleSet
from snncompiler.dodging.loss import spike_count_loss
from snncompiler.dodging.train import (TrainConfig, TrainResult, accuracy, batch_input, drain_steps,
                                       kep_mask, kep_windows, prepare_run, run_epochs, validation_row)
from snncompiler.errors import ConfigError

#: Synapse layers: the last one of a network is its readout's.
SYNAPSE_LAYERS = (nn.Linear, nn.Conv2d)


def split_readout(model: nn.Module) -> tuple[nn.Sequential, nn.Sequential]:
    """``(prefix, readout)`` of ``model`` (module docstring); both share ``model``'s modules."""
    if not isinstance(model, nn.Sequential):
        raise ConfigError(f"--train readout needs an nn.Sequential network, not {type(model).__name__}")
    children = list(model.children())
    synapses = [i for i, child in enumerate(children) if isinstance(child, SYNAPSE_LAYERS)]
    if not synapses:
        raise ConfigError("--train readout: the network has no synapse layer to train")
    return nn.Sequential(*children[:synapses[-1]]), nn.Sequential(*children[synapses[-1]:])


def prefix_spikes(prefix: nn.Module, samples: SampleSet, indices: np.ndarray, window_ms: float,
                  n_drain: int, encoding: str, batch: int = 32,
                  progress: Callable[[int, int], None] | None = None) -> torch.Tensor:
    """What ``prefix`` passes on for ``samples[indices]`` over each window and ``n_drain``
    steps after it: uint8 ``[W + n_drain, n, ...]`` (``progress(done, total)`` per batch)."""
    parts = []
    with torch.no_grad():
        for start in range(0, len(indices), batch):
            out = prefix(batch_input(samples, indices[start:start + batch], window_ms, n_drain,
                                     encoding=encoding))
            if out.numel() and (out.min() < 0 or out.max() > 255 or not torch.equal(out, out.round())):
                raise ConfigError("--train readout: the layers before the readout do not pass on "
                                  "spike counts 0..255", ["train the whole network (--train all)"])
            parts.append(out.to(torch.uint8))
            if progress:
                progress(min(start + batch, len(indices)), len(indices))
    return torch.cat(parts, dim=1)


def readout_counts(readout: nn.Module, spikes: torch.Tensor, batch: int = 256) -> np.ndarray:
    """Output spike counts ``[n, classes]`` (int64) of ``readout`` on cached ``spikes``."""
    readout.eval()
    with torch.no_grad():
        return np.concatenate([readout(spikes[:, s:s + batch].float()).sum(0).round().long().numpy()
                               for s in range(0, spikes.shape[1], batch)])


def _tenths(what: str) -> Callable[[int, int], None]:
    """``progress(done, total)`` that prints a line per tenth of the samples cached."""
    shown = [-1]

    def progress(done: int, total: int) -> None:
        if done * 10 // total > shown[0]:
            shown[0] = done * 10 // total
            print(f"caching the {what} samples' spikes into the readout: {done}/{total}",
                  file=sys.stderr, flush=True)
    return progress


def train_readout(model: nn.Module, samples: SampleSet, config: TrainConfig,
                  checkpoint_dir: str | Path | None = None, verbose: bool = True,
                  save_state: Callable[[dict, Path], None] = torch.save) -> TrainResult:
    """Train ``model``'s readout in place (module docstring); the rest stays as it is."""
    n_true, n_false = desired_counts(config.window_ms)
    kep_mask(0, config.kep_fraction, config.seed, 0)  # refuse a bad fraction up front
    prefix, readout = split_readout(model)
    train_idx, val_idx = prepare_run(samples, config)
    n_drain = drain_steps(model)
    model.eval()
    sources = {"raw": samples}
    if config.kep_fraction > 0:
        n = len(train_idx) + len(val_idx)
        sources["kep"] = kep_windows(samples.subset(np.arange(n)), config.window_ms, config.seed)

    train_spikes, val_spikes = (
        {kind: prefix_spikes(prefix, source, idx, config.window_ms, n_drain, config.input,
                             config.batch, _tenths(f"{what} ({kind})") if verbose else None)
         for kind, source in sources.items()}
        for idx, what in ((train_idx, "training"), (val_idx, "validation")))
    train_labels = torch.from_numpy(samples.labels[train_idx])
    frozen = [parameter for parameter in prefix.parameters() if parameter.requires_grad]
    for parameter in frozen:
        parameter.requires_grad_(False)
    optimizer = torch.optim.Adam([p for p in readout.parameters() if p.requires_grad], lr=config.lr)

    def validation() -> dict:
        """As :func:`~snncompiler.dodging.train.validate`, on the cached spikes."""
        if not len(val_idx):
            return {}
        scores = {kind: accuracy(readout_counts(readout, spikes), samples.labels[val_idx])
                  for kind, spikes in val_spikes.items()}
        return validation_row(scores["raw"], scores.get("kep"), config.kep_fraction)

    def batch_spikes(chunk: torch.Tensor, use_kep: np.ndarray) -> torch.Tensor:
        """The cached spikes of training positions ``chunk``: key events where ``use_kep``."""
        raw = train_spikes["raw"][:, chunk]
        if "kep" not in train_spikes:
            return raw
        mask = torch.from_numpy(use_kep[train_idx[chunk.numpy()]]).view(1, -1, *[1] * (raw.dim() - 2))
        return torch.where(mask, train_spikes["kep"][:, chunk], raw)

    def epoch_fn(epoch: int) -> dict:
        if epoch == 0:
            return {"epoch": 0} | validation()
        order = np.random.default_rng([config.seed, epoch]).permutation(len(train_idx))
        use_kep = kep_mask(len(samples), config.kep_fraction, config.seed, epoch)
        losses, start = [], time.perf_counter()
        readout.train()
        for first in range(0, len(order), config.batch):
            chunk = torch.from_numpy(order[first:first + config.batch])
            counts = readout(batch_spikes(chunk, use_kep).float()).sum(0)
            loss = spike_count_loss(counts, train_labels[chunk], n_true, n_false)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
        if verbose:
            print(f"readout epoch {epoch}: loss {np.mean(losses):.2f} "
                  f"({time.perf_counter() - start:.1f} s)", file=sys.stderr)
        return {"epoch": epoch, "train_loss": round(float(np.mean(losses)), 4)} | validation()

    try:
        return run_epochs(model, config, epoch_fn, checkpoint_dir, verbose, save_state, first_epoch=0)
    finally:
        for parameter in frozen:
            parameter.requires_grad_(True)

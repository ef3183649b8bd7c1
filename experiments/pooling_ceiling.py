"""How much of the direction survives each of DodgeNet's layers, from its first 4 x 4 pool on?

    python experiments/pooling_ceiling.py TRAIN DATA --window 30 --input pooled|full|pool1|conv1|...
        [--epochs 16] [--n-train 3600] [--no-augment]
        [--sets ball_indoor_normal human_indoor_normal] [-o OUT.json]

DodgeNet (the paper's Table 2) begins with an average pool over 4 x 4 input pixels, so
every later layer sees only the pooled event stream. This script trains one float classifier,
the same trunk every time, on what one stage passes on in the last ``W`` ms of each window:

- ``--input full``: the 2 x 128 x 128 events, binned in time, through a *learnt* first layer
  of 32 channels that also reads 4 x 4 pixels with stride 4 (so it can use where in the 4 x 4
  block an event fell: which input pixel, which polarity);
- ``--input pooled``: the same events summed over each 4 x 4 block per polarity (what
  DodgeNet's first pool sums, before its LIF threshold), then a learnt 1 x 1 layer of 32
  channels;
- ``--input pool1``, ``conv1``, ``pool2``, ``conv2``, ``pool3``: the *spikes* of that spiking
  layer of DodgeNet with the shipped weights for the window (``pool1`` has none: its spikes
  are what every DodgeNet passes on), over the window and the drain steps, each layer's
  delay taken off before binning; a learnt 1 x 1 layer of 32 channels reads all its
  channels.

The time bins (``--bins`` per window, ``log(1 + count)`` each) and the channels are the
channels of 2-D convolutions, so the first layer can weigh every bin of its pixels, as a
delay-and-compare detector does. The trunk after it is three 3 x 3 convolutions (64
channels, ReLU, a max pool of 2 after the first two), a global average and maximum over
space, and a linear layer to the two classes: translation-invariant, so it must read
motion, not position. Training: the first ``--n-train`` samples of TRAIN's ``train_ball_indoor_normal`` (the
paper's policy: indoor normal-light balls only), the next 400 for validation; each batch of
events or ``pool1`` spikes is augmented by mirroring x (which flips the label) and by
swapping the polarities (a bright object for a dark one: the label stays), unless
``--no-augment``; a later layer's windows are not (:data:`MIRROR_SYMMETRIC`). Adam,
cross-entropy, seed 0; the epoch with the best validation is kept and run on DATA's test
sets. Runs that differ only in the input estimate what each stage loses for the classifier
(an estimate from one trained model each, not a bound: a stage's figure below the one
before it means this classifier, trained this way, reads less from it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from snncompiler.dodging.dataset import SAMPLE_MS, TRAIN_SET, SampleSet, load_set
from snncompiler.dodging.evaluate import DEFINITION, shipped_weights
from snncompiler.dodging.train import batch_input, count_spiking_layers, drain_steps
from snncompiler.frontends.model_files import load_model

POOL = 4
N_VALIDATION = 400
#: What the classifier reads (``--input``, module docstring).
SPIKING_LAYERS = ("pool1", "conv1", "pool2", "conv2", "pool3")
INPUTS = ("pooled", "full") + SPIKING_LAYERS
#: The inputs that mirroring and polarity swapping map onto the input of a mirrored (or
#: contrast-swapped) scene, so that :func:`augment` is exact: the events and ``pool1``'s
#: spikes (no weights yet). A later layer's channels would have to be permuted as its
#: weights say, so its windows train without augmentation.
MIRROR_SYMMETRIC = ("pooled", "full", "pool1")


class Windows:
    """The windows of a set as flat voxel indices into ``[channels, bins, H, W]`` per sample (sample
    ``i``'s are ``voxel[ptr[i]:ptr[i + 1]]``), made dense batch by batch (:meth:`tensor`) so
    that 128 x 128 inputs need not all sit in memory. Built from the events
    (:meth:`from_events`) or from the spikes of one of DodgeNet's layers (:meth:`from_layer_spikes`)."""

    def __init__(self, voxel: np.ndarray, ptr: np.ndarray, labels: np.ndarray, size: int, bins: int,
                 channels: int = 2):
        self.voxel, self.ptr, self.size, self.bins, self.channels = voxel, ptr, size, bins, channels
        self.labels = torch.from_numpy(labels.astype(np.int64))

    @classmethod
    def from_events(cls, samples: SampleSet, window_ms: float, bins: int, pooled: bool) -> "Windows":
        """The events of the last ``window_ms`` (H = W = 128, or 32 when ``pooled``: 4 x 4
        pixels summed), in ``bins`` equal time bins."""
        size = samples.width // POOL if pooled else samples.width
        start_us, window_us = (SAMPLE_MS - window_ms) * 1000, window_ms * 1000
        ev = samples.events
        owner = np.repeat(np.arange(len(samples)), samples.n_events())
        keep = (ev["t"] >= start_us) & (ev["t"] < SAMPLE_MS * 1000)
        ev, owner = ev[keep], owner[keep]
        b = ((ev["t"] - start_us) * bins // window_us).astype(np.int64)
        x, y = ev["x"].astype(np.int64), ev["y"].astype(np.int64)
        if pooled:
            x, y = x // POOL, y // POOL
        voxel = ((ev["p"].astype(np.int64) * bins + b) * size + y) * size + x
        return cls(voxel, np.searchsorted(owner, np.arange(len(samples) + 1)), samples.labels,
                   size, bins)

    @classmethod
    def from_layer_spikes(cls, samples: SampleSet, window_ms: int, bins: int, layer: str,
                          batch: int = 64) -> "Windows":
        """The spikes of one of DodgeNet's spiking layers (``layer``: ``pool1`` ... ``pool3``,
        with the shipped weights for the window, ``models/dodgenet_w<W>.pt``) over the
        window's ``W`` steps and the drain. Layer ``k`` (from 1) answers the input of step
        ``s - k`` (one step of delay per layer), so its step ``s`` goes to bin
        ``min(max(s - k, 0) bins // W, bins - 1)``."""
        model = load_model(DEFINITION, weights=shipped_weights(window_ms)).module
        prefix = layer_prefix(model, layer)
        depth = count_spiking_layers(prefix)
        n_drain = drain_steps(model)
        steps = window_ms + n_drain
        step_bin = np.minimum(np.maximum(np.arange(steps) - depth, 0) * bins // window_ms, bins - 1)
        voxels, counts, shape = [], [], None
        with torch.no_grad():
            for first in range(0, len(samples), batch):
                idx = np.arange(first, min(first + batch, len(samples)))
                spikes = prefix(batch_input(samples, idx, window_ms, n_drain))  # [S, B, C, H, W]
                shape = spikes.shape[2:]
                s, b, c, y, x = (t.numpy() for t in torch.nonzero(spikes, as_tuple=True))
                order = np.argsort(b, kind="stable")  # grouped by sample, as ``ptr`` reads them
                s, b, c, y, x = s[order], b[order], c[order], y[order], x[order]
                voxels.append(((c * bins + step_bin[s]) * shape[1] + y) * shape[2] + x)
                counts.append(np.bincount(b, minlength=len(idx)))
        ptr = np.concatenate([[0], np.cumsum(np.concatenate(counts))])
        return cls(np.concatenate(voxels), ptr, samples.labels, shape[1], bins, shape[0])

    def __len__(self) -> int:
        return self.labels.numel()

    def tensor(self, indices) -> torch.Tensor:
        """``log(1 + counts)`` ``[len(indices), channels, bins, H, W]``."""
        n_voxels = self.channels * self.bins * self.size * self.size
        parts = [self.voxel[self.ptr[i]:self.ptr[i + 1]] + row * n_voxels
                 for row, i in enumerate(indices)]
        counts = np.bincount(np.concatenate(parts), minlength=len(indices) * n_voxels)
        counts = counts.reshape(len(indices), self.channels, self.bins, self.size, self.size)
        return torch.from_numpy(np.log1p(counts.astype(np.float32)))


def layer_prefix(model: nn.Module, layer: str) -> nn.Sequential:
    """DodgeNet's children up to and including ``layer``'s neuron (``<layer>_lif``)."""
    names = [name for name, _ in model.named_children()]
    return nn.Sequential(*list(model.children())[:names.index(f"{layer}_lif") + 1])


def load_windows(samples: SampleSet, window_ms: int, bins: int, source: str) -> Windows:
    """The windows of ``samples`` as the classifier reads them from ``source`` (``--input``)."""
    if source in SPIKING_LAYERS:
        return Windows.from_layer_spikes(samples, window_ms, bins, source)
    return Windows.from_events(samples, window_ms, bins, pooled=source == "pooled")


class Classifier(nn.Module):
    """Time bins and input channels as the channels of 2-D convolutions: the learnt first layer
    (``full``: 4 x 4 pixels, stride 4; ``pooled``: 1 x 1) to 32 channels, then the trunk."""

    def __init__(self, pooled: bool, bins: int, channels: int = 2):
        super().__init__()
        kernel = 1 if pooled else POOL
        self.features = nn.Sequential(
            nn.Conv2d(channels * bins, 32, kernel, stride=kernel), nn.ReLU(),
            nn.Conv2d(32, 64, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(64, 64, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
            nn.Conv2d(64, 64, 3, padding=1), nn.ReLU())
        self.readout = nn.Linear(128, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.features(x.flatten(1, 2)).flatten(2)
        return self.readout(torch.cat([h.mean(2), h.amax(2)], 1))


def augment(x: torch.Tensor, y: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror x (the label flips) and swap polarities (it stays), each with probability 1/2."""
    mirror = torch.rand(len(x), generator=gen) < 0.5
    swap = torch.rand(len(x), generator=gen) < 0.5
    x = torch.where(mirror[:, None, None, None, None], x.flip(-1), x)
    x = torch.where(swap[:, None, None, None, None], x.flip(1), x)
    return x, torch.where(mirror, 1 - y, y)


def accuracy(model: nn.Module, windows: Windows, indices: np.ndarray, batch: int = 64) -> float:
    model.eval()
    with torch.no_grad():
        pred = torch.cat([model(windows.tensor(indices[i:i + batch])).argmax(1)
                          for i in range(0, len(indices), batch)])
    return float((pred == windows.labels[indices]).float().mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("train", type=Path, help="data set holding train_ball_indoor_normal")
    parser.add_argument("data", type=Path, help="data set holding the test sets")
    parser.add_argument("--window", type=int, default=30)
    parser.add_argument("--input", choices=INPUTS, required=True)
    parser.add_argument("--bins", type=int, default=30)
    parser.add_argument("--no-augment", action="store_true",
                        help="train without mirroring and polarity swaps (always so for the "
                             "layers after pool1)")
    parser.add_argument("--epochs", type=int, default=16)
    parser.add_argument("--n-train", type=int, default=3600)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sets", nargs="+", default=["ball_indoor_normal", "human_indoor_normal"])
    parser.add_argument("-o", "--output", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    pooled = args.input != "full"
    augmented = args.input in MIRROR_SYMMETRIC and not args.no_augment
    train = load_windows(load_set(args.train, TRAIN_SET), args.window, args.bins, args.input)
    n_train = min(args.n_train, len(train) - N_VALIDATION)
    validation_idx = np.arange(n_train, n_train + N_VALIDATION)
    model = Classifier(pooled, args.bins, train.channels)
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, args.epochs)
    history, best, best_state = [], -1.0, None
    for epoch in range(1, args.epochs + 1):
        start = time.perf_counter()
        model.train()
        order = torch.randperm(n_train, generator=gen).numpy()
        for i in range(0, n_train, args.batch):
            idx = order[i:i + args.batch]
            x, y = train.tensor(idx), train.labels[idx]
            if augmented:
                x, y = augment(x, y, gen)
            loss = nn.functional.cross_entropy(model(x), y)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        schedule.step()
        validation = accuracy(model, train, validation_idx)
        history.append(validation)
        print(f"epoch {epoch}: validation {validation:.4f} ({time.perf_counter() - start:.0f} s)",
              flush=True)
        if validation > best:
            best, best_state = validation, {k: v.clone() for k, v in model.state_dict().items()}
    model.load_state_dict(best_state)
    results = {"window_ms": args.window, "input": args.input, "bins": args.bins,
               "augmented": augmented,
               "n_train": n_train, "epochs": args.epochs, "validation_per_epoch": history,
               "test": {}}
    for name in args.sets:
        windows = load_windows(load_set(args.data, name), args.window, args.bins, args.input)
        results["test"][name] = accuracy(model, windows, np.arange(len(windows)))
        print(f"{name}: {results['test'][name]:.4f} ({len(windows)} samples)", flush=True)
    if args.output:
        args.output.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()

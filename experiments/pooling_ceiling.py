"""How much of the direction survives DodgeNet's first layer, the fixed 4 x 4 sum pool?

    python experiments/pooling_ceiling.py TRAIN DATA --window 30 --input pooled|full
        [--epochs 16] [--n-train 3600] [--sets ball_indoor_normal human_indoor_normal] [-o OUT.json]

DodgeNet (the paper's Table 2) begins with an average pool over 4 x 4 input pixels, so
every later layer sees only the pooled event stream. This script trains one float classifier,
the same trunk either way, on the events of the last ``W`` ms of each window:

- ``--input full``: the 2 x 128 x 128 events, binned in time, through a *learnt* first layer
  of 32 channels that also reads 4 x 4 pixels with stride 4 (so it can use where in the 4 x 4
  block an event fell: which input pixel, which polarity);
- ``--input pooled``: the same events summed over each 4 x 4 block per polarity (what
  DodgeNet's first pool passes on, before its LIF threshold drops more), then a learnt
  1 x 1 layer of 32 channels.

The time bins (``--bins`` per window, ``log(1 + count)`` each) and the two polarities are
the channels of 2-D convolutions, so the first layer can weigh every bin of its pixels, as a
delay-and-compare detector does. The trunk after it is three 3 x 3 convolutions (64
channels, ReLU, a max pool of 2 after the first two), a global average and maximum over
space, and a linear layer to the two classes: translation-invariant, so it must read
motion, not position. Training: the first ``--n-train`` samples of TRAIN's ``train_ball_indoor_normal`` (the
paper's policy: indoor normal-light balls only), the next 400 for validation; each batch is
augmented by mirroring x (which flips the label) and by swapping the polarities (a bright
object for a dark one: the label stays); Adam, cross-entropy, seed 0; the epoch with the best
validation is kept and run on DATA's test sets. The two ``--input`` runs differ only in the
first layer, so the gap between them estimates what the pool loses for *any* network that
begins with it (an estimate from one trained model each, not a bound).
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

POOL = 4
N_VALIDATION = 400


class Windows:
    """The last ``window_ms`` of every sample of a set as flat voxel indices into
    ``[2, bins, H, W]`` (H = W = 128, or 32 when ``pooled``: 4 x 4 pixels summed), made dense
    batch by batch (:meth:`tensor`) so that 128 x 128 inputs need not all sit in memory."""

    def __init__(self, samples: SampleSet, window_ms: float, bins: int, pooled: bool):
        self.size = samples.width // POOL if pooled else samples.width
        self.bins = bins
        start_us, window_us = (SAMPLE_MS - window_ms) * 1000, window_ms * 1000
        ev = samples.events
        owner = np.repeat(np.arange(len(samples)), samples.n_events())
        keep = (ev["t"] >= start_us) & (ev["t"] < SAMPLE_MS * 1000)
        ev, owner = ev[keep], owner[keep]
        b = ((ev["t"] - start_us) * bins // window_us).astype(np.int64)
        x, y = ev["x"].astype(np.int64), ev["y"].astype(np.int64)
        if pooled:
            x, y = x // POOL, y // POOL
        self.voxel = ((ev["p"].astype(np.int64) * bins + b) * self.size + y) * self.size + x
        self.ptr = np.searchsorted(owner, np.arange(len(samples) + 1))
        self.labels = torch.from_numpy(samples.labels.astype(np.int64))

    def __len__(self) -> int:
        return self.labels.numel()

    def tensor(self, indices) -> torch.Tensor:
        """``log(1 + counts)`` ``[len(indices), 2, bins, H, W]``."""
        n_voxels = 2 * self.bins * self.size * self.size
        parts = [self.voxel[self.ptr[i]:self.ptr[i + 1]] + row * n_voxels
                 for row, i in enumerate(indices)]
        counts = np.bincount(np.concatenate(parts), minlength=len(indices) * n_voxels)
        counts = counts.reshape(len(indices), 2, self.bins, self.size, self.size)
        return torch.from_numpy(np.log1p(counts.astype(np.float32)))


class Classifier(nn.Module):
    """Time bins and polarities as the channels of 2-D convolutions: the learnt first layer
    (``full``: 4 x 4 pixels, stride 4; ``pooled``: 1 x 1) to 32 channels, then the trunk."""

    def __init__(self, pooled: bool, bins: int):
        super().__init__()
        kernel = 1 if pooled else POOL
        self.features = nn.Sequential(
            nn.Conv2d(2 * bins, 32, kernel, stride=kernel), nn.ReLU(),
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
    parser.add_argument("--input", choices=("pooled", "full"), required=True)
    parser.add_argument("--bins", type=int, default=30)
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
    pooled = args.input == "pooled"
    train = Windows(load_set(args.train, TRAIN_SET), args.window, args.bins, pooled)
    n_train = min(args.n_train, len(train) - N_VALIDATION)
    validation_idx = np.arange(n_train, n_train + N_VALIDATION)
    model = Classifier(pooled, args.bins)
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, args.epochs)
    history, best, best_state = [], -1.0, None
    for epoch in range(1, args.epochs + 1):
        start = time.perf_counter()
        model.train()
        order = torch.randperm(n_train, generator=gen).numpy()
        for i in range(0, n_train, args.batch):
            idx = order[i:i + args.batch]
            x, y = augment(train.tensor(idx), train.labels[idx], gen)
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
               "n_train": n_train, "epochs": args.epochs, "validation_per_epoch": history,
               "test": {}}
    for name in args.sets:
        windows = Windows(load_set(args.data, name), args.window, args.bins, pooled)
        results["test"][name] = accuracy(model, windows, np.arange(len(windows)))
        print(f"{name}: {results['test'][name]:.4f} ({len(windows)} samples)", flush=True)
    if args.output:
        args.output.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()

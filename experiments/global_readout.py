r"""How much of the direction a readout of global spike totals keeps, layer by layer.

    python experiments/global_readout.py TRAIN DATA --window 30 [--n-train 1600]
        [--sets ball_indoor_normal human_indoor_normal] [-o OUT.json]

The motion pathway (``snncompiler/dodging/motion_init.py``) decides from sums over all
positions: its first linear layer adds up each channel of the third pool, its readout weighs
those sums, and its gains are fitted on the decision. So a linear function of one layer's
*per-channel spike totals* is the kind of readout the pathway builds, and what it decides
shows how much of the direction that design can still reach after the layer.

For each spiking layer of DodgeNet with the shipped weights for the window (``pool1`` ...
``fc2``), this script sums the layer's spikes over the window, the drain steps and all
positions, one number per channel (:math:`n_c`; 2 for pool1, 16 for conv1 and pool2, 32 for
conv2 and pool3, 512 for fc1, 2 for fc2), and fits a logistic regression

.. math:: P(\text{from the left}) = \sigma\Big(b + \sum_c w_c \, \frac{\log(1 + n_c) - \mu_c}{s_c}\Big)

(:math:`\mu_c, s_c` the mean and spread over the fitting windows; L-BFGS on the cross-entropy
plus :math:`\lambda \lVert w \rVert^2`) on the first ``--n-train`` windows of TRAIN's
``train_ball_indoor_normal``. It is scored on the next 400 and on every window of DATA's test
sets; a window counts as decided when the class of the larger probability is its label (no
ties: this readout has a bias). Compare with ``experiments/pooling_ceiling.py``, whose
classifier reads the same spikes per position and per time bin: the difference is what
summing over positions and time costs.

Beside each fitted readout the script prints the **pathway's sign**: the share of windows whose
rightward channels' total beats the leftward ones' on the true side (a tie is wrong), with the
channels the motion start assigns (:func:`rightward_channels`), no fitting. It is the rule the
later layers build, so where it drops is where a layer loses the direction for the pathway.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from snncompiler.dodging.dataset import TRAIN_SET, SampleSet, load_set
from snncompiler.dodging.evaluate import DEFINITION, shipped_weights
from snncompiler.dodging.train import batch_input, drain_steps
from snncompiler.frontends.model_files import load_model
from snncompiler.nn import CubaLIF

N_VALIDATION = 400
#: The L2 penalty :math:`\lambda` of the module docstring.
L2_PENALTY = 1e-3
#: Channels of the opponent stage (conv2) that fc1's neurons sum, ``n mod`` this many.
OPPONENT_CHANNELS = 32


def layer_totals(model: nn.Module, samples: SampleSet, window_ms: int,
                 batch: int = 50) -> dict[str, np.ndarray]:
    """Each spiking layer's spikes over the window and the drain (the network's latency,
    :func:`~snncompiler.dodging.train.drain_steps`),
    summed over time and positions: ``{name: [n_samples, channels]}`` (int64), in layer order."""
    names = [name for name, module in model.named_children() if isinstance(module, CubaLIF)]
    parts: dict[str, list[np.ndarray]] = {name: [] for name in names}

    def record(name: str):
        def hook(module, inputs, spikes: torch.Tensor) -> None:  # [T, B, C, ...] -> [B, C]
            per_sample = spikes.sum(0)
            totals = per_sample.reshape(*per_sample.shape[:2], -1).sum(2)
            parts[name].append(totals.round().long().numpy())
        return hook

    hooks = [getattr(model, name).register_forward_hook(record(name)) for name in names]
    n_drain = drain_steps(model)
    model.eval()
    try:
        with torch.no_grad():
            for first in range(0, len(samples), batch):
                model(batch_input(samples, np.arange(first, min(first + batch, len(samples))),
                                  window_ms, n_drain))
    finally:
        for hook in hooks:
            hook.remove()
    return {name: np.concatenate(parts[name]) for name in names}


def rightward_channels(layer: str, channels: int) -> np.ndarray:
    """Which channels of ``layer`` carry rightward motion in the motion start
    (``snncompiler/dodging/motion_init.py``): the even detectors of conv1 (and pool2, which
    keeps its channels), the first half of the opponent stage conv2 (and pool3), the fc1
    neurons that sum those channels, and output 0. Empty for pool1 (no direction)."""
    index = np.arange(channels)
    if layer in ("conv1_lif", "pool2_lif"):
        return index % 2 == 0
    if layer in ("conv2_lif", "pool3_lif"):
        return index < channels // 2
    if layer == "fc1_lif":
        return index % OPPONENT_CHANNELS < OPPONENT_CHANNELS // 2
    if layer == "fc2_lif":
        return index == 0
    return np.zeros(channels, bool)


def pathway_sign(layer: str, totals: np.ndarray, labels: np.ndarray) -> float | None:
    """The pathway's sign of the module docstring on ``totals`` ``[n, C]`` (None for pool1)."""
    rightward = rightward_channels(layer, totals.shape[1])
    if not rightward.any():
        return None
    margin = totals[:, rightward].sum(1) - totals[:, ~rightward].sum(1)
    decided = np.where(margin > 0, 0, np.where(margin < 0, 1, -1))
    return float((decided == np.asarray(labels)).mean())


class TotalsReadout:
    """The logistic regression of the module docstring, fitted on ``totals`` ``[n, C]`` and
    ``labels`` ``[n]`` (0 or 1)."""

    def __init__(self, totals: np.ndarray, labels: np.ndarray, l2: float = L2_PENALTY):
        x = torch.log1p(torch.as_tensor(totals, dtype=torch.float64))
        self.mean, self.spread = x.mean(0), x.std(0) + 1e-6
        x = (x - self.mean) / self.spread
        y = torch.as_tensor(labels, dtype=torch.int64)
        self.linear = nn.Linear(x.shape[1], 2, dtype=torch.float64)
        nn.init.zeros_(self.linear.weight)
        nn.init.zeros_(self.linear.bias)
        optimiser = torch.optim.LBFGS(self.linear.parameters(), max_iter=500,
                                      line_search_fn="strong_wolfe")

        def closure() -> torch.Tensor:
            optimiser.zero_grad()
            loss = (nn.functional.cross_entropy(self.linear(x), y)
                    + l2 * self.linear.weight.pow(2).sum())
            loss.backward()
            return loss

        optimiser.step(closure)

    def predict(self, totals: np.ndarray) -> np.ndarray:
        x = (torch.log1p(torch.as_tensor(totals, dtype=torch.float64)) - self.mean) / self.spread
        with torch.no_grad():
            return self.linear(x).argmax(1).numpy()

    def accuracy(self, totals: np.ndarray, labels: np.ndarray) -> float:
        return float((self.predict(totals) == np.asarray(labels)).mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("train", type=Path, help="data set holding train_ball_indoor_normal")
    parser.add_argument("data", type=Path, help="data set holding the test sets")
    parser.add_argument("--window", type=int, default=30)
    parser.add_argument("--n-train", type=int, default=1600)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--sets", nargs="+", default=["ball_indoor_normal", "human_indoor_normal"])
    parser.add_argument("-o", "--output", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model(DEFINITION, weights=shipped_weights(args.window)).module
    train = load_set(args.train, TRAIN_SET)
    n_train = min(args.n_train, len(train) - N_VALIDATION)
    train = train.subset(np.arange(n_train + N_VALIDATION))
    fit, validation = np.arange(n_train), np.arange(n_train, n_train + N_VALIDATION)
    train_totals = layer_totals(model, train, args.window)
    test = {name: load_set(args.data, name) for name in args.sets}
    test_totals = {name: layer_totals(model, samples, args.window) for name, samples in test.items()}
    layers = {}
    for layer, totals in train_totals.items():
        readout = TotalsReadout(totals[fit], train.labels[fit])
        row = {"channels": int(totals.shape[1]),
               "spikes_per_window": float(totals.sum(1).mean()),
               "validation": readout.accuracy(totals[validation], train.labels[validation]),
               "test": {name: readout.accuracy(test_totals[name][layer], samples.labels)
                        for name, samples in test.items()},
               "pathway_sign": {"validation": pathway_sign(layer, totals[validation], train.labels[validation]),
                                **{name: pathway_sign(layer, test_totals[name][layer], samples.labels)
                                   for name, samples in test.items()}}}
        layers[layer] = row
        print(f"{layer:10s} {row['channels']:4d} channels, {row['spikes_per_window']:7.0f} spikes: "
              f"validation {row['validation']:.4f}  "
              + "  ".join(f"{name} {value:.4f}" for name, value in row["test"].items()), flush=True)
        if row["pathway_sign"]["validation"] is not None:
            print(f"{'':10s} pathway sign: " + "  ".join(f"{name} {value:.4f}" for name, value
                                                         in row["pathway_sign"].items()), flush=True)
    results = {"window_ms": args.window, "weights": shipped_weights(args.window).name,
               "n_train": n_train, "n_validation": N_VALIDATION, "l2": L2_PENALTY,
               "layers": layers}
    if args.output:
        args.output.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()

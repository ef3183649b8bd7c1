r"""DodgeNet's readout set from a logistic regression on the first linear layer's spike totals.

    python experiments/readout_fit.py TRAIN --window 100 [--weights START.pt] [--n-fit 1200]
        [--held-out 1600 2400] [--l2 1e-4 1e-3 1e-2] [--betas 0.1 0.2 0.42 0.8 1.6]
        [--mirror [--nonnegative]] [--cache DIR] [--save OUT.pt] [-o OUT.json]

The motion pathway (``snncompiler/dodging/motion_init.py``) reads its decision from fc1's 512
neurons with one weight per side, :math:`\pm g_4`. Gradient training of that last layer alone
with Eq. 9 (``snnc train --train readout``) pulls the output counts towards Table 3's targets
and lost held-out windows at W = 100 (``models/dodgenet_training.md``). This script instead
fits the direction the readout should weigh: with :math:`N_i` neuron ``i``'s spikes over the
window and the drain (the network's latency) and :math:`s_i` their spread over the fitting
windows plus one,

.. math:: P(\text{from the left}) = \sigma\Big(b + \sum_i w_i \frac{N_i}{s_i}\Big),
          \qquad \min_{w, b}\; \text{cross-entropy} + \lambda \lVert w \rVert^2

(L-BFGS), on the first ``--n-fit`` windows of TRAIN's ``train_ball_indoor_normal`` (the
paper's training policy). The readout's weights become the opponent pair

.. math:: W_0 = \beta u, \quad W_1 = -\beta u, \qquad u = \frac{w / s}{\max_i |w_i / s_i|}

(output 0: the object comes from the left), linear in the counts, so it is the same
synapse layer on the chip; the bias is dropped (the classes are balanced and the pathway is
mirror-symmetric). With ``--mirror`` the fit has the task's left-right symmetry built in:
fc1's neuron ``n`` sums opponent channel ``n mod 32`` (``motion_init``, step 3), whose mirror
is the channel 16 away, so neuron ``n`` and its mirror :math:`m(n) = n \pm 16` get opposite
weights, :math:`u_{m(n)} = -u_n`, fitted on the differences :math:`N_n - N_{m(n)}` of the
rightward neurons (half as many weights). ``--nonnegative`` (with ``--mirror``) also keeps
every rightward neuron's weight :math:`\ge 0` (:math:`w = \operatorname{softplus}(\theta)`):
each neuron votes for its own direction only, as in the hand-set readout, and the fit can
only grade the votes, not set one rung of the ladder against another. Each :math:`(\lambda, \beta)` of the grid is scored by the LIF readout's
decisions on the fitting windows (a tie is wrong), the best is kept, and both the start's
readout and the fitted one decide the ``--held-out`` windows, which nothing here fitted or
chose on. The layers before the readout are the start's and stay frozen; their spikes are
computed once (:func:`snncompiler.dodging.readout_train.prefix_spikes`), and ``--cache DIR``
keeps them as ``.npy`` files for a rerun. Run it from ``experiments/`` (it reads fc1's layout
from ``global_readout.py`` beside it).
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from global_readout import OPPONENT_CHANNELS, rightward_channels
from snncompiler.dodging.dataset import TRAIN_SET, load_set
from snncompiler.dodging.evaluate import shipped_weights
from snncompiler.dodging.readout_train import prefix_spikes, readout_counts, split_readout
from snncompiler.dodging.schemes import load_dodgenet_module, load_model
from snncompiler.dodging.train import accuracy, drain_steps
from snncompiler.frontends.architecture import TimeSpec
from snncompiler.frontends.checkpoint import save_checkpoint

L2_PENALTIES = (1e-4, 1e-3, 1e-2)
BETAS = (0.1, 0.2, 0.42, 0.8, 1.6)


def direction_weights(totals: np.ndarray, labels: np.ndarray, l2: float,
                      nonnegative: bool = False) -> torch.Tensor:
    """:math:`u` of the module docstring ``[C]`` (float32, largest magnitude 1) from spike
    totals ``[n, C]`` and labels ``[n]`` (0: from the left); every entry ``>= 0`` with
    ``nonnegative``."""
    x = torch.as_tensor(totals, dtype=torch.float64)
    spread = x.std(0) + 1.0
    x = x / spread
    target = torch.as_tensor(np.asarray(labels) == 0, dtype=torch.float64)
    theta = torch.zeros(x.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros((), dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.LBFGS([theta, b], max_iter=500, line_search_fn="strong_wolfe")

    def weights() -> torch.Tensor:
        return nn.functional.softplus(theta) if nonnegative else theta

    def closure() -> torch.Tensor:
        optimiser.zero_grad()
        w = weights()
        loss = (nn.functional.binary_cross_entropy_with_logits(x @ w + b, target)
                + l2 * w.pow(2).sum())
        loss.backward()
        return loss

    optimiser.step(closure)
    u = (weights() / spread).detach().float()
    return u / u.abs().max().clamp_min(1e-12)


def mirror_pairs(n_features: int) -> tuple[np.ndarray, np.ndarray]:
    """``(rightward, mirror)`` neuron indices of fc1: the rightward ones are
    :func:`global_readout.rightward_channels`'s, each one's mirror reads the opponent channel
    half the channels further on."""
    rightward = np.flatnonzero(rightward_channels("fc1_lif", n_features))
    return rightward, rightward + OPPONENT_CHANNELS // 2


def mirrored_direction(totals: np.ndarray, labels: np.ndarray, l2: float,
                       nonnegative: bool = False) -> torch.Tensor:
    """:math:`u` with :math:`u_{m(n)} = -u_n` (module docstring, ``--mirror``), fitted by
    :func:`direction_weights` on the rightward neurons' differences from their mirrors."""
    rightward, mirror = mirror_pairs(totals.shape[1])
    half = direction_weights(totals[:, rightward] - totals[:, mirror], labels, l2, nonnegative)
    u = torch.zeros(totals.shape[1])
    u[rightward], u[mirror] = half, -half
    return u


def opponent_readout(readout: nn.Sequential, u: torch.Tensor, beta: float) -> nn.Sequential:
    """A copy of ``readout`` (its synapse layer first, two outputs) with weights
    :math:`(\\beta u, -\\beta u)` and no bias."""
    fitted = copy.deepcopy(readout)
    with torch.no_grad():
        fitted[0].weight.copy_(torch.stack([beta * u, -beta * u]))
        if fitted[0].bias is not None:
            fitted[0].bias.zero_()
    return fitted


def cached_prefix(prefix: nn.Module, samples, indices: np.ndarray, window_ms: int, n_drain: int,
                  cache: Path | None) -> torch.Tensor:
    """The frozen layers' spikes for ``samples[indices]``, from ``cache`` when it holds them."""
    path = None if cache is None else cache / f"prefix_w{window_ms}_{indices[0]}_{indices[-1] + 1}.npy"
    if path is not None and path.exists():
        return torch.from_numpy(np.load(path, allow_pickle=False))
    spikes = prefix_spikes(prefix, samples, indices, window_ms, n_drain, "events",
                           progress=lambda done, total: print(f"  {done}/{total} windows", flush=True)
                           if done % 320 == 0 or done == total else None)
    if path is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.save(path, spikes.numpy(), allow_pickle=False)
    return spikes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("train", type=Path, help="data set holding train_ball_indoor_normal")
    parser.add_argument("--window", type=int, default=100)
    parser.add_argument("--weights", type=Path, help="the start (default: the shipped weights for the window)")
    parser.add_argument("--n-fit", type=int, default=1200)
    parser.add_argument("--held-out", type=int, nargs=2, default=(1600, 2400), metavar=("START", "STOP"))
    parser.add_argument("--l2", type=float, nargs="+", default=list(L2_PENALTIES))
    parser.add_argument("--betas", type=float, nargs="+", default=list(BETAS))
    parser.add_argument("--mirror", action="store_true",
                        help="opposite weights for each fc1 neuron and its mirror (the task's symmetry)")
    parser.add_argument("--nonnegative", action="store_true",
                        help="with --mirror: every neuron votes for its own direction (weights >= 0)")
    parser.add_argument("--cache", type=Path, help="folder for the frozen layers' spikes (.npy)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--save", type=Path, metavar="OUT.pt",
                        help="write the start with the fitted readout as a self-describing checkpoint")
    parser.add_argument("-o", "--output", type=Path)
    args = parser.parse_args()
    if args.nonnegative and not args.mirror:
        parser.error("--nonnegative needs --mirror (which neurons vote for which side)")
    torch.set_num_threads(args.threads)
    start = args.weights or shipped_weights(args.window)
    model = load_model("ours", start)
    prefix, readout = split_readout(model)
    every = load_set(args.train, TRAIN_SET)
    n_drain = drain_steps(model)
    fit_idx, held_idx = np.arange(args.n_fit), np.arange(*args.held_out)
    fit = cached_prefix(prefix, every, fit_idx, args.window, n_drain, args.cache)
    held = cached_prefix(prefix, every, held_idx, args.window, n_drain, args.cache)
    fit_labels, held_labels = every.labels[fit_idx], every.labels[held_idx]
    totals = fit.sum(0).numpy().astype(np.int64)
    directions = {l2: (mirrored_direction(totals, fit_labels, l2, args.nonnegative) if args.mirror
                       else direction_weights(totals, fit_labels, l2)) for l2 in args.l2}
    grid = []
    for l2, u in directions.items():
        for beta in args.betas:
            score = accuracy(readout_counts(opponent_readout(readout, u, beta), fit), fit_labels)
            grid.append({"l2": l2, "beta": beta, "fit": score})
            print(f"l2 {l2:g} beta {beta:g}: fitting windows {score:.4f}", flush=True)
    best = max(grid, key=lambda row: row["fit"])
    fitted = opponent_readout(readout, directions[best["l2"]], best["beta"])
    results = {"window_ms": args.window, "start": str(start), "mirror": args.mirror,
               "nonnegative": args.nonnegative, "n_fit": int(args.n_fit),
               "held_out": list(args.held_out), "grid": grid, "chosen": best,
               "start_readout": {"fit": accuracy(readout_counts(readout, fit), fit_labels),
                                 "held_out": accuracy(readout_counts(readout, held), held_labels)},
               "fitted_readout": {"fit": best["fit"],
                                  "held_out": accuracy(readout_counts(fitted, held), held_labels)}}
    print(f"chosen l2 {best['l2']:g} beta {best['beta']:g}; held-out windows "
          f"{args.held_out[0]}-{args.held_out[1] - 1}: start {results['start_readout']['held_out']:.4f}, "
          f"fitted {results['fitted_readout']['held_out']:.4f}", flush=True)
    if args.save:
        readout.load_state_dict(fitted.state_dict())  # the readout shares the model's modules
        save_checkpoint(args.save, model, load_dodgenet_module().INPUT_SHAPE,
                        TimeSpec(steps=args.window, step_us=1000))
    if args.output:
        args.output.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()

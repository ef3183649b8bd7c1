r"""Would synaptic delays lift DodgeNet's direction detectors? A float-model experiment.

    python experiments/delayed_detectors.py TRAIN --window 30 [--weights START.pt] [--n 1600]
        [--lags 0,0,0,0,0,0,0,0 0,2,4,8,12,16,24,32 ...] [--gain G1]
        [--end-to-end 0,2,4,8,12,16,24,32 [--save OUT.pt]] [-o OUT.json]

Loihi 1 gives every synapse a delay of 0-62 steps (DESIGN section 3). The motion pathway's
first layer (``snncompiler/dodging/motion_init.py``, step 1) without delays weighs time only
through the neuron's two decays. ``--weights`` is the start (default: the shipped weights for
the window, which delay their detectors since the thirteenth session; the twelfth session's
figures start from the undelayed ones, ``git show 1bb772c:models/dodgenet_w30.pt``). Its rightward detector of pair ``j`` excites from the centre column ``c`` and
inhibits from ``c + 1``; here that inhibition reaches the neuron :math:`d_j` steps late:

.. math:: I_{\rightarrow}[t, y, c] = g_1 b_j \sum_{p, \Delta y} a[t, p, y + \Delta y, c]
          - g_1 a_j \sum_{p, \Delta y} a[t - d_j, p, y + \Delta y, c + 1]

(:math:`a` the first pool's spikes, :math:`(b_j, a_j)` the pair's gains of
:data:`~snncompiler.dodging.motion_init.DETECTORS`, :math:`p` the polarity, :math:`\Delta y`
the kernel's three rows); the leftward detector is its mirror, with the same delay. The
neuron is the layer's own (Table 3, one step of delay), and :math:`g_1` the shipped weights'
for the window unless ``--gain`` says otherwise. ``--lags`` gives one list of eight
lags per variant (all zeros: the detectors without delays). For each variant the detectors run on
the first pool's spikes of the first ``--n`` windows of TRAIN's ``train_ball_indoor_normal``
over the window and the drain, and their spikes are summed per channel over time and
positions; the script prints

- **opponent sign**: the share of the second half of the windows whose rightward channels'
  total beats the leftward ones' on the true side (no fitting; a tie is wrong), the rule the
  motion pathway's opponent stage and readout build;
- **totals readout**: ``global_readout.TotalsReadout`` on the 16 totals, fitted on the first
  half and scored on the second.

``--end-to-end LAGS`` then asks how much of it the rest of the pathway keeps: the float
model with the delayed detectors in place of its first layer, its later gains fitted again
by the motion fit's own grid search (g1 kept; g2, g3, g4 over wider grids than the shipped
fit's, as the later layers now see more spikes), decides the next 800 training windows after
the first ``--n``, which neither fit saw; the start's weights decide the same windows.
``--save OUT.pt`` writes that model, delays and all, as a self-describing checkpoint that
``snnc compile`` puts on the chip (the compiler emits each synapse's delay).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

import snncompiler.nn as snn
from global_readout import TotalsReadout, pathway_sign
from snncompiler.dodging.dataset import TRAIN_SET, SampleSet, load_set
from snncompiler.dodging.evaluate import shipped_weights
from snncompiler.dodging.motion_fit import fit_gains, refit_grid
from snncompiler.dodging.motion_init import detector_delays, motion_kernels
from snncompiler.dodging.train import accuracy, batch_input, drain_steps, output_counts
from snncompiler.frontends.architecture import TimeSpec
from snncompiler.frontends.checkpoint import save_checkpoint
from snncompiler.dodging.schemes import load_dodgenet_module, load_model

INPUT_SHAPE = load_dodgenet_module().INPUT_SHAPE
#: The largest synaptic delay Loihi 1 takes (DESIGN section 3).
MAX_DELAY = 62
DEFAULT_LAGS = ("0,0,0,0,0,0,0,0", "0,0,2,2,4,4,8,8", "0,2,4,8,12,16,24,32", "8,8,8,8,8,8,8,8")
#: ``--end-to-end`` fits on the first this many training windows (the shipped gains' samples).
N_GAIN_FIT = 800


def delayed_layer(weight: torch.Tensor, delay: torch.Tensor) -> snn.Conv2d:
    """A 3 x 3 convolution (padding 1, no bias) holding ``weight`` and its synapses' ``delay``
    (:class:`snncompiler.nn.Conv2d` with delays: what the compiler puts on the chip). It is a
    :class:`torch.nn.Conv2d`, so the motion start's gain setters and fit act on it as on the
    shipped layer; the delays stay."""
    layer = snn.Conv2d(weight.shape[1], weight.shape[0], 3, padding=1, delays=True)
    with torch.no_grad():
        layer.weight.copy_(weight)
        layer.delay.copy_(delay)
    return layer


def detector_bank(lags: list[int], gain: float, in_channels: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights and delays ``[2 P, C, 3, 3]`` of the module docstring's detectors: pair ``j``
    (of ``P = len(lags)``) inhibits ``lags[j]`` steps late; channel ``2j`` is rightward,
    ``2j + 1`` its mirror (:func:`~snncompiler.dodging.motion_init.detector_delays`)."""
    if any(not 0 <= lag <= MAX_DELAY for lag in lags):
        raise ValueError(f"lags must lie in 0..{MAX_DELAY} (Loihi 1's synaptic delays): {lags}")
    shape = (2 * len(lags), in_channels, (3, 3))
    return gain * motion_kernels(*shape), detector_delays(tuple(lags), *shape)


def shipped_gain(model: nn.Module) -> float:
    """:math:`g_1` of ``model``'s first layer, a motion start's detectors times that gain."""
    weight = model.conv1.weight.detach()
    unit = motion_kernels(weight.shape[0], weight.shape[1], tuple(weight.shape[2:]))
    gain = float(weight.abs().max() / unit.abs().max())
    if not torch.allclose(weight, gain * unit):
        raise ValueError("the first layer is not the motion start's detectors; give --gain")
    return gain


def first_pool_spikes(model: nn.Module, samples: SampleSet, window_ms: int, longest_lag: int,
                      batch: int = 100) -> torch.Tensor:
    """The first pool's spikes ``[T, n, 2, 32, 32]`` (uint8) over each window and the drain
    of ``model`` with ``longest_lag`` more steps (so every variant's delays are drained)."""
    prefix = nn.Sequential(model.pool1, model.pool1_lif)
    n_drain = drain_steps(model) + longest_lag
    with torch.no_grad():
        return torch.cat([prefix(batch_input(samples, np.arange(s, min(s + batch, len(samples))),
                                             window_ms, n_drain)).to(torch.uint8)
                          for s in range(0, len(samples), batch)], dim=1)


def detector_totals(model: nn.Module, pool1: torch.Tensor, weight: torch.Tensor, delay: torch.Tensor,
                    batch: int = 100) -> np.ndarray:
    """Spikes per detector channel ``[n, 2 P]`` over time and positions, with the model's
    first-layer neuron."""
    layer = delayed_layer(weight, delay)
    with torch.no_grad():
        return np.concatenate([
            model.conv1_lif(layer(pool1[:, s:s + batch].float()))
            .sum(dim=(0, 3, 4)).round().long().numpy()
            for s in range(0, pool1.shape[1], batch)])


def end_to_end(model: nn.Module, samples: SampleSet, held_out: np.ndarray, window_ms: int,
               lags: list[int], gain: float) -> dict:
    """The whole motion pathway with delayed detectors: ``model``'s first layer replaced by
    the :func:`detector_bank` of ``lags`` at ``gain``, the later gains fitted again
    (:func:`~snncompiler.dodging.motion_fit.fit_gains` over
    :func:`~snncompiler.dodging.motion_fit.refit_grid`: g1 kept) on the first :data:`N_GAIN_FIT` windows; the
    float model's decisions on ``held_out`` before and after (a tie is wrong)."""
    labels = samples.labels[held_out]

    def decide() -> tuple[float, float]:
        counts = output_counts(model, samples, window_ms, indices=held_out)
        return accuracy(counts, labels), float((counts[:, 0] == counts[:, 1]).mean())

    shipped, shipped_ties = decide()
    model.conv1 = delayed_layer(*detector_bank(lags, gain))
    fit = fit_gains(model, samples, np.arange(N_GAIN_FIT), window_ms, grid=refit_grid(gain),
                    progress=lambda line: print(line, flush=True))
    delayed, delayed_ties = decide()
    return {"lags": lags, "gains": list(fit.gains), "fit_success": fit.success,
            "n_fit": N_GAIN_FIT, "held_out": [int(held_out[0]), int(held_out[-1]) + 1],
            "shipped": {"success": shipped, "ties": shipped_ties},
            "delayed": {"success": delayed, "ties": delayed_ties}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("train", type=Path, help="data set holding train_ball_indoor_normal")
    parser.add_argument("--window", type=int, default=30)
    parser.add_argument("--weights", type=Path, help="the start (default: the shipped weights for the window)")
    parser.add_argument("--n", type=int, default=1600)
    parser.add_argument("--gain", type=float,
                        help="g1 of the module docstring (default: the shipped weights')")
    parser.add_argument("--lags", nargs="+", default=list(DEFAULT_LAGS),
                        help="per variant, eight comma-separated lags (steps)")
    parser.add_argument("--end-to-end", metavar="LAGS",
                        help="also fit the later gains with these lags and decide the next "
                             f"{N_GAIN_FIT} training windows after the first --n")
    parser.add_argument("--save", type=Path, metavar="OUT.pt",
                        help="with --end-to-end: write the fitted model with its delays as a "
                             "self-describing checkpoint (snnc compile OUT.pt)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("-o", "--output", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load_model("ours", args.weights or shipped_weights(args.window))
    gain = args.gain if args.gain is not None else shipped_gain(model)
    every = load_set(args.train, TRAIN_SET)
    samples = every.subset(np.arange(min(args.n, len(every))))
    half = len(samples) // 2
    labels = samples.labels
    variant_lags = [[int(v) for v in text.split(",")] for text in args.lags]
    pool1 = first_pool_spikes(model, samples, args.window, max(max(lags) for lags in variant_lags))
    variants = []
    for text, lags in zip(args.lags, variant_lags):
        totals = detector_totals(model, pool1, *detector_bank(lags, gain))
        readout = TotalsReadout(totals[:half], labels[:half])
        row = {"lags": lags, "spikes_per_window": float(totals.sum(1).mean()),
               "opponent_sign": pathway_sign("conv1_lif", totals[half:], labels[half:]),
               "totals_readout": readout.accuracy(totals[half:], labels[half:])}
        variants.append(row)
        print(f"lags {text:24s} {row['spikes_per_window']:6.0f} spikes: opponent sign "
              f"{row['opponent_sign']:.4f}  totals readout {row['totals_readout']:.4f}", flush=True)
    results = {"window_ms": args.window, "gain": gain, "n_fit": half,
               "n_scored": len(samples) - half, "variants": variants}
    if args.end_to_end:
        held_out = np.arange(len(samples), min(len(samples) + N_GAIN_FIT, len(every)))
        row = end_to_end(model, every, held_out, args.window,
                         [int(v) for v in args.end_to_end.split(",")], gain)
        results["end_to_end"] = row
        print(f"end to end, gains {row['gains']}: fit {row['fit_success']:.4f}; windows "
              f"{row['held_out'][0]}-{row['held_out'][1] - 1}: shipped {row['shipped']['success']:.4f}"
              f", delayed {row['delayed']['success']:.4f} (ties {row['delayed']['ties']:.4f})", flush=True)
        if args.save:
            save_checkpoint(args.save, model, INPUT_SHAPE, TimeSpec(steps=args.window, step_us=1000))
    if args.output:
        args.output.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()

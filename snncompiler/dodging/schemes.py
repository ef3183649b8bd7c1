"""The four schemes of the paper's comparison (section IV-A), by name.

=========  ===========================================  ======================================
scheme     network                                      input (:mod:`~snncompiler.dodging.inputs`)
=========  ===========================================  ======================================
ours       DodgeNet (``models/dodgenet.py``), spiking   the events, binned into 1 ms steps
ef-snn     DodgeNet, spiking                            the normalised event frame, rate-coded
                                                        at every step
ef-ann     :func:`~.baselines.build_ef_ann`, float CNN   the standardised event frame
est-ann    :func:`~.baselines.build_est_ann`             the event spike tensor (learnt kernel)
=========  ===========================================  ======================================

The spiking schemes train with Eq. 9 (:func:`~snncompiler.dodging.train.train`; the readout
alone: :func:`~snncompiler.dodging.readout_train.train_readout`) and run on the chip like ours
(compiled by snnc, simulated by the reference simulator); the float ones train with
cross-entropy (:func:`~snncompiler.dodging.ann_train.train_ann`). Weights are read
with ``torch.load(..., weights_only=True)``: a self-describing checkpoint (what ``snnc train``
writes for the spiking schemes) or a plain ``state_dict`` (the float schemes).
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from snncompiler.sim.compare import decide
from snncompiler.dodging.ann_train import ann_scores, train_ann
from snncompiler.dodging.baselines import build_ef_ann, build_est_ann
from snncompiler.dodging.dataset import SampleSet
from snncompiler.dodging.motion_fit import GAIN_GRID, GainFit, fit_gains, refit_grid
from snncompiler.dodging.motion_init import check_init, delay_detectors, initialise_motion
from snncompiler.dodging.readout_train import train_readout
from snncompiler.dodging.train import TRAINED_LAYERS, TrainConfig, TrainResult, output_counts, prepare_run, train
from snncompiler.errors import ConfigError
from snncompiler.frontends.checkpoint import is_checkpoint_file
from snncompiler.frontends.model_files import load_model as load_model_file
from snncompiler.frontends.model_files import keyed_for, load_state_dict
from snncompiler.shipped import shipped_dir

SCHEMES = ("ours", "ef-snn", "ef-ann", "est-ann")
#: Spiking scheme -> its spike encoding (``TrainConfig.input``).
SPIKE_INPUT = {"ours": "events", "ef-snn": "frame"}
#: Display names, as in the paper.
LABELS = {"ours": "Ours", "ef-snn": "EF-SNN", "ef-ann": "EF-ANN", "est-ann": "EST-ANN"}

#: The project's DodgeNet definition (not part of the installed package).
DODGENET_PY = shipped_dir("models") / "dodgenet.py"


def load_dodgenet_module():
    """Import ``models/dodgenet.py``."""
    if not DODGENET_PY.is_file():
        raise ConfigError(f"{DODGENET_PY} is missing", ["run snnc from a project checkout"])
    spec = importlib.util.spec_from_file_location("dodgenet", DODGENET_PY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def check_scheme(scheme: str) -> str:
    """``scheme`` if it is one of :data:`SCHEMES`, else a :class:`ConfigError`."""
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r}", [f"the schemes are: {', '.join(SCHEMES)}"])
    return scheme


def is_spiking(scheme: str) -> bool:
    """Whether the scheme runs on the chip (a DodgeNet)."""
    return check_scheme(scheme) in SPIKE_INPUT


def build_model(scheme: str, seed: int = 0, initialise: bool = True) -> nn.Module:
    """A freshly initialised network of ``scheme``, seeded (``initialise=False``: skip the
    EST kernel's fit, for weights loaded next)."""
    torch.manual_seed(seed)
    if is_spiking(scheme):
        return load_dodgenet_module().build()
    return build_ef_ann() if scheme == "ef-ann" else build_est_ann(seed=seed, fit_kernel=initialise)


def train_scheme(scheme: str, samples: SampleSet, config: TrainConfig,
                 checkpoint_dir: str | Path | None = None, verbose: bool = True,
                 save_state: Callable[[dict, Path], None] = torch.save,
                 ) -> tuple[nn.Module, TrainResult]:
    """Build and train ``scheme``'s network under ``config`` (same policy for all); every
    epoch's state goes to ``save_state(state, checkpoint_dir / "epoch_NNN.pt")``."""
    if config.layers not in TRAINED_LAYERS:
        raise ConfigError(f"unknown layers {config.layers!r} to train", [f"give one of {', '.join(TRAINED_LAYERS)}"])
    if config.start is not None and (config.init != "random" or config.fit_gains or config.detector_lags):
        raise ConfigError("--start gives the weights to train from; --init, --fit-gains and "
                          "--detector-lags would set them again", ["give --start or those, not both"])
    model = build_model(scheme, config.seed) if config.start is None else load_model(scheme, config.start)
    if is_spiking(scheme):
        config = replace(config, input=SPIKE_INPUT[scheme])
        start = motion_start(model, samples, config, verbose) if check_init(config.init) == "motion" else None
        if start is None and (config.fit_gains or config.detector_lags):
            option = "--fit-gains" if config.fit_gains else "--detector-lags"
            raise ConfigError(f"{option} sets the motion start: give --init motion")
        trainer = train_readout if config.layers == "readout" else train
        result = trainer(model, samples, config, checkpoint_dir, verbose, save_state)
        result.start = start or ({"weights": config.start} if config.start else None)
        return model, result
    if config.kep_fraction or config.fit_gains or config.layers != "all":
        option = ("--kep-fraction" if config.kep_fraction else
                  "--fit-gains" if config.fit_gains else "--train readout")
        raise ConfigError(f"{option} applies to the spiking schemes, not to {scheme}")
    return model, train_ann(model, samples, config, checkpoint_dir, verbose, save_state)


def motion_start(model: nn.Module, samples: SampleSet, config: TrainConfig, verbose: bool) -> dict:
    """Set ``model`` to the motion pathway: its gains fitted when ``config.fit_gains`` says so,
    then, with ``config.detector_lags``, its detectors' inhibition delayed
    (:func:`~snncompiler.dodging.motion_init.delay_detectors`) and the later gains fitted
    again with :math:`g_1` kept (:func:`~snncompiler.dodging.motion_fit.refit_grid`). Returns
    what was fitted (empty for the default gains without delays)."""
    initialise_motion(model)
    start: dict = {}
    if config.fit_gains:
        fit = fit_motion_start(model, samples, config, verbose)
        start = {"gains": list(fit.gains), "fit_success": fit.success,
                 "fit_samples": fit.n_samples, "grid_points": len(fit.table)}
    if config.detector_lags:
        delay_detectors(model, config.detector_lags)
        start["detector_lags"] = list(config.detector_lags)
        if config.fit_gains:
            refit = fit_motion_start(model, samples, config, verbose, refit_grid(start["gains"][0]))
            start |= {"undelayed_gains": start["gains"], "gains": list(refit.gains),
                      "fit_success": refit.success, "grid_points": start["grid_points"] + len(refit.table)}
    return start


def fit_motion_start(model: nn.Module, samples: SampleSet, config: TrainConfig, verbose: bool,
                     grid: tuple[tuple[float, ...], ...] = GAIN_GRID) -> GainFit:
    """Set the motion start's gains to those fitted (:mod:`snncompiler.dodging.motion_fit`)
    over ``grid`` on the first ``config.fit_gains`` samples of the run's training split
    (never its validation)."""
    train_idx, _ = prepare_run(samples, config)
    if config.fit_gains > train_idx.size:
        raise ConfigError(f"--fit-gains {config.fit_gains}: the training split has only "
                          f"{train_idx.size} samples", [f"give --fit-gains {train_idx.size} or fewer"])
    log = (lambda line: print(line, file=sys.stderr)) if verbose else None
    fit = fit_gains(model, samples, train_idx[:config.fit_gains], config.window_ms, grid=grid,
                    progress=log)
    if log:
        log(f"[fit-gains] gains {fit.gains}: {100 * fit.success:.1f}% of {fit.n_samples} training samples")
    return fit


def load_model(scheme: str, weights: str | Path) -> nn.Module:
    """``scheme``'s network with the state_dict at ``weights``; for a spiking scheme, a
    self-describing checkpoint is the network it describes (a DodgeNet variant, such as one
    with delayed detectors, that the definition cannot hold)."""
    weights = Path(weights)
    if not weights.is_file():
        raise ConfigError(f"no trained weights at {weights}",
                          [f"train them with `snnc train --scheme {scheme}`"])
    if is_spiking(scheme) and is_checkpoint_file(weights):
        return load_model_file(weights).module
    model = build_model(scheme, initialise=False)
    try:
        model.load_state_dict(keyed_for(model, load_state_dict(weights), str(weights)))
    except (RuntimeError, KeyError) as exc:
        raise ConfigError(f"{weights}: not a {scheme} state_dict ({str(exc).splitlines()[0]})",
                          [f"pass weights written by `snnc train --scheme {scheme}`"]) from exc
    return model


def float_decisions(scheme: str, model: nn.Module, samples: SampleSet,
                    window_ms: float) -> tuple[np.ndarray, np.ndarray]:
    """``(decisions [n], outputs [n, 2])`` of the float network: spike counts of a spiking
    scheme (decided by Eq. 21), logits of a float one; -1 = tie."""
    if is_spiking(scheme):
        counts = output_counts(model, samples, window_ms, encoding=SPIKE_INPUT[scheme])
        return decide(counts), counts
    scores = ann_scores(model, samples, window_ms)
    return decide(scores), scores

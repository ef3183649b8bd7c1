r"""Train DodgeNet on the synthetic indoor normal-light balls (paper section III-C).

Each sample's last ``W`` ms, binned into ``T = W`` one-millisecond steps (time-major
``[T, B, 2, 128, 128]``), is followed by zero drain steps: one per spiking layer (each layer
delays by one step, DESIGN section 4) plus each delayed layer's longest synaptic delay
(:func:`drain_steps`). The loss is Eq. 9 (:func:`~snncompiler.dodging.loss.spike_count_loss`)
on the output spike counts over the whole run, with the desired counts of Table 3. Adam,
learning rate 0.001, the surrogate of Eq. 19 (built into :class:`~snncompiler.nn.CubaLIF`).

The training set is split once, seeded: the last ``val_fraction`` of a permutation is held out
for validation, which picks the best epoch. The start is validated too, as epoch 0, and is kept
when no epoch beats it: a hand-built start (``--init motion``) that training cannot improve
is not thrown away, and ``epochs = 0`` writes the validated start alone.

**KEP augmentation** (``kep_fraction`` = F, default 0: off). The deployed system runs KEP
(:func:`~snncompiler.events.kep.extract_key_events`) before the network, so training can show
the network what it sees there: the training set's windows are reduced to their key events
once (:func:`~snncompiler.dodging.evaluate.window_set`, KEP seed ``seed + index``), and in
epoch ``e`` sample ``i`` trains on its key events when :math:`u_{e,i} < F`, with
:math:`u_{e,i} \sim U[0, 1)` drawn from ``default_rng([seed, e, KEP_STREAM])`` (the same
draw whatever the batch order). With F > 0 the validation samples are also scored on their
key events, and the best epoch is picked by the mix
:math:`(1 - F)\, acc_{raw} + F\, acc_{KEP}`, the accuracy on the training input mix.
Each epoch's checkpoint is written by ``save_state(state_dict, path)`` (default: the bare
state_dict; ``snnc train`` writes self-describing checkpoints,
:mod:`snncompiler.frontends.checkpoint`), loaded back with ``torch.load(weights_only=True)``.
Progress goes to stderr.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from snncompiler.dodging.actions import desired_counts
from snncompiler.sim.compare import decide
from snncompiler.dodging.dataset import SampleSet, load_set
from snncompiler.dodging.inputs import spike_encoding
from snncompiler.dodging.loss import spike_count_loss
from snncompiler.errors import ConfigError
from snncompiler.nn import CubaLIF


@dataclass(frozen=True)
class TrainConfig:
    """What a training run does (every field is recorded with the result)."""

    window_ms: int = 100
    epochs: int = 10
    batch: int = 16
    lr: float = 1e-3
    seed: int = 0
    val_fraction: float = 0.1
    n_train: int | None = None  # use only the first n training samples (None: all)
    kep_fraction: float = 0.0  # probability that a sample trains on its key events (KEP)
    input: str = "events"  # spike encoding of a window (dodging.inputs.SPIKE_ENCODINGS)
    init: str = "random"  # start of the spiking schemes (dodging.motion_init.INITS)
    fit_gains: int = 0  # with init "motion": fit its gains on this many training samples
    detector_lags: tuple[int, ...] = ()  # with init "motion": delay the detectors' inhibition
    start: str | None = None  # train from these weights instead of ``init``'s (a file)
    layers: str = "all"  # what the epochs train: "all" layers or the "readout" alone (TRAINED_LAYERS)


@dataclass
class TrainResult:
    """Per-epoch history and the best epoch (by validation accuracy, then loss)."""

    config: TrainConfig
    history: list[dict] = field(default_factory=list)
    best_epoch: int = 0
    best_state: dict | None = None
    seconds: float = 0.0
    start: dict | None = None  # how the start was set, where it was fitted (motion gains)

    def as_dict(self) -> dict:
        return {"config": asdict(self.config), "history": self.history, "start": self.start,
                "best_epoch": self.best_epoch, "seconds": round(self.seconds, 1)}


def count_spiking_layers(model: nn.Module) -> int:
    """The number of :class:`CubaLIF` layers."""
    return sum(isinstance(m, CubaLIF) for m in model.modules())


def drain_steps(model: nn.Module) -> int:
    r"""Zero steps after a window that let its last input reach the outputs: one per spiking
    layer plus, per delayed layer, the longest delay of a non-zero weight,
    :math:`L + \sum_l D_l` (the latency of a chain, as
    :meth:`~snncompiler.ir.tables.Tables.latency_steps` on the compiled network)."""
    delays = [int((m.delay * (m.weight != 0)).max()) for m in model.modules()
              if getattr(m, "delay", None) is not None and m.delay.numel()]
    return count_spiking_layers(model) + sum(delays)


#: What ``TrainConfig.layers`` may say: every layer, or the last synapse layer alone
#: (:mod:`snncompiler.dodging.readout_train`).
TRAINED_LAYERS = ("all", "readout")

#: Third seed word of the per-epoch KEP draw (keeps it apart from the batch-order stream).
KEP_STREAM = 1


def batch_input(samples: SampleSet, indices: np.ndarray, window_ms: float, n_drain: int,
                kep_samples: SampleSet | None = None,
                use_kep: np.ndarray | None = None, encoding: str = "events") -> torch.Tensor:
    """Float spikes ``[W + n_drain, B, 2, H, W']`` of the given samples, drain steps zero.

    Sample ``i`` comes from ``kep_samples`` (its key events) where ``use_kep[i]``, else from
    ``samples``; ``encoding`` names its spike encoding (:mod:`snncompiler.dodging.inputs`).
    """
    def source(i: int) -> SampleSet:
        return kep_samples if use_kep is not None and use_kep[i] else samples

    encode = spike_encoding(encoding)
    spikes = np.stack([encode(source(int(i)), int(i), window_ms) for i in indices], axis=1)
    drain = np.zeros((n_drain,) + spikes.shape[1:], spikes.dtype)
    return torch.from_numpy(np.concatenate([spikes, drain])).float()


def output_counts(model: nn.Module, samples: SampleSet, window_ms: float, batch: int = 32,
                  indices: np.ndarray | None = None, encoding: str = "events",
                  n_drain: int | None = None) -> np.ndarray:
    """Output spike counts ``[n, 2]`` (int64) of the float model over each window and
    ``n_drain`` steps after it (None: :func:`drain_steps`), no gradient."""
    indices = np.arange(len(samples)) if indices is None else np.asarray(indices)
    n_drain = drain_steps(model) if n_drain is None else n_drain
    counts = []
    model.eval()
    with torch.no_grad():
        for start in range(0, len(indices), batch):
            x = batch_input(samples, indices[start:start + batch], window_ms, n_drain,
                            encoding=encoding)
            counts.append(model(x).sum(0).round().long().numpy())
    return np.concatenate(counts) if counts else np.zeros((0, 2), np.int64)


def accuracy(counts: np.ndarray, labels: np.ndarray) -> float:
    """Share of samples whose decided class (ties = no decision = wrong) is the label."""
    return float((decide(counts) == np.asarray(labels)).mean()) if len(labels) else 0.0


def evaluate_sets(model: nn.Module, data_dir: str | Path, window_ms: float,
                  sets: tuple[str, ...], n_max: int | None = None, batch: int = 32,
                  verbose: bool = True) -> dict[str, dict]:
    """Float-model accuracy on each set (its first ``n_max`` samples): counts and success."""
    results = {}
    for name in sets:
        samples = load_set(data_dir, name)
        indices = np.arange(len(samples) if n_max is None else min(n_max, len(samples)))
        start = time.perf_counter()
        counts = output_counts(model, samples, window_ms, batch, indices)
        results[name] = {"n_samples": int(len(indices)),
                         "accuracy": accuracy(counts, samples.labels[indices]),
                         "n_ties": int((decide(counts) < 0).sum()),
                         "mean_true_count": float(np.take_along_axis(
                             counts, samples.labels[indices][:, None], 1).mean())}
        if verbose:
            print(f"{name}: {results[name]} ({time.perf_counter() - start:.0f} s)",
                  file=sys.stderr)
    return results


def kep_windows(samples: SampleSet, window_ms: float, seed: int) -> SampleSet:
    """Every sample's last ``window_ms`` reduced to its key events (KEP seed ``seed + i``)."""
    # Imported here: evaluate imports this module (count_spiking_layers, output_counts).
    from snncompiler.dodging.evaluate import window_set
    return window_set(samples, window_ms, use_kep=True, seed=seed)


def kep_mask(n: int, fraction: float, seed: int, epoch: int) -> np.ndarray:
    """Which of ``n`` samples train on their key events in ``epoch``: ``u_i < fraction``."""
    if not 0.0 <= fraction <= 1.0:
        raise ConfigError(f"kep_fraction={fraction} must be in [0, 1]")
    if fraction == 0.0:
        return np.zeros(n, bool)
    return np.random.default_rng([seed, epoch, KEP_STREAM]).random(n) < fraction


def split_indices(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded ``(train, validation)`` split of ``range(n)``."""
    if not 0.0 <= val_fraction < 1.0:
        raise ConfigError(f"val_fraction={val_fraction} must be in [0, 1)")
    order = np.random.default_rng(seed).permutation(n)
    n_val = int(round(n * val_fraction))
    return np.sort(order[:n - n_val]), np.sort(order[n - n_val:])


def show_progress(epoch: int, step: int, n_steps: int, loss: float, seconds: float) -> None:
    eta = seconds / step * (n_steps - step)
    print(f"\repoch {epoch}: batch {step}/{n_steps} loss {loss:8.2f} "
          f"({seconds / step:.2f} s/batch, epoch ETA {eta:4.0f} s)", end="", file=sys.stderr,
          flush=True)


def train_epoch(model: nn.Module, optimizer: torch.optim.Optimizer, samples: SampleSet,
                indices: np.ndarray, config: TrainConfig, epoch: int,
                verbose: bool = True, kep_samples: SampleSet | None = None) -> float:
    """One pass over ``indices`` in a seeded order; returns the mean loss.

    With ``kep_samples``, each sample's input is its key events with probability
    ``config.kep_fraction`` (:func:`kep_mask`).
    """
    n_true, n_false = desired_counts(config.window_ms)
    n_drain = drain_steps(model)
    order = np.random.default_rng([config.seed, epoch]).permutation(indices)
    use_kep = (None if kep_samples is None else
               kep_mask(len(samples), config.kep_fraction, config.seed, epoch))
    n_steps = (len(order) + config.batch - 1) // config.batch
    losses, start = [], time.perf_counter()
    model.train()
    for step in range(n_steps):
        chunk = order[step * config.batch:(step + 1) * config.batch]
        x = batch_input(samples, chunk, config.window_ms, n_drain, kep_samples, use_kep,
                        config.input)
        labels = torch.from_numpy(samples.labels[chunk])
        loss = spike_count_loss(model(x).sum(0), labels, n_true, n_false)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
        if verbose:
            show_progress(epoch, step + 1, n_steps, float(np.mean(losses)), time.perf_counter() - start)
    if verbose:
        print(file=sys.stderr)
    return float(np.mean(losses))


def validate(model: nn.Module, samples: SampleSet, val_idx: np.ndarray, config: TrainConfig,
             kep_samples: SampleSet | None) -> dict:
    """Validation accuracy on the raw windows and, with ``kep_samples``, on the key events,
    plus ``val_score``: their mix :math:`(1 - F) acc_{raw} + F acc_{KEP}` (module docstring)."""
    if not len(val_idx):
        return {}
    def score(source: SampleSet) -> float:
        counts = output_counts(model, source, config.window_ms, config.batch, val_idx, config.input)
        return accuracy(counts, samples.labels[val_idx])
    return validation_row(score(samples), None if kep_samples is None else score(kep_samples),
                          config.kep_fraction)


def validation_row(raw: float, kep: float | None, kep_fraction: float) -> dict:
    """``val_accuracy`` (raw windows), ``val_kep_accuracy`` (key events, when measured) and
    ``val_score``, :math:`(1 - F) acc_{raw} + F acc_{KEP}` (``acc_{raw}`` without KEP)."""
    if kep is None:
        return {"val_accuracy": raw, "val_score": raw}
    return {"val_accuracy": raw, "val_kep_accuracy": kep,
            "val_score": (1 - kep_fraction) * raw + kep_fraction * kep}


def train(model: nn.Module, samples: SampleSet, config: TrainConfig,
          checkpoint_dir: str | Path | None = None, verbose: bool = True,
          save_state: Callable[[dict, Path], None] = torch.save) -> TrainResult:
    """Train ``model`` in place; the result holds the history and the best state_dict.

    Every epoch's state_dict goes to ``save_state(state, checkpoint_dir / "epoch_NNN.pt")``.
    """
    desired_counts(config.window_ms)  # refuse a window without Table 3 counts up front
    kep_mask(0, config.kep_fraction, config.seed, 0)  # refuse a bad fraction up front
    spike_encoding(config.input)  # and an unknown input encoding
    train_idx, val_idx = prepare_run(samples, config)
    kep_samples = None
    if config.kep_fraction > 0:
        n = len(train_idx) + len(val_idx)
        kep_samples = kep_windows(samples.subset(np.arange(n)), config.window_ms, config.seed)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)

    def epoch_fn(epoch: int) -> dict:
        if epoch == 0:
            return {"epoch": 0} | validate(model, samples, val_idx, config, kep_samples)
        loss = train_epoch(model, optimizer, samples, train_idx, config, epoch, verbose,
                           kep_samples)
        return ({"epoch": epoch, "train_loss": round(loss, 4)}
                | validate(model, samples, val_idx, config, kep_samples))
    return run_epochs(model, config, epoch_fn, checkpoint_dir, verbose, save_state,
                      first_epoch=0)


def prepare_run(samples: SampleSet, config: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """Check the epoch and batch counts, seed torch, and split: ``(train, validation)``."""
    if config.epochs < 0 or config.batch < 1:
        raise ConfigError(f"epochs={config.epochs} must be >= 0 and batch={config.batch} >= 1")
    torch.manual_seed(config.seed)
    n = len(samples) if config.n_train is None else min(config.n_train, len(samples))
    return split_indices(n, config.val_fraction, config.seed)


def run_epochs(model: nn.Module, config: TrainConfig, epoch_fn, checkpoint_dir: str | Path | None,
               verbose: bool, save_state: Callable[[dict, Path], None] = torch.save,
               first_epoch: int = 1) -> TrainResult:
    """Call ``epoch_fn(epoch) -> row`` for epochs ``first_epoch .. config.epochs``; keep the
    best state (by the row's ``val_score``, then the lower ``train_loss``; a row without one,
    the start's, loses a tie) and save each epoch's state_dict with ``save_state``."""
    if first_epoch > config.epochs:
        raise ConfigError(f"epochs={config.epochs}: this scheme trains at least {first_epoch} epoch",
                          ["only the spiking schemes validate their start as epoch 0; give "
                           f"--epochs {first_epoch} or more"])
    result, start = TrainResult(config), time.perf_counter()
    best_key = (-1.0, -float("inf"))
    for epoch in range(first_epoch, config.epochs + 1):
        row = epoch_fn(epoch)
        result.history.append(row)
        key = (row.get("val_score", 0.0), -row.get("train_loss", float("inf")))
        if key > best_key:
            best_key, result.best_epoch = key, epoch
            result.best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        if checkpoint_dir is not None:
            Path(checkpoint_dir).mkdir(parents=True, exist_ok=True)
            save_state(model.state_dict(), Path(checkpoint_dir) / f"epoch_{epoch:03d}.pt")
        if verbose:
            print(f"epoch {epoch}: {row}  ({time.perf_counter() - start:.0f} s)", file=sys.stderr)
    result.seconds = time.perf_counter() - start
    return result

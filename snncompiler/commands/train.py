"""``snnc train``: train DodgeNet, or a baseline of the paper's comparison, on a synthetic data
set's indoor normal-light balls (schemes: :mod:`snncompiler.dodging.schemes`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from snncompiler.commands import FRACTION, SEED, add_format_option, bounded, count, print_json
from snncompiler.dodging.dataset import TRAIN_SET, load_set
from snncompiler.dodging.actions import DESIRED_COUNTS
from snncompiler.dodging.motion_init import DETECTOR_LAGS, INITS, delay_detectors
from snncompiler.dodging.schemes import SCHEMES, is_spiking, load_dodgenet_module, load_model, train_scheme
from snncompiler.dodging.train import TRAINED_LAYERS, TrainConfig
from snncompiler.errors import ConfigError
from snncompiler.events.prepare import DEFAULT_STEP_US
from snncompiler.frontends.architecture import TimeSpec
from snncompiler.frontends.checkpoint import write_checkpoint
from snncompiler.frontends.sequential import describe_module
from snncompiler.safe_files import check_output_file, write_file_atomically


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train", description="Train DodgeNet (models/dodgenet.py) on the indoor normal-light balls of a "
                    "data set: loss Eq. 9, Adam. Writes the best epoch as a self-describing "
                    "checkpoint (architecture + state_dict, for `snnc compile OUTPUT`) to OUTPUT, "
                    "a summary to OUTPUT with suffix .json, and every epoch's checkpoint to "
                    "the checkpoint directory. --scheme picks the network and its input: "
                    "ours (DodgeNet on the binned events), ef-snn (DodgeNet on the rate-coded "
                    "event frame), ef-ann (float CNN on the event frame), est-ann (learnt event "
                    "spike tensor + float CNN; both float schemes save plain state_dicts); all "
                    "under the same training policy.")
    parser.add_argument("--scheme", choices=SCHEMES, default="ours",
                        help="which network and input to train (default ours)")
    parser.add_argument("--data", required=True, type=Path,
                        help="data set directory (from `snnc dataset synth`)")
    parser.add_argument("--window", type=int, default=100, choices=sorted(DESIRED_COUNTS),
                        help="time window W in ms (default 100)")
    parser.add_argument("-o", "--output", required=True, type=Path,
                        help="where to write the trained self-describing checkpoint (.pt)")
    parser.add_argument("--epochs", type=bounded(int, 0, 100_000), default=TrainConfig.epochs,
                        help=f"passes over the training samples (default {TrainConfig.epochs}); "
                             "the start is validated as epoch 0 and kept if no epoch beats it, "
                             "so 0 writes the validated start (spiking schemes)")
    parser.add_argument("--batch", type=count(1 << 16), default=TrainConfig.batch,
                        help=f"samples per step (default {TrainConfig.batch})")
    parser.add_argument("--lr", type=bounded(float, 0.0, 10.0, low_open=True), default=TrainConfig.lr,
                        help=f"Adam learning rate (default {TrainConfig.lr})")
    parser.add_argument("--seed", type=SEED, default=TrainConfig.seed,
                        help="seed of the weights, the split and the batch order (default 0)")
    parser.add_argument("--n-train", type=count(1 << 24), default=None,
                        help="use only the first N training samples")
    parser.add_argument("--kep-fraction", type=FRACTION, default=TrainConfig.kep_fraction,
                        help="probability that a training sample's window is replaced by its "
                             "key events (KEP, as deployed), drawn per epoch and sample "
                             "(default 0: raw windows only)")
    parser.add_argument("--init", choices=INITS, default=TrainConfig.init,
                        help="start of the spiking schemes: random (torch's, as the paper; "
                             "the default) or motion (every layer set by hand to compute the "
                             "direction of motion, dodging/motion_init.py; the shipped weights "
                             "are this start, written with --epochs 0)")
    parser.add_argument("--fit-gains", type=bounded(int, 0, 1 << 24), default=0, metavar="N",
                        help="with --init motion: fit the start's four layer gains to the "
                             "window by grid search on the first N samples of the training "
                             "split (dodging/motion_fit.py; validation never seen), before "
                             "the epochs (default 0: the default gains)")
    parser.add_argument("--detector-lags", type=lags, default=(), metavar="D1,...,D8",
                        help="with --init motion: the first layer's detectors take their "
                             "inhibition through synaptic delays of these steps, one per "
                             "opponent pair (e.g. " + ",".join(map(str, DETECTOR_LAGS)) +
                             "); with --fit-gains the later gains are fitted again after. "
                             "The output is a self-describing checkpoint of that variant")
    parser.add_argument("--start", type=Path, default=None, metavar="WEIGHTS.pt",
                        help="train from these weights (a checkpoint `snnc train` wrote, or a "
                             "state_dict of the scheme's network) instead of --init's; the "
                             "output keeps the start's architecture (its delays too)")
    parser.add_argument("--train", dest="layers", choices=TRAINED_LAYERS, default=TrainConfig.layers,
                        help="what the epochs train: all layers (default), or the readout alone, "
                             "the last synapse layer on the cached spikes of the frozen layers "
                             "before it (dodging/readout_train.py; spiking schemes)")
    parser.add_argument("--threads", type=count(1024), default=None,
                        help="torch CPU threads (default: torch's choice; 1 is fastest on a "
                             "machine shared with other jobs)")
    parser.add_argument("--checkpoint-dir", type=Path, default=None,
                        help="checkpoint after every epoch (default: OUTPUT.checkpoints/)")
    add_format_option(parser)
    parser.set_defaults(func=run)


def lags(text: str) -> tuple[int, ...]:
    """``--detector-lags``: comma-separated whole numbers of steps."""
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not comma-separated whole numbers of steps") from None


def _checkpoint_writer(scheme: str, window_ms: int, detector_lags: tuple[int, ...] = (),
                       start: Path | None = None):
    """``save(state_dict, path)``, atomic: a self-describing checkpoint for a spiking scheme
    (what ``snnc compile`` reads: the network of ``start`` when given, else DodgeNet's, its
    first layer with delays when ``detector_lags`` are given), a plain state_dict for a
    float one."""
    import torch

    if not is_spiking(scheme):
        return lambda state, path: write_file_atomically(
            path, "the weights", lambda handle: torch.save(state, handle))
    dodgenet = load_dodgenet_module()
    network = dodgenet.build() if start is None else load_model(scheme, start)
    if detector_lags:
        delay_detectors(network, detector_lags)
    architecture = describe_module(network, dodgenet.INPUT_SHAPE,
                                   TimeSpec(steps=window_ms, step_us=DEFAULT_STEP_US))
    return lambda state, path: write_checkpoint(path, architecture, state)


def run(args: argparse.Namespace) -> int:
    import torch

    config = TrainConfig(window_ms=args.window, epochs=args.epochs, batch=args.batch,
                         lr=args.lr, seed=args.seed, n_train=args.n_train,
                         kep_fraction=args.kep_fraction, init=args.init, fit_gains=args.fit_gains,
                         detector_lags=args.detector_lags,
                         start=None if args.start is None else str(args.start), layers=args.layers)
    summary_path = args.output.with_suffix(".json")
    for path in (args.output, summary_path):  # before any work
        check_output_file(path, "the training output")
    samples = load_set(args.data, TRAIN_SET)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    save = _checkpoint_writer(args.scheme, config.window_ms, config.detector_lags, args.start)

    checkpoints = args.checkpoint_dir or args.output.with_name(args.output.name + ".checkpoints")
    _, result = train_scheme(args.scheme, samples, config, checkpoint_dir=checkpoints,
                             save_state=save)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    save(result.best_state, args.output)
    summary = result.as_dict() | {"scheme": args.scheme, "output": str(args.output),
                                  "checkpoints": str(checkpoints), "data": str(args.data)}
    text = json.dumps(summary, indent=2, sort_keys=True) + "\n"
    write_file_atomically(summary_path, "the training summary", lambda handle: handle.write(text.encode()))
    if args.format == "json":
        print_json(summary)
        return 0
    best = next(row for row in result.history if row["epoch"] == result.best_epoch)
    print(f"trained {config.epochs} epochs in {result.seconds:.0f} s; best epoch "
          f"{result.best_epoch}: {best}; written to {args.output}")
    return 0

"""``snnc pack MODEL [--weights W] -o OUT``: make a self-describing checkpoint.

The model (a ``.py`` definition with its state_dict, or a checkpoint to re-pack) is loaded as
``snnc compile`` loads it, its architecture is described as plain data
(:func:`~snncompiler.frontends.sequential.describe_module`, which checks that the description
rebuilds a network computing exactly what the model computes) and written with the weights as
one ``snnc-checkpoint`` (:mod:`snncompiler.frontends.checkpoint`): ``snnc compile OUT`` then
needs no Python definition.
"""

from __future__ import annotations

import argparse

from snncompiler.commands import add_format_option, bounded, count, print_json
from snncompiler.recipe import MAX_STEP_US, MAX_STEPS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "pack", description="Describe a model's architecture as plain data and save it with its weights "
                            "as one checkpoint that `snnc compile` and `snnc verify --model` read alone.")
    parser.add_argument("model", help="model definition (.py) or a checkpoint to re-pack")
    parser.add_argument("--weights", help="state_dict checkpoint for a .py model definition "
                                          "(default: <stem>.pt beside it)")
    parser.add_argument("-o", "--output", required=True, help="checkpoint to write (.pt)")
    parser.add_argument("--steps", type=count(MAX_STEPS), help="input steps of the window the model was trained "
                                                  "for (default: as recorded in a checkpoint, else not recorded)")
    parser.add_argument("--step-us", type=bounded(int, 1, MAX_STEP_US), default=1000,
                        help="event time per step in microseconds (default 1000: one per millisecond)")
    add_format_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from snncompiler.frontends.architecture import TimeSpec
    from snncompiler.errors import ConfigError
    from snncompiler.frontends.checkpoint import write_checkpoint
    from snncompiler.frontends.model_files import load_model
    from snncompiler.frontends.sequential import describe_module
    if (args.steps is not None and args.steps < 1) or args.step_us < 1:
        raise ConfigError(f"--steps {args.steps} and --step-us {args.step_us} must be at least 1")
    loaded = load_model(args.model, weights=args.weights)
    if loaded.module is None:
        raise ConfigError(f"{args.model} has no torch module to describe (it is {loaded.source})",
                          ["give the .py model definition and its --weights"])
    time = None if args.steps is None else TimeSpec(steps=args.steps, step_us=args.step_us)
    if time is None and loaded.architecture is not None:
        time = loaded.architecture.time
    architecture = describe_module(loaded.module, loaded.input_shape, time)
    path = write_checkpoint(args.output, architecture, loaded.module.state_dict())
    if args.format == "json":
        print_json({"model": loaded.source, "output": str(path), "architecture": architecture.to_data()})
        return 0
    print(f"packed {loaded.source}\n  -> {path}: snnc-checkpoint, {architecture.describe()}")
    return 0

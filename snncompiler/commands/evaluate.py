"""``snnc eval``: success rates of the compiled dodging network on the nine sets of Table 1."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from snncompiler.commands import SEED, add_format_option, bounded, count, print_json
from snncompiler.dodging.dataset import SET_NAMES, TRAIN_SET, load_set, synthesize_set
from snncompiler.dodging.evaluate import (CHUNK_SAMPLES, EvalTask, compile_dodgenet,
                                          evaluate_tasks, shipped_weights, window_set)
from snncompiler.dodging.shortcut import fit_position_classifier
from snncompiler.errors import ConfigError
from snncompiler.dodging.figures import plot_results, result_table
from snncompiler.recipe import MAX_STEPS
from snncompiler.safe_files import check_output_dir


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval", description="Success rates of the compiled DodgeNet per set, window and KEP, and the "
                            "position-only shortcut check (a logistic regression on event centroid, "
                            "spread and count per polarity, fitted on the training set's windows; a "
                            "set it scores above 60% on leaks position).")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--data", help="a data set folder written by `snnc dataset synth`")
    source.add_argument("--synth", type=count(100_000), metavar="N",
                        help="render N samples per set instead (seeded, not written)")
    parser.add_argument("--sets", nargs="+", default=list(SET_NAMES[1:]), choices=SET_NAMES,
                        help="which sets (default: the eight test sets)")
    parser.add_argument("--n", type=count(100_000), help="use the first N samples of each set")
    parser.add_argument("--windows", nargs="+", type=count(10_000), default=[30, 50, 100], help="windows W in ms")
    parser.add_argument("--kep", choices=("both", "on", "off"), default="both")
    parser.add_argument("--drain-steps", type=bounded(int, 0, MAX_STEPS), metavar="N",
                        help="steps run after each window before the outputs are read (default: "
                             "the network's latency, one per layer plus each layer's longest "
                             "synaptic delay: 7 + 32 = 39 for the shipped DodgeNet); the "
                             "decision comes N ms after the window, and a shorter drain cuts "
                             "off evidence still in flight")
    parser.add_argument("--weights", help="trained weights for DodgeNet's definition (default: "
                                          "models/dodgenet_w<W>.pt, else models/dodgenet.pt), or "
                                          "a self-describing checkpoint of a DodgeNet variant")
    parser.add_argument("--target", default="kapoho-bay")
    parser.add_argument("--no-float", action="store_true", help="skip the float model's figures")
    parser.add_argument("--seed", type=SEED, default=0)
    parser.add_argument("--jobs", type=count(64), default=1,
                        help="worker processes (default 1; the results are the same for any value)")
    parser.add_argument("-o", "--output", required=True, help="folder for builds, table, plot, JSON")
    add_format_option(parser)
    parser.set_defaults(func=run)


def show_chunks(done: int, total: int) -> None:
    print(f"\r[snnc] evaluated {done}/{total} chunks of up to {CHUNK_SAMPLES} samples",
          end="\n" if done == total else "", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    out = check_output_dir(args.output, "the evaluation")
    out.mkdir(parents=True, exist_ok=True)
    kep_modes = {"both": (False, True), "on": (True,), "off": (False,)}[args.kep]
    progress = lambda message: print(message, file=sys.stderr)  # noqa: E731
    compiled, tasks = {}, []
    data = Path(args.data) if args.data else None
    # The shortcut check is fitted on the training set: all of it with --data, else rendered.
    train = (load_set(data, TRAIN_SET) if data
             else synthesize_set(TRAIN_SET, args.synth or args.n or 40, args.seed))
    for window in args.windows:
        shortcut = fit_position_classifier(window_set(train, window, False))
        weights = Path(args.weights) if args.weights else shipped_weights(window)
        drain = "" if args.drain_steps is None else f"-drain{args.drain_steps}"
        build_dir = out / f"build-{weights.stem}{drain}"
        if build_dir not in compiled:
            compiled[build_dir] = compile_dodgenet(weights, args.target, build_dir, progress,
                                                   args.drain_steps)
        tasks += [EvalTask(build_dir, weights, name, window, kep, not args.no_float, data, args.n,
                           args.synth or args.n or 40, args.seed, shortcut)
                  for name in args.sets for kep in kep_modes]
    results = evaluate_tasks(tasks, args.jobs, compiled, progress=show_chunks)
    for task, result in zip(tasks, results):
        progress(f"[snnc] {task.set_name} W={task.window_ms} KEP={'on' if task.kep else 'off'}: "
                 f"chip {100 * result.chip_success:.1f}% ({task.weights.name}), position-only "
                 f"{100 * result.position_only_success:.1f}%")
    table = result_table(results)
    (out / "eval.md").write_text(table + "\n")
    (out / "eval.json").write_text(json.dumps([r.as_dict() for r in results], indent=2, sort_keys=True) + "\n")
    plot_results(results, out / "eval.png")
    if args.format == "json":
        print_json([r.as_dict() for r in results])
    else:
        print(table)
        print(f"\nwritten: {out / 'eval.md'}, {out / 'eval.json'}, {out / 'eval.png'}")
    return 0

"""``snnc demo``: the paper's system end to end on shipped defaults.

Renders a small seeded test set with the synthetic event camera (its default ``crossing`` scene:
the label is the direction of lateral motion), keeps the key events (KEP),
compiles the shipped DodgeNet for the target, runs the reference simulator event by event
through the build's event map, decodes the actions (Eq. 21) and prints the success rate with
the energy estimate next to the paper's measured figures.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snncompiler.commands import SEED, add_format_option, count, print_json
from snncompiler.dodging.actions import decode_action, desired_counts
from snncompiler.dodging.dataset import synthesize_set
from snncompiler.dodging.evaluate import (SHIPPED_SCENARIO, compile_dodgenet, evaluate_set,
                                          shipped_weights)
from snncompiler.events.synthetic import SCENARIOS
from snncompiler.safe_files import check_output_dir

DEMO_SETS = ("ball_indoor_normal", "human_indoor_normal")
WINDOW_MS = 100


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("demo")
    parser.add_argument("-o", "--output", default="build/demo", help="work folder (default build/demo)")
    parser.add_argument("--n", type=count(10_000), default=16, help="samples per set (default 16)")
    parser.add_argument("--target", default="kapoho-bay")
    parser.add_argument("--seed", type=SEED, default=1, help="test-set seed (training used 0)")
    parser.add_argument("--scenario", choices=SCENARIOS, default=SCENARIOS[0],
                        help=f"synthetic scene (default {SCENARIOS[0]}; the shipped weights were "
                             f"made for {SHIPPED_SCENARIO})")
    add_format_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_output_dir(args.output, "the demo's work folder")  # before any work
    progress = lambda message: print(message, file=sys.stderr)  # noqa: E731
    weights = shipped_weights(WINDOW_MS)
    compiled = compile_dodgenet(weights, args.target, Path(args.output) / "build", progress)
    program, model = compiled.program, compiled.model
    n_true = desired_counts(WINDOW_MS)[0]
    rows = []
    for name in DEMO_SETS:
        progress(f"[snnc] rendering {args.n} samples of {name} (seed {args.seed}) ...")
        samples = synthesize_set(name, args.n, args.seed, scenario=args.scenario)
        progress(f"[snnc] KEP and reference simulation of {name} ...")
        result = evaluate_set(program, model, samples, WINDOW_MS, use_kep=True, seed=args.seed,
                              drain_steps=compiled.drain_steps)
        actions = [decode_action(c, n_true) for c in result.chip_counts]
        rows.append((result, actions))
    measured = program.target.measured
    if args.format == "json":
        print_json({"weights": str(weights), "target": program.target.name, "scenario": args.scenario,
                    "shipped_scenario": SHIPPED_SCENARIO,
                    "sets": [{**r.as_dict(), "actions": [a.__dict__ for a in acts]} for r, acts in rows]})
        return 0
    print(f"DodgeNet ({weights.name}) compiled for {program.target.name}: "
          f"{len(program.tables.cores)} cores; window {WINDOW_MS} ms, KEP on, scene {args.scenario}")
    if args.scenario != SHIPPED_SCENARIO:
        print(f"note: the shipped weights were made for the {SHIPPED_SCENARIO} scene (they read "
              f"the direction of motion); {args.scenario} is another scene, so their figures here "
              f"say nothing about them (see models/dodgenet_training.md). "
              f"`snnc demo --scenario {SHIPPED_SCENARIO}` shows them on their own scene.")
    for result, actions in rows:
        print(f"\n{result.set_name}: {result.n_samples} samples, events {result.mean_events_raw:.0f} -> "
              f"{result.mean_events_used:.0f} after KEP "
              f"({100 * result.mean_events_used / max(result.mean_events_raw, 1):.1f}% kept)")
        for label, action in list(zip(result.chip_counts.tolist(), actions))[:4]:
            print(f"  counts {tuple(label)} -> object from {action.approach or '?'}, "
                  f"move {action.direction} at {action.speed:.2f}")
        print(f"  success on the chip {100 * result.chip_success:.1f}%  "
              f"(float model {100 * result.float_success:.1f}%, chip and float agree on "
              f"{100 * result.chip_float_agreement:.1f}%)")
        print(f"  energy estimate {result.energy_uj / 1000:.3f} mJ per inference (Davies 2018 "
              f"pre-silicon figures)" + (f"; the paper measured {measured.energy_per_inference_mj} mJ "
                                         f"and {measured.inferences_per_s:.0f} inf/s on Kapoho Bay"
                                         if measured else ""))
    return 0

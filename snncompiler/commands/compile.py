"""``snnc compile``: run the compiler on a model, by flags or from a YAML recipe."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snncompiler.commands import (add_format_option, add_model_options, bounded, count, model_overrides,
                                  print_json)
from snncompiler.pipeline import STAGES, compile_recipe
from snncompiler.recipe import MAX_STEPS, Recipe, resolve_recipe
from snncompiler.report.quantization import format_quantization_report, quantization_rows


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("compile")
    parser.add_argument("model", nargs="?", help="model file: a self-describing checkpoint (snnc train, snnc "
                        "pack), a .py definition, a torch.export archive (any suffix), .nir")
    parser.add_argument("--config", help="YAML recipe; flags given here override it")
    parser.add_argument("--weights", help="state_dict checkpoint for a .py model definition")
    parser.add_argument("--target", help="target name (see `snnc targets`) or board YAML path")
    parser.add_argument("-o", "--output", help="build directory to write (default: the recipe's "
                                               "output, else build/<model>-<target>)")
    parser.add_argument("--steps", type=count(MAX_STEPS), help="input time steps of one run")
    parser.add_argument("--weight-exponent", type=bounded(int, -64, 64), help="wgtExp of every layer (default 0)")
    add_model_options(parser)
    parser.add_argument("--until", choices=STAGES, default=STAGES[-1],
                        help="stop after this stage and print its report")
    add_format_option(parser)
    parser.set_defaults(func=run)


def _overrides(args: argparse.Namespace) -> dict:
    return {"model": args.model, "weights": args.weights, "target": args.target,
            "output": args.output, "time.steps": args.steps,
            "quantization.weight_exponent": args.weight_exponent, **model_overrides(args)}


def _summary(outcome) -> dict:
    """Cores used against the lower bound, chips, inter-chip routes and stage times."""
    parts, placement = outcome.partitioning, outcome.placement
    data = {"model": outcome.loaded.source, "target": outcome.target.name,
            "stage_seconds": {k: round(v, 3) for k, v in outcome.stage_seconds.items()}}
    if parts is not None:
        data.update(cores_used=parts.n_cores, lower_bound=parts.lower_bound.cores,
                    lower_bound_binding=parts.lower_bound.binding)
    if placement is not None:
        data.update(chips_used=placement.n_chips_used, inter_chip_routes=placement.inter_chip_routes)
    if outcome.build_dir is not None:
        data["build_dir"] = str(outcome.build_dir)
    return data


def default_output(recipe: Recipe) -> Path:
    """``build/<model stem>-<target name>`` (``network`` for a network declared in the recipe)."""
    model = "network" if recipe.model is None else Path(recipe.model).stem
    return Path("build") / f"{model}-{Path(recipe.target).stem}"


def run(args: argparse.Namespace) -> int:
    recipe = resolve_recipe(args.config, _overrides(args))
    if recipe.output is None and args.until == STAGES[-1]:
        recipe = recipe.model_copy(update={"output": str(default_output(recipe))})
    outcome = compile_recipe(recipe, until=args.until, progress=lambda m: print(m, file=sys.stderr))
    if args.until == "quantize":
        report = outcome.quantized.report
        if args.format == "json":
            print_json({**_summary(outcome), "layers": quantization_rows(report)})
        else:
            print(f"model {outcome.loaded.source} -> target {outcome.target.name}")
            print(format_quantization_report(report))
        return 0
    summary = _summary(outcome)
    if args.format == "json":
        print_json(summary)
        return 0
    print(f"model {summary['model']} -> target {summary['target']}")
    print(f"cores used {summary['cores_used']} (lower bound {summary['lower_bound']}, "
          f"bound by {summary['lower_bound_binding']})")
    if "chips_used" in summary:
        print(f"chips used {summary['chips_used']}, inter-chip routes {summary['inter_chip_routes']}")
    if "build_dir" in summary:
        print(f"build written to {summary['build_dir']}  (see `snnc inspect {summary['build_dir']}`, "
              f"report.html inside)")
    return 0

"""``snnc verify DIR [--model MODEL] [--input FILE]``: prove a build's tables match its network.

The same inputs (FILE, read as ``snnc simulate`` reads it, or ``--samples`` seeded random
sparse rasters of the recipe's ``time.steps`` at ``--rate``) run through the reference
simulator (the tables) and the quantized-graph simulator (the build's quantized network);
they must agree at every step, layer and neuron. With ``--model``, the float model runs too,
as it is (its agreement is reported, not required: plain float arithmetic is not the chip's)
and as its chip-equivalent float64 copy (which must spike exactly like the quantized network).

Exit codes: 0 all agree; 3 a mismatch (the first divergence is printed: step, layer,
neuron and its chip/core/compartment); 2 a user error (bad build, input or option).
"""

from __future__ import annotations

import argparse

import numpy as np

from snncompiler.artifact import Build, load
from snncompiler.commands import PROBABILITY, SEED, add_format_option, count, print_json
from snncompiler.errors import ConfigError
from snncompiler.sim.compare import agreement
from snncompiler.sim.inputs import check_tables_run, random_inputs, read_input
from snncompiler.sim.reference import load_program

#: Exit statuses: 0 agree, 3 a mismatch (2 is a user error, 1 an internal bug: see cli.py).
EXIT_OK, EXIT_MISMATCH = 0, 3
#: Most random input samples one verify runs.
MAX_SAMPLES = 1024


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "verify", description="Run the same inputs through the build's tables and its quantized network.",
        epilog="exit status: 0 the tables agree bit for bit; 3 a mismatch (the first divergence "
               "is printed); 2 a user error (bad build, input or option); 1 an internal bug")
    parser.add_argument("build", help="build directory written by snnc compile")
    parser.add_argument("--model", help="the float model (.py definition) to compare as well")
    parser.add_argument("--weights", help="state_dict checkpoint for a .py model definition")
    parser.add_argument("--input", help="spike raster or event file (default: random inputs)")
    parser.add_argument("--seed", type=SEED, default=0, help="seed of the random inputs")
    parser.add_argument("--samples", type=count(MAX_SAMPLES), default=4, help="random input samples")
    parser.add_argument("--rate", type=PROBABILITY, default=0.05, help="random input spike probability")
    add_format_option(parser)
    parser.set_defaults(func=run)


def float_runs(build: Build, model_path: str, weights: str | None, spikes: np.ndarray,
               output: str) -> dict[str, dict[str, np.ndarray]]:
    """Output spikes of the float model as it is and of its chip-equivalent copy."""
    import torch
    from snncompiler.frontends.model_files import load_model
    from snncompiler.nn.fixed_point import chip_equivalent
    from snncompiler.passes.quantize import quantize
    loaded = load_model(model_path, weights=weights, nir_options=build.manifest.recipe.nir)
    if loaded.module is None:
        raise ConfigError(f"{model_path} has no torch module to run",
                          ["give the .py model definition (and --weights)"])
    result = quantize(loaded.graph, build.target, build.manifest.recipe.quantization)
    x = torch.from_numpy(spikes.reshape(spikes.shape[0], spikes.shape[1], *build.tables.input_shape))
    runs = {}
    models = {"float": loaded.module.double(),
              "chip_equivalent": chip_equivalent(loaded.module, result.qgraph, build.target.chip.registers)}
    for name, module in models.items():
        with torch.no_grad():
            out = module(x.double()).numpy()
        runs[name] = {output: out.reshape(out.shape[0], out.shape[1], -1).astype(np.uint8)}
    return runs


def run(args: argparse.Namespace) -> int:
    build = load(args.build)
    program = load_program(build.tables, build.target)
    if args.input:
        spikes, from_events = read_input(args.input, build)
    else:
        spikes = random_inputs(build.tables, build.manifest.recipe.time, args.seed, args.samples, args.rate)
        from_events = False
    reference, checked, divergence = check_tables_run(program, build.qgraph, spikes, from_events)
    report = {"build": str(build.path), **checked}
    if args.model:
        for name, out in float_runs(build, args.model, args.weights, spikes, reference.output_name).items():
            report[f"reference_vs_{name}"] = agreement(reference.spikes, out)
    status = EXIT_OK if divergence is None else EXIT_MISMATCH
    if args.format == "json":
        print_json({**report, "ok": status == EXIT_OK})
        return status
    print(f"{build.path}: {report['steps']} steps x {report['samples']} sample(s)")
    for key, value in report.items():
        if key.startswith("reference_vs_"):
            layers = value["layers"]
            same = sum(v["identical"] for v in layers.values())
            print(f"{key}: {same}/{len(layers)} layers identical; output count difference max "
                  f"{value['output_count_diff_max']}, mean {value['output_count_diff_mean']:.3f}; "
                  f"decision agreement {value['decision_agreement']:.3f}")
    if divergence is not None:
        print(f"MISMATCH: {divergence.describe()}")
        print("the tables do not compute what the quantized network computes")
    else:
        print("ok: the tables reproduce the quantized network bit for bit")
    return status

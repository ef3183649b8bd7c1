"""``snnc export SOURCE --format netx|nir -o FILE``: write a network in an exchange format.

SOURCE is a build directory (from ``snnc compile``) or a model file (as ``snnc compile`` takes
it). ``netx`` writes the quantized network for lava-dl (:mod:`snncompiler.export.netx`): from a
build directory its quantized graph, from a model file the graph quantized for ``--target``.
``nir`` writes the float graph (:mod:`snncompiler.export.nir_export`), so it needs the model
file: a build directory holds only the integers. ``--dt-s`` is the network's time step both
ways: of a ``.nir`` source (with ``--nir-flavor``) and written into a NIR output (default 1 ms).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from snncompiler.commands import add_model_options, model_overrides
from snncompiler.errors import ArtifactError
from snncompiler.frontends.nir_options import DEFAULT_DT_S, DEFAULT_TARGET
from snncompiler.recipe import Recipe, resolve_recipe
from snncompiler.safe_files import check_output_file

FORMATS = ("netx", "nir")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("export")
    parser.add_argument("source", help="build directory, or model file (.py, .pt2, .nir)")
    parser.add_argument("--format", choices=FORMATS, required=True, help="netx (HDF5 for lava-dl) or nir")
    parser.add_argument("-o", "--output", required=True, help="file to write")
    parser.add_argument("--target", default=DEFAULT_TARGET,
                        help=f"target to quantize a model file for (netx; default {DEFAULT_TARGET})")
    parser.add_argument("--weights", help="state_dict for a .py model definition")
    add_model_options(parser)
    parser.set_defaults(func=run)


def _options(args: argparse.Namespace) -> Recipe:
    """The flags as a validated recipe (its ``nir`` and ``quantization`` sections)."""
    return resolve_recipe(None, {"model": args.source, "target": args.target, **model_overrides(args)})


def _load_graph(args: argparse.Namespace):
    from snncompiler.frontends.model_files import load_model
    return load_model(args.source, weights=args.weights, nir_options=_options(args).nir).graph


def _quantized(args: argparse.Namespace):
    """The quantized graph of a build directory, or of a model file quantized for --target."""
    if Path(args.source).is_dir():
        from snncompiler.artifact import load
        return load(args.source).qgraph
    from snncompiler.passes.quantize import quantize
    from snncompiler.target import load_target
    return quantize(_load_graph(args), load_target(args.target), _options(args).quantization).qgraph


def run(args: argparse.Namespace) -> int:
    check_output_file(args.output, f"the {args.format} file")  # before any work
    if args.format == "netx":
        from snncompiler.export.netx import write_netx
        qgraph = _quantized(args)
        path = write_netx(qgraph, args.output)
        pools = [layer.name for layer in qgraph.layers if "Pool" in layer.op]
        note = (f"; pooling layers {', '.join(pools)} written as grouped conv layers with their "
                "uniform weights (netx cannot load pool layers)") if pools else ""
        print(f"wrote {path}: {len(qgraph.layers)} layers for lava-dl netx{note}")
        return 0
    if Path(args.source).is_dir():
        raise ArtifactError(f"{args.source} is a build directory, which holds only the quantized "
                            "integers, not the float graph NIR describes",
                            ["pass the model file instead: snnc export model.py --format nir -o net.nir"])
    from snncompiler.export.nir_export import write_nir
    graph = _load_graph(args)
    dt_s = DEFAULT_DT_S if args.dt_s is None else args.dt_s
    path = write_nir(graph, args.output, dt_s=dt_s)
    print(f"wrote {path}: {len(graph.nodes)} nodes as NIR (dt = {dt_s:g} s, forward Euler)")
    return 0

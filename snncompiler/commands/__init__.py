"""One module per ``snnc`` sub-command; each defines ``register(subparsers)``."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def add_format_option(parser: argparse.ArgumentParser) -> None:
    """The ``--format text|json`` option every reporting command takes."""
    parser.add_argument("--format", choices=("text", "json"), default="text",
                        help="print a human-readable report (text) or JSON")


def print_json(data: Any) -> None:
    """Print ``data`` as deterministic JSON (sorted keys) on stdout."""
    json.dump(data, sys.stdout, indent=2, sort_keys=True)
    sys.stdout.write("\n")


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """How a model file is read and quantized, shared by ``compile`` and ``export``."""
    parser.add_argument("--dt-s", type=float,
                        help="seconds per step of a .nir model (its decays depend on it; snnTorch 1e-4, "
                             "Norse 1e-3 by default, lava-dl 2^-12); default: the file's metadata or the flavor's")
    parser.add_argument("--nir-flavor",
                        help="exporter conventions of a .nir model: spec (default), snntorch, norse, lava-dl "
                             "(README: what each changes)")
    parser.add_argument("--bias-exponent", type=int,
                        help="biasExp of every biased layer (default: the smallest that fits; netx needs 6)")


def model_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The recipe keys of :func:`add_model_options`' flags."""
    return {"nir.dt_s": args.dt_s, "nir.flavor": args.nir_flavor,
            "quantization.bias_exponent": args.bias_exponent}

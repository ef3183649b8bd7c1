"""One module per ``snnc`` sub-command; each defines ``register(subparsers)``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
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
    parser.add_argument("--dt-s", type=bounded(float, 0.0, 1.0, low_open=True),
                        help="seconds per step of a .nir model (its decays depend on it; snnTorch 1e-4, "
                             "Norse 1e-3 by default, lava-dl 2^-12); default: the file's metadata or the flavor's")
    parser.add_argument("--nir-flavor",
                        help="exporter conventions of a .nir model: spec (default), snntorch, norse, lava-dl "
                             "(README: what each changes)")
    parser.add_argument("--bias-exponent", type=bounded(int, -64, 64),
                        help="biasExp of every biased layer (default: the smallest that fits; netx needs 6)")


def model_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The recipe keys of :func:`add_model_options`' flags."""
    return {"nir.dt_s": args.dt_s, "nir.flavor": args.nir_flavor,
            "quantization.bias_exponent": args.bias_exponent}


def bounded(kind: type, low: float, high: float, *, low_open: bool = False) -> Callable[[str], Any]:
    """An argparse ``type=``: ``kind(text)`` within ``low..high`` (``low`` excluded when
    ``low_open``); nan, inf and out-of-range values are refused at parse time (exit 2) with the
    legal range in the message."""
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        below = value <= low if low_open else value < low
        if (kind is float and not math.isfinite(value)) or below or value > high:
            raise argparse.ArgumentTypeError(
                f"{text} is outside {'(' if low_open else '['}{low:g}, {high:g}]")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


#: The common option kinds: a seed, a count of at least one, a probability.
SEED = bounded(int, 0, 2**32 - 1)
PROBABILITY = bounded(float, 0.0, 1.0, low_open=True)
#: A time window in milliseconds: above zero, at most a day.
WINDOW_MS = bounded(float, 0.0, 86_400_000.0, low_open=True)
FRACTION = bounded(float, 0.0, 1.0)


def count(high: int) -> Callable[[str], int]:
    """An integer option of at least 1 and at most ``high``."""
    return bounded(int, 1, high)

"""The ``snnc`` command line: one sub-command per module in :mod:`snncompiler.commands`.

A user error (:class:`~snncompiler.errors.SnncError`) is printed without a traceback and
exits 2; anything else is an internal bug, printed with its traceback, exiting 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from snncompiler import __version__
from snncompiler.errors import SnncError

#: Sub-command modules under snncompiler.commands, each with ``register(subparsers)``.
COMMAND_MODULES = ("targets", "compile", "pack", "events", "kep", "export", "inspect", "dataset",
                   "train", "simulate", "verify", "run", "evaluate", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="snnc", description="Compile spiking networks from PyTorch onto Intel Loihi 1.")
    parser.add_argument("--version", action="version", version=f"snnc {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module_name in COMMAND_MODULES:
        importlib.import_module(f"snncompiler.commands.{module_name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``snnc``; returns the exit status (0 ok, 2 user error, 1 internal bug)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SnncError as exc:
        print(f"error: {exc.message}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (e.g. `| head`): nothing left to say
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception:  # an internal bug: show everything
        traceback.print_exc()
        print("internal error: this is a bug in snnc, please report it with the traceback above",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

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

#: Every sub-command: name -> (module under snncompiler.commands, one-line help). The module's
#: ``register(subparsers)`` adds the command's own parser; it is imported only when its command
#: runs, so ``snnc --help`` and a light command never load torch, matplotlib or the compiler.
COMMANDS = {
    "targets": ("targets", "list the hardware targets, or show one"),
    "compile": ("compile", "compile a model for a Loihi target"),
    "pack": ("pack", "write a self-describing checkpoint (architecture + weights)"),
    "events": ("events", "inspect event-camera recordings"),
    "kep": ("kep", "extract key events (KEP, paper section III-B)"),
    "export": ("export", "write a build or model as Lava netx HDF5 or NIR"),
    "inspect": ("inspect", "show a build's core placement: utilization per chip, core and layer"),
    "dataset": ("dataset", "make the dodging data set"),
    "train": ("train", "train DodgeNet on the synthetic balls"),
    "simulate": ("simulate", "run a build's tables on input spikes or events"),
    "verify": ("verify", "check a build's tables against its network"),
    "run": ("run", "the robot loop: stream events in, actions out"),
    "eval": ("evaluate", "success rate per data set, window and KEP, on the chip and in float"),
    "experiment": ("experiment", "the paper's comparison: fig6, table4, table5, table6 or all"),
    "demo": ("demo", "event camera -> KEP -> compiled DodgeNet on the reference simulator -> "
                     "dodge actions"),
}


def _chosen_command(argv: list[str]) -> str | None:
    """The sub-command named on the command line (the first word that is not an option)."""
    words = [word for word in argv if not word.startswith("-")]
    return words[0] if words and words[0] in COMMANDS else None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``snnc`` parser; only the command ``argv`` names (all, when ``argv`` is None) gets
    its full parser, the others are listed with their help line."""
    parser = argparse.ArgumentParser(
        prog="snnc", description="Compile spiking networks from PyTorch onto Intel Loihi 1.")
    parser.add_argument("--version", action="version", version=f"snnc {__version__}")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = None if argv is None else _chosen_command(argv)
    for name, (module_name, help_text) in COMMANDS.items():
        if argv is None or name == chosen:
            module = importlib.import_module(f"snncompiler.commands.{module_name}")
            module.register(_WithHelp(subparsers, help_text))
        else:
            subparsers.add_parser(name, help=help_text)
    return parser


class _WithHelp:
    """The sub-parsers action as a command module sees it: ``add_parser`` fills in the
    command's help line from :data:`COMMANDS`."""

    def __init__(self, subparsers: argparse._SubParsersAction, help_text: str) -> None:
        self._subparsers, self._help = subparsers, help_text

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        return self._subparsers.add_parser(name, help=self._help, **kwargs)


def main(argv: list[str] | None = None) -> int:
    """Run ``snnc``; returns the exit status (0 ok, 2 user error, 1 internal bug)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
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

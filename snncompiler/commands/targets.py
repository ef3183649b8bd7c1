"""``snnc targets``: list the hardware targets, or show one."""

from __future__ import annotations

import argparse

import yaml

from snncompiler.commands import add_format_option, print_json
from snncompiler.target import list_target_names, load_target


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("targets")
    add_format_option(parser)
    sub = parser.add_subparsers(dest="targets_command", metavar="show")
    show = sub.add_parser("show", help="print one target's every number")
    show.add_argument("name", help="target name (see `snnc targets`) or path to a YAML file")
    add_format_option(show)
    parser.set_defaults(func=run)


def _summary(name: str) -> dict:
    target = load_target(name)
    return {"name": target.name, "chips": target.n_chips, "cores": target.n_cores,
            "compartments": target.n_compartments, "chip": target.chip.name}


def run(args: argparse.Namespace) -> int:
    if args.targets_command == "show":
        data = load_target(args.name).model_dump()
        if args.format == "json":
            print_json(data)
        else:
            print(yaml.safe_dump(data, sort_keys=False), end="")
        return 0
    rows = [_summary(name) for name in list_target_names()]
    if args.format == "json":
        print_json(rows)
        return 0
    print(f"{'target':<18}{'chips':>6}{'cores':>8}{'compartments':>14}")
    for row in rows:
        print(f"{row['name']:<18}{row['chips']:>6}{row['cores']:>8}{row['compartments']:>14,}")
    return 0

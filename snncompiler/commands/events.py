"""``snnc events info FILE``: what an event recording holds."""

from __future__ import annotations

import argparse

import numpy as np

from snncompiler.commands import add_format_option, print_json
from snncompiler.commands.event_options import add_reader_options, read_from_args
from snncompiler.events.types import EventStream


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("events")
    sub = parser.add_subparsers(dest="events_command", metavar="info", required=True)
    info = sub.add_parser("info", help="events, duration, rate, resolution, polarity balance")
    add_reader_options(info)
    add_format_option(info)
    parser.set_defaults(func=run)


def summarize(stream: EventStream) -> dict:
    """The numbers ``snnc events info`` prints."""
    n = len(stream)
    duration_s = stream.duration_us / 1e6
    return {"source": stream.source, "events": n, "width": stream.width,
            "height": stream.height, "duration_s": duration_s,
            "rate_events_per_s": n / duration_s if duration_s else 0.0,
            "on_fraction": float(np.mean(stream.events["p"])) if n else 0.0,
            "t_first_us": int(stream.events["t"][0]) if n else None,
            "t_last_us": int(stream.events["t"][-1]) if n else None}


def run(args: argparse.Namespace) -> int:
    data = summarize(read_from_args(args))
    if args.format == "json":
        print_json(data)
        return 0
    print(f"{data['source']}\n  events      {data['events']:,}\n"
          f"  resolution  {data['width']}x{data['height']}\n"
          f"  duration    {data['duration_s']:.6f} s\n"
          f"  rate        {data['rate_events_per_s']:,.0f} events/s\n"
          f"  polarity    {100 * data['on_fraction']:.1f}% ON, "
          f"{100 * (1 - data['on_fraction']):.1f}% OFF")
    return 0

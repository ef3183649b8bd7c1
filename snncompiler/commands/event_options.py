"""The event-recording options ``snnc events`` and ``snnc kep`` share, and reading by them."""

from __future__ import annotations

import argparse

from snncompiler.events.readers import FORMATS, TEXT_COLUMNS, read_events
from snncompiler.events.types import EventStream

#: Widest sensor side accepted (event coordinates are 16-bit).
MAX_SENSOR_SIDE = 1 << 16


def sensor_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` (e.g. ``346x260``) as an argparse type."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not WIDTHxHEIGHT, e.g. 346x260") from None
    if not (0 < width <= MAX_SENSOR_SIDE and 0 < height <= MAX_SENSOR_SIDE):
        raise argparse.ArgumentTypeError(f"{text}: width and height must be 1..{MAX_SENSOR_SIDE}")
    return width, height


def add_reader_options(parser: argparse.ArgumentParser) -> None:
    """The options of :func:`~snncompiler.events.readers.read_events`, as flags."""
    parser.add_argument("file", help="event recording (.aedat4, .bag, .txt, .npz, .h5)")
    parser.add_argument("--file-format", choices=FORMATS, help="format (default: by suffix)")
    parser.add_argument("--topic", help="ROS bag topic (needed when a bag has several)")
    parser.add_argument("--columns", choices=TEXT_COLUMNS,
                        help="text column order: txyp (t in s) or xypt (t in us)")
    parser.add_argument("--sensor-size", type=sensor_size, metavar="WxH",
                        help="sensor size, required for text files, e.g. 346x260")


def read_from_args(args: argparse.Namespace) -> EventStream:
    """The recording the :func:`add_reader_options` flags name."""
    return read_events(args.file, format=args.file_format, topic=args.topic,
                       columns=args.columns, sensor_size=args.sensor_size)

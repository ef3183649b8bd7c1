"""Readers (and our own writers) for event-camera recordings, all returning one type.

Every reader returns an :class:`~snncompiler.events.types.EventStream` of
:data:`~snncompiler.events.types.EVENT_DTYPE` (t in microseconds). Formats, picked by
:func:`read_events` from the file suffix unless ``format`` says otherwise:

``aedat4`` (``.aedat4``)
    AEDAT 4.0 as written by DV, decoded with the ``aedat`` package; the sensor size is read
    from the file's event stream description.
``bag`` (``.bag``)
    ROS1 bag read with ``rosbags`` (no ROS install). ``dvs_msgs/EventArray`` (rpg_dvs_ros,
    DAVIS) is decoded by viewing the raw ROS1 records with NumPy: after the header, height,
    width and the array length, each ``dvs_msgs/Event`` is 13 packed bytes
    ``x:u16 y:u16 sec:u32 nsec:u32 polarity:u8``, and ``t = sec * 10^6 + nsec // 1000``.
    ``event_camera_msgs/EventPacket`` with encoding ``evt3`` (Prophesee) is decoded by
    :func:`decode_evt3`. Where a bag holds several event topics, ``topic`` must name one.
``text`` (``.txt``, ``.csv``)
    One event per line, whitespace or comma separated, ``#`` comments. The column order cannot
    be told from the file, so ``columns`` must say it: ``"txyp"`` (uzh-rpg Event Camera
    Dataset: t in seconds, float) or ``"xypt"`` (rpg_dvs_ros dvs_file_writer: t in integer
    microseconds). ``sensor_size=(width, height)`` is required too. A wrong choice is caught:
    coordinates must be non-negative integers inside the sensor, polarity in {0, 1}, xypt
    times integers, and times non-decreasing.
``npz`` / ``hdf5`` (``.npz``, ``.h5``, ``.hdf5``)
    Our own files, written by :func:`write_events_npz` / :func:`write_events_hdf5`: columns
    ``t x y p`` plus ``width``, ``height`` and ``format_version``. Read without pickle.

Anything that cannot be decoded raises :class:`~snncompiler.errors.EventFormatError` naming
the file and the fix.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from snncompiler.errors import EventFormatError
from snncompiler.events.evt3 import decode_evt3
from snncompiler.events.types import EVENT_DTYPE, EventStream, make_events
from snncompiler.safe_files import check_hdf5_sizes, check_input, load_npz, write_file_atomically

#: Version written into our npz/HDF5 files.
FORMAT_VERSION = 1
FORMATS = ("aedat4", "bag", "text", "npz", "hdf5")
SUFFIX_FORMATS = {".aedat4": "aedat4", ".bag": "bag", ".txt": "text", ".csv": "text",
                  ".npz": "npz", ".h5": "hdf5", ".hdf5": "hdf5"}
TEXT_COLUMNS = ("txyp", "xypt")
#: Text files are parsed this many lines at a time (memory follows the events, not the text).
_TEXT_CHUNK_LINES = 1 << 16
#: Longest line of a text event file, in characters (four numbers and separators).
_MAX_TEXT_LINE = 256
#: Most events one recording may hold (16 bytes each once decoded).
MAX_EVENTS = 1 << 26
#: Latest event time accepted, in microseconds (about 146 years: far from int64 overflow).
MAX_TIME_US = 2.0 ** 62 / 1000
DVS_EVENT_ARRAY = "dvs_msgs/msg/EventArray"
EVENT_PACKET = "event_camera_msgs/msg/EventPacket"
#: One ``dvs_msgs/Event`` in a ROS1 record: 13 packed little-endian bytes.
_DVS_EVENT_RAW = np.dtype({"names": ["x", "y", "sec", "nsec", "p"],
                           "formats": ["<u2", "<u2", "<u4", "<u4", "u1"],
                           "offsets": [0, 2, 4, 8, 12], "itemsize": 13})


def read_events(path: str | Path, *, format: str | None = None, topic: str | None = None,
                columns: str | None = None,
                sensor_size: tuple[int, int] | None = None) -> EventStream:
    """Read an event recording of any supported format (see the module docstring).

    Parameters
    ----------
    path
        The file.
    format
        One of :data:`FORMATS`; by default chosen from the suffix.
    topic
        ROS bag topic, required when a bag holds more than one event topic.
    columns
        Text column order, ``"txyp"`` or ``"xypt"`` (required for text files).
    sensor_size
        ``(width, height)``; required for text files, checked against the file otherwise.
    """
    path = check_input(path, "event file", EventFormatError)
    fmt = format or SUFFIX_FORMATS.get(path.suffix.lower())
    if fmt not in FORMATS:
        raise EventFormatError(
            f"{path}: cannot tell the event format from the suffix {path.suffix!r}",
            [f"pass format= one of {', '.join(FORMATS)}"])
    if fmt == "text":
        stream = read_text(path, columns=columns, sensor_size=sensor_size)
    else:
        reader = {"aedat4": read_aedat4, "npz": read_npz, "hdf5": read_hdf5}.get(fmt)
        stream = read_bag(path, topic=topic) if fmt == "bag" else reader(path)
        _check_sensor_size(stream, sensor_size)
    return stream


def _check_sensor_size(stream: EventStream, sensor_size: tuple[int, int] | None) -> None:
    if sensor_size is not None and tuple(sensor_size) != (stream.width, stream.height):
        raise EventFormatError(
            f"{stream.source}: the file says the sensor is {stream.width}x{stream.height}, "
            f"but sensor_size={sensor_size[0]}x{sensor_size[1]} was given",
            ["drop the sensor size option, or check the file is the one you meant"])


def read_aedat4(path: str | Path) -> EventStream:
    """Read the polarity events of an AEDAT 4.0 file (``aedat`` package)."""
    import aedat

    path = Path(path)
    try:
        decoder = aedat.Decoder(str(path))
        streams = decoder.id_to_stream()
        sizes = [(s["width"], s["height"]) for s in streams.values() if s["type"] == "events"]
        if not sizes:
            raise EventFormatError(f"{path}: the AEDAT 4 file holds no event stream")
        chunks, n_events = [], 0
        for packet in decoder:
            if "events" in packet:
                chunks.append(packet["events"])
                n_events += len(packet["events"])
                _check_event_count(path, n_events)
    except RuntimeError as exc:  # the decoder's error for bad or short files
        raise EventFormatError(f"{path}: not a readable AEDAT 4 file ({exc})",
                               ["the file may be truncated or of another format"]) from exc
    raw = np.concatenate(chunks) if chunks else np.empty(0, [("t", "<u8"), ("x", "<u2"),
                                                             ("y", "<u2"), ("on", "?")])
    events = make_events(raw["t"].astype(np.int64), raw["x"], raw["y"], raw["on"])
    width, height = sizes[0]
    return EventStream(events, int(width), int(height), str(path))


def read_bag(path: str | Path, *, topic: str | None = None) -> EventStream:
    """Read one event topic of a ROS1 bag (``dvs_msgs/EventArray`` or evt3 ``EventPacket``)."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    path = Path(path)
    try:
        with AnyReader([path]) as reader:
            connections = _event_connections(path, reader.connections, topic)
            records = [raw for _, _, raw in reader.messages(connections=connections)]
        if connections[0].msgtype == DVS_EVENT_ARRAY:
            events, width, height = _decode_dvs_records(path, records)
        else:
            events, width, height = _decode_packet_records(path, records)
    except EventFormatError:
        raise
    except AnyReaderError as exc:
        raise EventFormatError(f"{path}: not a readable ROS1 bag ({exc})",
                               ["the bag may be truncated or not a bag"]) from exc
    except Exception as exc:  # rosbags' ReaderError, UnicodeDecodeError, struct errors, ...
        raise EventFormatError(f"{path}: a corrupt ROS1 bag ({type(exc).__name__}: {str(exc)[:200]})",
                               ["the bag may be truncated or damaged"]) from None
    return EventStream(events, width, height, f"{path}:{connections[0].topic}")


def _check_event_count(path: Path, n_events: int) -> None:
    if n_events > MAX_EVENTS:
        raise EventFormatError(f"{path}: more than {MAX_EVENTS:,} events",
                               ["cut the recording into shorter files"])


def _event_connections(path: Path, connections, topic: str | None) -> list:
    supported = (DVS_EVENT_ARRAY, EVENT_PACKET)
    topics = sorted({c.topic for c in connections if c.msgtype in supported})
    if topic is None and len(topics) == 1:
        topic = topics[0]
    chosen = [c for c in connections if c.topic == topic and c.msgtype in supported]
    if not chosen:
        listing = ", ".join(f"{c.topic} ({c.msgtype})" for c in connections) or "none"
        why = "holds several event topics" if topic is None and topics else (
            f"has no event topic {topic!r}" if topic else "has no event topic")
        raise EventFormatError(f"{path}: the bag {why}",
                               [f"topics in the bag: {listing}",
                                f"readable types: {', '.join(supported)}; choose with topic="])
    return chosen


def _ros1_string_end(path: Path, record: memoryview, offset: int) -> int:
    """Offset just past a ROS1 string (``u32`` length + bytes) that starts at ``offset``."""
    if offset + 4 > len(record):
        raise EventFormatError(f"{path}: an event message is cut short (corrupt bag)")
    return offset + 4 + int(np.frombuffer(record, "<u4", 1, offset)[0])


def _decode_dvs_records(path: Path, records: list[bytes]) -> tuple[np.ndarray, int, int]:
    """Raw ROS1 ``dvs_msgs/EventArray`` records -> events, width, height (NumPy views)."""
    chunks, sizes = [], set()
    for record in map(memoryview, records):
        offset = _ros1_string_end(path, record, 12)  # seq, stamp (sec, nsec), frame_id
        if offset + 12 > len(record):
            raise EventFormatError(f"{path}: an EventArray message is cut short (corrupt bag)")
        height, width, n = np.frombuffer(record, "<u4", 3, offset)
        offset += 12
        if len(record) - offset != n * _DVS_EVENT_RAW.itemsize:
            raise EventFormatError(
                f"{path}: an EventArray message says {n} events but holds "
                f"{len(record) - offset} bytes ({n * _DVS_EVENT_RAW.itemsize} expected)",
                ["the bag is corrupt"])
        sizes.add((int(width), int(height)))
        chunks.append(np.frombuffer(record, _DVS_EVENT_RAW, int(n), offset))
        _check_event_count(path, sum(len(c) for c in chunks))
    if len(sizes) > 1:
        raise EventFormatError(f"{path}: EventArray messages disagree on the sensor size "
                               f"({sorted(sizes)})")
    if not sizes:
        raise EventFormatError(f"{path}: the event topic holds no message")
    raw = np.concatenate(chunks)
    t_us = raw["sec"].astype(np.int64) * 1_000_000 + raw["nsec"].astype(np.int64) // 1000
    (width, height), = sizes
    return make_events(t_us, raw["x"], raw["y"], raw["p"] != 0), width, height


def _decode_packet_records(path: Path, records: list[bytes]) -> tuple[np.ndarray, int, int]:
    """Raw ROS1 ``event_camera_msgs/EventPacket`` records (evt3) -> events, width, height."""
    payloads, sizes, encodings = [], set(), set()
    for record in map(memoryview, records):
        offset = _ros1_string_end(path, record, 12)
        height, width = np.frombuffer(record, "<u4", 2, offset)
        offset += 24  # height, width, seq (u64), time_base (u64)
        end = _ros1_string_end(path, record, offset)
        encodings.add(bytes(record[offset + 4:end]).decode("ascii", "replace"))
        big_endian = record[end]
        payload_end = _ros1_string_end(path, record, end + 1)
        if payload_end != len(record) or big_endian:
            raise EventFormatError(f"{path}: an EventPacket message is malformed or big-endian")
        payloads.append(np.frombuffer(record, np.uint8, payload_end - end - 5, end + 5))
        sizes.add((int(width), int(height)))
    if len(sizes) != 1:
        raise EventFormatError(f"{path}: EventPacket messages give sensor sizes {sorted(sizes)}")
    _check_event_count(path, sum(len(p) for p in payloads) // 2)
    if encodings != {"evt3"}:
        raise EventFormatError(f"{path}: EventPacket encoding {sorted(encodings)} is not "
                               "supported", ["only the evt3 encoding is decoded"])
    (width, height), = sizes
    events = decode_evt3(np.concatenate(payloads), source=str(path))
    return events, width, height


def read_text(path: str | Path, *, columns: str | None,
              sensor_size: tuple[int, int] | None) -> EventStream:
    """Read a text event file in the column order ``columns`` (see the module docstring)."""
    path = Path(path)
    problems = []
    if columns not in TEXT_COLUMNS:
        problems.append(f"columns={columns!r}: choose 'txyp' (uzh-rpg, t in seconds) or "
                        "'xypt' (rpg_dvs_ros file writer, t in microseconds)")
    if sensor_size is None:
        problems.append("sensor_size=(width, height) is required: a text file does not say it")
    if problems:
        raise EventFormatError(f"{path}: a text event file needs explicit options", problems)
    table = _load_table(path)
    cols = dict(zip(columns, table.T))
    width, height = (int(v) for v in sensor_size)
    problems = _text_problems(cols, columns, width, height)
    if problems:
        raise EventFormatError(f"{path}: the file does not read as {columns!r} columns of a "
                               f"{width}x{height} sensor", problems + [
                                   "check the columns option (txyp or xypt) and sensor_size"])
    t_us = np.rint(cols["t"] * 1e6) if columns == "txyp" else cols["t"]
    events = make_events(t_us.astype(np.int64), cols["x"], cols["y"], cols["p"])
    return EventStream(events, width, height, str(path))


def _text_rows(path: Path, handle) -> list[str]:
    """Up to :data:`_TEXT_CHUNK_LINES` data lines (commas as spaces), [] at the end."""
    rows = []
    while len(rows) < _TEXT_CHUNK_LINES:
        line = handle.readline(_MAX_TEXT_LINE + 1)
        if not line:
            break
        if len(line) > _MAX_TEXT_LINE:
            raise EventFormatError(f"{path}: a line is longer than {_MAX_TEXT_LINE} characters",
                                   ["one event per line: four numbers"])
        if line.strip() and not line.startswith("#"):
            rows.append(line.replace(",", " "))
    return rows


def _load_table(path: Path) -> np.ndarray:
    """The file's numbers as ``[n, 4]`` float64, parsed in chunks of lines."""
    chunks, n_rows = [], 0
    try:
        with path.open("r", encoding="ascii", errors="strict", newline="") as handle:
            while rows := _text_rows(path, handle):
                chunk = np.loadtxt(rows, dtype=np.float64, ndmin=2, comments="#")
                if chunk.shape[1] != 4:
                    raise EventFormatError(f"{path}: expected 4 columns, found {chunk.shape[1]}")
                n_rows += len(chunk)
                _check_event_count(path, n_rows)
                chunks.append(chunk)
    except (ValueError, UnicodeDecodeError) as exc:
        raise EventFormatError(f"{path}: not a table of numbers ({str(exc)[:200]})") from None
    return np.concatenate(chunks) if chunks else np.zeros((0, 4))


def _text_problems(cols: dict, columns: str, width: int, height: int) -> list[str]:
    bad_rows = ~np.isfinite(np.stack(list(cols.values()))).all(axis=0)
    if bad_rows.any():
        return [f"{int(bad_rows.sum())} lines hold nan or inf (first: line of event "
                f"{int(np.flatnonzero(bad_rows)[0])})"]
    problems = []
    for name, limit in (("x", width), ("y", height)):
        values = cols[name]
        bad = (values != np.floor(values)) | (values < 0) | (values >= limit)
        if bad.any():
            problems.append(f"column {name}: {int(bad.sum())} values are not integers in "
                            f"0..{limit - 1} (first: {values[bad][0]!r})")
    bad_p = (cols["p"] != 0) & (cols["p"] != 1)
    if bad_p.any():
        problems.append(f"column p: {int(bad_p.sum())} values not in {{0, 1}} "
                        f"(first: {cols['p'][bad_p][0]!r})")
    t_us = cols["t"] * 1e6 if columns == "txyp" else cols["t"]
    if columns == "xypt" and (t_us != np.floor(t_us)).any():
        problems.append("column t: xypt times must be integer microseconds")
    if np.any((t_us < 0) | (t_us > MAX_TIME_US)):
        problems.append(f"column t: times must be 0..{MAX_TIME_US:.0f} microseconds")
    backwards = int((np.diff(t_us) < 0).sum())
    if backwards:
        problems.append(f"column t: time goes backwards {backwards} times")
    return problems


def write_events_npz(path: str | Path, stream: EventStream) -> Path:
    """Write ``stream`` as an uncompressed npz (columns, sensor size, format version), atomically
    and exactly at ``path`` (no ``.npz`` is added)."""
    ev = stream.events
    return write_file_atomically(path, "the event file", lambda handle: np.savez(
        handle, t=ev["t"], x=ev["x"], y=ev["y"], p=ev["p"], width=stream.width,
        height=stream.height, format_version=FORMAT_VERSION))


def read_npz(path: str | Path) -> EventStream:
    """Read a file written by :func:`write_events_npz` (``allow_pickle=False``)."""
    return _stream_from_columns(Path(path), load_npz(path, "event file", EventFormatError))


def write_events_hdf5(path: str | Path, stream: EventStream) -> Path:
    """Write ``stream`` as HDF5: datasets ``events/{t,x,y,p}``, size and version attributes."""
    import h5py

    def write(handle) -> None:
        with h5py.File(handle, "w") as file:
            group = file.create_group("events")
            for name in EVENT_DTYPE.names:
                group.create_dataset(name, data=stream.events[name])
            file.attrs.update(width=stream.width, height=stream.height,
                              format_version=FORMAT_VERSION)

    return write_file_atomically(path, "the event file", write)


def read_hdf5(path: str | Path) -> EventStream:
    """Read a file written by :func:`write_events_hdf5`."""
    import h5py

    path = Path(path)
    check_hdf5_sizes(path, "HDF5 event file", EventFormatError)
    try:
        with h5py.File(path, "r") as file:
            columns = {name: file["events"][name][()] for name in EVENT_DTYPE.names
                       if name in file.get("events", {})}
            columns.update({k: file.attrs[k] for k in file.attrs})
    except (OSError, KeyError, TypeError) as exc:
        raise EventFormatError(f"{path}: not a readable HDF5 event file ({exc})",
                               ["the file may be truncated; write it with write_events_hdf5"]
                               ) from exc
    return _stream_from_columns(path, columns)


def _stream_from_columns(path: Path, columns: dict) -> EventStream:
    """Check the keys and version of one of our files and build its stream."""
    needed = (*EVENT_DTYPE.names, "width", "height", "format_version")
    missing = [key for key in needed if key not in columns]
    if missing:
        raise EventFormatError(f"{path}: not an snnc event file, missing {', '.join(missing)}",
                               ["write it with write_events_npz / write_events_hdf5"])
    if int(columns["format_version"]) != FORMAT_VERSION:
        raise EventFormatError(f"{path}: event file format_version "
                               f"{int(columns['format_version'])}, this snnc reads "
                               f"{FORMAT_VERSION}")
    if any(np.ndim(columns[name]) != 1 for name in EVENT_DTYPE.names):
        raise EventFormatError(f"{path}: the event columns must be one-dimensional")
    lengths = {columns[name].shape for name in EVENT_DTYPE.names}
    if len(lengths) != 1:
        raise EventFormatError(f"{path}: the event columns differ in length ({sorted(lengths)})")
    events = make_events(*(columns[name] for name in EVENT_DTYPE.names))
    return EventStream(events, int(columns["width"]), int(columns["height"]), str(path))

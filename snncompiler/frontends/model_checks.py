"""Checks of untrusted model files before (and right after) torch touches them.

A checkpoint is read by ``torch.load(weights_only=True)`` only once its zip records are known
to be sane: the uncompressed sizes the zip declares (its own central directory, read without
inflating anything) must stay under :data:`~snncompiler.safe_files.MAX_ARRAY_BYTES` in total,
so neither a zip bomb nor a record declaring gigabytes is ever inflated; torch then checks
each storage's declared element count against its record. A file that is not a zip is told
apart (a bare pickle: the legacy format or a pickled object; anything else: not a checkpoint)
rather than all reported as "pickled objects". Loaded tensors must be dense, real and
non-quantized (a complex weight would otherwise be truncated silently).

A model definition's code is the user's: whatever it raises, including ``SystemExit`` and
``RecursionError``, becomes a :class:`~snncompiler.errors.ModelFormatError` naming the file and
the function; ``INPUT_SHAPE`` must be a short tuple of positive integers of bounded size.
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from snncompiler.errors import ModelFormatError, SnncError
from snncompiler.safe_files import MAX_ARRAY_BYTES, check_input

#: Most input neurons a definition's INPUT_SHAPE may declare (per sample).
MAX_INPUT_NEURONS = 1 << 24
#: Most dimensions of a per-sample input shape (channels, height, width at most).
MAX_INPUT_DIMS = 4
_PICKLE_PROTOCOL_OPCODE = 0x80


def check_checkpoint(path: Path, how_to_save: str) -> Path:
    """Refuse a weights file that is not a regular zip checkpoint of sane declared size."""
    path = check_input(path, "weights file", ModelFormatError)
    if not zipfile.is_zipfile(path):
        with path.open("rb") as handle:
            head = handle.read(2)
        if head[:1] == bytes([_PICKLE_PROTOCOL_OPCODE]):
            raise ModelFormatError(f"{path} is a bare pickle (the legacy torch format or a pickled "
                                   "Python object), which is refused: only torch's zip format can "
                                   "be checked before loading", [f"fix: {how_to_save}"])
        raise ModelFormatError(f"{path} is not a torch checkpoint (neither a zip archive nor a "
                               "pickle: random or text bytes?)", [f"fix: {how_to_save}"])
    records = check_zip_records(path)
    if not any(record.filename.endswith("data.pkl") for record in records):
        raise ModelFormatError(f"{path} is a zip archive without data.pkl: not a torch checkpoint",
                               [f"fix: {how_to_save}"])
    return path


def check_zip_records(path: Path) -> list[zipfile.ZipInfo]:
    """The records of the zip ``path``, refused when their declared uncompressed sizes add up
    to more than :data:`~snncompiler.safe_files.MAX_ARRAY_BYTES` (nothing is inflated)."""
    try:
        with zipfile.ZipFile(path) as archive:
            records = archive.infolist()
    except (zipfile.BadZipFile, OSError) as exc:
        raise ModelFormatError(f"{path} is a damaged zip archive ({exc})") from None
    declared = sum(record.file_size for record in records)
    if declared > MAX_ARRAY_BYTES:
        raise ModelFormatError(f"{path} declares {declared:,} bytes of records "
                               f"({sum(r.compress_size for r in records):,} stored), over the "
                               f"{MAX_ARRAY_BYTES:,}-byte limit (a zip bomb?)")
    return records


def check_tensors(path: Path, state: dict[str, torch.Tensor]) -> None:
    """Every tensor dense (strided), real and not quantized; list every one that is not."""
    problems = []
    for key, tensor in state.items():
        if tensor.layout != torch.strided:
            problems.append(f"{key!r}: a {tensor.layout} tensor (only dense tensors are read)")
        elif tensor.is_complex() or tensor.is_quantized:
            problems.append(f"{key!r}: dtype {tensor.dtype} (only real, non-quantized tensors)")
    if problems:
        raise ModelFormatError(f"{path} holds tensors snnc cannot take as weights", problems)


def call_user(path: Path, name: str, fn: Callable[[], Any]) -> Any:
    """``fn()``, which runs the code or parses the contents of ``path``: anything it raises
    (but a typed snnc error) is the file's problem, named ``name`` in the message."""
    try:
        return fn()
    except SnncError as exc:  # already typed (an unsupported layer): say which file it is in
        if str(path) not in exc.summary:
            exc.summary = f"{path}: {exc.summary}"
            exc.args = (exc.message,)
        raise
    except (Exception, SystemExit) as exc:  # the user's code: even sys.exit() is its failure
        what = "calls sys.exit" if isinstance(exc, SystemExit) else f"raises {type(exc).__name__}"
        raise ModelFormatError(f"{path}: {name} {what}: {str(exc)[:300]}",
                               ["fix the file so that it loads on its own"]) from None


def checked_input_shape(path: Path, value: Any, source: str) -> tuple[int, ...]:
    """``value`` as a per-sample input shape: 1..4 positive ints, at most
    :data:`MAX_INPUT_NEURONS` neurons in all."""
    items = list(value) if isinstance(value, (tuple, list, torch.Size)) else None
    if items is None or not items or len(items) > MAX_INPUT_DIMS or \
            not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in items):
        raise ModelFormatError(f"{path}: {source} {str(value)[:80]!r} is not a per-sample shape",
                               [f"give 1..{MAX_INPUT_DIMS} positive integers, channels first, "
                                "e.g. INPUT_SHAPE = (2, 128, 128)"])
    n = 1
    for v in items:
        n *= v
    if n > MAX_INPUT_NEURONS:
        raise ModelFormatError(f"{path}: {source} {tuple(items)} has {n:,} input neurons, over "
                               f"the {MAX_INPUT_NEURONS:,} snnc accepts")
    return tuple(items)

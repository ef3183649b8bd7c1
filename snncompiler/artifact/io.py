"""Deterministic files in, verified files out: the byte level of a build directory.

:class:`DirectoryWriter` writes JSON (sorted keys, fixed indentation, no NaN) and ``.npy``
arrays (little-endian, C order, format 1.0 header: no timestamps anywhere; each integer array
in the narrowest type that holds it, :mod:`snncompiler.artifact.dtypes`) and fingerprints
each file it writes. :func:`write_atomically` fills a temporary folder beside the destination
and moves it into place only once complete. :class:`DirectoryReader` checks every file against
the manifest's sha256 and size before anything is parsed, and parses arrays with
``allow_pickle=False``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import stat
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel, ValidationError

from snncompiler.artifact.dtypes import dtype_problem, narrowest_dtype
from snncompiler.artifact.format import FileEntry, IntegerDType
from snncompiler.errors import ArtifactError
from snncompiler.safe_files import (MAX_FILE_BYTES, check_output_parent, input_problem, parse_npy,
                                    read_input_bytes, staging_dir, temp_prefix)
from snncompiler.schema import validation_problems

MANIFEST_NAME = "manifest.json"
Model = TypeVar("Model", bound=BaseModel)


def encode_json(data: BaseModel | Any) -> bytes:
    """The canonical bytes of a JSON file: sorted keys, 1-space indent, trailing newline."""
    if isinstance(data, BaseModel):
        data = data.model_dump(mode="json")
    return (json.dumps(data, sort_keys=True, indent=1, allow_nan=False) + "\n").encode()


def fingerprint(path: Path) -> FileEntry:
    """sha256 and size of a file, read in chunks."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return FileEntry(sha256=digest.hexdigest(), size=path.stat().st_size)


class DirectoryWriter:
    """Writes files under ``root`` and records each one's :class:`FileEntry` (and each
    array's stored type in ``dtypes``)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.entries: dict[str, FileEntry] = {}
        self.dtypes: dict[str, IntegerDType] = {}

    def _path(self, name: str) -> Path:
        path = self.root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def write_bytes(self, name: str, data: bytes) -> None:
        self._path(name).write_bytes(data)
        self.entries[name] = fingerprint(self.root / name)

    def write_json(self, name: str, data: BaseModel | Any) -> None:
        self.write_bytes(name, encode_json(data))

    def write_array(self, name: str, array: np.ndarray) -> None:
        """Write the integer ``array`` as ``.npy`` in the narrowest type holding its values:
        explicit little-endian dtype, C order, header 1.0."""
        dtype = narrowest_dtype(array)
        array = np.ascontiguousarray(array, dtype=np.dtype(dtype).newbyteorder("<"))
        with self._path(name).open("wb") as handle:
            np.lib.format.write_array(handle, array, version=(1, 0), allow_pickle=False)
        self.entries[name] = fingerprint(self.root / name)
        self.dtypes[name] = dtype


def _replace_directory(staged: Path, dest: Path) -> None:
    """Move ``staged`` to ``dest``; an existing ``dest`` is removed only once it is swapped out."""
    if not dest.exists():
        os.replace(staged, dest)
        return
    retired = Path(staged.parent / (temp_prefix(dest, "old") + staged.name.rsplit("-", 1)[-1]))
    retired.mkdir()
    try:
        os.replace(dest, retired / dest.name)
        try:
            os.replace(staged, dest)
        except BaseException:
            os.replace(retired / dest.name, dest)
            raise
    finally:
        shutil.rmtree(retired, ignore_errors=True)


def check_destination(dest: Path) -> None:
    """Refuse to replace anything at ``dest`` but an empty folder or an earlier build, and a
    destination whose folder cannot be written; run before the work, and again before writing."""
    if dest.is_symlink() or (dest.exists() and not dest.is_dir()):
        raise ArtifactError(f"cannot write the build to {dest}: it exists and is not a folder",
                            ["choose another output path (-o) or remove it"])
    if dest.is_dir() and any(dest.iterdir()) and not (dest / MANIFEST_NAME).is_file():
        raise ArtifactError(f"refusing to replace {dest}: it is not empty and holds no "
                            f"{MANIFEST_NAME}, so it is not an snnc build",
                            ["choose another output path (-o) or empty that folder"])
    check_output_parent(dest, "the build")


def write_atomically(dest: Path, fill: Callable[[DirectoryWriter], None]) -> Path:
    """Run ``fill`` on a writer over a temporary folder beside ``dest``, then move it to ``dest``.

    If ``fill`` raises (or the process is interrupted), the temporary folder is removed and
    ``dest`` is left as it was; temporaries of killed compiles are swept first
    (:func:`snncompiler.safe_files.sweep_stale`). Returns ``dest``.
    """
    dest = Path(dest)
    check_destination(dest)
    with staging_dir(dest) as staged:
        fill(DirectoryWriter(staged))
        staged.chmod(0o755)
        _replace_directory(staged, dest)
    return dest


class DirectoryReader:
    """Reads a build's files after :meth:`verify` has checked them against the manifest;
    ``dtypes`` are the arrays' declared types."""

    def __init__(self, root: Path, entries: dict[str, FileEntry],
                 dtypes: dict[str, IntegerDType]) -> None:
        self.root = root
        self.entries = entries
        self.dtypes = dtypes

    def verify(self) -> None:
        """Every listed file present with its size and sha256, and no unlisted file.

        Every file must be a regular file with one link; a symlink, hard link, FIFO or device
        anywhere in the build is refused (it could lead outside the build or block a read).

        Raises
        ------
        ArtifactError
            Listing every missing, truncated, changed, unexpected or special file.
        """
        problems = []
        for name, entry in sorted(self.entries.items()):
            path = self.root / name
            problem = _entry_problem(self.root, name, entry)
            if problem is None and fingerprint(path).sha256 != entry.sha256:
                problem = "sha256 differs from the manifest (the file was changed)"
            if problem is not None:
                problems.append(f"{name}: {problem}")
        listed = set(self.entries) | {MANIFEST_NAME}
        problems += [f"{name}: {why}" for name, why in _unlisted(self.root, listed)]
        if problems:
            raise ArtifactError(f"build {self.root} fails its manifest check", problems)

    def read_json(self, name: str, model: type[Model]) -> Model:
        """Parse ``name`` with ``model``; a schema violation names the file and key."""
        return parse_json(self.root / name, model)

    def read_array(self, name: str, ndim: int) -> np.ndarray:
        """Load ``name`` (no pickles), check its declared type and number of dimensions, and
        return it widened to ``int64``."""
        if name not in self.entries:
            raise ArtifactError(f"build {self.root} lacks {name}", ["rebuild it with snnc compile"])
        path = self.root / name
        array = parse_npy(read_input_bytes(path, "build file", ArtifactError, single_link=True),
                          str(path), ArtifactError, max_bytes=self.entries[name].size)
        problem = dtype_problem(name, array, self.dtypes.get(name))
        if problem is not None:
            raise ArtifactError(f"build {self.root}: {problem}", ["rebuild it with snnc compile"])
        if array.ndim != ndim:
            raise ArtifactError(f"{path}: expected {ndim}-d, got {array.ndim}-d")
        return array.astype(np.int64)


def _entry_problem(root: Path, name: str, entry: FileEntry) -> str | None:
    """Why the listed file ``name`` is unfit (None when its size matches; sha256 is next)."""
    parts = Path(name).parts
    if ".." in parts or Path(name).is_absolute():
        return "the manifest names a file outside the build"
    for depth in range(1, len(parts)):
        folder = root.joinpath(*parts[:depth])
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            return f"{'/'.join(parts[:depth])} is not a plain folder (a symlink?)"
    problem = input_problem(root / name, single_link=True)
    if problem is not None:
        return "missing" if problem == "does not exist" else problem
    size = (root / name).stat().st_size
    if size != entry.size:
        return f"{size} bytes, the manifest says {entry.size} (truncated or rewritten)"
    return None


def _unlisted(root: Path, listed: set[str]) -> list[tuple[str, str]]:
    """Entries of the build the manifest does not list, and any special file, with why."""
    found = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        for entry in sorted(dirs + files):
            path = Path(folder) / entry
            name = path.relative_to(root).as_posix()
            mode = os.lstat(path).st_mode
            if stat.S_ISLNK(mode) or not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                if name not in listed:
                    found.append((name, f"{input_problem(path)} (not listed in the manifest)"))
            elif stat.S_ISREG(mode) and name not in listed:
                found.append((name, "not listed in the manifest"))
    return found


def parse_json(path: Path, model: type[Model], *, max_bytes: int = MAX_FILE_BYTES,
               single_link: bool = True) -> Model:
    """Validate the JSON file ``path`` against ``model`` (strict, unknown keys refused).

    The file must be a regular file (no symlink, special file or hard link) of at most
    ``max_bytes``.
    """
    data = read_input_bytes(path, "build file", ArtifactError, max_bytes=max_bytes,
                            single_link=single_link)
    try:
        return model.model_validate_json(data)
    except ValidationError as exc:
        raise ArtifactError(f"{path} does not follow the build format",
                            validation_problems(exc, "not part of the format")) from None

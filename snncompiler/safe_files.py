"""File safety for everything snnc reads from or writes for a user.

Inputs are opened only when they are what they claim to be: a *regular* file (not a symlink,
FIFO, device or folder; inside a build also not a hard link) no larger than a cap, so a
hostile path can neither hang a read (a FIFO blocks, ``/dev/zero`` never ends) nor lead
outside what was named. NumPy arrays (``.npy`` and ``.npz`` members) have their header read
first: the declared ``prod(shape) * itemsize`` must equal the bytes present and stay under a
cap before anything is allocated.

Outputs go exactly where asked: :func:`check_output_file` refuses a folder, a special file, a
symlink or a path under a file and probes that the folder is writable *before* the work
starts; :func:`write_file_atomically` writes ``.NAME.tmp-PID-*`` beside the destination and
renames it into place, removing the temporary on any failure. Temporaries left by a process
that was killed (``kill -9``) carry its pid in their name; :func:`sweep_stale` removes those
whose process is gone.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import stat
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from snncompiler.errors import OutputPathError, SnncError

#: Largest YAML recipe or target file read (bytes).
MAX_CONFIG_BYTES = 1 << 20
#: Largest single file read from a build directory or an event/model input (bytes).
MAX_FILE_BYTES = 1 << 32
#: Largest array a file may declare (bytes), in a build, a raster or an event file.
MAX_ARRAY_BYTES = 1 << 30


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def input_problem(path: Path, *, max_bytes: int = MAX_FILE_BYTES,
                  single_link: bool = False) -> str | None:
    """Why ``path`` is not a safe input file (None when it is one).

    Parameters
    ----------
    path
        The file, not followed if it is a symlink.
    max_bytes
        Largest size accepted.
    single_link
        Refuse a file with more than one hard link (inside build directories, where a link
        could make a build's file an alias of a file elsewhere).
    """
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        return "does not exist"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if not stat.S_ISREG(info.st_mode):
        return f"is {_kind(info.st_mode)}, not a regular file"
    if single_link and info.st_nlink > 1:
        return f"is a hard link ({info.st_nlink} names for one file), not a file of its own"
    if info.st_size > max_bytes:
        return f"is {info.st_size:,} bytes, over the {max_bytes:,}-byte limit"
    return None


def check_input(path: str | Path, what: str, error: type[SnncError], *,
                max_bytes: int = MAX_FILE_BYTES, single_link: bool = False) -> Path:
    """``path`` if it is a safe input (see :func:`input_problem`), else raise ``error``."""
    path = Path(path)
    problem = input_problem(path, max_bytes=max_bytes, single_link=single_link)
    if problem is not None:
        if problem == "does not exist":
            raise error(f"{what} {path} does not exist")
        raise error(f"cannot read {what} {path}: it {problem}",
                    ["give the path of a regular file (symlinks and special files are refused)"])
    return path


def read_input_bytes(path: str | Path, what: str, error: type[SnncError], *,
                     max_bytes: int = MAX_FILE_BYTES, single_link: bool = False) -> bytes:
    """The bytes of a safe input file, opened without following a symlink or blocking."""
    path = check_input(path, what, error, max_bytes=max_bytes, single_link=single_link)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    with os.fdopen(fd, "rb") as handle:
        if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):
            raise error(f"{what} {path} is not a regular file")
        data = handle.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise error(f"{what} {path} is over the {max_bytes:,}-byte limit")
    return data


def _npy_header(handle: BinaryIO, where: str, error: type[SnncError]) -> tuple[np.dtype, tuple, bool]:
    try:
        version = np.lib.format.read_magic(handle)
        reader = {(1, 0): np.lib.format.read_array_header_1_0,
                  (2, 0): np.lib.format.read_array_header_2_0}.get(version)
        if reader is None:
            raise ValueError(f"npy format version {version} is not read")
        shape, fortran, dtype = reader(handle, max_header_size=10000)
    except (ValueError, SyntaxError, EOFError, TypeError) as exc:
        raise error(f"{where} is not a valid .npy array: {exc}") from None
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise error(f"{where} is not a valid .npy array of plain numbers: its dtype {dtype} "
                    "holds Python objects or fields, which are never unpickled")
    return dtype, shape, fortran


def parse_npy(data: bytes, where: str, error: type[SnncError], *,
              max_bytes: int = MAX_ARRAY_BYTES) -> np.ndarray:
    """An ``.npy`` file's array from its bytes, its header checked before anything is allocated.

    The header's ``prod(shape) * itemsize`` must equal the bytes after the header exactly and
    be at most ``max_bytes``.
    """
    handle = io.BytesIO(data)
    dtype, shape, fortran = _npy_header(handle, where, error)
    declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
    present = len(data) - handle.tell()
    if declared > max_bytes:
        raise error(f"{where} declares a {shape} array of {declared:,} bytes, over the "
                    f"{max_bytes:,}-byte limit")
    if declared != present:
        raise error(f"{where} declares a {shape} {dtype} array ({declared:,} bytes) but holds "
                    f"{present:,} bytes (truncated or forged header)")
    array = np.frombuffer(data, dtype, offset=handle.tell()) if declared else np.zeros(0, dtype)
    return array.reshape(shape, order="F" if fortran else "C").copy()


def load_npz(path: str | Path, what: str, error: type[SnncError], *,
             max_bytes: int = MAX_ARRAY_BYTES) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` (no pickles), each member's size and header checked first.

    A member's uncompressed size (the zip's own record) and its total over the archive must
    stay under ``max_bytes`` before a byte is inflated, so a zip bomb is refused unopened.
    """
    path = check_input(path, what, error)
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
            total = sum(m.file_size for m in members)
            if total > max_bytes:
                raise error(f"{what} {path} unpacks to {total:,} bytes, over the "
                            f"{max_bytes:,}-byte limit (a zip bomb?)")
            arrays = {}
            for member in members:
                name = member.filename.removesuffix(".npy")
                arrays[name] = parse_npy(archive.read(member), f"{path}[{name}]", error,
                                         max_bytes=max_bytes)
    except (zipfile.BadZipFile, OSError, EOFError, NotImplementedError, RuntimeError) as exc:
        raise error(f"{what} {path}: not a readable npz archive ({exc})",
                    ["the file may be truncated or of another format"]) from None
    return arrays


def check_hdf5_sizes(path: str | Path, what: str, error: type[SnncError], *,
                     max_bytes: int = MAX_ARRAY_BYTES) -> None:
    """Refuse an HDF5 file whose datasets declare more than ``max_bytes`` (shape * itemsize),
    before any dataset is read (a small compressed file can declare gigabytes)."""
    import h5py

    path = check_input(path, what, error)
    total = 0

    def visit(name: str, node) -> None:
        nonlocal total
        if isinstance(node, h5py.Dataset):
            total += int(np.prod(node.shape or (), dtype=object)) * node.dtype.itemsize

    try:
        with h5py.File(path, "r") as file:
            file.visititems(visit)
    except (OSError, ValueError, KeyError, TypeError, RuntimeError) as exc:
        raise error(f"{path} is not a {what} (not a readable HDF5 file: {exc})") from None
    if total > max_bytes:
        raise error(f"{what} {path} declares {total:,} bytes of datasets, over the "
                    f"{max_bytes:,}-byte limit")


# --- outputs -------------------------------------------------------------------------------

_TEMP_PATTERN = re.compile(r"^\.(?P<name>.+)\.(?:tmp|old)-(?P<pid>\d+)-[^/]*$")


def temp_prefix(dest: Path, kind: str = "tmp") -> str:
    """Prefix of a temporary beside ``dest``: ``.NAME.tmp-PID-`` (the pid marks its owner)."""
    return f".{dest.name}.{kind}-{os.getpid()}-"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale(dest: Path) -> list[Path]:
    """Remove ``.NAME.tmp-PID-*`` / ``.NAME.old-PID-*`` beside ``dest`` whose process is gone."""
    dest = Path(dest)
    removed = []
    with contextlib.suppress(OSError):
        for entry in dest.parent.iterdir():
            match = _TEMP_PATTERN.match(entry.name)
            if match is None or match["name"] != dest.name or _alive(int(match["pid"])):
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def _existing_ancestor(path: Path) -> Path:
    ancestor = path.parent
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    return ancestor


def check_output_parent(path: Path, what: str) -> None:
    """The folder ``path`` goes in exists or can be made, and a file can be created there."""
    ancestor = _existing_ancestor(path)
    if not ancestor.is_dir():
        raise OutputPathError(f"cannot write {what} {path}: {ancestor} is not a folder",
                              ["choose an output path whose parent is a folder"])
    try:
        probe, name = tempfile.mkstemp(prefix=temp_prefix(path, "tmp"), dir=ancestor)
    except OSError as exc:
        raise OutputPathError(f"cannot write {what} {path}: {ancestor} is not writable "
                              f"({exc.strerror})", ["choose a folder you can write to"]) from None
    os.close(probe)
    os.unlink(name)


def check_output_file(path: str | Path, what: str) -> Path:
    """``path`` if a file can be written exactly there; else :class:`OutputPathError`.

    Refused: an existing folder, symlink, device, FIFO or socket at ``path``, a path under a
    file, a folder that cannot be written.
    """
    path = Path(path)
    if os.path.lexists(path):
        mode = os.lstat(path).st_mode
        if not stat.S_ISREG(mode):
            raise OutputPathError(f"cannot write {what} to {path}: it is {_kind(mode)}",
                                  ["give the path of a file to write (it is replaced whole)"])
    check_output_parent(path, what)
    return path


def check_output_dir(path: str | Path, what: str) -> Path:
    """``path`` if files can be written in that folder (it may not exist yet); refused: a file,
    symlink or special file at ``path``, a path under a file, a folder that is not writable."""
    path = Path(path)
    if os.path.lexists(path) and not (path.is_dir() and not path.is_symlink()):
        raise OutputPathError(f"cannot write {what} to {path}: it is "
                              f"{_kind(os.lstat(path).st_mode)}, not a folder",
                              ["give a folder to write into (it is made if missing)"])
    check_output_parent(path / "probe" if path.is_dir() else path, what)
    return path


def write_file_atomically(path: str | Path, what: str, write: Callable[[BinaryIO], None]) -> Path:
    """Write ``path`` (exactly that path) through ``write(handle)``: into ``.NAME.tmp-PID-*``
    beside it, then renamed over it; on any failure the temporary is removed and ``path`` is
    left as it was."""
    path = check_output_file(path, what)
    path.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(path)
    fd, staged = tempfile.mkstemp(prefix=temp_prefix(path), dir=path.parent)
    try:
        with os.fdopen(fd, "w+b") as handle:
            write(handle)
        os.chmod(staged, 0o644)
        os.replace(staged, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(staged)
        if isinstance(exc, OSError):
            raise OutputPathError(f"cannot write {what} {path}: {exc.strerror or exc}") from None
        raise
    return path


@contextlib.contextmanager
def staging_dir(dest: Path) -> Iterator[Path]:
    """A fresh ``.NAME.tmp-PID-*`` folder beside ``dest`` (stale ones swept first), removed
    when the block fails; the caller moves it into place."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale(dest)
    staged = Path(tempfile.mkdtemp(prefix=temp_prefix(dest), dir=dest.parent))
    try:
        yield staged
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        raise


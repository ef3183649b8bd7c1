"""Running ``snnc`` on hostile input and checking that it keeps DESIGN section 6's promise.

A hostile case must end with exit status 2, one ``error:`` message naming the file (or option)
and the problem, no traceback, nothing written outside the requested output and, for cases
run in a subprocess, below :data:`MEMORY_CAP_BYTES` of address space and within its timeout.

Most cases run in-process through :func:`snncompiler.cli.main` (fast); the classes whose point
is memory, hangs or kill -9 run ``python -m snncompiler.cli`` under ``resource.setrlimit``.
"""

from __future__ import annotations

import hashlib
import json
import os
import resource
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from io import StringIO
from pathlib import Path

from snncompiler.cli import main

REPO = Path(__file__).resolve().parents[1]
#: Address-space limit of every subprocess case (importing torch alone takes ~0.9 GB).
MEMORY_CAP_BYTES = 3 << 30
#: Seconds a subprocess case may run before it counts as a hang.
TIMEOUT_S = 90
#: A model definition small enough to compile in a second: input (2, 4, 4) -> 4 neurons.
TINY_DEFINITION = """
import snncompiler.nn as snn
from torch import nn
INPUT_SHAPE = (2, 4, 4)
def build():
    return nn.Sequential(snn.Flatten(), snn.Linear(32, 4), snn.CubaLIF())
"""


def snapshot(root: Path) -> set[str]:
    """Every path under ``root`` (not following links), relative."""
    found = set()
    for folder, dirs, files in os.walk(root, followlinks=False):
        for name in dirs + files:
            found.add((Path(folder) / name).relative_to(root).as_posix())
    return found


def run_in_process(argv: list[str]) -> tuple[int, str, str]:
    """``snnc argv`` in this process: (exit status, stdout, stderr); argparse exits are caught."""
    out, err = StringIO(), StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            status = main([str(a) for a in argv])
        except SystemExit as exc:
            status = exc.code if isinstance(exc.code, int) else 1
    return status, out.getvalue(), err.getvalue()


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP_BYTES, MEMORY_CAP_BYTES))


def run_limited(argv: list[str], *, timeout: float = TIMEOUT_S) -> tuple[int, str, str]:
    """``snnc argv`` in a subprocess under :data:`MEMORY_CAP_BYTES` and ``timeout`` seconds.

    A hang fails the test (``subprocess.TimeoutExpired`` kills the child and propagates).
    """
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "snncompiler.cli", *map(str, argv)],
                          capture_output=True, text=True, timeout=timeout, env=env,
                          preexec_fn=_limit_memory, cwd=REPO)
    return proc.returncode, proc.stdout, proc.stderr


def assert_refused(result: tuple[int, str, str], *names: str, root: Path | None = None,
                   before: set[str] | None = None, allowed: set[str] = frozenset()) -> str:
    """Exit 2, one message naming each of ``names``, no traceback, no new file under ``root``
    but ``allowed``. Returns the message."""
    status, _, err = result
    assert status == 2, f"exit {status}, stderr:\n{err[-3000:]}"
    assert "Traceback" not in err and "internal error" not in err, err[-3000:]
    assert err.count("error:") == 1, err
    for name in names:
        assert str(name) in err, f"{name!r} not named in:\n{err}"
    if root is not None:
        new = snapshot(root) - (before or set()) - set(allowed)
        assert not new, f"files left behind: {sorted(new)}"
    return err


def rehash(build: Path, name: str) -> None:
    """Make the manifest agree with a rewritten file, as a careful forger would."""
    path = build / "manifest.json"
    data = json.loads(path.read_text())
    data["files"][name] = {"sha256": hashlib.sha256((build / name).read_bytes()).hexdigest(),
                           "size": (build / name).stat().st_size}
    path.write_text(json.dumps(data))


def edit_manifest(build: Path, change) -> None:
    """Apply ``change(data)`` to the manifest's JSON data and write it back."""
    path = build / "manifest.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))

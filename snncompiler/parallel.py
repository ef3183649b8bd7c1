"""Ordered parallel map over processes, for batch work whose items are independent.

``ordered_map(fn, items, jobs)`` returns ``[fn(x) for x in items]`` whatever ``jobs`` is:
with ``jobs > 1`` the items go to ``jobs`` worker processes (``spawn``: a worker starts from a
fresh interpreter, so no thread or lock state is inherited) and the results come back in item
order. Every item must carry its own seed, so that the results are bit for bit those of
``jobs = 1``. ``initializer(*initargs)`` runs once per worker (to load what every item
needs, such as a build); with ``jobs = 1`` it runs once in this process. ``progress(done,
total)`` is called in this process as each result arrives, in item order.

Workers start with one thread in each BLAS / OpenMP pool (:data:`WORKER_THREADS`): the
processes already share out the cores, and numpy's OpenBLAS otherwise starts a thread per
core in every process, which spin beside the other process (rendering a set on one process
took 157% CPU for the same wall time as with one thread, and two such processes gained
only 1.17x).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from snncompiler.errors import ConfigError

#: Thread counts of the BLAS / OpenMP pools in a worker process.
WORKER_THREADS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

Item = TypeVar("Item")
Result = TypeVar("Result")


def check_jobs(jobs: int) -> int:
    """``jobs`` if it is at least 1 (a ``--jobs`` flag), else a :class:`ConfigError`."""
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs}: give at least 1 worker process")
    return jobs


def ordered_map(fn: Callable[[Item], Result], items: Iterable[Item], jobs: int,
                initializer: Callable[..., Any] | None = None, initargs: tuple = (),
                progress: Callable[[int, int], None] | None = None) -> list[Result]:
    """``[fn(x) for x in items]`` on ``jobs`` processes, in item order (module docstring).

    ``fn`` and ``initializer`` must be module-level functions and items and results
    picklable when ``jobs > 1``.
    """
    items = list(items)
    if check_jobs(jobs) == 1 or len(items) <= 1:
        if initializer is not None:
            initializer(*initargs)
        return _collect(map(fn, items), len(items), progress)
    context = multiprocessing.get_context("spawn")
    with _environment(WORKER_THREADS), ProcessPoolExecutor(
            max_workers=min(jobs, len(items)), mp_context=context, initializer=initializer,
            initargs=initargs) as pool:
        return _collect(pool.map(fn, items), len(items), progress)


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    """``os.environ`` with ``values`` set (the workers spawned inside inherit them), restored
    afterwards."""
    saved = {key: os.environ.get(key) for key in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _collect(results: Iterable[Result], total: int,
             progress: Callable[[int, int], None] | None) -> list[Result]:
    collected = []
    for result in results:
        collected.append(result)
        if progress is not None:
            progress(len(collected), total)
    return collected

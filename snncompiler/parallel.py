"""Ordered parallel map over processes, for batch work whose items are independent.

``ordered_map(fn, items, jobs)`` returns ``[fn(x) for x in items]`` whatever ``jobs`` is:
with ``jobs > 1`` the items go to ``jobs`` worker processes (``spawn``: a worker starts from a
fresh interpreter, so no thread or lock state is inherited) and the results come back in item
order. Every item must carry its own seed, so that the results are bit for bit those of
``jobs = 1``. ``initializer(*initargs)`` runs once per worker (to load what every item
needs, such as a build); with ``jobs = 1`` it runs once in this process.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from snncompiler.errors import ConfigError

Item = TypeVar("Item")
Result = TypeVar("Result")


def check_jobs(jobs: int) -> int:
    """``jobs`` if it is at least 1 (a ``--jobs`` flag), else a :class:`ConfigError`."""
    if jobs < 1:
        raise ConfigError(f"--jobs {jobs}: give at least 1 worker process")
    return jobs


def ordered_map(fn: Callable[[Item], Result], items: Iterable[Item], jobs: int,
                initializer: Callable[..., Any] | None = None, initargs: tuple = ()) -> list[Result]:
    """``[fn(x) for x in items]`` on ``jobs`` processes, in item order (module docstring).

    ``fn`` and ``initializer`` must be module-level functions and items and results
    picklable when ``jobs > 1``.
    """
    items = list(items)
    if check_jobs(jobs) == 1 or len(items) <= 1:
        if initializer is not None:
            initializer(*initargs)
        return [fn(item) for item in items]
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(items)), mp_context=context,
                             initializer=initializer, initargs=initargs) as pool:
        return list(pool.map(fn, items))

"""How fast this host runs now: the benchmarks' yardstick for a shared or throttled machine.

On a virtual machine the same code runs at different speeds from one hour to the next (the
host's other tenants share its cores and caches: the reference simulator's rate per CPU
second fell from 147 to 84 inf/s within an hour on 21 Dec, with no change to the code). A
benchmark that times :data:`BUSY_LOOP` in the same run says which of the two moved.
"""

from __future__ import annotations

import subprocess
import sys
import time

#: Pure interpreter work, no memory traffic to speak of (about 1.5 s on a quiet 2-core VM).
BUSY_LOOP = "s = 0\nfor i in range(30_000_000):\n    s += i * i"


def busy_loop_seconds() -> float:
    """Wall seconds of one :data:`BUSY_LOOP` in a fresh interpreter."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", BUSY_LOOP], check=True)
    return time.perf_counter() - start


def machine_ceiling(jobs: int) -> float:
    """How many times one process's work ``jobs`` copies of :data:`BUSY_LOOP` do at once."""
    alone = busy_loop_seconds()
    start = time.perf_counter()
    for process in [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(jobs)]:
        process.wait()
    return jobs * alone / (time.perf_counter() - start)

"""The ordered process map behind every ``--jobs`` flag (snncompiler/parallel.py)."""

from __future__ import annotations

import os

import pytest

from snncompiler.errors import ConfigError
from snncompiler.parallel import WORKER_THREADS, check_jobs, ordered_map


def test_results_come_back_in_item_order_with_progress():
    seen = []
    items = [f"{n:03d}" for n in range(20)]
    assert ordered_map(int, items, 2, progress=lambda d, t: seen.append((d, t))) == list(range(20))
    assert seen == [(d, 20) for d in range(1, 21)]


def test_workers_start_with_one_blas_thread_and_the_parent_keeps_its_environment(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "7")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    names = list(WORKER_THREADS) * 2
    assert ordered_map(os.getenv, names, 2) == ["1"] * len(names)
    assert os.environ["OPENBLAS_NUM_THREADS"] == "7" and "MKL_NUM_THREADS" not in os.environ
    assert ordered_map(os.getenv, ["OPENBLAS_NUM_THREADS"], 1) == ["7"]  # in this process


def test_fewer_than_one_job_is_refused():
    with pytest.raises(ConfigError, match="at least 1"):
        check_jobs(0)

"""The allocator settings of big compiles (snncompiler/allocator.py)."""

from __future__ import annotations

import sys

import pytest

from snncompiler.allocator import reuse_large_allocations


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_the_settings_apply_on_glibc_once_and_stay():
    assert reuse_large_allocations()
    assert reuse_large_allocations()  # a second call keeps them and reports so

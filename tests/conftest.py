"""Shared fixtures: targets, the shipped data folder, DodgeNet's definition."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def load_model_definition(name: str):
    """Import models/<name>.py as a module (model definitions are plain files, not a package)."""
    path = ROOT / "models" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"snnc_test_models_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def active_dodgenet(definition):
    """DodgeNet with weights seeded 0 and its two dense layers strengthened (x2, x6), so that
    every layer, the output included, spikes on random sparse input."""
    import torch
    torch.manual_seed(0)
    model = definition.build()
    with torch.no_grad():
        model.fc1.weight.mul_(2.0)
        model.fc2.weight.mul_(6.0)
    return model


@pytest.fixture(scope="session")
def dodgenet():
    return load_model_definition("dodgenet")


@pytest.fixture(scope="session")
def kapoho():
    from snncompiler.target import load_target
    return load_target("kapoho-bay")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real recordings folder {SHARED_DATA} is absent")
    return SHARED_DATA


def pytest_addoption(parser):
    parser.addoption("--regen-golden", action="store_true", default=False,
                     help="rewrite tests/golden/ from the current code instead of comparing")


@pytest.fixture(scope="session")
def regen_golden(request) -> bool:
    """True when golden files are to be rewritten (--regen-golden or SNNC_REGEN_GOLDEN=1)."""
    import os
    return bool(request.config.getoption("--regen-golden")) or os.environ.get("SNNC_REGEN_GOLDEN") == "1"

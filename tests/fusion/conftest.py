"""Fixtures of the fusion tests: the independent reference and the synthetic scenes.

Both helpers are loaded by path under unique module names (the tests folders are not
packages, so a plain ``import reference`` could pick up another folder's module)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

HERE = Path(__file__).resolve().parent


def load_helper(name: str) -> ModuleType:
    """Import ``tests/fusion/<name>.py`` as ``_wlst_tests_fusion_<name>``."""
    mod_name = f"_wlst_tests_fusion_{name}"
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, HERE / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def ref() -> ModuleType:
    """tests/fusion/reference.py: the pure-Python/shapely fusion rules."""
    return load_helper("reference")


@pytest.fixture(scope="session")
def scenes() -> ModuleType:
    """tests/fusion/scenes.py: synthetic cameras, cars and prediction sets."""
    return load_helper("scenes")

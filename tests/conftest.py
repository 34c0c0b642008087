"""Shared fixtures: paths to the real dataset samples beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("WLST_SHARED", REPO.parent / "shared"))
DATA = SHARED / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` (real KITTI, Waymo-KITTI-format and nuScenes samples)."""
    if not DATA.is_dir():
        pytest.fail(f"shared data not found at {DATA} (set WLST_SHARED)")
    return DATA

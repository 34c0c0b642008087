"""Shared fixtures: paths to the real dataset samples beside the checkout."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _find_shared() -> Path:
    """``$WLST_SHARED``, else ``../shared`` beside this checkout, else beside the local
    checkout it was cloned from (a fresh ``git clone /path/to/repo`` elsewhere)."""
    if "WLST_SHARED" in os.environ:
        return Path(os.environ["WLST_SHARED"])
    here = REPO.parent / "shared"
    if here.is_dir():
        return here
    try:
        url = subprocess.run(["git", "-C", str(REPO), "remote", "get-url", "origin"],
                             capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        url = ""
    origin = Path(url) if url and "://" not in url and ":" not in url.split("/")[0] else None
    if origin is not None and (origin.parent / "shared").is_dir():
        return origin.parent / "shared"
    return here


SHARED = _find_shared()
DATA = SHARED / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` (real KITTI, Waymo-KITTI-format and nuScenes samples)."""
    if not DATA.is_dir():
        pytest.fail(f"shared data not found at {DATA} (set WLST_SHARED)")
    return DATA

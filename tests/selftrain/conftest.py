"""A tiny simulated waymo_like -> kitti_like task shared by the framework tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from wlst.selftrain.demo import TINY, simulate_task


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder whose ``data/`` holds the TINY profile's simulated source (6 frames) and target
    (6 train + 3 val frames)."""
    root = tmp_path_factory.mktemp("tiny_task")
    simulate_task(TINY, root, progress=False, log=lambda s: None)
    return root

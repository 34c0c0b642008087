"""Helpers of the framework tests: the TINY profile's experiment on pre-simulated data."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from wlst.config import to_dict
from wlst.selftrain.demo import TINY
from wlst.selftrain.methods import ExperimentConfig


def tiny_config(root: Path, methods: tuple[str, ...], **changes: object) -> ExperimentConfig:
    """The TINY experiment on the data simulated under ``root`` (``root/data``)."""
    return replace(TINY.config_for(root), methods=methods, **changes)  # type: ignore[arg-type]


def write_config(path: Path, cfg: ExperimentConfig) -> Path:
    """``cfg`` as a JSON file (what ``--config`` reads)."""
    path.write_text(json.dumps(to_dict(cfg)))
    return path

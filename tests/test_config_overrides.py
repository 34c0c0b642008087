"""Typed config round trip and --set overrides."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import json
import pytest

from wlst.config import apply_overrides, from_dict, save_json_atomic, to_dict
from wlst.errors import ConfigError


@dataclass(frozen=True)
class Inner:
    lr: float = 1e-3
    steps: tuple[int, ...] = (10, 20)
    mode: Literal["hull", "hull_bbox"] = "hull"


@dataclass(frozen=True)
class Outer:
    name: str = "x"
    rounds: int = 2
    flag: bool = False
    inner: Inner = field(default_factory=Inner)
    maybe: float | None = None


def test_round_trip(tmp_path: Path) -> None:
    c = Outer(name="y", inner=Inner(lr=0.5, steps=(1,)))
    d = to_dict(c)
    assert from_dict(Outer, json.loads(json.dumps(d))) == c
    save_json_atomic(tmp_path / "c.json", d)
    assert json.loads((tmp_path / "c.json").read_text()) == d


def test_overrides() -> None:
    c = apply_overrides(Outer(), ["rounds=5", "inner.lr=3e-4", "flag=true", "inner.steps=[1,2,3]",
                                  "inner.mode=hull_bbox", "maybe=0.5", "name=abc"])
    assert c.rounds == 5 and c.inner.lr == 3e-4 and c.flag is True and c.inner.steps == (1, 2, 3)
    assert c.inner.mode == "hull_bbox" and c.maybe == 0.5 and c.name == "abc"


@pytest.mark.parametrize("bad, match", [
    (["nope=1"], "unknown config key 'nope'"),
    (["rounds=1.5"], "integer"),
    (["inner.mode=other"], "not one of"),
    (["rounds"], "key=value"),
    (["inner.lr.x=1"], "not inside"),
])
def test_bad_overrides(bad: list[str], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        apply_overrides(Outer(), bad)
    with pytest.raises(ValueError):
        apply_overrides(Outer(), bad)

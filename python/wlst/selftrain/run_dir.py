"""The run directory: resolved config, progress state, metrics (JSON lines), checkpoints,
pseudo-labels and plots of one run.

Layout of ``runs/<name>/``::

    config.json          resolved config (written once, checked on --resume)
    state.json           progress: completed stages / epochs / rounds (atomic rewrite)
    metrics.jsonl        one JSON object per line: {"stage", "epoch"|"round", ...}
    checkpoints/         model checkpoints (safetensors + JSON), atomic
    pseudo_labels/       round_XXX.npz (see wlst.selftrain.store)
    plots/               PNG figures

Everything is written atomically or append-only with fsync, so ``kill -9`` at any moment
leaves a directory that :class:`RunDir` can resume from: a torn last metrics line (the only
possible damage) is dropped on read.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from wlst.config import save_json_atomic
from wlst.errors import ConfigError

__all__ = ["RunDir"]


class RunDir:
    """A run directory (see the module docstring)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    # layout -------------------------------------------------------------------------------
    @property
    def checkpoints(self) -> Path:
        """Folder of checkpoints."""
        return self.root / "checkpoints"

    @property
    def pseudo_labels(self) -> Path:
        """Folder of pseudo-label rounds."""
        return self.root / "pseudo_labels"

    @property
    def plots(self) -> Path:
        """Folder of PNG plots."""
        return self.root / "plots"

    def create(self, config: Mapping[str, Any], resume: bool) -> None:
        """Create the directory and write ``config.json``.

        With ``resume`` an existing directory must hold the same config (else
        :class:`ConfigError`); without it an existing non-empty state is an error, so a run
        never silently overwrites another.
        """
        cfg_path = self.root / "config.json"
        if cfg_path.exists():
            old = json.loads(cfg_path.read_text())
            if not resume:
                raise ConfigError(f"{self.root} already holds a run; pass --resume to continue it or choose another --out")
            if old != json.loads(json.dumps(config)):
                raise ConfigError(f"{self.root}: --resume with a different config than the one it was started with")
        else:
            for d in (self.root, self.checkpoints, self.pseudo_labels, self.plots):
                d.mkdir(parents=True, exist_ok=True)
            save_json_atomic(cfg_path, config)

    # state --------------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """The progress state (empty dict for a new run)."""
        p = self.root / "state.json"
        if not p.exists():
            return {}
        return dict(json.loads(p.read_text()))

    def update_state(self, **kv: Any) -> dict[str, Any]:
        """Merge ``kv`` into the state and rewrite it atomically."""
        s = self.state()
        s.update(kv)
        save_json_atomic(self.root / "state.json", s)
        return s

    def is_done(self, key: str) -> bool:
        """Whether stage ``key`` was marked done."""
        return bool(self.state().get("done", {}).get(key))

    def mark_done(self, key: str, **result: Any) -> None:
        """Mark stage ``key`` as done (with an optional JSON-safe result)."""
        s = self.state()
        done = dict(s.get("done", {}))
        done[key] = result or True
        self.update_state(done=done)

    def result(self, key: str) -> Any:
        """The result stored with :meth:`mark_done`, or None."""
        v = self.state().get("done", {}).get(key)
        return None if v is True else v

    # metrics ------------------------------------------------------------------------------
    def log(self, record: Mapping[str, Any]) -> None:
        """Append one metrics record (one JSON line, fsync'ed)."""
        self.root.mkdir(parents=True, exist_ok=True)
        line = json.dumps(dict(record), sort_keys=True)
        with open(self.root / "metrics.jsonl", "a") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())

    def metrics(self) -> Iterator[dict[str, Any]]:
        """All metrics records (a torn last line is skipped)."""
        p = self.root / "metrics.jsonl"
        if not p.exists():
            return iter(())
        out = []
        for line in p.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        return iter(out)

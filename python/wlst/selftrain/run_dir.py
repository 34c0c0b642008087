"""The run directory: resolved config, progress state, metrics (JSON lines), checkpoints,
pseudo-labels and plots of one run.

Layout of ``runs/<name>/``::

    config.json          resolved config (written once, checked on --resume)
    state.json           progress: completed stages with their results (atomic rewrite)
    metrics.jsonl        one JSON object per line: {"key", "kind", "epoch"|"round", ...}
    checkpoints/         model checkpoints (safetensors + JSON), atomic
    pseudo_labels/       <method>/round_XXX.npz (see wlst.selftrain.store), per source
                         sets in <method>/{detector,autolabeler}/, KITTI exports in
                         <method>/kitti/round_XXX/
    plots/               PNG figures
    results.json         the comparison (written at the end of a run)

Everything is written atomically or append-only with fsync, so ``kill -9`` at any moment
leaves a directory that :class:`RunDir` can resume from: a torn last metrics line (the only
possible damage) is dropped on read. Several processes may work in one run directory at once
(``--jobs``, :mod:`wlst.selftrain.parallel`): updates of ``state.json`` are serialised by an
advisory lock (``.state.lock``, ``flock``), and metrics lines are single appends.
"""

from __future__ import annotations

import contextlib
import fcntl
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

    def create(self, config: Mapping[str, Any], resume: bool, ignore_keys: tuple[str, ...] = ("methods",)) -> None:
        """Create the directory and write ``config.json``.

        With ``resume`` an existing directory must hold the same config (else
        :class:`ConfigError` naming the first differing keys); without it an existing run is an
        error, so a run never silently overwrites another. Top-level keys in ``ignore_keys``
        (default: the list of methods to run) do not take part in the comparison: running
        another method in the same run directory continues the same experiment.
        """
        cfg_path = self.root / "config.json"
        if cfg_path.exists():
            old = json.loads(cfg_path.read_text())
            if not resume:
                raise ConfigError(f"{self.root} already holds a run; pass --resume to continue it or choose another --out")
            new = json.loads(json.dumps(config))
            diff = _diff({k: v for k, v in old.items() if k not in ignore_keys},
                         {k: v for k, v in new.items() if k not in ignore_keys})
            if diff:
                raise ConfigError(f"{self.root}: --resume with a different config than the one it was started with "
                                  f"(differs at {', '.join(diff[:4])}{' ...' if len(diff) > 4 else ''})")
        else:
            for d in (self.root, self.checkpoints, self.pseudo_labels, self.plots):
                d.mkdir(parents=True, exist_ok=True)
            save_json_atomic(cfg_path, config)

    def config(self) -> dict[str, Any]:
        """The stored ``config.json`` (raises :class:`ConfigError` when there is none)."""
        p = self.root / "config.json"
        if not p.exists():
            raise ConfigError(f"{self.root}: no run here (config.json missing)")
        return dict(json.loads(p.read_text()))

    # state --------------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """The progress state (empty dict for a new run)."""
        p = self.root / "state.json"
        if not p.exists():
            return {}
        return dict(json.loads(p.read_text()))

    @contextlib.contextmanager
    def _state_lock(self) -> Iterator[None]:
        """Exclusive lock of the state's read-modify-write (between processes; released by
        the kernel when the holder dies, so a ``kill -9`` cannot leave it held)."""
        self.root.mkdir(parents=True, exist_ok=True)
        with open(self.root / ".state.lock", "a+b") as f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    def update_state(self, **kv: Any) -> dict[str, Any]:
        """Merge ``kv`` into the state and rewrite it atomically (under the state lock)."""
        with self._state_lock():
            s = self.state()
            s.update(kv)
            save_json_atomic(self.root / "state.json", s)
        return s

    def is_done(self, key: str) -> bool:
        """Whether stage ``key`` was marked done."""
        return bool(self.state().get("done", {}).get(key))

    def mark_done(self, key: str, **result: Any) -> None:
        """Mark stage ``key`` as done (with an optional JSON-safe result)."""
        with self._state_lock():
            s = self.state()
            done = dict(s.get("done", {}))
            done[key] = result or True
            s["done"] = done
            save_json_atomic(self.root / "state.json", s)

    def result(self, key: str) -> Any:
        """The result stored with :meth:`mark_done`, or None."""
        v = self.state().get("done", {}).get(key)
        return None if v is True else v

    # metrics ------------------------------------------------------------------------------
    def log(self, record: Mapping[str, Any]) -> None:
        """Append one metrics record (one JSON line, fsync'ed).

        A record may carry a ``"key"`` naming what it measures (e.g. ``"eval/wlst/epoch10"``);
        :meth:`metrics` keeps the last record of each key, so a stage redone after a kill does
        not count twice. A torn last line left by ``kill -9`` is terminated first, so it
        cannot swallow the new record.
        """
        self.root.mkdir(parents=True, exist_ok=True)
        line = json.dumps(dict(record), sort_keys=True)
        p = self.root / "metrics.jsonl"
        with open(p, "a+b") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() > 0:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":
                    f.write(b"\n")
            f.write(line.encode() + b"\n")
            f.flush()
            os.fsync(f.fileno())

    def metrics(self) -> Iterator[dict[str, Any]]:
        """All metrics records in order of first appearance; torn lines are skipped and of
        records sharing a ``"key"`` only the last is kept (at the first one's position)."""
        p = self.root / "metrics.jsonl"
        if not p.exists():
            return iter(())
        out: list[dict[str, Any]] = []
        slot: dict[str, int] = {}
        for line in p.read_text().splitlines():
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if not isinstance(rec, dict):
                continue
            key = rec.get("key")
            if isinstance(key, str):
                if key in slot:
                    out[slot[key]] = rec
                    continue
                slot[key] = len(out)
            out.append(rec)
        return iter(out)

    def logged_keys(self) -> set[str]:
        """The ``"key"`` of every metrics record written so far."""
        return {str(r["key"]) for r in self.metrics() if "key" in r}


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted paths where two JSON values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append(prefix + str(k))
            else:
                out.extend(_diff(a[k], b[k], f"{prefix}{k}."))
        return out
    return [] if a == b else [prefix.rstrip(".") or "<root>"]

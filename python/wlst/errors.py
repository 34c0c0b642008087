"""The exception hierarchy of wlst.

Every error wlst raises on purpose derives from :class:`WlstError`. Errors caused by bad
arguments or bad files also derive from :class:`ValueError`, so ``except ValueError`` keeps
working for callers that do not know wlst.

The Rust core (``wlst._core``) raises :class:`InvalidInputError` for every bad argument
(wrong shape, dtype, NaN/inf, negative size, out-of-range index); the message names the
argument.
"""

from __future__ import annotations

__all__ = [
    "WlstError",
    "InvalidInputError",
    "DataFormatError",
    "CheckpointError",
    "ConfigError",
    "RunLockedError",
    "WorkerDiedError",
]


class WlstError(Exception):
    """Root of every exception wlst raises on purpose."""


class InvalidInputError(WlstError, ValueError):
    """An argument has the wrong shape, dtype or value; the message names the argument."""


class DataFormatError(WlstError, ValueError):
    """A dataset file is malformed; the message names the file (and line, where known)."""

    def __init__(self, path: object, message: str, line: int | None = None) -> None:
        self.path = str(path)
        self.line = line
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class CheckpointError(WlstError, ValueError):
    """A checkpoint or pseudo-label file is missing, corrupt or of another version."""


class ConfigError(WlstError, ValueError):
    """A configuration value or override is invalid."""


class RunLockedError(WlstError):
    """A run directory is in use by another process (its PID is in the message)."""


class WorkerDiedError(WlstError):
    """A ``--jobs`` worker process ended without finishing its stage (killed, e.g. by the
    kernel's out-of-memory killer); the run directory keeps every finished step."""

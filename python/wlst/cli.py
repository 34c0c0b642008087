"""The ``wlst`` command-line interface."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np


def _cmd_demo(args: argparse.Namespace) -> int:
    """Geometry showcase (the full WLST demo replaces this once the models land)."""
    import wlst

    rng = np.random.default_rng(0)
    n = 1000
    a = np.empty((n, 7))
    a[:, 0] = rng.uniform(0, 70, n)
    a[:, 1] = rng.uniform(-40, 40, n)
    a[:, 2] = -0.9
    a[:, 3:6] = (4.2, 1.8, 1.6)
    a[:, 6] = rng.uniform(-np.pi, np.pi, n)
    b = a + rng.normal(0, 0.1, a.shape)
    b[:, 3:6] = np.abs(b[:, 3:6])
    t0 = time.perf_counter()
    m = wlst.iou_bev(a, b)
    dt = time.perf_counter() - t0
    print(f"wlst {wlst.__version__}: BEV IoU {n}x{n} in {dt * 1e3:.2f} ms, "
          f"mean diagonal IoU {float(np.diag(m).mean()):.3f}")
    return 0


def _register_demo(sub: "argparse._SubParsersAction[argparse.ArgumentParser]") -> None:
    d = sub.add_parser("demo", help="run the built-in demo")
    d.set_defaults(func=_cmd_demo)


# Each area registers its own subcommands: a function taking the subparsers object and
# calling ``sub.add_parser(...)`` with ``set_defaults(func=...)``; ``func(args) -> int``.
# Add one entry per area module (imported lazily so ``wlst --help`` stays fast).
_REGISTRARS: list[str] = [
    "wlst.cli:_register_demo",
    "wlst.eval.cli:register",
    "wlst.sim.cli:register",
]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``wlst`` command."""
    import importlib

    p = argparse.ArgumentParser(prog="wlst", description="wlst: weakly-supervised domain adaptation of LiDAR 3D detectors")
    sub = p.add_subparsers(dest="command", required=True)
    for ref in _REGISTRARS:
        mod, fn = ref.split(":")
        getattr(importlib.import_module(mod), fn)(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wlst`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as e:  # bad input: one line, non-zero exit
        print(f"wlst: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

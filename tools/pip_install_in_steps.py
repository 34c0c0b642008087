"""Install a pip requirement's dependencies in steps, so that the disk never holds every
downloaded wheel beside every unpacked package.

``pip install`` downloads all the wheels it resolved, then unpacks them, then deletes the
downloads: with PyTorch's CUDA libraries that is about 3.7 GB of wheels beside 6 GB of
installed files (measured: 9.9 GB at the peak for ``pip install -e '.[dev]'``, 6.8 GB after).
Here pip resolves first (``--dry-run --report``: metadata only), then installs the small
packages in one call and each large one (PyTorch, Triton, the ``nvidia-*`` and ``cuda-*`` libraries) in a
call of its own, every one pinned to the resolved version and with ``--no-deps``; the caller's
own ``pip install`` afterwards finds them all in place. The peak is then the installed size
plus one wheel.

Every call runs with ``--no-cache-dir``: pip's cache would keep a second copy of the 3.7 GB
of wheels. ``--skip NAME`` (repeatable, before the pip arguments) leaves a distribution out of
the plan; the Makefile skips ``triton`` (PyTorch's GPU kernel compiler, 1.0 GB installed) on a
machine without an NVIDIA driver, where nothing imports it.

Usage: ``python tools/pip_install_in_steps.py [--skip NAME ...] [pip install arguments...]``,
e.g. ``python tools/pip_install_in_steps.py --skip triton -e '.[dev]'``. The project named by a
path argument is not installed here (only its dependencies).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

#: Distributions installed one per pip call (their wheels are hundreds of MB each).
LARGE_PREFIXES = ("torch", "triton", "nvidia-", "cuda-")


def _pip(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-cache-dir", *args], check=True)


def _normalize(name: str) -> str:
    return name.lower().replace("_", "-").replace(".", "-")


def plan(report: dict[str, Any], skip: frozenset[str] = frozenset()) -> list[list[str]]:
    """The pip calls for a ``pip install --report`` document: first the small distributions
    together, then each large one alone (every one as ``name==version``); the project itself
    (a local ``file:`` download) and the distributions named in ``skip`` are left out."""
    skipped = {_normalize(name) for name in skip}
    small: list[str] = []
    large: list[list[str]] = []
    for item in report.get("install", []):
        if item.get("download_info", {}).get("url", "").startswith("file:"):
            continue
        meta = item["metadata"]
        if _normalize(meta["name"]) in skipped:
            continue
        req = f"{meta['name']}=={meta['version']}"
        if meta["name"].lower().startswith(LARGE_PREFIXES):
            large.append([req])
        else:
            small.append(req)
    return ([small] if small else []) + large


def resolve(args: list[str]) -> dict[str, Any]:
    """pip's installation report for ``pip install args`` in this environment (what is
    already satisfied is not in its ``install`` list); nothing is installed."""
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        _pip("--dry-run", "--report", str(report), *args)
        data: dict[str, Any] = json.loads(report.read_text())
    return data


def split_skips(argv: list[str]) -> tuple[frozenset[str], list[str]]:
    """The names given as leading ``--skip NAME`` pairs, and the pip arguments after them."""
    skip: set[str] = set()
    rest = list(argv)
    while rest and rest[0] == "--skip":
        if len(rest) < 2:
            raise SystemExit("pip_install_in_steps: --skip needs a distribution name")
        skip.add(rest[1])
        rest = rest[2:]
    return frozenset(skip), rest


def main(argv: list[str]) -> int:
    skip, args = split_skips(argv)
    for reqs in plan(resolve(args), skip):
        _pip("--no-deps", *reqs)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

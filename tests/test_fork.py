"""The Rust pool keeps working in forked children (PyTorch DataLoader workers fork)."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np

import wlst


def _child(q: "mp.Queue[float]") -> None:
    a = np.array([[0.0, 0, 0, 2, 2, 2, 0]])
    b = np.array([[1.0, 0, 0, 2, 2, 2, 0]])
    q.put(float(wlst.iou_bev(a, b)[0, 0]))


def test_kernels_work_after_fork() -> None:
    a = np.random.default_rng(0).uniform(0, 10, (200, 7))
    a[:, 3:6] = np.abs(a[:, 3:6])
    wlst.iou_bev(a, a)  # start the pool in the parent first
    ctx = mp.get_context("fork")
    q: "mp.Queue[float]" = ctx.Queue()
    procs = [ctx.Process(target=_child, args=(q,)) for _ in range(2)]
    for p in procs:
        p.start()
    vals = [q.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    assert vals == [np.float32(1 / 3).item()] * 2

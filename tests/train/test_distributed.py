"""Distributed helpers in one process (the 2-process run is in tests/models/test_detector_train.py)."""

from __future__ import annotations

import torch

from wlst.train import distributed as D


def test_single_process_fallbacks(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    info = D.init_distributed()
    assert info == D.DistInfo() and info.is_main and not info.is_distributed
    assert D.current() == info
    m = torch.nn.Linear(2, 2)
    assert D.wrap_ddp(m, info) is m and D.unwrap(m) is m
    t = torch.tensor([1.0, 3.0])
    out = D.all_reduce_mean(t, info)
    assert torch.equal(out, t) and out is not t
    assert D.all_gather_objects({"a": 1}, info) == [{"a": 1}]
    assert D.shard(list(range(5)), info) == [0, 1, 2, 3, 4]
    assert D.shard(list(range(5)), D.DistInfo(rank=1, world_size=2)) == [1, 3]
    D.barrier(info)
    D.broadcast_buffers(m, info)
    D.destroy()

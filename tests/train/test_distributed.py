"""Distributed helpers in one process (the 2-process run is in tests/models/test_detector_train.py)."""

from __future__ import annotations

import pytest
import torch

from wlst.train import distributed as D


def test_single_process_fallbacks(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    monkeypatch.setenv(D.DEVICE_ENV, "cpu")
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


def _fake_cuda(monkeypatch, count: int) -> None:
    """Pretend this machine has ``count`` CUDA devices (only the device choice is tested)."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: count > 0)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: count)


def test_default_device_choice(monkeypatch):
    monkeypatch.delenv(D.DEVICE_ENV, raising=False)
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    _fake_cuda(monkeypatch, 0)
    assert D.default_device() == torch.device("cpu")
    assert D.init_distributed().device == torch.device("cpu")
    with pytest.raises(ValueError, match="device=cuda: CUDA is not available"):
        D.default_device("cuda")
    _fake_cuda(monkeypatch, 2)
    # a one-process run on a CUDA machine trains on the first GPU (issue 16: it used the CPU)
    assert D.default_device() == torch.device("cuda:0")
    assert D.init_distributed().device == torch.device("cuda:0")
    assert D.current().device == torch.device("cuda:0")
    assert D.default_device("cuda") == torch.device("cuda:0")
    assert D.default_device("CUDA:1") == torch.device("cuda:1")
    assert D.default_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="has 2 CUDA device"):
        D.default_device("cuda:2")
    for bad in ("gpu", "cuda:x", "cuda:-1", ""):
        with pytest.raises(ValueError, match="not a device"):
            D.default_device(bad if bad else "  x ")
    monkeypatch.setenv(D.DEVICE_ENV, "cpu")
    assert D.default_device() == torch.device("cpu")
    assert D.init_distributed().device == torch.device("cpu")
    monkeypatch.setenv(D.DEVICE_ENV, "cuda:1")
    assert D.init_distributed().device == torch.device("cuda:1")
    monkeypatch.setenv(D.DEVICE_ENV, "nope")
    with pytest.raises(ValueError, match="WLST_DEVICE"):
        D.default_device()


def test_device_drives_jobs_and_bf16(monkeypatch):
    from wlst.selftrain import methods, parallel

    monkeypatch.delenv("WORLD_SIZE", raising=False)
    monkeypatch.setenv(D.DEVICE_ENV, "cpu")
    _fake_cuda(monkeypatch, 0)
    cpu_jobs, cpu_bf16 = parallel.auto_jobs(), methods.bf16_is_fast()
    _fake_cuda(monkeypatch, 1)
    # forced onto the CPU, a CUDA machine behaves like a CPU one
    assert (parallel.auto_jobs(), methods.bf16_is_fast()) == (cpu_jobs, cpu_bf16)
    monkeypatch.setenv(D.DEVICE_ENV, "auto")
    assert parallel.auto_jobs() == 1 and methods.bf16_is_fast()

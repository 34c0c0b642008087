"""torchrun / DistributedDataParallel helpers (gloo on CPU, nccl on GPU).

Launch any wlst training entry point with ``torchrun --nproc-per-node N ...`` (or
``python -m torch.distributed.run``); torchrun sets ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``,
``MASTER_ADDR`` and ``MASTER_PORT``, and :func:`init_distributed` turns them into a process
group and a :class:`DistInfo`. Without those variables everything degrades to one process
(rank 0 of 1), so the same code runs with and without torchrun.

Device: under torchrun with nccl each rank trains on ``cuda:<LOCAL_RANK>``; a single process
trains on :func:`default_device`: the first CUDA device when there is one, else the CPU, or what
the ``WLST_DEVICE`` environment variable names (``auto``, ``cpu``, ``cuda``, ``cuda:N``; the
CLI's ``--device`` sets it, so that worker processes inherit it).

The process group itself is torch's (``torch.distributed``); this module keeps no state of
its own.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import torch
import torch.distributed as dist
from torch import nn

__all__ = [
    "DistInfo",
    "all_gather_objects",
    "all_reduce_mean",
    "barrier",
    "broadcast_buffers",
    "current",
    "default_device",
    "destroy",
    "init_distributed",
    "shard",
    "unwrap",
    "wrap_ddp",
]

T = TypeVar("T")

#: The environment variable naming a one-process run's device (see :func:`default_device`).
DEVICE_ENV = "WLST_DEVICE"


def default_device(spec: str | None = None) -> torch.device:
    """The device a one-process run trains on.

    Args:
        spec: ``"auto"`` (the first CUDA device when CUDA is available, else the CPU), ``"cpu"``,
            ``"cuda"`` or ``"cuda:N"``; default the ``WLST_DEVICE`` environment variable, else
            ``"auto"``.

    Raises:
        ValueError: an unknown name, or a CUDA device that this machine does not have (the
            message names ``WLST_DEVICE`` when the value came from there).
    """
    where = "device"
    if spec is None:
        spec = os.environ.get(DEVICE_ENV, "").strip() or "auto"
        where = DEVICE_ENV
    name = spec.strip().lower()
    if name == "auto":
        return torch.device("cuda:0") if torch.cuda.is_available() else torch.device("cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or name.startswith("cuda:"):
        index = 0
        if name != "cuda":
            try:
                index = int(name[5:])
            except ValueError:
                raise ValueError(f"{where}: {spec!r} is not a device (auto, cpu, cuda or cuda:N)") from None
            if index < 0:
                raise ValueError(f"{where}: {spec!r} is not a device (auto, cpu, cuda or cuda:N)")
        if not torch.cuda.is_available():
            raise ValueError(f"{where}={spec}: CUDA is not available on this machine (use cpu or auto)")
        count = torch.cuda.device_count()
        if index >= count:
            raise ValueError(f"{where}={spec}: this machine has {count} CUDA device(s)")
        return torch.device(f"cuda:{index}")
    raise ValueError(f"{where}: {spec!r} is not a device (auto, cpu, cuda or cuda:N)")


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands in a (possibly one-process) job.

    Attributes:
        rank / world_size / local_rank: as torchrun sets them.
        device: the device this process trains on (``cuda:<local_rank>`` under nccl; in one
            process :func:`default_device`; else the CPU).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def is_main(self) -> bool:
        """Rank 0 (the process that writes files and shows progress bars)."""
        return self.rank == 0

    @property
    def is_distributed(self) -> bool:
        """More than one process."""
        return self.world_size > 1


def current() -> DistInfo:
    """The :class:`DistInfo` of an already initialised process group (or one process, on
    :func:`default_device`)."""
    if not (dist.is_available() and dist.is_initialized()):
        return DistInfo(device=default_device())
    local = int(os.environ.get("LOCAL_RANK", dist.get_rank()))
    backend = dist.get_backend()
    dev = torch.device(f"cuda:{local}") if backend == "nccl" else torch.device("cpu")
    return DistInfo(dist.get_rank(), dist.get_world_size(), local, dev)


def init_distributed(backend: str | None = None) -> DistInfo:
    """Initialise the process group from torchrun's environment variables, if present.

    Args:
        backend: ``"gloo"`` or ``"nccl"``; default nccl when CUDA is available, else gloo.

    Returns:
        This process's :class:`DistInfo` (rank 0 of 1 on :func:`default_device` when not
        launched by torchrun with ``WORLD_SIZE > 1``). Calling it again returns the existing
        group's info.
    """
    if dist.is_available() and dist.is_initialized():
        return current()
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1 or not dist.is_available():
        return DistInfo(device=default_device())
    if backend is None:
        backend = "nccl" if torch.cuda.is_available() else "gloo"
    local = int(os.environ.get("LOCAL_RANK", os.environ.get("RANK", "0")))
    if backend == "nccl":
        torch.cuda.set_device(local)
    dist.init_process_group(backend=backend)
    return current()


def destroy() -> None:
    """Tear the process group down (no-op without one)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def wrap_ddp(model: nn.Module, info: DistInfo) -> nn.Module:
    """Move ``model`` to ``info.device`` and wrap it in DDP when distributed.

    The model's ``forward`` must be its training step (the built-in detectors' ``forward`` is
    ``loss``), because DDP synchronises gradients of what ``forward`` returns.
    """
    model = model.to(info.device)
    if not info.is_distributed:
        return model
    ids = [info.device.index] if info.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def unwrap(model: nn.Module) -> nn.Module:
    """The module inside a DDP wrapper (or ``model`` itself)."""
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def barrier(info: DistInfo) -> None:
    """Wait for every process (no-op in one process)."""
    if info.is_distributed:
        dist.barrier()


def broadcast_buffers(model: nn.Module, info: DistInfo, src: int = 0) -> None:
    """Copy rank ``src``'s buffers (BatchNorm running statistics) to every process.

    DDP broadcasts buffers at the start of each forward, so after the last step every rank
    holds its own last update; call this before saving or evaluating on several ranks so all
    ranks hold the same model.
    """
    if not info.is_distributed:
        return
    for b in unwrap(model).buffers():
        dist.broadcast(b.data, src)


def all_reduce_mean(t: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Mean of ``t`` over processes (a copy; ``t`` itself unchanged)."""
    if not info.is_distributed:
        return t.clone()
    out = t.detach().clone().to(info.device)
    dist.all_reduce(out)
    return out / info.world_size


def all_gather_objects(obj: T, info: DistInfo) -> list[T]:
    """Every process's ``obj`` (picklable), in rank order; ``[obj]`` in one process."""
    if not info.is_distributed:
        return [obj]
    out: list[Any] = [None] * info.world_size
    dist.all_gather_object(out, obj)
    return out


def shard(items: Sequence[T], info: DistInfo) -> list[T]:
    """This process's share ``items[rank::world_size]`` (e.g. frames to pseudo-label)."""
    return list(items[info.rank::info.world_size])

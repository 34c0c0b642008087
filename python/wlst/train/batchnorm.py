"""Frozen batch norms for fine-tuning: :func:`freeze_batchnorm`."""

from __future__ import annotations

from torch import nn

__all__ = ["freeze_batchnorm"]


def freeze_batchnorm(module: nn.Module) -> None:
    """Put every batch norm of ``module`` in evaluation mode: it normalises with its running
    statistics and leaves them unchanged, while its scale and shift still train (detectron2's
    ``FrozenBatchNorm``). Call it after ``module.train()``, which undoes it."""
    for m in module.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            m.eval()

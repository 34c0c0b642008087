"""freeze_batchnorm: batch norms in eval mode (statistics unchanged), everything else untouched."""

from __future__ import annotations

import torch
from torch import nn

from wlst.train.batchnorm import freeze_batchnorm


def test_freeze_batchnorm_keeps_statistics_and_trains_affine() -> None:
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(4, 8), nn.BatchNorm1d(8), nn.ReLU(), nn.Dropout(0.5), nn.Linear(8, 1))
    net.train()
    freeze_batchnorm(net)
    bn = net[1]
    assert not bn.training and net.training and net[3].training  # only the batch norm
    before = (bn.running_mean.clone(), bn.running_var.clone(), bn.weight.detach().clone())
    opt = torch.optim.SGD(net.parameters(), lr=0.1)
    loss = net(torch.randn(16, 4) * 3 + 2).pow(2).mean()
    loss.backward()
    opt.step()
    assert torch.equal(bn.running_mean, before[0]) and torch.equal(bn.running_var, before[1])
    assert not torch.equal(bn.weight.detach(), before[2])  # the scale still trains
    net.train()  # undone by train()
    assert bn.training

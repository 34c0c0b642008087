"""The pillar encoder's CPU max-pooling (``_core.segment_argmax`` + gather) against
``scatter_reduce(..., "amax")``: same values, same gradients, bit for bit."""

from __future__ import annotations

import pytest
import torch

from wlst.models.detector.pillars import _max_pool


def amax(h: torch.Tensor, seg: torch.Tensor, n: int) -> torch.Tensor:
    return h.new_zeros(n, h.shape[1]).scatter_reduce(0, seg[:, None].expand_as(h), h, reduce="amax",
                                                     include_self=False)


@pytest.mark.parametrize("seed", range(3))
def test_values_and_gradients_equal_amax(seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    n_rows, n_seg, c = 3000, 200, 16
    seg = torch.randint(0, n_seg, (n_rows,), generator=g)
    seg[:n_seg] = torch.arange(n_seg)  # no empty pillar
    x = torch.randn(n_rows, 9, generator=g)
    # exact duplicates inside a pillar (positive ties), as a LiDAR scan can hold
    x[100:140] = x[60:100]
    seg[100:140] = seg[60:100]
    lin = torch.nn.Linear(9, c)
    grads, outs = [], []
    for pool in (amax, _max_pool):
        lin.zero_grad()
        xx = x.clone().requires_grad_(True)
        h = torch.relu(lin(xx))  # many zeros: channels switched off, zero maxima shared
        out = pool(h, seg, n_seg)
        w = torch.randn(out.shape, generator=torch.Generator().manual_seed(99))
        (out * w).sum().backward()
        outs.append(out.detach())
        grads.append((xx.grad.clone(), lin.weight.grad.clone(), lin.bias.grad.clone()))
    assert torch.equal(outs[0], outs[1])
    for a, b in zip(grads[0], grads[1]):
        assert torch.equal(a, b)
    # the duplicates really tied: amax split their gradient
    assert (grads[0][0][60:100] != 0).any()
    assert torch.equal(grads[0][0][60:100], grads[0][0][100:140])


def test_loss_falls_when_training_through_the_pool() -> None:
    g = torch.Generator().manual_seed(0)
    seg = torch.arange(400) % 40
    x = torch.randn(400, 4, generator=g)
    torch.manual_seed(1)
    teacher = torch.nn.Linear(4, 8)
    with torch.no_grad():  # a reachable target: a teacher's pooled features
        target = _max_pool(torch.relu(teacher(x)), seg, 40)
    lin = torch.nn.Linear(4, 8)
    opt = torch.optim.Adam(lin.parameters(), lr=0.05)
    losses = []
    for _ in range(200):
        opt.zero_grad()
        loss = ((_max_pool(torch.relu(lin(x)), seg, 40) - target) ** 2).mean()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.1 * losses[0]

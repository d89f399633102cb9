"""The loss: the point loss without a sigma head; with one, a Gaussian NLL that leaves the estimates alone."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from lidarodom.training.losses import gaussian_nll, motion_loss


def test_gaussian_nll_known_answer():
    mu, y = torch.zeros(1, 2), torch.tensor([[1.0, 2.0]])
    log_sigma = torch.log(torch.tensor([[1.0, 2.0]]))
    # per element log(sigma) + z^2 / 2: (0 + 0.5) and (log 2 + 0.5)
    assert float(gaussian_nll(mu, log_sigma, y)) == pytest.approx((0.5 + math.log(2) + 0.5) / 2)


def test_the_nll_is_smallest_at_the_true_sigma():
    torch.manual_seed(0)
    y = 0.7 * torch.randn(20000, 2)  # errors of std 0.7 around a zero estimate
    mu = torch.zeros_like(y)
    losses = {s: float(gaussian_nll(mu, torch.full_like(y, math.log(s)), y)) for s in (0.35, 0.7, 1.4)}
    assert min(losses, key=losses.get) == 0.7


def test_without_a_sigma_head_the_loss_is_the_point_loss():
    out, y = torch.randn(8, 2), torch.randn(8, 2)
    assert torch.equal(motion_loss(out, y, "mse"), F.mse_loss(out, y))
    assert torch.equal(motion_loss(out, y, "huber"), F.huber_loss(out, y, delta=1.0))


def test_the_sigma_head_does_not_pull_on_the_estimates():
    torch.manual_seed(1)
    y = torch.randn(16, 2)
    out = torch.randn(16, 4, requires_grad=True)
    motion_loss(out, y, "mse", sigma_weight=3.0).backward()
    estimate_grad = out.grad[:, :2].clone()
    plain = out.detach()[:, :2].clone().requires_grad_(True)
    F.mse_loss(plain, y).backward()
    assert torch.allclose(estimate_grad, plain.grad)  # the estimates learn as without the head
    assert out.grad[:, 2:].abs().sum() > 0  # and the head learns


def test_target_weights_weigh_the_point_loss_of_each_signal():
    out, y = torch.tensor([[1.0, 2.0], [3.0, -1.0]]), torch.zeros(2, 2)
    # squared errors: speed 1 and 9, yaw rate 4 and 1; weighted mean over the four elements
    expected = (0.5 * (1 + 9) + 1.5 * (4 + 1)) / 4
    assert float(motion_loss(out, y, "mse", target_weights=(0.5, 1.5))) == pytest.approx(expected)
    assert torch.equal(motion_loss(out, y, "mse", target_weights=(1.0, 1.0)), F.mse_loss(out, y))


def test_target_weights_leave_the_sigma_heads_nll_alone():
    torch.manual_seed(2)
    out, y = torch.randn(8, 4), torch.randn(8, 2)
    nll = gaussian_nll(out[:, :2], out[:, 2:], y)
    weighted = motion_loss(out, y, "huber", target_weights=(2.0, 0.5))
    point = (F.huber_loss(out[:, :2], y, delta=1.0, reduction="none") * torch.tensor([2.0, 0.5])).mean()
    assert torch.allclose(weighted, point + nll)

"""The training loss: a point loss on the estimates, plus a Gaussian NLL for a sigma head.

Everything is in standardised target units (the loop divides the labels by the training
set's std).  A network with a sigma head (``sigma=True``, 4 outputs: speed, yaw rate and
their log standard deviations) adds

    NLL = mean( log sigma + 0.5 * ((y - mu) / sigma)^2 )

with the estimate ``mu`` detached: the estimates learn from the point loss exactly as
without the head, and the log-likelihood only teaches the head how far off they are.  A
plain NLL lets the network buy likelihood by giving up on hard samples (large sigma, a
worse estimate: Seitzer et al., "On the pitfalls of heteroscedastic uncertainty
estimation", ICLR 2022); detaching is the limit of their beta-NLL that keeps the point
estimate's accuracy (docs/training.md, "Uncertainty").
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from lidarodom.inference.uncertainty import LOG_SIGMA_RANGE

__all__ = ["gaussian_nll", "motion_loss"]


def gaussian_nll(mu: torch.Tensor, log_sigma: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Mean Gaussian negative log-likelihood (without the constant 0.5 log 2 pi); all (B, 2), standardised."""
    log_sigma = log_sigma.clamp(*LOG_SIGMA_RANGE)
    z = (y - mu) * torch.exp(-log_sigma)
    return (log_sigma + 0.5 * z * z).mean()


def motion_loss(
    out: torch.Tensor,
    y: torch.Tensor,
    kind: str,
    *,
    sigma_weight: float = 1.0,
    target_weights: tuple[float, float] = (1.0, 1.0),
) -> torch.Tensor:
    """The loss of network outputs ``out`` (B, 2) or (B, 4) against standardised labels ``y`` (B, 2).

    ``target_weights`` weigh the point loss of speed and of yaw rate (each per element, so
    (1, 1) is the plain mean); the sigma head's NLL is not weighted.
    """
    estimate = out[:, :2]
    # unweighted: the plain mean, bit for bit the loss of runs made before the weights existed
    reduction = "mean" if tuple(target_weights) == (1.0, 1.0) else "none"
    point = (
        F.mse_loss(estimate, y, reduction=reduction)
        if kind == "mse"
        else F.huber_loss(estimate, y, delta=1.0, reduction=reduction)
    )
    if reduction == "none":  # (B, 2) -> the weighted mean
        point = (point * point.new_tensor(target_weights)).mean()
    if out.shape[1] == 2:
        return point
    return point + sigma_weight * gaussian_nll(estimate.detach(), out[:, 2:4], y)

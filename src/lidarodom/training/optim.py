"""The optimiser, its learning-rate schedule and the gradient-clipping groups of a training run."""

from __future__ import annotations

import math

import torch
import torch.nn as nn

from lidarodom.training.config import OptimConfig

__all__ = ["clip_groups", "lr_at", "make_optimizer"]


def make_optimizer(model: nn.Module, cfg: OptimConfig) -> torch.optim.Optimizer:
    """The optimiser; weight decay applies to weight matrices and kernels only, never biases or norms."""
    decay = [p for p in model.parameters() if p.ndim > 1]
    no_decay = [p for p in model.parameters() if p.ndim <= 1]
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    if cfg.optimizer == "adam":  # the paper's Adam: L2 penalty in the gradient
        return torch.optim.Adam(groups, lr=cfg.lr)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(groups, lr=cfg.lr)
    return torch.optim.SGD(groups, lr=cfg.lr, momentum=0.9, nesterov=True)


def clip_groups(model: nn.Module) -> list[list[nn.Parameter]]:
    """The parameters whose gradients are clipped together: a detached sigma head's apart from the rest.

    One norm over both would let the sigma head's gradients shrink the estimates' steps, and the
    estimates would no longer be those of the same network trained without the head.
    """
    head = getattr(model, "sigma_head", None)
    if head is None:
        return [list(model.parameters())]
    own = {id(p) for p in head.parameters()}
    return [[p for p in model.parameters() if id(p) not in own], list(head.parameters())]


def lr_at(progress: float, cfg: OptimConfig) -> float:
    """Learning rate at ``progress`` in [0, 1] of the run: constant, one-cycle or cosine."""
    p = min(max(progress, 0.0), 1.0)
    final = cfg.lr * cfg.final_lr_fraction
    if cfg.schedule == "constant":
        return cfg.lr
    if cfg.schedule == "onecycle" and p < cfg.warmup_fraction:
        start = cfg.lr / 25.0  # torch's OneCycleLR div_factor
        return start + (cfg.lr - start) * 0.5 * (1 - math.cos(math.pi * p / cfg.warmup_fraction))
    warm = cfg.warmup_fraction if cfg.schedule == "onecycle" else 0.0
    q = (p - warm) / (1.0 - warm)
    return final + (cfg.lr - final) * 0.5 * (1 + math.cos(math.pi * q))

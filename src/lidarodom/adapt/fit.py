"""The adaptation fit: the head refitted on cached trunk features, with rehearsal and an anchor.

What simulation taught is kept three ways, after the feasibility note's lesson that a head
refitted on one real drive's pairs reads every drive at that drive's speeds:

- **rehearsal**: every batch of adaptation pairs comes with as many simulated pairs with
  their true labels;
- **an anchor**: an L2 pull of the head's weights toward the initial ones (L2-SP, Li et al.
  2018), which keeps the head near a solution that works everywhere simulation reaches;
- **the validation rule**: each epoch is scored on the recordings' held-out tails (teacher
  labels) and on a simulated drive unlike them (truth); the epoch kept is the best on the
  held-out tails among those whose simulated score is at most ``1 + sim_tolerance`` times
  the initial model's, and epoch 0 (the initial head) is a candidate, so the result is
  never worse than zero-shot on either by that rule.

The trunk stays as it is (its features are computed once per pair), which is what makes a
fit over thousands of pairs take seconds an epoch on two cores.
"""

from __future__ import annotations

import copy
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from lidarodom.adapt.config import AdaptConfig
from lidarodom.image import mirror_image
from lidarodom.labels import mirror_labels, to_reference_period

__all__ = ["EpochRow", "FitSet", "fit_head", "head_outputs", "pair_features"]

log = logging.getLogger(__name__)


@dataclass
class FitSet:
    """Cached trunk features and standardised reference-period targets of a set of pairs."""

    features: torch.Tensor  # (N, 2, K): left and right sector views
    targets: torch.Tensor  # (N, 2) standardised, at the 0.1 s reference period

    def __len__(self) -> int:
        return len(self.targets)


@dataclass
class EpochRow:
    epoch: int  # 0: the initial head
    train_loss: float
    holdout_score: float  # the recordings' held-out tails against the teacher
    sim_score: float  # the simulated validation drive against the truth (NaN: none)
    eligible: bool = True


def pair_features(model, x: np.ndarray, *, batch_size: int = 256) -> torch.Tensor:
    """(N, 2, K) pooled trunk features of pairs (N, 2, H, W), in eval mode, without gradients."""
    model.eval()
    parts = []
    with torch.no_grad():
        for a in range(0, len(x), batch_size):
            left, right = model.pooled_features(torch.as_tensor(x[a : a + batch_size], dtype=torch.float32))
            parts.append(torch.stack([left, right], dim=1))
    return torch.cat(parts) if parts else torch.zeros((0, 2, 0))


def standardised(y_si: np.ndarray, dt: np.ndarray, mean, std) -> torch.Tensor:
    """SI labels over pairs ``dt`` apart -> the network's standardised reference-period targets."""
    ref = to_reference_period(np.asarray(y_si, np.float64), np.asarray(dt, np.float64))
    return torch.as_tensor((ref - np.asarray(mean)) / np.asarray(std), dtype=torch.float32)


def fit_set(model, x: np.ndarray, y_si: np.ndarray, dt: np.ndarray, mean, std, *, mirror: bool) -> FitSet:
    """The FitSet of pairs, with their mirror images appended when ``mirror`` (label (v, -w))."""
    if mirror and len(x):
        x = np.concatenate([x, mirror_image(x)])
        y_si = np.concatenate([y_si, mirror_labels(np.asarray(y_si, np.float64))])
        dt = np.concatenate([dt, dt])
    return FitSet(pair_features(model, x), standardised(y_si, dt, mean, std))


def head_outputs(model, features: torch.Tensor, *, batch_size: int = 1024) -> torch.Tensor:
    """(N, 4) head outputs (standardised estimates, log sigmas) on cached features, in eval mode."""
    model.eval()
    with torch.no_grad():
        parts = [
            model.head_forward(features[a : a + batch_size, 0], features[a : a + batch_size, 1])
            for a in range(0, len(features), batch_size)
        ]
    return torch.cat(parts) if parts else torch.zeros((0, 4))


def score(model, data: FitSet | None, weights: torch.Tensor) -> float:
    """The training's validation score (weighted mean standardised squared error); NaN without data."""
    if data is None or not len(data):
        return math.nan
    mu = head_outputs(model, data.features)[:, :2]
    return float((((mu - data.targets) ** 2) * weights).mean())


def _anchor(params: list[torch.nn.Parameter], initial: list[torch.Tensor]) -> torch.Tensor:
    return sum(((p - p0) ** 2).sum() for p, p0 in zip(params, initial))


def _choose(rows: list[EpochRow], tolerance: float) -> EpochRow:
    """The validation rule (module docstring): the best held-out score among the eligible epochs."""
    base = rows[0].sim_score
    for row in rows:
        row.eligible = math.isnan(base) or row.sim_score <= (1.0 + tolerance) * base
    eligible = [r for r in rows if r.eligible and not math.isnan(r.holdout_score)]
    return min(eligible, key=lambda r: r.holdout_score) if eligible else rows[0]


def fit_head(
    model,
    train: FitSet,
    rehearsal: FitSet | None,
    holdout: FitSet,
    sim_val: FitSet | None,
    cfg: AdaptConfig,
    loss_of: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    *,
    target_weights: tuple[float, float] = (1.0, 1.0),
    train_loss: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    on_epoch: Callable[[EpochRow], None] | None = None,
) -> tuple[dict, list[EpochRow], EpochRow]:
    """Fit the head (estimate and sigma heads) of ``model``; (chosen state dict, rows, chosen row).

    ``train_loss(outputs, batch)``: the adaptation pairs' loss given the head's outputs and the
    batch's indices into ``train`` (default: ``loss_of`` against ``train.targets``; the geometric
    labels replace it).  ``model`` is left with the chosen epoch's weights.
    """
    if train_loss is None:

        def train_loss(out: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
            return loss_of(out, train.targets[batch])

    weights = torch.tensor(target_weights, dtype=torch.float32)
    params = list(model.head.parameters()) + (list(model.sigma_head.parameters()) if model.sigma_head else [])
    initial = [p.detach().clone() for p in params]
    optimiser = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = cfg.epochs * math.ceil(len(train) / cfg.batch_size)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda k: 0.5 * (1 + math.cos(math.pi * min(k / steps, 1))))
    generator = torch.Generator().manual_seed(cfg.seed)
    rows = [EpochRow(0, math.nan, score(model, holdout, weights), score(model, sim_val, weights))]
    states = {0: copy.deepcopy(model.state_dict())}
    if on_epoch:
        on_epoch(rows[0])
    for epoch in range(1, cfg.epochs + 1):
        model.eval()  # the trunk is not run; the head's dropout trains
        model.head.train()
        order, total = torch.randperm(len(train), generator=generator), 0.0
        for a in range(0, len(order), cfg.batch_size):
            batch = order[a : a + cfg.batch_size]
            loss = train_loss(model.head_forward(train.features[batch, 0], train.features[batch, 1]), batch)
            if rehearsal is not None and len(rehearsal) and cfg.rehearsal_weight:
                r = torch.randint(len(rehearsal), (len(batch),), generator=generator)
                out = model.head_forward(rehearsal.features[r, 0], rehearsal.features[r, 1])
                loss = loss + cfg.rehearsal_weight * loss_of(out, rehearsal.targets[r])
            if cfg.anchor_weight:
                loss = loss + cfg.anchor_weight * _anchor(params, initial)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += float(loss.detach()) * len(batch)
        row = EpochRow(epoch, total / len(order), score(model, holdout, weights), score(model, sim_val, weights))
        if not math.isfinite(row.train_loss):
            raise ValueError(f"the adaptation diverged at epoch {epoch} (loss {row.train_loss}); lower lr")
        rows.append(row)
        states[epoch] = copy.deepcopy(model.state_dict())
        if on_epoch:
            on_epoch(row)
    chosen = _choose(rows, cfg.sim_tolerance)
    model.load_state_dict(states[chosen.epoch])
    model.eval()
    return states[chosen.epoch], rows, chosen

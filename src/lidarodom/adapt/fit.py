"""The adaptation fit: the head's last layer refitted in closed form, anchored, with rehearsal.

What simulation taught is kept three ways, after the feasibility note's lesson that a head
refitted on one real drive's pairs reads every drive at that drive's speeds:

- **only the last layer moves**, in closed form: for each output, the weights that minimise
  the mean squared error on the adaptation pairs, plus ``rehearsal_weight`` times that on
  simulated pairs with their true labels, plus ``anchor * |w - w0|^2``, the pull toward the
  initial weights (L2-SP, Li et al. 2018).  A gradient refit of the whole head moved the
  simulated validation score by 30-200 % within one epoch, even on simulated pairs alone and
  at a learning rate of 1e-4 (BENCHMARKS.md, "Adapting to a vehicle"); a ridge solution moves
  exactly as far as its anchor allows;
- **the candidates** are a grid of anchors, from the initial layer (an infinite anchor) down;
- **the validation rule**: each candidate is scored on the recordings' held-out tails (teacher
  labels) and on a simulated drive unlike them (truth); the one kept is the best on the
  held-out tails among those whose simulated score is at most ``1 + sim_tolerance`` times the
  initial model's.  The initial layer is a candidate, so the result is never worse than
  zero-shot on either by that rule.

The symmetric correlation network reads speed from the mean of the hidden features of the
pair and its mirror, and yaw rate from half their difference (``CorrNet.head_forward``), so
each output is linear in its row of the last layer: the fit is exact least squares.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from lidarodom.adapt.config import AdaptConfig
from lidarodom.image import mirror_image
from lidarodom.labels import mirror_labels, to_reference_period

__all__ = ["Candidate", "FitSet", "fit_head", "head_outputs", "pair_features"]

log = logging.getLogger(__name__)


@dataclass
class FitSet:
    """Cached trunk features and standardised reference-period targets of a set of pairs."""

    features: torch.Tensor  # (N, 2, K): left and right sector views
    targets: torch.Tensor  # (N, 2) standardised, at the 0.1 s reference period

    def __len__(self) -> int:
        return len(self.targets)


@dataclass
class Candidate:
    """One candidate of the fit: its index (0: the initial layer), its anchor, and its two scores."""

    index: int
    anchor: float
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


def hidden_features(model, data: FitSet) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, F+1) speed and (N, F) yaw-rate regressors of the last layer: the mean and half the
    difference of the hidden features of each pair and its mirror (a bias column for speed)."""
    from lidarodom.models.layers import run_head

    model.eval()
    with torch.no_grad():
        left, right = data.features[:, 0], data.features[:, 1]
        _, h1 = run_head(model.head, torch.cat([left, right], dim=1))
        _, h2 = run_head(model.head, torch.cat([right, left], dim=1))
    ones = torch.ones((len(h1), 1), dtype=h1.dtype)
    return torch.cat([0.5 * (h1 + h2), ones], dim=1).double(), (0.5 * (h1 - h2)).double()


def _last_layer(model) -> torch.nn.Linear:
    layer = list(model.head)[-1]
    if not isinstance(layer, torch.nn.Linear) or layer.out_features != 2 or not getattr(model, "symmetric", False):
        raise ValueError("adapt refits the last layer of a symmetric corrnet head (2 outputs)")
    return layer


def _solve(regressors: list[tuple[torch.Tensor, torch.Tensor, float]], w0: torch.Tensor, anchor: float) -> torch.Tensor:
    """argmin_w sum_i c_i mean((G_i w - y_i)^2) + anchor |w - w0|^2, for (G_i, y_i, c_i)."""
    a = anchor * torch.eye(len(w0), dtype=torch.float64)
    b = anchor * w0
    for g, y, c in regressors:
        if len(y) and c:
            a = a + c * g.T @ g / len(y)
            b = b + c * g.T @ y / len(y)
    return torch.linalg.solve(a, b)


def _set_layer(layer: torch.nn.Linear, w_speed: torch.Tensor, w_yaw: torch.Tensor) -> None:
    """The last layer from its two rows; the yaw rate's bias cancels in the symmetric head and stays."""
    with torch.no_grad():
        layer.weight[0] = w_speed[:-1].to(layer.weight.dtype)
        layer.bias[0] = w_speed[-1].to(layer.bias.dtype)
        layer.weight[1] = w_yaw.to(layer.weight.dtype)


def _choose(rows: list[Candidate], tolerance: float) -> Candidate:
    """The validation rule (module docstring): the best held-out score among the eligible candidates."""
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
    *,
    target_weights: tuple[float, float] = (1.0, 1.0),
    on_candidate: Callable[[Candidate], None] | None = None,
) -> tuple[list[Candidate], Candidate]:
    """Refit the last layer of ``model``'s head for each anchor of ``cfg.anchors``; (rows, chosen row).

    ``model`` is left with the chosen candidate's layer (row 0: the initial one).
    """
    weights = torch.tensor(target_weights, dtype=torch.float32)
    layer = _last_layer(model)
    w0_speed = torch.cat([layer.weight[0], layer.bias[:1]]).detach().double()
    w0_yaw = layer.weight[1].detach().double()
    sets = [(train, 1.0)] + ([(rehearsal, cfg.rehearsal_weight)] if rehearsal is not None else [])
    features = [(hidden_features(model, data), data.targets.double(), c) for data, c in sets]
    rows = [Candidate(0, math.inf, score(model, holdout, weights), score(model, sim_val, weights))]
    solutions = {0: (w0_speed, w0_yaw)}
    for k, anchor in enumerate(cfg.anchors, start=1):
        w_speed = _solve([(g[0], y[:, 0], c) for g, y, c in features], w0_speed, anchor)
        w_yaw = _solve([(g[1], y[:, 1], c) for g, y, c in features], w0_yaw, anchor)
        _set_layer(layer, w_speed, w_yaw)
        solutions[k] = (w_speed, w_yaw)
        rows.append(Candidate(k, anchor, score(model, holdout, weights), score(model, sim_val, weights)))
    for row in rows:
        if on_candidate:
            on_candidate(row)
    chosen = _choose(rows, cfg.sim_tolerance)
    _set_layer(layer, *solutions[chosen.index])
    model.eval()
    return rows, chosen

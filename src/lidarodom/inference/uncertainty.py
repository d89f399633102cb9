"""The sigma of an estimate, and the ROS covariances built from it (SI units throughout).

Today the networks predict a point estimate only.  Until a model carries a learned
per-estimate sigma (:attr:`Estimate.speed_sigma` / :attr:`Estimate.yaw_rate_sigma`, None
today), the sigma of every estimate is one constant per model: the checkpoint's
validation RMS (``Checkpoint.metrics["val_rms_speed_kmh"]`` and ``["val_rms_yaw_degs"]``,
stored by the training loop in report units, converted here to m/s and rad/s).  That is
an honest average spread of the errors on held-out data, not a per-scan calibration: it
says nothing about a scan that is harder than usual.  Whatever is written records where
its sigma came from (``sigma_source``: ``model`` | ``validation_rms`` | ``user``).

The 6x6 twist covariance (row-major, axes x y z roll pitch yaw of the vehicle frame)
holds var(speed) at [0, 0], var(yaw rate) at [5, 5] and :data:`UNOBSERVED_VARIANCE` on
the diagonal of the four axes the network does not estimate, so a filter that fuses the
message anyway gives them no weight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = [
    "UNOBSERVED_VARIANCE",
    "ModelSigma",
    "estimate_sigma",
    "pose_covariance",
    "sigma_from_metrics",
    "twist_covariance",
]

#: variance [(m/s)^2 or (rad/s)^2] on the axes the network does not observe (y, z, roll, pitch rates)
UNOBSERVED_VARIANCE = 1e6


@dataclass(frozen=True)
class ModelSigma:
    """One standard deviation per output, for every estimate of a model (SI)."""

    speed: float  # m/s
    yaw_rate: float  # rad/s
    source: str  # "validation_rms" (the checkpoint's) | "user" (given on the command line)

    def as_metadata(self) -> dict[str, str]:
        return {
            "sigma_source": self.source,
            "speed_sigma_mps": repr(self.speed),
            "yaw_rate_sigma_radps": repr(self.yaw_rate),
        }


def sigma_from_metrics(metrics: dict | None) -> ModelSigma | None:
    """The validation RMS of a checkpoint's metrics as a :class:`ModelSigma`; None when it has none."""
    metrics = metrics or {}
    try:
        speed = float(metrics["val_rms_speed_kmh"]) / MPS_TO_KMH
        yaw = float(metrics["val_rms_yaw_degs"]) / RADS_TO_DEGS
    except (KeyError, TypeError, ValueError):
        return None
    if not (math.isfinite(speed) and math.isfinite(yaw) and speed > 0 and yaw > 0):
        return None
    return ModelSigma(speed, yaw, "validation_rms")


def estimate_sigma(estimate, fallback: ModelSigma | None) -> tuple[float, float, str] | None:
    """(speed sigma, yaw-rate sigma, source) of one estimate: its own when the model gave one, else ``fallback``.

    None when neither exists.  The values are returned as they are: the caller checks
    that they are finite and positive (a writer flags and counts an estimate whose are not).
    """
    own_v, own_w = getattr(estimate, "speed_sigma", None), getattr(estimate, "yaw_rate_sigma", None)
    if own_v is not None and own_w is not None:
        return float(own_v), float(own_w), "model"
    if fallback is None:
        return None
    return (
        float(own_v) if own_v is not None else fallback.speed,
        float(own_w) if own_w is not None else fallback.yaw_rate,
        fallback.source,
    )


def usable_sigma(*sigmas: float) -> bool:
    """Finite and positive: a variance a filter can invert."""
    return all(math.isfinite(s) and s > 0 for s in sigmas)


def twist_covariance(speed_sigma: float, yaw_rate_sigma: float) -> np.ndarray:
    """The (36,) row-major covariance of a TwistWithCovariance (see the module docstring)."""
    cov = np.zeros((6, 6))
    cov[np.diag_indices(6)] = UNOBSERVED_VARIANCE
    cov[0, 0] = speed_sigma**2
    cov[5, 5] = yaw_rate_sigma**2
    return cov.reshape(36)


def propagate_pose(
    state: np.ndarray, cov: np.ndarray, v: float, w: float, dt: float, var_v: float, var_w: float
) -> tuple[np.ndarray, np.ndarray]:
    """One dead-reckoning step of (x, y, yaw) and its 3x3 covariance, to first order.

    The motion is the exact arc of :func:`lidarodom.evaluation.trajectory.dead_reckon`;
    the covariance assumes the errors of consecutive estimates independent, which they
    are not (a bias accumulates): it is a lower bound on the drift, and a filter should
    fuse the twist, not this pose.
    """
    x, y, yaw = state
    yaw_end = yaw + w * dt
    if abs(w) > 1e-9:
        dx, dy = v / w * (math.sin(yaw_end) - math.sin(yaw)), -v / w * (math.cos(yaw_end) - math.cos(yaw))
    else:
        dx, dy = v * dt * math.cos(yaw), v * dt * math.sin(yaw)
    mid = yaw + 0.5 * w * dt  # the chord's direction
    F = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
    G = np.array([[dt * math.cos(mid), 0.0], [dt * math.sin(mid), 0.0], [0.0, dt]])
    new_cov = F @ cov @ F.T + G @ np.diag([var_v, var_w]) @ G.T
    return np.array([x + dx, y + dy, yaw_end]), new_cov


def pose_covariance(cov_xy_yaw: np.ndarray) -> np.ndarray:
    """A planar (x, y, yaw) covariance as the (36,) row-major pose covariance of an Odometry message."""
    cov = np.zeros((6, 6))
    cov[np.diag_indices(6)] = UNOBSERVED_VARIANCE  # z, roll, pitch: not estimated
    idx = [0, 1, 5]
    cov[np.ix_(idx, idx)] = cov_xy_yaw
    return cov.reshape(36)

"""The sigma of an estimate, and the ROS covariances built from it (SI units throughout).

A network built with a sigma head (``sigma=True``; :mod:`lidarodom.training.losses`)
predicts, with each estimate, the log of its standard deviation in standardised units.
:func:`sigma_to_si` turns that into m/s and rad/s, times the checkpoint's ``sigma_scale``:
one factor per output that the trainer fits on the validation drive (:func:`fit_sigma_scale`:
the scale whose intervals hold the share of errors they promise), because a head trained on
the training drive learns the spread of errors it has seen, which are smaller than those on
data it never saw.  The estimate then carries its own sigma (``sigma_source`` ``model``).

A network without the head gets one constant per model: the checkpoint's validation RMS
(``Checkpoint.metrics["val_rms_speed_kmh"]`` and ``["val_rms_yaw_degs"]``, stored by the
training loop in report units, converted here to m/s and rad/s).  That is an honest
average spread of the errors on held-out data, not a per-scan calibration
(``sigma_source`` ``validation_rms``; ``user`` when given on the command line).

The 6x6 twist covariance (row-major, axes x y z roll pitch yaw of the vehicle frame)
holds var(speed) at [0, 0], var(yaw rate) at [5, 5] and :data:`UNOBSERVED_VARIANCE` on
the diagonal of the four axes the network does not estimate, so a filter that fuses the
message anyway gives them no weight.

An estimate that is not valid (``Estimate.valid``: its quality below ``VALID_QUALITY``) is
still written, with its variances times :data:`INVALID_VARIANCE_FACTOR` (sigma times 100,
:func:`inflated_sigma`; :func:`output_sigma` applies the rule to an estimate), so a filter
that trusts covariances gives it no weight; its pose covariance grows by the same variances.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = [
    "CALIBRATION_LEVELS",
    "CALIBRATION_QUANTILES",
    "INVALID_VARIANCE_FACTOR",
    "LOG_SIGMA_RANGE",
    "SIGMA_CALIBRATION_METHODS",
    "SIGMA_SCALE_KEYS",
    "UNOBSERVED_VARIANCE",
    "ModelSigma",
    "estimate_sigma",
    "fit_sigma_scale",
    "inflated_sigma",
    "output_sigma",
    "pose_covariance",
    "report_sigma",
    "sigma_from_metrics",
    "sigma_scale_from_metrics",
    "sigma_to_si",
    "twist_covariance",
]

#: variance [(m/s)^2 or (rad/s)^2] on the axes the network does not observe (y, z, roll, pitch rates)
UNOBSERVED_VARIANCE = 1e6
#: what the variances of an estimate that is not valid are multiplied by in the covariances written (sigma x 100)
INVALID_VARIANCE_FACTOR = 1e4
#: the central-interval probabilities of a reliability plot (expected vs observed coverage)
CALIBRATION_LEVELS = tuple(round(0.05 * k, 2) for k in range(1, 20)) + (0.99,)
#: the half-width of each of those central intervals, in standard deviations (1.0 is ~68 %)
CALIBRATION_QUANTILES = tuple(NormalDist().inv_cdf(0.5 + p / 2) for p in CALIBRATION_LEVELS)
#: the checkpoint metrics that hold the validation-fitted factors on a sigma head's sigmas
SIGMA_SCALE_KEYS = ("val_sigma_scale_speed", "val_sigma_scale_yaw")
#: how fit_sigma_scale may fit the factors (``optim.sigma_calibration``, ``lidarodom calibrate --method``)
SIGMA_CALIBRATION_METHODS = ("coverage", "two_sigma", "nll")
_TWO_SIGMA_SHARE = 2 * NormalDist().cdf(2.0) - 1  # 0.9545
#: where a predicted log sigma (standardised) is clipped, in training and inference: 1e-3 to 1e3 target stds
LOG_SIGMA_RANGE = (-7.0, 7.0)


def sigma_to_si(log_sigma: np.ndarray, target_std, scale=(1.0, 1.0)) -> np.ndarray:
    """(B, 2) standardised log sigmas -> (B, 2) sigmas in m/s and rad/s (times the per-output ``scale``)."""
    log_sigma = np.asarray(log_sigma, np.float64)
    if log_sigma.ndim != 2 or log_sigma.shape[1] != 2:
        raise ValueError(f"log sigmas must be (B, 2), got {log_sigma.shape}")
    sigma = (
        np.exp(np.clip(log_sigma, *LOG_SIGMA_RANGE))
        * np.asarray(target_std, np.float64).reshape(1, 2)
        * np.asarray(scale).reshape(1, 2)
    )
    sigma[~np.isfinite(log_sigma)] = np.nan  # a non-finite output stays flagged: writers count and skip it
    return sigma


def fit_sigma_scale(errors: np.ndarray, sigma: np.ndarray, *, method: str = "two_sigma") -> np.ndarray:
    """(2,) factors s, one per output, so that ``s * sigma`` describes ``errors`` (both (N, 2)).

    ``two_sigma`` (the default): the s that puts exactly the Gaussian share (95.45 %) of the
    errors within 2 sigma (split-conformal calibration at that level); with heavy tails the
    1-sigma band then holds more than 68 %, the cautious side for a filter.  ``coverage``:
    the s whose central Gaussian intervals hold the share of errors they promise, least
    squares over :data:`CALIBRATION_LEVELS` (a one-parameter form of Kuleshov et al.'s
    recalibration), which heavy tails leave short at 2 sigma.  ``nll``: s = sqrt(mean((e /
    sigma)^2)), the maximum-likelihood factor, which heavy tails pull up until the 1-sigma
    band holds far more than 68 % of the errors.  Rows with a non-finite error or sigma are
    left out; without any, the factor is 1.
    """
    errors, sigma = np.asarray(errors, np.float64), np.asarray(sigma, np.float64)
    if errors.shape != sigma.shape or errors.ndim != 2 or errors.shape[1] != 2:
        raise ValueError(f"errors {errors.shape} and sigmas {sigma.shape} must both be (N, 2)")
    if method not in SIGMA_CALIBRATION_METHODS:
        raise ValueError(f"method must be one of {', '.join(SIGMA_CALIBRATION_METHODS)}, got {method!r}")
    scale = np.ones(2)
    for k in range(2):
        ok = np.isfinite(errors[:, k]) & np.isfinite(sigma[:, k]) & (sigma[:, k] > 0)
        if ok.any():
            z = np.abs(errors[ok, k]) / sigma[ok, k]
            scale[k] = _SCALE_FITS[method](z)
    return np.where(scale > 0, scale, 1.0)


def _two_sigma_scale(z: np.ndarray) -> float:
    """The factor s with the Gaussian 2-sigma share of the |z| within s * 2 (the empirical quantile)."""
    return float(np.quantile(z, _TWO_SIGMA_SHARE) / 2.0)


def _nll_scale(z: np.ndarray) -> float:
    return float(np.sqrt(np.mean(z**2)))


def _coverage_scale(z: np.ndarray) -> float:
    """The factor s (log grid, 0.5 % steps) whose intervals s * q_p hold closest to p of the |z| (least squares)."""
    quantiles = np.asarray(CALIBRATION_QUANTILES)  # (L,)
    grid = np.exp(np.arange(math.log(1e-3), math.log(1e3), 0.005))  # (S,)
    z_sorted = np.sort(z)
    inside = np.searchsorted(z_sorted, grid[:, None] * quantiles[None, :], side="right") / z.size  # (S, L)
    misfit = ((inside - np.asarray(CALIBRATION_LEVELS)[None, :]) ** 2).sum(axis=1)
    return float(grid[int(np.argmin(misfit))])


_SCALE_FITS = {"coverage": _coverage_scale, "two_sigma": _two_sigma_scale, "nll": _nll_scale}


def sigma_scale_from_metrics(metrics: dict | None) -> tuple[float, float]:
    """The validation-fitted sigma factors of a checkpoint's metrics; (1, 1) when it has none."""
    metrics = metrics or {}
    try:
        scale = tuple(float(metrics[k]) for k in SIGMA_SCALE_KEYS)
    except (KeyError, TypeError, ValueError):
        return (1.0, 1.0)
    return scale if all(math.isfinite(v) and v > 0 for v in scale) else (1.0, 1.0)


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


def inflated_sigma(speed_sigma: float, yaw_rate_sigma: float, valid: bool) -> tuple[float, float]:
    """The sigmas a covariance is written with: as given when ``valid``, else times
    sqrt(:data:`INVALID_VARIANCE_FACTOR`), so the variances grow by that factor."""
    if valid:
        return float(speed_sigma), float(yaw_rate_sigma)
    factor = math.sqrt(INVALID_VARIANCE_FACTOR)
    return float(speed_sigma) * factor, float(yaw_rate_sigma) * factor


def output_sigma(estimate, fallback: ModelSigma | None) -> tuple[float, float, str] | None:
    """:func:`estimate_sigma`, inflated by :func:`inflated_sigma` when the estimate is not valid
    (``estimate.valid``; an object without it counts as valid): what a covariance or a filter weighs it by."""
    sigma = estimate_sigma(estimate, fallback)
    if sigma is None:
        return None
    return (*inflated_sigma(sigma[0], sigma[1], bool(getattr(estimate, "valid", True))), sigma[2])


def usable_sigma(*sigmas: float) -> bool:
    """Finite and positive: a variance a filter can invert."""
    return all(math.isfinite(s) and s > 0 for s in sigmas)


def report_sigma(estimate, fallback: ModelSigma | None) -> tuple[float, float, str] | None:
    """(speed sigma km/h, yaw-rate sigma deg/s, source) of one estimate, as :func:`estimate_sigma` picks it;
    None when there is none or it is not finite and positive (a writer then writes none)."""
    sigma = estimate_sigma(estimate, fallback)
    if sigma is None or not usable_sigma(sigma[0], sigma[1]):
        return None
    return sigma[0] * MPS_TO_KMH, sigma[1] * RADS_TO_DEGS, sigma[2]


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

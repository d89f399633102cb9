"""Error statistics of speed and yaw-rate predictions.

Everything is computed in SI (m/s, rad/s); :func:`to_report_units` converts a
metrics dict to km/h and deg/s for reports and the CLI, the units of the paper.
"""

from __future__ import annotations

import math

import numpy as np

from lidarodom.inference.uncertainty import CALIBRATION_LEVELS, CALIBRATION_QUANTILES
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = [
    "CALIBRATION_LEVELS",
    "MPS_TO_KMH",
    "RADS_TO_DEGS",
    "calibration_stats",
    "error_stats",
    "motion_calibration",
    "motion_metrics",
    "to_report_units",
    "PAPER_TEST_RMS",
    "PAPER_TRAIN_RMS",
]

#: The paper's results (section IV), in report units.
PAPER_TEST_RMS = {"speed_kmh": 3.61, "yaw_rate_degs": 2.8}
PAPER_TRAIN_RMS = {"speed_kmh": 0.92, "yaw_rate_degs": 0.94}

_STATS = ("rms", "mae", "bias", "p95", "max")


def error_stats(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """RMS, mean absolute, mean signed (pred - truth), 95th percentile and max absolute error."""
    pred, truth = np.asarray(pred, np.float64).ravel(), np.asarray(truth, np.float64).ravel()
    if pred.shape != truth.shape:
        raise ValueError(f"prediction {pred.shape} and truth {truth.shape} differ in length")
    if pred.size == 0:
        return {k: math.nan for k in _STATS} | {"n": 0}
    err = pred - truth
    abs_err = np.abs(err)
    return {
        "rms": float(np.sqrt(np.mean(err**2))),
        "mae": float(abs_err.mean()),
        "bias": float(err.mean()),
        "p95": float(np.percentile(abs_err, 95)),
        "max": float(abs_err.max()),
        "n": int(err.size),
    }


def motion_metrics(pred: np.ndarray, truth: np.ndarray) -> dict[str, dict[str, float]]:
    """``{"speed": stats in m/s, "yaw_rate": stats in rad/s}`` of (N, 2) predictions and truths."""
    pred, truth = np.asarray(pred), np.asarray(truth)
    if pred.ndim != 2 or pred.shape[1] != 2 or pred.shape != truth.shape:
        raise ValueError(f"expected two (N, 2) arrays, got {pred.shape} and {truth.shape}")
    return {"speed": error_stats(pred[:, 0], truth[:, 0]), "yaw_rate": error_stats(pred[:, 1], truth[:, 1])}


def to_report_units(metrics: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """SI metrics -> ``{"speed_kmh": ..., "yaw_rate_degs": ...}`` (bias keeps its sign; n unchanged)."""
    out = {}
    for key, scale, name in (("speed", MPS_TO_KMH, "speed_kmh"), ("yaw_rate", RADS_TO_DEGS, "yaw_rate_degs")):
        out[name] = {k: (v if k == "n" else v * scale) for k, v in metrics[key].items()}
    return out


_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def calibration_stats(pred: np.ndarray, sigma: np.ndarray, truth: np.ndarray) -> dict:
    """How well Gaussian sigmas describe the errors of one output (all (N,), the same units).

    ``within_1sigma`` / ``within_2sigma``: the share of |error| <= 1 and 2 sigma (ideal
    0.683 and 0.954); ``nll``: the mean Gaussian negative log-likelihood (natural log, in the
    units given); ``sigma_error_corr``: the Pearson correlation of sigma with |error| (does
    the sigma rise where the error does?); ``reliability``: the observed coverage of each
    central interval of :data:`CALIBRATION_LEVELS`.  Rows with a non-finite or non-positive
    sigma are left out and counted (``n_invalid``).
    """
    pred, sigma, truth = (np.asarray(a, np.float64).ravel() for a in (pred, sigma, truth))
    if not (pred.shape == sigma.shape == truth.shape):
        raise ValueError(f"prediction {pred.shape}, sigma {sigma.shape} and truth {truth.shape} differ in length")
    ok = np.isfinite(sigma) & (sigma > 0) & np.isfinite(pred) & np.isfinite(truth)
    err, sig = np.abs(pred[ok] - truth[ok]), sigma[ok]
    out = {"n": int(ok.sum()), "n_invalid": int((~ok).sum())}
    if err.size == 0:
        return out | {k: math.nan for k in ("within_1sigma", "within_2sigma", "nll", "sigma_error_corr")}
    z = err / sig
    corr = float(np.corrcoef(sig, err)[0, 1]) if err.size > 2 and sig.std() > 0 and err.std() > 0 else math.nan
    return out | {
        "within_1sigma": float(np.mean(z <= 1.0)),
        "within_2sigma": float(np.mean(z <= 2.0)),
        "nll": float(np.mean(np.log(sig) + 0.5 * z**2) + _HALF_LOG_2PI),
        "sigma_error_corr": corr,
        "mean_sigma": float(sig.mean()),
        "reliability": [float(np.mean(z <= q)) for q in CALIBRATION_QUANTILES],
    }


def motion_calibration(pred: np.ndarray, sigma: np.ndarray, truth: np.ndarray) -> dict[str, dict]:
    """:func:`calibration_stats` of speed (m/s) and yaw rate (rad/s) for (N, 2) arrays."""
    pred, sigma, truth = np.asarray(pred), np.asarray(sigma), np.asarray(truth)
    if pred.ndim != 2 or pred.shape[1] != 2 or not (pred.shape == sigma.shape == truth.shape):
        raise ValueError(f"expected three (N, 2) arrays, got {pred.shape}, {sigma.shape} and {truth.shape}")
    return {k: calibration_stats(pred[:, i], sigma[:, i], truth[:, i]) for i, k in enumerate(("speed", "yaw_rate"))}

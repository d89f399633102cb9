"""Error statistics of speed and yaw-rate predictions.

Everything is computed in SI (m/s, rad/s); :func:`to_report_units` converts a
metrics dict to km/h and deg/s for reports and the CLI, the units of the paper.
"""

from __future__ import annotations

import math

import numpy as np

from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = [
    "MPS_TO_KMH",
    "RADS_TO_DEGS",
    "error_stats",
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

"""Error statistics of speed and yaw-rate predictions.

Everything is computed in SI (m/s, rad/s); :func:`to_report_units` converts a
metrics dict to km/h and deg/s for reports and the CLI, the units of the paper.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from lidarodom.inference.uncertainty import CALIBRATION_LEVELS, CALIBRATION_QUANTILES
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = [
    "CALIBRATION_LEVELS",
    "MPS_TO_KMH",
    "RADS_TO_DEGS",
    "calibration_stats",
    "error_stats",
    "estimate_lag",
    "motion_calibration",
    "motion_metrics",
    "to_report_units",
    "PAPER_TEST_RMS",
    "drive_rows",
    "PAPER_TRAIN_RMS",
    "speed_bin_metrics",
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


def drive_rows(drives: np.ndarray, t: np.ndarray, *, min_rows: int = 2) -> list[np.ndarray]:
    """Per drive (named in ``drives`` (N,)) of at least ``min_rows`` rows, its row indices in time order."""
    groups = []
    for name in dict.fromkeys(np.asarray(drives).tolist()):
        rows = np.flatnonzero(np.asarray(drives) == name)
        rows = rows[np.argsort(np.asarray(t)[rows], kind="stable")]
        if len(rows) >= min_rows:
            groups.append(rows)
    return groups


def estimate_lag(
    drives: np.ndarray,
    t: np.ndarray,
    pred: np.ndarray,
    truth: np.ndarray,
    *,
    max_lag_s: float = 0.2,
    step_s: float = 0.005,
) -> dict[str, dict[str, float]]:
    """How late the estimates are: per signal, the lag L that minimises RMS(pred(t) - truth(t - L)).

    ``drives`` (N,) names each row's drive and ``t`` (N,) its time [s]; ``pred`` and ``truth``
    are (N, 2) speed and yaw rate (SI).  truth(t - L) is interpolated linearly in time within
    each drive, for L from -``max_lag_s`` to ``max_lag_s`` in steps of ``step_s``; only rows
    whose t - ``max_lag_s`` and t + ``max_lag_s`` lie inside their drive (and whose estimate is
    finite) are scored, the same rows at every lag.  A positive lag: the estimates trail the
    truth (previous ground truth as the estimate has lag = the scan period).  Returns
    ``{"speed": {"lag_s", "rms_at_lag", "rms", "n"}, "yaw_rate": {...}}``, ``rms`` at zero lag.
    """
    drives, t = np.asarray(drives), np.asarray(t, np.float64)
    pred, truth = np.asarray(pred, np.float64), np.asarray(truth, np.float64)
    if t.ndim != 1 or drives.shape != t.shape or pred.shape != (len(t), 2) or truth.shape != pred.shape:
        raise ValueError(
            f"need drives (N,), t (N,), pred and truth (N, 2); got {drives.shape}, {t.shape}, {pred.shape}, "
            f"{truth.shape}"
        )
    if not (max_lag_s > 0 and 0 < step_s <= max_lag_s):
        raise ValueError(f"need max_lag_s > 0 and 0 < step_s <= max_lag_s; got {max_lag_s} and {step_s}")
    lags = np.arange(-round(max_lag_s / step_s), round(max_lag_s / step_s) + 1) * step_s  # (L,)
    out = {}
    for k, key in enumerate(("speed", "yaw_rate")):
        sq_sum, n = np.zeros(len(lags)), 0
        for rows in drive_rows(drives, t):
            tt = t[rows]
            keep = (tt - max_lag_s >= tt[0]) & (tt + max_lag_s <= tt[-1]) & np.isfinite(pred[rows, k])
            if not keep.any():
                continue
            shifted = np.stack([np.interp(tt[keep] - lag, tt, truth[rows, k]) for lag in lags])  # (L, n)
            sq_sum += np.sum((pred[rows[keep], k] - shifted) ** 2, axis=1)
            n += int(keep.sum())
        if n == 0:
            out[key] = {"lag_s": math.nan, "rms_at_lag": math.nan, "rms": math.nan, "n": 0}
            continue
        rms = np.sqrt(sq_sum / n)
        best = int(np.argmin(rms))
        zero = int(np.argmin(np.abs(lags)))
        out[key] = {"lag_s": float(lags[best]), "rms_at_lag": float(rms[best]), "rms": float(rms[zero]), "n": n}
    return out


def _speed_bin_index(speed_kmh: np.ndarray, bin_kmh: float) -> np.ndarray:
    """The bin k of each speed, with k * bin_kmh <= speed < (k + 1) * bin_kmh as the edges print."""
    k = np.floor(speed_kmh / bin_kmh)
    k += speed_kmh >= (k + 1) * bin_kmh  # floor of a quotient rounded down across an edge
    k -= speed_kmh < k * bin_kmh
    return k.astype(np.int64)


def _bin_output_stats(err: np.ndarray, sig: np.ndarray | None, scale: float) -> dict[str, float]:
    """RMS and bias of one output's errors (SI) in report units; with sigmas, their 1- and 2-sigma coverage."""
    out = {"rms": float(np.sqrt(np.mean(err**2)) * scale), "bias": float(np.mean(err) * scale)}
    if sig is not None:
        ok = np.isfinite(sig) & (sig > 0) & np.isfinite(err)
        for k, key in ((1.0, "within_1sigma"), (2.0, "within_2sigma")):
            out[key] = float(np.mean(np.abs(err[ok]) <= k * sig[ok])) if ok.any() else math.nan
    return out


def speed_bin_metrics(
    pred: np.ndarray, truth: np.ndarray, *, sigma: np.ndarray | None = None, bin_kmh: float = 20.0
) -> dict[str, dict]:
    """Errors per bin of TRUE speed, in report units (km/h, deg/s).

    ``pred``, ``truth`` and ``sigma`` (optional: a sigma head's standard deviations) are (N, 2)
    speed and yaw rate in SI.  The bins are ``bin_kmh`` wide by true speed: [0, w), [w, 2w), ...
    up to the one holding the highest true speed; a bin without a pair is left out.  Keyed
    ``"0-20 km/h"`` in increasing speed, each bin holds ``range_kmh`` ([lo, hi]), ``n`` and, for
    ``speed_kmh`` and ``yaw_rate_degs``, ``rms`` and ``bias`` (the mean of estimate - truth); with
    ``sigma`` also ``within_1sigma`` and ``within_2sigma``: the share of |error| <= 1 and 2 sigma
    among the bin's pairs whose sigma is finite and positive (NaN when there is none).
    """
    pred, truth = np.asarray(pred, np.float64), np.asarray(truth, np.float64)
    if pred.ndim != 2 or pred.shape[1] != 2 or pred.shape != truth.shape:
        raise ValueError(f"expected pred and truth as two (N, 2) arrays, got {pred.shape} and {truth.shape}")
    if sigma is not None:
        sigma = np.asarray(sigma, np.float64)
        if sigma.shape != pred.shape:
            raise ValueError(f"sigma must be (N, 2) like pred {pred.shape}, got {sigma.shape}")
    if isinstance(bin_kmh, bool) or not isinstance(bin_kmh, numbers.Real) or not (0 < bin_kmh < math.inf):
        raise ValueError(f"bin_kmh must be a finite number > 0, got {bin_kmh!r}")
    speed_kmh = truth[:, 0] * MPS_TO_KMH
    if not np.all(np.isfinite(speed_kmh) & (speed_kmh >= 0)):
        raise ValueError("every true speed must be finite and >= 0 (a speed is a magnitude)")
    index = _speed_bin_index(speed_kmh, float(bin_kmh))
    out = {}
    for k in np.unique(index).tolist():
        rows = index == k
        lo, hi = k * float(bin_kmh), (k + 1) * float(bin_kmh)
        err = pred[rows] - truth[rows]
        entry = {"range_kmh": [lo, hi], "n": int(rows.sum())}
        for i, (key, scale) in enumerate((("speed_kmh", MPS_TO_KMH), ("yaw_rate_degs", RADS_TO_DEGS))):
            entry[key] = _bin_output_stats(err[:, i], None if sigma is None else sigma[rows, i], scale)
        out[f"{lo:g}-{hi:g} km/h"] = entry
    return out

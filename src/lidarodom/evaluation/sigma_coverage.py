"""How well a sigma head's standard deviations describe the errors: metrics, report rows, the reliability plot.

The metrics are :func:`lidarodom.evaluation.metrics.motion_calibration`'s, here in report
units (km/h, deg/s: the NLL and the mean sigma change with the unit, coverage and
correlation do not), overall and per sequence.
"""

from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from lidarodom.evaluation.metrics import CALIBRATION_LEVELS, calibration_stats
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = ["CALIBRATION_HEADER", "calibration_metrics", "calibration_rows", "plot_reliability"]

_OUTPUTS = (("speed_kmh", 0, MPS_TO_KMH), ("yaw_rate_degs", 1, RADS_TO_DEGS))


def _stats(pred: np.ndarray, sigma: np.ndarray, truth: np.ndarray) -> dict:
    return {name: calibration_stats(pred[:, i] * k, sigma[:, i] * k, truth[:, i] * k) for name, i, k in _OUTPUTS}


def calibration_metrics(table: dict, pred: np.ndarray, sigma: np.ndarray) -> dict:
    """``{"overall": {...}, "per_sequence": {name: {...}}}``, each ``{"speed_kmh": stats, "yaw_rate_degs": stats}``."""
    truth = table["truth"]
    out = {"overall": _stats(pred, sigma, truth), "per_sequence": {}}
    for name in dict.fromkeys(table["sequence"].tolist()):
        rows = table["sequence"] == name
        out["per_sequence"][str(name)] = _stats(pred[rows], sigma[rows], truth[rows])
    return out


CALIBRATION_HEADER = [
    "group",
    "n",
    "speed within 1σ",
    "2σ",
    "NLL",
    "corr(σ, |err|)",
    "mean σ km/h",
    "yaw within 1σ",
    "2σ",
    "NLL",
    "corr(σ, |err|)",
    "mean σ deg/s",
]


def _fmt(value: float, spec: str) -> str:
    return "–" if value is None or not math.isfinite(value) else format(value, spec)


def calibration_rows(metrics: dict) -> list[list[str]]:
    """Rows of the report's calibration table (nothing when the model has no sigma head)."""
    calibration = metrics.get("calibration")
    if not calibration:
        return []
    groups = [("overall", calibration["overall"])] + list(calibration["per_sequence"].items())
    rows = []
    for group, stats in groups:
        row = [group, str(stats["speed_kmh"]["n"])]
        for key in ("speed_kmh", "yaw_rate_degs"):
            s = stats[key]
            row += [_fmt(s.get("within_1sigma"), ".2f"), _fmt(s.get("within_2sigma"), ".2f")]
            row += [
                _fmt(s.get("nll"), ".2f"),
                _fmt(s.get("sigma_error_corr"), "+.2f"),
                _fmt(s.get("mean_sigma"), ".2f"),
            ]
        rows.append(row)
    return rows


def plot_reliability(calibration: dict) -> Figure:
    """Observed against expected coverage of the central intervals (the diagonal is perfect calibration)."""
    fig, ax = plt.subplots(figsize=(4.6, 4.2), layout="constrained")
    levels = np.asarray(CALIBRATION_LEVELS)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="ideal")
    for key, label in (("speed_kmh", "speed"), ("yaw_rate_degs", "yaw rate")):
        observed = calibration["overall"][key].get("reliability")
        if observed:
            ax.plot(levels, observed, marker="o", ms=3, label=label)
    ax.set_xlabel("expected coverage (central Gaussian interval)")
    ax.set_ylabel("observed share of errors inside")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title("reliability of the network's sigma", loc="left", fontsize=10)
    return fig

"""Evaluation figures: the paper's Figures 6 and 7, error histograms, scatter, trajectories.

Every function takes plain arrays in report units (km/h, deg/s, m) and returns a
matplotlib Figure; nothing is written here.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_time_series", "plot_error_histograms", "plot_scatter", "plot_trajectories", "shade_spans"]

_BASELINE_STYLE = {"kiss-icp": ":", "kiss-icp-fov": "-.", "constant": "--", "zero": (0, (1, 3))}


def shade_spans(ax, t: np.ndarray, mask: np.ndarray, *, label: str = "area never seen in training") -> None:
    """Shade the time spans where ``mask`` is true (e.g. frames in the area never seen in training)."""
    mask = np.asarray(mask, dtype=bool)
    if not mask.any():
        return
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2] - 1)):
        ax.axvspan(t[a], t[b], color="0.85", zorder=0, label=label if k == 0 else None)


def plot_time_series(
    t: np.ndarray,
    true: np.ndarray,
    pred: np.ndarray,
    *,
    quantity: str,
    unit: str,
    unseen: np.ndarray | None = None,
    baselines: dict[str, np.ndarray] | None = None,
    title: str = "",
    sigma: np.ndarray | None = None,
) -> Figure:
    """Estimate against truth over time, like the paper's Figures 6 (speed) and 7 (yaw rate); ``sigma``: a band."""
    fig, ax = plt.subplots(figsize=(11, 3.6), layout="constrained")
    if unseen is not None:
        shade_spans(ax, t, unseen)
    ax.plot(t, true, color="black", lw=1.4, label="ground truth")
    ax.plot(t, pred, color="tab:red", lw=1.0, label="network")
    if sigma is not None:
        ax.fill_between(t, pred - sigma, pred + sigma, color="tab:red", alpha=0.2, lw=0, label="network ±1σ")
    for name, values in (baselines or {}).items():
        ax.plot(t, values, lw=0.9, ls=_BASELINE_STYLE.get(name, "--"), label=name, alpha=0.8)
    rms = float(np.sqrt(np.mean((np.asarray(pred) - np.asarray(true)) ** 2)))
    ax.set_title(f"{title}{quantity}: network RMS {rms:.2f} {unit}", loc="left", fontsize=10)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(f"{quantity} ({unit})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncols=4, loc="upper right")
    return fig


def plot_error_histograms(errors: dict[str, np.ndarray], units: dict[str, str]) -> Figure:
    """One histogram per quantity of (prediction - truth)."""
    fig, axes = plt.subplots(1, len(errors), figsize=(5 * len(errors), 3.4), layout="constrained", squeeze=False)
    for ax, (name, err) in zip(axes[0], errors.items()):
        err = np.asarray(err)
        ax.hist(err, bins=60, color="tab:blue", alpha=0.8)
        ax.axvline(0, color="black", lw=0.8)
        ax.set_title(f"{name} error: mean {err.mean():+.2f}, σ {err.std():.2f} {units[name]}", fontsize=9, loc="left")
        ax.set_xlabel(f"prediction − truth ({units[name]})")
        ax.set_ylabel("transitions")
    return fig


def plot_scatter(pairs: dict[str, tuple[np.ndarray, np.ndarray]], units: dict[str, str]) -> Figure:
    """Truth against prediction, with the identity line."""
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs), 4.4), layout="constrained", squeeze=False)
    for ax, (name, (true, pred)) in zip(axes[0], pairs.items()):
        lo = float(min(np.min(true), np.min(pred)))
        hi = float(max(np.max(true), np.max(pred)))
        ax.plot([lo, hi], [lo, hi], color="black", lw=0.8)
        ax.scatter(true, pred, s=4, alpha=0.5)
        ax.set_xlabel(f"true {name} ({units[name]})")
        ax.set_ylabel(f"predicted {name} ({units[name]})")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    return fig


def plot_trajectories(true_xy: np.ndarray, estimates: dict[str, np.ndarray], *, title: str = "") -> Figure:
    """Dead-reckoned trajectories (x, y in metres) against the true one, start marked."""
    fig, ax = plt.subplots(figsize=(6.5, 6.5), layout="constrained")
    ax.plot(true_xy[:, 0], true_xy[:, 1], color="black", lw=1.6, label="ground truth")
    for name, xy in estimates.items():
        ax.plot(xy[:, 0], xy[:, 1], lw=1.0, label=name)
    ax.plot(*true_xy[0, :2], "o", color="black", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10, loc="left")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_estimates(run) -> Figure:
    """Speed and yaw rate over time of each sequence of a :class:`~lidarodom.inference.recording.PredictionRun`."""
    names = list(dict.fromkeys(row[0] for row in run.rows))
    fig, (ax_v, ax_w) = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True, layout="constrained")
    for name in names:
        s = run.series(name)
        t = s[:, 0] - s[0, 0]
        ax_v.plot(t, s[:, 1], lw=1.0, label=f"sequence {name}")
        ax_w.plot(t, s[:, 2], lw=1.0)
    ax_v.set_ylabel("speed (km/h)")
    ax_w.set_ylabel("yaw rate (deg/s)")
    ax_w.set_xlabel("time since the sequence's first estimate (s)")
    if len(names) <= 10:
        ax_v.legend(fontsize=8, ncols=min(len(names), 5))
    ax_v.set_title("estimates per scan", loc="left", fontsize=10)
    return fig

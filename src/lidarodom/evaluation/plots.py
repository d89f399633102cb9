"""Evaluation figures: the paper's Figures 6 and 7, error histograms, scatter, trajectories.

Every function takes plain arrays in report units (km/h, deg/s, m) and returns a
matplotlib Figure; nothing is written here.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

__all__ = [
    "plot_estimates",
    "plot_time_series",
    "plot_error_histograms",
    "plot_scatter",
    "plot_trajectories",
    "shade_spans",
    "write_estimates_plot",
]

_BASELINE_STYLE = {"kiss-icp": ":", "kiss-icp-fov": "-.", "constant": "--", "zero": (0, (1, 3))}
# predict's extra lines: the truth as evaluate draws it, the filter and the smoother apart from the estimate
_ESTIMATE_STYLE = {
    "ground truth": {"color": "black", "lw": 1.4, "zorder": 1},
    "filtered": {"color": "tab:blue", "lw": 1.0, "ls": "--"},
    "smoothed": {"color": "tab:green", "lw": 1.2},
}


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
    """Speed and yaw rate over time of each sequence of a :class:`~lidarodom.inference.recording.PredictionRun`.

    As :func:`plot_time_series` draws an evaluation: the estimates with their ±1σ band (where the
    rows have a sigma), the causal filter's and the smoother's lines when the run has them, and the
    ground truth in black when the recording has it.
    """
    names = list(dict.fromkeys(row[0] for row in run.rows))
    seq = np.array([row[0] for row in run.rows], dtype=object)
    values = np.array([row[2:7] for row in run.rows], np.float64).reshape(-1, 5)  # t, v, w, v_sigma, w_sigma
    extra = {"filtered": run.filtered, "smoothed": run.smoothed, "ground truth": run.truth}
    fig, axes = plt.subplots(2, 1, figsize=(11, 5.5), sharex=True, layout="constrained")
    for k, name in enumerate(names):
        rows = seq == name
        t = values[rows, 0] - values[rows, 0][0]
        color = f"C{k % 10}" if len(names) > 1 else "tab:red"
        for column, ax in enumerate(axes):
            est, sigma = values[rows, 1 + column], values[rows, 3 + column]
            ax.plot(t, est, color=color, lw=1.0, label=f"sequence {name}" if len(names) > 1 else "network")
            if np.isfinite(sigma).any():
                ax.fill_between(t, est - sigma, est + sigma, color=color, alpha=0.2, lw=0, label="±1σ")
            for what, array in extra.items():
                if array is not None:
                    ax.plot(t, array[rows, column], **_ESTIMATE_STYLE[what], label=what)
    axes[0].set_ylabel("speed (km/h)")
    axes[1].set_ylabel("yaw rate (deg/s)")
    axes[1].set_xlabel("time since the sequence's first estimate (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    unique = dict(zip(labels, handles))  # one entry per line kind, not one per sequence
    if len(unique) <= 12:
        axes[0].legend(unique.values(), unique.keys(), fontsize=8, ncols=min(len(unique), 5), loc="upper right")
    axes[0].set_title("estimates per scan", loc="left", fontsize=10)
    return fig


def write_estimates_plot(run, path) -> Path:
    """:func:`plot_estimates` of ``run`` saved to ``path`` (PNG, PDF or SVG; atomically), its path returned."""
    from lidarodom.io_utils import save_figure

    return save_figure(plot_estimates(run), path)

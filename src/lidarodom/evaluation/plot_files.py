"""Write the evaluation's plot files for a prediction table (PNG files in the report folder)."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from lidarodom.evaluation.plots import plot_error_histograms, plot_scatter, plot_time_series, plot_trajectories
from lidarodom.evaluation.sigma_coverage import plot_reliability
from lidarodom.io_utils import save_figure
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = ["write_all"]

log = logging.getLogger(__name__)

# Per-sequence plots beyond this would drown the report; 8 keeps all 7 sequences of
# kitti_odom_mini (the 7th, 10, has the network's worst yaw rate: it must not vanish).
MAX_SEQUENCE_FIGURES = 8
# floors (zero, constant) would only clutter the time plots
_OVERLAID = ("filtered", "kiss-icp", "kiss-icp-fov")


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _sequence_figures(
    out: Path, name: str, table: dict, rows: np.ndarray, preds: dict, sigma: np.ndarray | None
) -> list[tuple[str, str]]:
    t = table["t"][rows] - table["t"][rows][0]
    unseen = table["unseen"][rows]
    written = []
    for column, quantity, unit, scale, figure in (
        (0, "speed", "km/h", MPS_TO_KMH, "Figure 6"),
        (1, "yaw rate", "deg/s", RADS_TO_DEGS, "Figure 7"),
    ):
        fig = plot_time_series(
            t,
            table["truth"][rows, column] * scale,
            preds["network"][rows, column] * scale,
            quantity=quantity,
            unit=unit,
            unseen=unseen if unseen.any() else None,
            baselines={k: preds[k][rows, column] * scale for k in _OVERLAID if k in preds},
            title=f"{name} — ",
            sigma=None if sigma is None else sigma[rows, column] * scale,
        )
        file = f"{quantity.replace(' ', '_')}_{_safe(name)}.png"
        save_figure(fig, out / file)
        written.append((f"{quantity} over time, sequence {name} (as the paper's {figure})", file))
    return written


def _trajectory_figure(out: Path, name: str, track: dict) -> tuple[str, str]:
    estimates = {k: v[:, :2] for k, v in track.items() if k != "truth" and k in ("network",) + _OVERLAID}
    fig = plot_trajectories(track["truth"][:, :2], estimates, title=f"{name}: dead-reckoned trajectories")
    file = f"trajectory_{_safe(name)}.png"
    save_figure(fig, out / file)
    return (f"trajectory from speed and yaw rate, sequence {name}", file)


def write_all(
    out: Path,
    table: dict,
    preds: dict[str, np.ndarray],
    tracks: dict,
    *,
    sigma: np.ndarray | None = None,
    metrics: dict | None = None,
) -> list[tuple[str, str]]:
    """All figures; returns (caption, file name) pairs in report order.

    ``sigma`` (N, 2, SI): the network's, drawn as a 1-sigma band; ``metrics["calibration"]``: the reliability plot.
    """
    written = []
    sequences = list(dict.fromkeys(table["sequence"].tolist()))
    if len(sequences) > MAX_SEQUENCE_FIGURES:
        log.warning(
            "per-sequence figures only for the first %d of %d sequences; left out: %s",
            MAX_SEQUENCE_FIGURES,
            len(sequences),
            ", ".join(sequences[MAX_SEQUENCE_FIGURES:]),
        )
    for name in sequences[:MAX_SEQUENCE_FIGURES]:
        rows = np.flatnonzero(table["sequence"] == name)
        written += _sequence_figures(out, name, table, rows, preds, sigma)
        written.append(_trajectory_figure(out, name, tracks[name]))
    err = preds["network"] - table["truth"]
    units = {"speed": "km/h", "yaw rate": "deg/s"}
    save_figure(
        plot_error_histograms({"speed": err[:, 0] * MPS_TO_KMH, "yaw rate": err[:, 1] * RADS_TO_DEGS}, units),
        out / "error_histograms.png",
    )
    written.append(("error histograms of the network", "error_histograms.png"))
    pairs = {
        "speed": (table["truth"][:, 0] * MPS_TO_KMH, preds["network"][:, 0] * MPS_TO_KMH),
        "yaw rate": (table["truth"][:, 1] * RADS_TO_DEGS, preds["network"][:, 1] * RADS_TO_DEGS),
    }
    save_figure(plot_scatter(pairs, units), out / "scatter.png")
    written.append(("truth against prediction", "scatter.png"))
    if metrics and metrics.get("calibration"):
        save_figure(plot_reliability(metrics["calibration"]), out / "reliability.png")
        written.append(("reliability of the network's sigma: observed against expected coverage", "reliability.png"))
    return written

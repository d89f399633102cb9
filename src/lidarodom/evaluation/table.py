"""Per-transition prediction tables and their breakdowns (per sequence, area, speed band and bin).

A table is a dict of equal-length numpy columns in SI units; the CSV writer
converts to the report units (km/h, deg/s) with the column names of the
evaluation report.
"""

from __future__ import annotations

import csv
import os

import numpy as np

from lidarodom.evaluation.metrics import motion_metrics, speed_bin_metrics, to_report_units
from lidarodom.inference.estimate import VALID_QUALITY
from lidarodom.io_utils import atomic_path
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = ["AREA_NAMES", "SPEED_BANDS_KMH", "area_label", "breakdown", "write_predictions_csv"]

#: Speed bands of the breakdown, by true speed [km/h]; the last one is open.
SPEED_BANDS_KMH = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0)


#: What each area tag of a frame names.  The town's areas are A and B (lidarodom.sim.streets); a
#: road's letter is that of lidarodom.sim.roads.AREA_LETTER (src/lidarodom/sim/roads.py, the source:
#: a test holds the two equal).  Kept here so that an evaluation does not load the simulator.
AREA_NAMES = {
    "A": "town area A",
    "B": "town area B",
    "H": "highway",
    "R": "rural",
    "T": "avenue",
    "F": "fields",
    "S": "suburb",
    "P": "carpark",
}


def area_label(tag: str) -> str:
    """An area tag with the scene it names, e.g. ``"H (highway)"``; a tag of no known scene as it is."""
    name = AREA_NAMES.get(tag)
    return f"{tag} ({name})" if name else tag


def _stats(pred: np.ndarray, truth: np.ndarray) -> dict:
    return to_report_units(motion_metrics(pred, truth))


def _band_names() -> list[tuple[str, float, float]]:
    edges = list(SPEED_BANDS_KMH) + [np.inf]
    return [(f"{a:g}-{b:g} km/h" if np.isfinite(b) else f">={a:g} km/h", a, b) for a, b in zip(edges[:-1], edges[1:])]


def breakdown(table: dict[str, np.ndarray], pred: np.ndarray, *, sigma: np.ndarray | None = None) -> dict:
    """Metrics (report units) overall, per sequence, per area, per true-speed band and per speed bin.

    ``table`` holds ``sequence``, ``area`` and ``truth`` (N, 2) in SI; ``pred`` is (N, 2) in SI,
    and ``sigma`` (N, 2, SI) its standard deviations when it has any: ``per_speed_bin``
    (:func:`~lidarodom.evaluation.metrics.speed_bin_metrics`) then holds their coverage.
    Groups without a transition are left out.
    """
    truth = table["truth"]
    out = {"overall": _stats(pred, truth), "per_sequence": {}, "per_area": {}, "per_speed_band": {}}
    for name in dict.fromkeys(table["sequence"].tolist()):
        m = table["sequence"] == name
        out["per_sequence"][str(name)] = _stats(pred[m], truth[m])
    for area in dict.fromkeys(table["area"].tolist()):
        m = table["area"] == area
        out["per_area"][str(area) or "unknown"] = _stats(pred[m], truth[m])
    speed_kmh = truth[:, 0] * MPS_TO_KMH
    for label, lo, hi in _band_names():
        m = (speed_kmh >= lo) & (speed_kmh < hi)
        if m.any():
            out["per_speed_band"][label] = _stats(pred[m], truth[m])
    out["per_speed_bin"] = speed_bin_metrics(pred, truth, sigma=sigma)
    return out


def write_predictions_csv(
    path: str | os.PathLike,
    table: dict[str, np.ndarray],
    pred: np.ndarray,
    *,
    sigma: np.ndarray | None = None,
    quality: np.ndarray | None = None,
) -> None:
    """One row per transition: sequence, frame (at t), t, area, truth and prediction in km/h and deg/s.

    With ``sigma`` (N, 2) in SI (a sigma head's), two more columns: ``speed_kmh_sigma``, ``yaw_rate_degs_sigma``;
    with ``quality`` (N,), ``quality`` and ``valid`` (1 or 0: quality >= 0.5, as ``Estimate.valid``).
    """
    columns = ["sequence", "frame", "t", "area", "speed_kmh_true", "speed_kmh_pred"]
    columns += ["yaw_rate_degs_true", "yaw_rate_degs_pred"]
    if sigma is not None:
        columns += ["speed_kmh_sigma", "yaw_rate_degs_sigma"]
    if quality is not None:
        columns += ["quality", "valid"]
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for i in range(len(pred)):
            row = [table["sequence"][i], int(table["frame"][i]), f"{table['t'][i]:.6f}", table["area"][i]]
            row += [f"{table['truth'][i, 0] * MPS_TO_KMH:.4f}", f"{pred[i, 0] * MPS_TO_KMH:.4f}"]
            row += [f"{table['truth'][i, 1] * RADS_TO_DEGS:.4f}", f"{pred[i, 1] * RADS_TO_DEGS:.4f}"]
            if sigma is not None:
                row += [f"{sigma[i, 0] * MPS_TO_KMH:.4f}", f"{sigma[i, 1] * RADS_TO_DEGS:.4f}"]
            if quality is not None:
                row += [f"{quality[i]:.4f}", int(quality[i] >= VALID_QUALITY)]
            writer.writerow(row)

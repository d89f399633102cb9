"""``evaluate``: a checkpoint against a store or a recording, with baselines, plots and a report.

Everything lands in one folder::

    REPORT/predictions.csv            the network, one row per transition
    REPORT/predictions_filtered.csv   the network through the causal filter (a model with a sigma head)
    REPORT/predictions_smoothed.csv   the network through the offline smoother (a model with a sigma head)
    REPORT/predictions_<baseline>.csv each baseline on the same transitions
    REPORT/metrics.json               headline RMS + per sequence / area / speed band / speed bin, drift, timings
    REPORT/trajectories/SEQ/MODEL.tum   dead-reckoned poses of the network, each baseline and the
    REPORT/trajectories/SEQ/MODEL.kitti ground truth ("truth"), for evo (docs/evaluation.md)
    REPORT/*.png                      Figures 6 and 7, histograms, scatter, trajectories
    REPORT/report.md, report.html     one page with the tables and the plots
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from warnings import warn

import numpy as np

from lidarodom.data.dataset import PairDataset
from lidarodom.evaluation import plot_files
from lidarodom.evaluation.baselines import run_baselines
from lidarodom.evaluation.choose import (
    EvaluateError,
    check_held_out,
    check_image_rows,
    check_report_folder,
    check_sensors,
    choose_dataset,
    open_or_build_store,
    selected_frame_ranges,
    trained_on,
    training_areas,
)
from lidarodom.evaluation.metrics import PAPER_TEST_RMS, estimate_lag, motion_metrics, to_report_units
from lidarodom.evaluation.pose_frame import recording_poses
from lidarodom.evaluation.refined import refine_dataset, register_dataset
from lidarodom.evaluation.report import write_reports
from lidarodom.evaluation.sigma_coverage import calibration_metrics
from lidarodom.evaluation.table import AREA_NAMES, breakdown, write_predictions_csv
from lidarodom.evaluation.trajectory import (
    dead_reckon,
    endpoint_error,
    in_pose_frame,
    kitti_text,
    segment_drift,
    tum_text,
)
from lidarodom.inference.estimate import VALID_QUALITY, upgrade_field_names
from lidarodom.inference.motion_filter import filter_drives
from lidarodom.inference.motion_smoother import smooth_drives
from lidarodom.inference.predictor import Predictor
from lidarodom.io_utils import atomic_path, atomic_write_text
from lidarodom.models.checkpoint import load_checkpoint
from lidarodom.sources.selection import Selection

__all__ = [
    "EvaluateError",
    "EvaluationResult",
    "check_held_out",
    "check_image_rows",
    "check_report_folder",
    "evaluate",
    "open_or_build_store",
    "read_metrics",
    "trained_on",
]

log = logging.getLogger(__name__)


@dataclass
class EvaluationResult:
    out_dir: Path
    metrics: dict  # as written to metrics.json (report units)
    table: dict[str, np.ndarray] = field(default_factory=dict)  # the transitions: sequence, t, area, truth (SI)
    predictions: dict[str, np.ndarray] = field(default_factory=dict)  # model name -> (N, 2) in SI, rows of table

    @property
    def speed_kmh_rms(self) -> float:
        """The network's speed RMS over the evaluated transitions, km/h."""
        return self.metrics["speed_kmh_rms"]

    @property
    def yaw_rate_degs_rms(self) -> float:
        """The network's yaw-rate RMS over the evaluated transitions, deg/s."""
        return self.metrics["yaw_rate_degs_rms"]

    @property
    def speed_rms_kmh(self) -> float:
        """Deprecated name of :attr:`speed_kmh_rms` (read for one release)."""
        warn("EvaluationResult.speed_rms_kmh is renamed speed_kmh_rms", DeprecationWarning, stacklevel=2)
        return self.speed_kmh_rms

    @property
    def yaw_rate_rms_degs(self) -> float:
        """Deprecated name of :attr:`yaw_rate_degs_rms` (read for one release)."""
        warn("EvaluationResult.yaw_rate_rms_degs is renamed yaw_rate_degs_rms", DeprecationWarning, stacklevel=2)
        return self.yaw_rate_degs_rms


def read_metrics(path: str | os.PathLike) -> dict:
    """A report's metrics.json with its keys named as today (docs/conventions.md, "Field names"): the
    metrics.json of the release before (``speed_rms_kmh`` ...) reads the same."""
    metrics = upgrade_field_names(json.loads(Path(path).read_text()))
    if isinstance(metrics.get("quality"), dict):
        metrics["quality"] = upgrade_field_names(metrics["quality"])
    return metrics


def _table(dataset: PairDataset, seen_areas: set[str]) -> dict[str, np.ndarray]:
    info = dataset.pair_info()
    area = info["area"].astype(str)
    return {
        "sequence": info["sequence"],
        "frame": info["frame_to"],
        "t": info["t_to"],
        "t_from": info["t_from"],
        "area": area,
        # frames in a tagged area that no training sequence of this store visits (none when
        # the store has no training sequences: then nothing is known to be unseen)
        "unseen": (area != "") & ~np.isin(area, sorted(seen_areas)) if seen_areas else np.zeros(len(area), bool),
        "truth": dataset.labels.astype(np.float64),
    }


def _predict(predictor: Predictor, dataset: PairDataset, store) -> tuple[tuple, float, dict]:
    """(estimates (N, 2), their sigmas (N, 2) or None without a sigma head (SI), qualities (N,)), ms per
    frame, and the summaries of the refinement and the registration, each run where the predictor asks for it."""
    start = time.perf_counter()
    plain = predictor.predict_dataset(dataset, return_sigma=True, return_quality=True)
    refined, refinement = refine_dataset(predictor, store, dataset, plain)
    registered, registration = register_dataset(predictor, store, dataset, refined)
    summaries = {"refinement": refinement, "registration": registration}
    return registered, 1e3 * (time.perf_counter() - start) / max(len(dataset), 1), summaries


def quality_metrics(table: dict, pred: np.ndarray, quality: np.ndarray) -> dict:
    """The share of estimates flagged valid, the median quality, and the RMS of the valid ones (km/h, deg/s)."""
    valid = quality >= VALID_QUALITY
    rms = to_report_units(motion_metrics(pred[valid], table["truth"][valid])) if valid.any() else None
    return {
        "valid_share": float(np.mean(valid)) if len(valid) else math.nan,
        "median_quality": float(np.median(quality)) if len(quality) else math.nan,
        "speed_kmh_rms_valid": rms["speed_kmh"]["rms"] if rms else math.nan,
        "yaw_rate_degs_rms_valid": rms["yaw_rate_degs"]["rms"] if rms else math.nan,
    }


def _through(over_drives, table: dict, pred: np.ndarray, sigma: np.ndarray, ms_network: float):
    """The network's estimates through ``over_drives`` (the causal filter's or the smoother's
    ``*_drives``), one drive at a time, and ms per frame of both."""
    start = time.perf_counter()
    out = over_drives(table["sequence"], table["t"], pred, sigma)
    return out, ms_network + 1e3 * (time.perf_counter() - start) / max(len(pred), 1)


def _trajectory_metrics(table: dict, predictions: dict[str, np.ndarray]) -> tuple[dict, dict, dict]:
    """Drift and end-point error of every model per sequence; the trajectories and their pose times."""
    metrics, tracks, times = {}, {}, {}
    for name in dict.fromkeys(table["sequence"].tolist()):
        rows = np.flatnonzero(table["sequence"] == name)
        dt = table["t"][rows] - table["t_from"][rows]
        truth = dead_reckon(table["truth"][rows, 0], table["truth"][rows, 1], dt)
        tracks[name] = {"truth": truth}
        times[name] = np.concatenate([table["t_from"][rows[:1]], table["t"][rows]])
        metrics[name] = {}
        for model, pred in predictions.items():
            p = np.nan_to_num(pred[rows])
            est = dead_reckon(p[:, 0], p[:, 1], dt)
            tracks[name][model] = est
            metrics[name][model] = {**endpoint_error(truth, est), "drift": segment_drift(truth, est)}
    return metrics, tracks, times


def write_trajectories(out: Path, tracks: dict, times: dict, pose_frames: dict | None = None) -> list[Path]:
    """OUT/trajectories/SEQ/MODEL.tum and .kitti for every sequence and model (``truth`` included).

    ``.tum``: the vehicle frame at the first pose, planar (what the drift figures use).  ``.kitti``:
    the recording's own pose frame where ``pose_frames`` has the sequence
    (:func:`~lidarodom.evaluation.pose_frame.recording_poses`: KITTI's cam0 through ``Tr``, from the
    recording's pose at the first frame; ``truth`` is then the recording's poses themselves), else
    the vehicle frame too.
    """
    import re

    written = []
    for seq, models in tracks.items():
        folder = out / "trajectories" / (re.sub(r"[^A-Za-z0-9_.-]", "_", str(seq)) or "sequence")
        frame = (pose_frames or {}).get(seq)
        for model, poses in models.items():
            written.append(atomic_write_text(folder / f"{model}.tum", tum_text(times[seq], poses)))
            if frame is not None:  # the recording's poses as they are; the models from its first one
                recorded, tr = frame
                poses = recorded if model == "truth" else in_pose_frame(poses, start_pose=recorded[0], T_pose_sensor=tr)
            written.append(atomic_write_text(folder / f"{model}.kitti", kitti_text(poses)))
    return written


def evaluate(
    checkpoint: str | os.PathLike,
    data: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    baselines: list[str] = ("constant", "zero"),
    roles: list[str] | None = None,
    mirror: bool = False,
    fmt: str = "auto",
    on_step: Callable[[str], None] | None = None,
    force: bool = False,
    any_sensor: bool = False,
    filtered: bool = True,
    row_check: bool = True,
    selection: Selection | None = None,
    refine: bool = True,
) -> EvaluationResult:
    """Evaluate ``checkpoint`` on ``data`` (a store or a recording); write the report folder.

    ``out_dir`` must be new, empty or a report folder (``force``: any); a failed evaluation
    removes the folder it created.  A model of another sensor than the data's is refused
    unless ``any_sensor`` (then the report records the mismatch).  ``filtered``: also report
    the network's estimates through the causal filter (:mod:`lidarodom.inference.motion_filter`)
    as the model ``filtered``, and through the offline smoother
    (:mod:`lidarodom.inference.motion_smoother`) as ``smoothed``, when the network gives sigmas.
    ``row_check``: refuse data whose sensor leaves rows of the model's image empty
    (:func:`check_image_rows`), as ``predict`` does.  ``selection``
    (:class:`~lidarodom.sources.selection.Selection`): one sequence, the first N scans after skipping
    J; the pairs within them are evaluated.  ``refine``: refine the estimates beyond the network's
    reach coarse to fine on the raw scans (:mod:`lidarodom.evaluation.refined`), as ``predict`` does.
    """
    out = Path(out_dir)
    check_report_folder(out, force=force)
    created = not out.exists()
    try:
        options = (baselines, roles, mirror, fmt, on_step, any_sensor, filtered, row_check, selection, refine)
        return _evaluate(checkpoint, data, out, *options)
    except BaseException:
        if created:
            import shutil

            shutil.rmtree(out, ignore_errors=True)  # everything in it is this evaluation's
        raise


def _evaluate(
    checkpoint,
    data,
    out: Path,
    baselines,
    roles,
    mirror,
    fmt,
    on_step,
    any_sensor,
    filtered,
    row_check,
    selection,
    refine,
) -> EvaluationResult:
    step = on_step or (lambda _msg: None)
    ckpt = load_checkpoint(checkpoint)
    predictor = Predictor.from_checkpoint(ckpt, mirror=mirror, source=checkpoint)
    if not refine:
        predictor.use_refinement(False)
    step("reading data")
    given_store = (Path(data) / "store.json").is_file()
    store = open_or_build_store(data, ckpt.image_spec, out, fmt=fmt, selection=selection)
    ranges = selected_frame_ranges(store, selection) if given_store else None  # a built store holds only them
    warnings = check_sensors(ckpt, store, any_sensor=any_sensor)
    dataset, chosen = choose_dataset(store, roles, ckpt.image_spec, ckpt.split, frame_ranges=ranges)
    if len(dataset) == 0:
        raise EvaluateError(f"{data}: no transition with ground truth to evaluate on ({chosen}; see --role)")
    if row_check:
        check_image_rows(dataset)
    out.mkdir(parents=True, exist_ok=True)
    table = _table(dataset, training_areas(store))
    step("network")
    (pred, sigma, quality), ms_network, summaries = _predict(predictor, dataset, store)
    table["quality"] = quality
    runs = {"network": (pred, ms_network)}
    if filtered and sigma is not None:
        runs["filtered"] = _through(filter_drives, table, pred, sigma, ms_network)
        runs["smoothed"] = _through(smooth_drives, table, pred, sigma, ms_network)
    runs.update(run_baselines(store, table, list(baselines), spec=ckpt.image_spec, on_step=step))
    step("metrics and plots")
    metrics = _metrics(ckpt, checkpoint, data, table, runs, sigma)
    metrics["unseen_areas"] = sorted(set(table["area"][table["unseen"]].tolist()))
    metrics["evaluated_on"] = chosen
    metrics["sensors"] = {"model": list(ckpt.sensors), "data": store.sensors}
    metrics["warnings"] = warnings
    metrics["quality"] = quality_metrics(table, pred, quality)
    metrics.update(summaries)
    # a store simulated without scans is not registered: said in metrics.json only (registration.simulated)
    unread = dict.fromkeys(summaries["refinement"]["without_scans"] + summaries["registration"]["without_scans"])
    if unread:
        warnings.append(f"not refined (their raw scans could not be read): {', '.join(unread)}")
    if sigma is not None:
        metrics["calibration"] = calibration_metrics(table, pred, sigma)
    metrics["lag"] = {
        name: estimate_lag(table["sequence"], table["t"], p, table["truth"]) for name, (p, _) in runs.items()
    }
    metrics["trajectory"], tracks, times = _trajectory_metrics(table, {k: v[0] for k, v in runs.items()})
    write_trajectories(out, tracks, times, recording_poses(store, table))
    for name, (p, _) in runs.items():
        csv_path = out / ("predictions.csv" if name == "network" else f"predictions_{name}.csv")
        own = name == "network"
        write_predictions_csv(csv_path, table, p, sigma=sigma if own else None, quality=quality if own else None)
    plots = plot_files.write_all(out, table, {k: v[0] for k, v in runs.items()}, tracks, sigma=sigma, metrics=metrics)
    with atomic_path(out / "metrics.json") as tmp:
        tmp.write_text(json.dumps(metrics, indent=2))
    write_reports(out, metrics, plots)
    return EvaluationResult(out, metrics, table, {k: v[0] for k, v in runs.items()})


def _metrics(ckpt, checkpoint, data, table: dict, runs: dict, sigma: np.ndarray | None) -> dict:
    per_model = {}
    for name, (p, ms) in runs.items():  # only the network's own estimates have sigmas
        per_model[name] = {**breakdown(table, p, sigma=sigma if name == "network" else None), "ms_per_frame": ms}
    headline = per_model["network"]["overall"]
    return {
        "speed_kmh_rms": headline["speed_kmh"]["rms"],
        "yaw_rate_degs_rms": headline["yaw_rate_degs"]["rms"],
        "paper_test_rms": {"speed_kmh": PAPER_TEST_RMS["speed_kmh"], "yaw_rate_degs": PAPER_TEST_RMS["yaw_rate_degs"]},
        "checkpoint": str(checkpoint),
        "model": ckpt.model_name,
        "spec": ckpt.image_spec.name,
        "data": str(data),
        "n_transitions": int(len(table["truth"])),
        "sequences": sorted(set(table["sequence"].tolist())),
        "area_names": {a: AREA_NAMES[a] for a in sorted(set(table["area"].tolist())) if a in AREA_NAMES},
        "models": per_model,
    }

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

import numpy as np

from lidarodom.data.dataset import PairDataset, check_spec
from lidarodom.data.store import Store, open_store
from lidarodom.evaluation import figures
from lidarodom.evaluation.baseline_runs import run_baselines
from lidarodom.evaluation.calibration import calibration_metrics
from lidarodom.evaluation.metrics import PAPER_TEST_RMS, estimate_lag, motion_metrics, to_report_units
from lidarodom.evaluation.report import write_reports
from lidarodom.evaluation.table import AREA_NAMES, breakdown, write_predictions_csv
from lidarodom.evaluation.trajectory import dead_reckon, endpoint_error, kitti_text, segment_drift, tum_text
from lidarodom.inference.estimate import VALID_QUALITY
from lidarodom.inference.motion_filter import filter_drives
from lidarodom.inference.motion_smoother import smooth_drives
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.recording import check_stored_rows
from lidarodom.io_utils import atomic_path, atomic_write_text
from lidarodom.models.checkpoint import load_checkpoint
from lidarodom.sensors import sensor_rule

__all__ = [
    "EvaluateError",
    "EvaluationResult",
    "check_held_out",
    "check_image_rows",
    "check_report_folder",
    "evaluate",
    "open_or_build_store",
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
    def speed_rms_kmh(self) -> float:
        return self.metrics["speed_rms_kmh"]

    @property
    def yaw_rate_rms_degs(self) -> float:
        return self.metrics["yaw_rate_rms_degs"]


REPORT_FILES = ("metrics.json", "report.md", "report.html", "store")  # what marks a report folder as ours


class EvaluateError(ValueError):
    """An evaluation cannot run as asked; the message names the file or flag."""


def open_or_build_store(data: str | os.PathLike, spec, out_dir: Path, *, fmt: str = "auto") -> Store:
    """A store as it is, or any readable recording converted on the fly with ``spec`` into OUT/store.

    OUT/store is built afresh for each evaluation (into a temporary folder, then renamed),
    so a report never counts the transitions of a recording evaluated before.
    """
    data = Path(data)
    if (data / "store.json").is_file():
        store = open_store(data)
        check_spec(spec, store)
        return store
    import shutil
    import tempfile

    from lidarodom.data.build import build_store
    from lidarodom.sources import open_source

    sequences = open_source(data, fmt)
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out_dir, prefix=".store-"))
    try:
        build_store(sequences, tmp / "store", spec=spec)
        shutil.rmtree(out_dir / "store", ignore_errors=True)  # the previous evaluation's: ours
        os.replace(tmp / "store", out_dir / "store")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return open_store(out_dir / "store")


def check_report_folder(out: Path, *, force: bool = False) -> None:
    """EvaluateError unless ``out`` is new, empty or a report folder (``force``: any folder)."""
    if out.exists() and not out.is_dir():
        raise EvaluateError(f"--out {out}: is a file, not a folder; choose a report folder")
    if force or not out.is_dir():
        return
    names = [p.name for p in out.iterdir() if not p.name.startswith(".")]
    if names and not any(n in REPORT_FILES for n in names):
        raise EvaluateError(
            f"--out {out}: not a report folder (it holds {', '.join(sorted(names)[:4])}); choose a new folder, "
            "or pass --force to write the report into it"
        )


def check_image_rows(dataset: PairDataset) -> None:
    """ElevationBandError naming the rows of the model's image that no return reached in the first
    scans of an evaluated sequence: the sensor does not cover them, and the network never saw such
    an image.  The rule and message of ``predict``'s row check."""
    for k in dataset.sequence_indices:
        check_stored_rows(dataset.store, dataset.store.sequences[k])


def check_sensors(ckpt, store: Store, *, any_sensor: bool = False) -> list[str]:
    """The one sensor rule (:func:`lidarodom.sensors.sensor_rule`) for a checkpoint and a store: the warnings
    to record; SensorMismatchError (a ValueError) for a single-sensor model on another sensor's data."""
    return sensor_rule(ckpt.sensors, store.sensors, where=str(store.root), any_sensor=any_sensor)


def _choose_dataset(store: Store, roles: list[str] | None, spec, split: dict | None = None) -> tuple[PairDataset, str]:
    """The run's recorded test part on the store it was split on, else the test sequences when the store
    marks any, else every sequence.

    Never the drives the model trained on (:func:`check_held_out`); a run split without a test part
    is refused, naming ``--split``, where it would score the sequences that trained or validated it.
    """
    split = split or {}
    test = {n: tuple(r) for n, r in split.get("parts", {}).get("test", {}).items()}
    if roles is None and test:
        keys, held = split.get("keys", {}), {store.label(s): s.key for s in store.sequences}
        if all(held.get(n) == keys.get(n) for n in test):  # the very store the run was split on
            return PairDataset(store, frame_ranges=test, mirror=False, spec=spec), "the run's test split"
    if roles is None:
        roles = ["test"] if any(s.role == "test" for s in store.sequences) else None
    what = f"roles {roles}" if roles else "every sequence"
    dataset = PairDataset(store, roles=roles, mirror=False, spec=spec)
    chosen = [store.sequences[k] for k in dataset.sequence_indices]
    if split.get("parts") and not test:
        _refuse_split_without_test(split, store, chosen)
    check_held_out(split, store, chosen)
    return dataset, what


def _refuse_split_without_test(split: dict, store: Store, chosen) -> None:
    """EvaluateError naming --split when a chosen sequence is in the train or validation part of a run
    split without a test part (``seq:01,02/05``): it used to score every sequence, silently."""
    keys = split.get("keys", {})
    used = {keys.get(n) for part in ("train", "val") for n in split["parts"].get(part, {})}
    names = [store.label(s) for s in chosen if s.key in used]
    if names:
        raise EvaluateError(
            f"{store.root}: the run was split --split {split.get('spec', split.get('description'))} with no test "
            f"part, and {', '.join(names)} trained or validated it. Evaluate on held-out data (or --role of "
            "held-out sequences), or train with a test part (--split seq:TRAIN/VAL/TEST, or --split time)"
        )


def trained_on(split: dict, seq) -> bool:
    """Whether the split record says ``seq`` trained: by key (``train_keys``), and by name and key (older
    runs' records, which a head refit extends with ``train_keys``)."""
    if seq.key in split.get("train_keys", ()):
        return True
    keys, train_roles = split.get("keys", {}), set(split.get("train_roles") or [])
    trained_names = set(split.get("parts", {}).get("train", {}))
    trained = seq.name in trained_names or (split.get("kind") == "roles" and seq.role in train_roles)
    return keys.get(seq.name) == seq.key and trained


def check_held_out(split: dict | None, store: Store, sequences) -> None:
    """EvaluateError naming the chosen sequences the model trained on (or refitted its head on): scored,
    they would flatter it; ``calibrate`` refuses them by the same rule."""
    names = [s.name for s in sequences if trained_on(split or {}, s)]
    if names:
        which = f"sequence {names[0]} is one" if len(names) == 1 else f"sequences {', '.join(names)} are ones"
        raise EvaluateError(
            f"{store.root}: {which} the model trained on (or refitted its head on): scores there would "
            "flatter it. Give held-out data, or --role to choose the held-out sequences"
        )


def training_areas(store: Store) -> set[str]:
    """The area tags of the store's training sequences (role ``train``): the places a model saw."""
    return {str(a) for s in store.sequences if s.role == "train" for a in np.unique(s.areas) if str(a)}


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


def _predict(predictor: Predictor, dataset: PairDataset) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, float]:
    """Estimates (N, 2), their sigmas (N, 2) or None without a sigma head (SI), qualities (N,), ms per frame."""
    start = time.perf_counter()
    pred, sigma, quality = predictor.predict_dataset(dataset, return_sigma=True, return_quality=True)
    return pred, sigma, quality, 1e3 * (time.perf_counter() - start) / max(len(dataset), 1)


def quality_metrics(table: dict, pred: np.ndarray, quality: np.ndarray) -> dict:
    """The share of estimates flagged valid, the median quality, and the RMS of the valid ones (km/h, deg/s)."""
    valid = quality >= VALID_QUALITY
    rms = to_report_units(motion_metrics(pred[valid], table["truth"][valid])) if valid.any() else None
    return {
        "valid_share": float(np.mean(valid)) if len(valid) else math.nan,
        "median_quality": float(np.median(quality)) if len(quality) else math.nan,
        "valid_speed_rms_kmh": rms["speed_kmh"]["rms"] if rms else math.nan,
        "valid_yaw_rate_rms_degs": rms["yaw_rate_degs"]["rms"] if rms else math.nan,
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


def write_trajectories(out: Path, tracks: dict, times: dict) -> list[Path]:
    """OUT/trajectories/SEQ/MODEL.tum and .kitti for every sequence and model (``truth`` included)."""
    import re

    written = []
    for seq, models in tracks.items():
        folder = out / "trajectories" / (re.sub(r"[^A-Za-z0-9_.-]", "_", str(seq)) or "sequence")
        for model, poses in models.items():
            written.append(atomic_write_text(folder / f"{model}.tum", tum_text(times[seq], poses)))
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
) -> EvaluationResult:
    """Evaluate ``checkpoint`` on ``data`` (a store or a recording); write the report folder.

    ``out_dir`` must be new, empty or a report folder (``force``: any); a failed evaluation
    removes the folder it created.  A model of another sensor than the data's is refused
    unless ``any_sensor`` (then the report records the mismatch).  ``filtered``: also report
    the network's estimates through the causal filter (:mod:`lidarodom.inference.motion_filter`)
    as the model ``filtered``, and through the offline smoother
    (:mod:`lidarodom.inference.motion_smoother`) as ``smoothed``, when the network gives sigmas.
    ``row_check``: refuse data whose sensor leaves rows of the model's image empty
    (:func:`check_image_rows`), as ``predict`` does.
    """
    out = Path(out_dir)
    check_report_folder(out, force=force)
    created = not out.exists()
    try:
        return _evaluate(checkpoint, data, out, baselines, roles, mirror, fmt, on_step, any_sensor, filtered, row_check)
    except BaseException:
        if created:
            import shutil

            shutil.rmtree(out, ignore_errors=True)  # everything in it is this evaluation's
        raise


def _evaluate(
    checkpoint, data, out: Path, baselines, roles, mirror, fmt, on_step, any_sensor, filtered, row_check
) -> EvaluationResult:
    step = on_step or (lambda _msg: None)
    ckpt = load_checkpoint(checkpoint)
    predictor = Predictor.from_checkpoint(ckpt, mirror=mirror, source=checkpoint)
    step("reading data")
    store = open_or_build_store(data, ckpt.image_spec, out, fmt=fmt)
    warnings = check_sensors(ckpt, store, any_sensor=any_sensor)
    dataset, chosen = _choose_dataset(store, roles, ckpt.image_spec, ckpt.split)
    if len(dataset) == 0:
        raise EvaluateError(f"{data}: no transition with ground truth to evaluate on ({chosen}; see --role)")
    if row_check:
        check_image_rows(dataset)
    out.mkdir(parents=True, exist_ok=True)
    table = _table(dataset, training_areas(store))
    step("network")
    pred, sigma, quality, ms_network = _predict(predictor, dataset)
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
    if sigma is not None:
        metrics["calibration"] = calibration_metrics(table, pred, sigma)
    metrics["lag"] = {
        name: estimate_lag(table["sequence"], table["t"], p, table["truth"]) for name, (p, _) in runs.items()
    }
    metrics["trajectory"], tracks, times = _trajectory_metrics(table, {k: v[0] for k, v in runs.items()})
    write_trajectories(out, tracks, times)
    for name, (p, _) in runs.items():
        csv_path = out / ("predictions.csv" if name == "network" else f"predictions_{name}.csv")
        own = name == "network"
        write_predictions_csv(csv_path, table, p, sigma=sigma if own else None, quality=quality if own else None)
    plots = figures.write_all(out, table, {k: v[0] for k, v in runs.items()}, tracks, sigma=sigma, metrics=metrics)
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
        "speed_rms_kmh": headline["speed_kmh"]["rms"],
        "yaw_rate_rms_degs": headline["yaw_rate_degs"]["rms"],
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

"""A model over a whole recording (any source, or a store): one estimate per scan, as on the vehicle.

What ``lidarodom predict`` runs.  Each sequence streams through a :class:`Predictor`
frame by frame; a frame that cannot be read is skipped, counted and named, and the
scan after it gets no estimate (the pair would span two periods): nothing is filled in.
A scan is usable by the rule ``build`` stores it by (``lidarodom.sources.base.clean_points``):
its non-finite points are dropped (and counted), and a scan with no point left (a 0-byte
file, an all-NaN scan) is skipped like an unreadable one: neither pair that touches it is
estimated.  A model's estimate that is not finite stops the run
(:class:`~lidarodom.inference.finite.NonFiniteEstimateError`, naming the sequence and frame).
Where the recording has ground truth, the CSV also holds it (``speed_kmh_true``, ``yaw_rate_degs_true``),
read apart from the scans (:mod:`lidarodom.inference.recording_truth`).  Column names follow
docs/conventions.md, "Field names"; :func:`read_estimates_csv` also reads those of earlier releases.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from lidarodom.image import row_point_counts
from lidarodom.inference.estimate import reported_quality, upgrade_field_names
from lidarodom.inference.finite import NonFiniteEstimateError
from lidarodom.inference.motion_filter import FilterConfig, filter_drives
from lidarodom.inference.motion_smoother import SmootherConfig, smooth_drives
from lidarodom.inference.predictor import Estimate, Predictor
from lidarodom.inference.recording_truth import RecordingTruth, read_recording_truth
from lidarodom.inference.ros_output import McapEstimateWriter
from lidarodom.inference.row_check import ROW_CHECK_SCANS, ElevationBandError, check_elevation_band, check_stored_rows
from lidarodom.inference.uncertainty import ModelSigma, estimate_sigma, output_sigma, report_sigma
from lidarodom.io_utils import atomic_write_text
from lidarodom.sensors import sensor_rule
from lidarodom.units import SI_TO_REPORT, to_degs, to_kmh

__all__ = [
    "CSV_COLUMNS",
    "FILTERED_COLUMNS",
    "SMOOTHED_COLUMNS",
    "TRUTH_COLUMNS",
    "ElevationBandError",
    "check_stored_rows",
    "PredictionRun",
    "check_elevation_band",
    "predict_recording",
    "read_estimates_csv",
]

log = logging.getLogger(__name__)

CSV_COLUMNS = (
    "sequence",
    "frame",
    "t",
    "speed_kmh",
    "yaw_rate_degs",
    "speed_kmh_sigma",
    "yaw_rate_degs_sigma",
    "quality",  # in [0, 1], 4 decimals; empty when the predictor gave none
    "valid",  # 1 or 0 (Estimate.valid): `valid == 1` keeps the estimates to use
)
FILTERED_COLUMNS = ("speed_kmh_filtered", "yaw_rate_degs_filtered")  # after CSV_COLUMNS, with a filter
SMOOTHED_COLUMNS = ("speed_kmh_smoothed", "yaw_rate_degs_smoothed")  # after those, with the smoother
TRUTH_COLUMNS = ("speed_kmh_true", "yaw_rate_degs_true")  # last, where the recording has ground truth


@dataclass
class PredictionRun:
    """The estimates of a recording, and what could not be estimated."""

    # CSV_COLUMNS: sequence, frame, t, km/h, deg/s, their sigmas (NaN: none), quality (None: none), valid
    rows: list[tuple[str, int, float, float, float, float, float, float | None, bool]] = field(default_factory=list)
    frames: int = 0
    skipped: list[str] = field(default_factory=list)  # "where: why" of each unreadable or empty frame
    warnings: list[str] = field(default_factory=list)  # what the estimates should be read with (the sensor rule)
    nonfinite_points: int = 0  # NaN/inf points dropped from scans that were used (as build counts them)
    without_estimate: int = 0  # first scans of sequences and scans after a gap or a skipped frame
    estimates: list[Estimate] = field(default_factory=list)  # SI, one per row (dt, sigma for the MCAP)
    # sigma of estimates without their own (a model without a sigma head): the validation RMS
    fallback_sigma: ModelSigma | None = None
    sigma_source: str | None = None  # model | validation_rms | user: where the CSV's sigmas come from
    invalid_sigma: int = 0  # estimates whose sigma was not finite and positive: written without one
    filtered: np.ndarray | None = None  # (rows, 2) km/h, deg/s through the causal filter (apply_filter)
    smoothed: np.ndarray | None = None  # (rows, 2) km/h, deg/s through the offline smoother (apply_smoother)
    truth: np.ndarray | None = None  # (rows, 2) km/h, deg/s of the ground truth (NaN: none there); None: no truth
    why_no_truth: str = ""  # why truth is None, when it was looked for
    refined: tuple[int, int] = (0, 0)  # estimates refined beyond the network's reach, and of those refused
    registered: tuple[int, int] = (0, 0)  # pairs registered on their raw scans, and of those refused

    def apply_filter(self, config: FilterConfig | None = None) -> None:
        """Fill :attr:`filtered`: each sequence's rows through the causal filter, with the rows' sigmas.

        Causal, so each filtered value is what a vehicle would have had at that scan.  A row
        without a usable sigma is not used (the filter predicts through it); ValueError when
        no row has one (nothing to weigh the estimates by).
        """
        self.filtered = filter_drives(*self._weighted_rows(), config=config) * SI_TO_REPORT

    def apply_smoother(self, config: SmootherConfig | None = None) -> None:
        """Fill :attr:`smoothed`: each sequence's rows through the offline smoother, with the rows' sigmas.

        Not causal: each value also uses the scans after it (what an offline analysis can
        have, not a vehicle).  Sigmas are used and refused as by :meth:`apply_filter`.
        """
        self.smoothed = smooth_drives(*self._weighted_rows(), config=config) * SI_TO_REPORT

    def _weighted_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Drives (rows,), stamps (rows,), estimates and sigmas (rows, 2) in SI; ValueError without sigmas."""
        if self.sigma_source is None:
            raise ValueError(
                "the filter and the smoother weigh each estimate by its sigma, and none has one: the model "
                "has no sigma head and records no validation RMS"
            )
        t = np.array([e.stamp for e in self.estimates], np.float64)
        estimates = np.array([(e.speed, e.yaw_rate) for e in self.estimates], np.float64).reshape(-1, 2)
        sigmas = np.array(
            [(output_sigma(e, self.fallback_sigma) or (math.nan, math.nan))[:2] for e in self.estimates], np.float64
        ).reshape(-1, 2)  # an estimate that is not valid weighs as it does in the MCAP: next to nothing
        drives = np.array([r[0] for r in self.rows], dtype=object)
        return drives, t, estimates, sigmas

    def apply(self, *, filtered: bool = False, smoothed: bool = False) -> None:
        """:meth:`apply_filter` and :meth:`apply_smoother` as asked; ValueError naming ``--filter`` or ``--smooth``."""
        steps = (("--filter", filtered, self.apply_filter), ("--smooth", smoothed, self.apply_smoother))
        for flag, wanted, method in steps:
            if wanted:
                try:
                    method()
                except ValueError as exc:
                    raise ValueError(f"{flag}: {exc}; give --sigma-speed-kmh and --sigma-yaw-degs") from None

    def set_truth(self, truth: RecordingTruth) -> None:
        """Fill :attr:`truth` (report units) from the ground truth of the rows' sequences and frames."""
        self.why_no_truth = truth.why_none
        _add_warnings(self, truth.warnings)
        if truth.why_none or not self.rows:
            self.truth = None
            return
        names = np.array([r[0] for r in self.rows], dtype=object)
        frames = np.array([r[1] for r in self.rows], dtype=np.int64)
        si = np.full((len(self.rows), 2), np.nan)
        for name in dict.fromkeys(names.tolist()):
            rows = names == name
            si[rows] = truth.at(name, frames[rows])
        self.truth = si * SI_TO_REPORT if np.isfinite(si).any() else None
        if self.truth is None:
            self.why_no_truth = "the ground truth covers none of the estimated transitions"

    def to_csv(self) -> str:
        """The CSV text: :data:`CSV_COLUMNS`, then the filtered, smoothed and truth columns there are."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        pairs = ((FILTERED_COLUMNS, self.filtered), (SMOOTHED_COLUMNS, self.smoothed), (TRUTH_COLUMNS, self.truth))
        added = [(c, v) for c, v in pairs if v is not None]
        writer.writerow(CSV_COLUMNS + tuple(name for columns, _ in added for name in columns))
        for i, (seq, frame, t, v, w, v_sigma, w_sigma, quality, valid) in enumerate(self.rows):
            sigmas = [f"{v_sigma:.4f}", f"{w_sigma:.4f}"] if math.isfinite(v_sigma) else ["", ""]
            flags = ["" if quality is None else f"{quality:.4f}", int(valid)]
            extra = [f"{x:.4f}" if math.isfinite(x) else "" for _, values in added for x in values[i]]
            writer.writerow([seq, frame, f"{t:.6f}", f"{v:.4f}", f"{w:.4f}", *sigmas, *flags, *extra])
        return buffer.getvalue()

    def write_csv(self, target: str | os.PathLike | TextIO) -> Path | None:
        """The CSV to a file (atomically: a temporary name, then a rename; returns its path) or to an
        open text stream such as ``sys.stdout`` (written as it is, returns None)."""
        if hasattr(target, "write"):
            target.write(self.to_csv())
            return None
        return atomic_write_text(target, self.to_csv())

    def add(self, name: str, frame: int, estimate: Estimate) -> None:
        sigma = report_sigma(estimate, self.fallback_sigma)
        v_sigma = w_sigma = math.nan
        if sigma is not None:
            v_sigma, w_sigma, self.sigma_source = sigma
        elif (unusable := estimate_sigma(estimate, self.fallback_sigma)) is not None:  # flagged, written without
            self.invalid_sigma += 1
            log.warning("%s, frame %s: sigma %r is not finite and positive; written without one", name, frame, unusable)
        row = (name, int(frame), float(estimate.stamp), to_kmh(estimate.speed), to_degs(estimate.yaw_rate))
        self.rows.append((*row, v_sigma, w_sigma, reported_quality(estimate), bool(estimate.valid)))
        self.estimates.append(estimate)

    def write_mcap(
        self,
        path: str | os.PathLike,
        *,
        sigma: ModelSigma | None,
        input_bag: str | os.PathLike | None = None,
        force: bool = False,
        **opts,
    ) -> McapEstimateWriter:
        """The estimates as ROS 2 messages (:mod:`lidarodom.inference.ros_output`); ``opts``: topics and frames.

        One drive keeps the plain topics; several go under one namespace each
        (``/sequence_<name>/...``).  ``input_bag``: also copy that bag's messages.
        The bag folder appears only complete (temporary name, then a rename); ``force`` replaces a lidarodom bag.
        """
        from lidarodom.sources.rosbag import bag_paths  # the one rule of what rosbags opens for a bag

        names = list(dict.fromkeys(r[0] for r in self.rows))
        writer = McapEstimateWriter(path, sigma=sigma, streaming=False, force=force, **opts)  # at once: no .partial
        with writer:
            if input_bag is not None:
                writer.copy_bag(input_bag, bag_paths=bag_paths(input_bag))
            for (name, frame, *_), estimate in zip(self.rows, self.estimates):
                writer.add(estimate, sequence=name if len(names) > 1 else None, where=f"{name}, frame {frame}")
        return writer

    def series(self, sequence: str) -> np.ndarray:
        """(n, 3) t, km/h, deg/s of one sequence."""
        return np.array([(t, v, w) for s, _, t, v, w, *_ in self.rows if s == sequence], float).reshape(-1, 3)


def _estimate_frames(predictor: Predictor, run: PredictionRun, name: str, frames: Iterable, check_rows: bool) -> None:
    """Stream one sequence's (frame number, time, points-or-error) through the predictor."""
    predictor.reset()
    counts, checked = np.zeros(predictor.spec.n_rows, np.int64), 0
    for frame, stamp, points, error in frames:
        run.frames += 1
        if error is not None:
            run.skipped.append(f"{name}, frame {frame}: {error}")
            log.warning("skipped %s, frame %s: %s", name, frame, error)
            run.without_estimate += 1
            predictor.reset()  # the next scan must not pair with the one before the hole
            continue
        if check_rows and checked < ROW_CHECK_SCANS and points is not None:
            counts += row_point_counts(points, spec=predictor.spec)
            checked += 1
            if checked == ROW_CHECK_SCANS:
                check_elevation_band(counts, predictor.spec, where=name, scans=checked)
        try:
            estimate = predictor.update(points, stamp) if points is not None else None
        except NonFiniteEstimateError as exc:
            raise exc.at(f"sequence {name}, frame {frame}") from None
        if estimate is None:
            run.without_estimate += 1
            continue
        run.add(name, frame, estimate)
    if check_rows and 0 < checked < ROW_CHECK_SCANS:
        check_elevation_band(counts, predictor.spec, where=name, scans=checked)


def _source_frames(sequence, run: PredictionRun) -> Iterable[tuple[int, float, np.ndarray | None, str | None]]:
    """(frame, time, points, None) of each usable scan, (frame, time, None, why) of the others."""
    from lidarodom.sources import SourceError
    from lidarodom.sources.base import clean_points

    for i in range(len(sequence)):
        frame, stamp = int(sequence.frame_numbers[i]), float(sequence.times[i])
        try:
            points, n_bad = clean_points(sequence.read_points(i), where=sequence.describe(i))
        except (SourceError, OSError, ValueError) as exc:
            yield frame, stamp, None, str(exc)
            continue
        if points.shape[0] == 0:  # build's rule: a scan with no finite point is no scan
            yield frame, stamp, None, f"empty scan, no point with finite coordinates in {sequence.frame_path(i)}"
            continue
        run.nonfinite_points += n_bad
        yield frame, stamp, points, None


def predict_recording(
    recording: str | os.PathLike,
    predictor: Predictor,
    *,
    fmt: str = "auto",
    source_options: dict | None = None,
    check_rows: bool = True,
    on_sequence: Callable[[str, int], None] | None = None,
    on_frame: Callable[[], None] | None = None,
    fallback_sigma: ModelSigma | None = None,
    any_sensor: bool = False,
    selection=None,
    truth: bool = True,
) -> PredictionRun:
    """Estimates for every scan of ``recording`` (a store, or anything ``open_source`` reads).

    The sensor rule of every command (:func:`lidarodom.sensors.sensor_rule`): a single-sensor model
    is refused another sensor's scans unless ``any_sensor``; a multi-sensor model's mismatch goes
    into :attr:`PredictionRun.warnings`.  The elevation-band check is ``check_rows``.

    Each row's sigma is the estimate's own (a sigma head's), else ``fallback_sigma``, else
    the predictor's ``model_sigma`` (the validation RMS), else none (empty CSV cells).  Each row
    also carries the estimate's quality (empty: none) and its valid flag (``Estimate.valid``).

    ``source_options``: the format's options (e.g. ``scan_topic`` for a bag; None values are defaults).
    ``selection`` (:class:`~lidarodom.sources.selection.Selection`): one sequence, the first N scans
    after skipping J; the first selected scan of a sequence has no estimate (no predecessor in it).
    The estimates come from the scans alone (the recording opened ``truth=False``); with ``truth``,
    the ground truth is then read apart (:func:`~lidarodom.inference.recording_truth.read_recording_truth`)
    into :attr:`PredictionRun.truth`, None where the recording has none.
    """
    path = Path(recording)
    run = PredictionRun(fallback_sigma=fallback_sigma or predictor.model_sigma)
    if (path / "store.json").is_file():
        _predict_store(path, predictor, run, on_sequence, on_frame, check_rows, any_sensor, selection, truth)
        return run
    from lidarodom.sources import open_source
    from lidarodom.sources.selection import select_sequences

    opened = open_source(path, fmt, truth=False, **(source_options or {}))
    sequences = select_sequences(opened, selection, where=str(path))
    for sequence in sequences:  # every sequence checked before the first is estimated
        where = f"{path}: sequence {sequence.name}"
        _add_warnings(run, sensor_rule(predictor.sensors, [sequence.sensor], where=where, any_sensor=any_sensor))
    before = (predictor.refined, predictor.refused, predictor.registered, predictor.register_refused)
    for sequence in sequences:
        if on_sequence:
            on_sequence(sequence.name, len(sequence))
        frames = _source_frames(sequence, run)
        _estimate_frames(predictor, run, sequence.name, _ticking(frames, on_frame), check_rows)
    run.refined = (predictor.refined - before[0], predictor.refused - before[1])
    run.registered = (predictor.registered - before[2], predictor.register_refused - before[3])
    if truth and run.rows:
        run.set_truth(read_recording_truth(path, fmt=fmt, source_options=source_options, selection=selection))
    return run


def _add_warnings(run: PredictionRun, warnings: list[str]) -> None:
    for warning in warnings:
        if warning not in run.warnings:
            run.warnings.append(warning)
            log.warning("%s", warning)


def _predict_store(
    path: Path,
    predictor: Predictor,
    run: PredictionRun,
    on_sequence,
    on_frame,
    check_rows,
    any_sensor,
    selection,
    truth,
) -> None:
    """A store holds images, not scans: they go straight to the network (same spec required); its
    labels are the truth.  ``selection`` picks sequences by their store label and cuts their images."""
    from lidarodom.data.dataset import check_spec
    from lidarodom.data.store import open_store
    from lidarodom.sources.selection import pick_sequences, scan_range

    store = open_store(path)
    check_spec(predictor.spec, store)
    _add_warnings(run, sensor_rule(predictor.sensors, store.sensors, where=str(path), any_sensor=any_sensor))
    labels = [store.label(seq) for seq in store.sequences]  # unique even in a merged store
    n_scans, jump = getattr(selection, "n_scans", None), getattr(selection, "jump", 0)
    found = {}
    for k in pick_sequences(labels, getattr(selection, "sequence", None), where=str(path)):
        seq, label = store.sequences[k], labels[k]
        if check_rows:
            check_stored_rows(store, seq)
        kept = slice(*scan_range(len(seq.times), n_scans=n_scans, jump=jump, where=f"{path}: sequence {label}"))
        if on_sequence:
            on_sequence(label, len(seq.times[kept]))
        _predict_images(predictor, run, label, seq, kept, on_frame)
        stored = np.array(seq.labels[kept], np.float64)
        stored[:1] = np.nan  # the first kept image has no transition in the selection
        found[label] = (np.asarray(seq.frames[kept], np.int64), stored)
    if truth and run.rows:
        with_truth = {name: v for name, v in found.items() if np.isfinite(v[1]).any()}
        run.set_truth(RecordingTruth(with_truth) if with_truth else RecordingTruth(why_none=f"{path}: no labels"))


def _predict_images(predictor: Predictor, run: PredictionRun, label: str, seq, kept: slice, on_frame) -> None:
    """One stored sequence's images ``kept`` through the predictor."""
    from lidarodom.data.store import decode_images

    predictor.reset()
    for image, stamp, frame in zip(seq.images[kept], seq.times[kept], seq.frames[kept]):
        run.frames += 1
        try:
            estimate = predictor.update_image(decode_images(np.asarray(image)), float(stamp))
        except NonFiniteEstimateError as exc:
            raise exc.at(f"sequence {label}, frame {frame}") from None
        if on_frame:
            on_frame()
        if estimate is None:
            run.without_estimate += 1
            continue
        run.add(label, frame, estimate)


def _ticking(frames: Iterable, on_frame: Callable[[], None] | None) -> Iterable:
    for item in frames:
        yield item
        if on_frame:
            on_frame()


def read_estimates_csv(source: str | os.PathLike | TextIO) -> list[dict[str, str]]:
    """The rows of an estimates CSV (``predict --out``; a path or an open text stream) as dicts keyed by
    today's column names: a file of an earlier release (``speed_sigma_kmh``, ...) reads the same."""
    if hasattr(source, "read"):
        text = source.read()
    else:
        try:
            text = Path(source).read_text()
        except OSError as exc:
            raise OSError(f"{source}: cannot read the estimates CSV ({exc.strerror or exc})") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        raise ValueError(f"{source}: empty, expected an estimates CSV with a header line")
    names = upgrade_field_names(header)
    return [dict(zip(names, row)) for row in reader if row]

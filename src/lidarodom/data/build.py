"""Build a store from sources: data images in a pool (:mod:`lidarodom.data.build_pool`), labels and
writing in this process.

Work is cut into chunks of frames (a long drive is parallel too); results come back
in order, a bounded number in flight, so memory stays flat.  Per frame:

- an unreadable scan (e.g. a truncated ``.bin``) is skipped with a warning and
  counted (``strict=True`` raises instead, naming file and frame);
- non-finite points are dropped and counted; a scan with no point left is skipped
  as ``empty scan``;
- labels are computed for the transitions between consecutive stored frames;
  uncovered transitions are NaN (no pair), implausible ones raise.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lidarodom.data.build_pool import Chunk, chunks_of, make_executor, ordered, tasks_of
from lidarodom.data.store import StoredSequence, sequence_key, valid_pairs
from lidarodom.data.store_target import DEFAULT_FLAGS, StoreFlags, check_target
from lidarodom.data.store_writer import StoreWriter
from lidarodom.image import ImageSpec, make_image
from lidarodom.sources.base import (
    LabelLimits,
    Sequence,
    SourceError,
    TransitionLabels,
    check_labels,
    check_scan_period,
    check_times,
    clean_points,
)
from lidarodom.sources.streams import GroundTruthStream

__all__ = ["SequenceReport", "build_store", "build_from_frames", "write_sequence"]

log = logging.getLogger(__name__)


@dataclass
class SequenceReport:
    """What happened to one sequence: the build summary's row."""

    name: str
    source: str
    status: str = "built"  # built | rebuilt | already in store
    frames: int = 0  # listed in the source
    stored: int = 0
    pairs: int = 0
    skipped: Counter = field(default_factory=Counter)  # reason -> frames
    nonfinite_points: int = 0
    no_label: int = 0  # transitions without ground truth
    label_source: str = ""
    warnings: list[str] = field(default_factory=list)


def write_sequence(
    writer: StoreWriter,
    seq: Sequence,
    chunks: Iterable[Chunk],
    report: SequenceReport,
    limits: LabelLimits = LabelLimits(),
    max_gap_factor: float = 1.5,
    replace: bool = False,
) -> None:
    """Append the chunks of ``seq`` to the store, label its transitions and publish it (``replace``: rebuild)."""
    tags = {**seq.tags(), "fingerprint": seq.fingerprint()}
    out = writer.sequence(sequence_key(tags, seq.key_options(), writer.spec), tags, replace=replace)
    try:
        kept_all = []
        for chunk in chunks:
            areas = None if seq.areas is None else seq.areas[chunk.kept]
            out.append(chunk.images, seq.times[chunk.kept], seq.frame_numbers[chunk.kept], areas)
            kept_all.append(chunk.kept)
            report.skipped.update(chunk.skipped)
            report.nonfinite_points += chunk.nonfinite
            report.warnings.extend(chunk.warnings)
        kept = np.concatenate(kept_all) if kept_all else np.zeros(0, np.int64)
        _label_and_commit(
            out,
            report,
            seq.times[kept],
            seq.frame_numbers[kept],
            lambda: seq.labels(kept),
            str(seq.path),
            limits,
            max_gap_factor,
            label_file=str(seq.tags().get("label_source_file") or seq.path),
        )
    except BaseException:
        out.abort()
        raise


def _label_and_commit(
    out,
    report: SequenceReport,
    times: np.ndarray,
    frames: np.ndarray,
    make_labels: Callable[[], TransitionLabels],
    where: str,
    limits: LabelLimits,
    max_gap_factor: float,
    *,
    label_file: str = "",
) -> None:
    labels = np.full((len(times), 2), np.nan)
    label_source = ""
    if len(times) >= 2:
        lab = check_labels(make_labels(), where=where, frames=frames, limits=limits)
        labels[1:, 0], labels[1:, 1], label_source = lab.speed, lab.yaw_rate, lab.source
    report.stored, report.label_source = len(times), label_source
    report.no_label = int(np.count_nonzero(~np.isfinite(labels[1:]).all(axis=1)))
    n_transitions = max(len(times) - 1, 0)
    gt = label_file or where
    if n_transitions and report.no_label == n_transitions:
        raise SourceError(
            f"{where}: none of the {n_transitions} transitions (scans at t = {float(times[0]):.3f} .. "
            f"{float(times[-1]):.3f} s) is covered by the ground truth ({label_source or 'labels'}, {gt}). "
            "Do its times use the scans' clock? (pcap: --gt-time-offset; poses: one line per frame)"
        )
    if report.no_label:
        report.warnings.append(
            f"{where}: {report.no_label} of {n_transitions} transitions have no ground truth ({gt}); "
            "they are not pairs (counted in 'no GT')"
        )
    report.pairs = int(len(valid_pairs(times, labels, max_gap_factor=max_gap_factor)))
    summary = {
        "frames": report.frames,
        "skipped": dict(report.skipped),
        "nonfinite_points": report.nonfinite_points,
        "no_label": report.no_label,
        "pairs": report.pairs,
    }
    out.commit(labels, label_source=label_source, summary=summary)


def _unpack_frame(item) -> tuple[np.ndarray, float, int, str]:
    """A streamed frame: an object with points, t/time_s, frame/index[, area], or a tuple of those."""
    if isinstance(item, tuple):
        points, t, number, *rest = item
        return points, float(t), int(number), str(rest[0]) if rest else ""
    t = getattr(item, "t", None)
    t = item.time_s if t is None else t
    number = getattr(item, "frame", None)
    number = item.index if number is None else number
    return item.points, float(t), int(number), str(getattr(item, "area", "") or "")


def build_from_frames(
    out: str | Path,
    frames: Iterable,
    *,
    name: str,
    path: str,
    gt: GroundTruthStream,
    role: str = "",
    format: str = "stream",
    spec: ImageSpec = ImageSpec(),
    image_dtype: str = "float16",
    options: dict | None = None,
    limits: LabelLimits = LabelLimits(),
    max_gap_factor: float = 1.5,
    sensor: str = "",
    force: bool = False,
) -> SequenceReport:
    """Stream one sequence's frames straight into the store (e.g. ``lidarodom.sim``'s ``iter_frames``).

    ``frames`` yields ``(points, t, frame[, area])`` or objects with those attributes
    (``SimFrame``: ``points``, ``time_s``, ``index``, ``area``); ``gt`` gives the labels,
    averaged over each transition.  Images are made in this process, one frame at a
    time; ``(path, format, name, options, spec)`` is the idempotency key.
    """
    report = SequenceReport(name, str(path))
    tags = {
        "name": name,
        "path": str(path),
        "format": format,
        "role": role,
        "time_reference": "end of sweep",
        "sensor": sensor,
    }
    with StoreWriter(out, spec=spec, image_dtype=image_dtype, force=force) as writer:
        key = sequence_key(tags, options or {}, spec)
        if writer.has(key):
            report.status = "already in store"
            return report
        seq_out = writer.sequence(key, tags)
        try:
            times, numbers = [], []
            for item in frames:
                points, t, number, area = _unpack_frame(item)
                report.frames += 1
                pts, n_bad = clean_points(points, where=f"{path}, frame {number}")
                report.nonfinite_points += n_bad
                if pts.shape[0] == 0:
                    report.skipped["empty scan"] += 1
                    continue
                seq_out.append(make_image(pts, spec=spec), t, number, [area])
                times.append(t)
                numbers.append(number)
            t_arr = check_times(np.array(times), where=f"{path} (streamed times)", frames=np.array(numbers))
            check_scan_period(t_arr, where=f"{path} (streamed times)", frames=np.array(numbers), sensor=sensor)
            _label_and_commit(
                seq_out,
                report,
                t_arr,
                np.array(numbers),
                lambda: gt.labels_for(t_arr),
                str(path),
                limits,
                max_gap_factor,
            )
        except BaseException:
            seq_out.abort()
            raise
    return report


def build_store(
    sequences: list[Sequence],
    out: str | Path,
    *,
    spec: ImageSpec = ImageSpec(),
    image_dtype: str = "float16",
    workers: int = 2,
    executor: str = "thread",
    strict: bool = False,
    limits: LabelLimits = LabelLimits(),
    on_progress: Callable[[str, int, int], None] | None = None,
    force: bool = False,
    mix_sensors: bool = False,
    flags: StoreFlags = DEFAULT_FLAGS,
) -> list[SequenceReport]:
    """Add ``sequences`` to the store at ``out`` (created if needed); returns one report each.

    Idempotent: a sequence already stored with the same source, options and spec is
    reported as ``already in store`` and not rebuilt.  ``on_progress(name, done, total)``
    is called as frames are processed.  ``executor``: ``thread`` (the default:
    ``workers`` threads, no start-up, the image kernels release the GIL; measured faster
    than processes in every run, BENCHMARKS.md) or ``process`` (a pool of spawned processes);
    ``workers=1`` runs in this thread.

    A stored sequence whose source files changed since (sizes, modification times) is
    rebuilt (status ``rebuilt``); ``force=True`` rebuilds every one, and also lets the store
    go into a folder that is not one (``--force``); one whose stored files are broken (cut off,
    of another shape) is rebuilt too.  The scan period is checked (times in seconds), sensors
    are not mixed in one store unless ``mix_sensors``, and a recording given twice is refused,
    all before anything is written.  ``flags``: the command's flags, for what messages advise.
    """
    for seq in sequences:
        check_scan_period(seq.times, where=_times_where(seq), frames=seq.frame_numbers, sensor=seq.sensor)
    keys = _keys_once(sequences, spec)
    sensors = [seq.sensor for seq in sequences]
    check_target(
        out, spec=spec, image_dtype=image_dtype, force=force, flags=flags, sensors=sensors, mix_sensors=mix_sensors
    )
    with StoreWriter(
        out, spec=spec, image_dtype=image_dtype, force=force, mix_sensors=mix_sensors, flags=flags
    ) as writer:
        writer.check_sensors(sensors)
        reports, todo, replace = _plan(writer, sequences, keys, force, on_progress)
        if not todo:
            return reports
        tasks = tasks_of(sequences, todo)
        n_workers = min(workers, len(tasks))
        pool, fn = make_executor(executor, sequences, spec, strict, n_workers)
        with pool:
            # inline: compute each chunk when it is consumed; pools: keep both workers busy
            stream = ordered(pool, fn, tasks, window=4 * n_workers if n_workers > 1 else 1)
            for k in todo:
                seq = sequences[k]
                write_sequence(
                    writer, seq, chunks_of(stream, k, seq, on_progress), reports[k], limits, replace=k in replace
                )
                for w in reports[k].warnings[:20]:
                    log.warning(w)
    return reports


def _plan(
    writer: StoreWriter, sequences: list[Sequence], keys: list[str], force: bool, on_progress
) -> tuple[list[SequenceReport], list[int], set[int]]:
    """One report per sequence, the indices to build and those of them that replace a stored copy."""
    reports, todo, replace = [], [], set()
    for k, seq in enumerate(sequences):
        rep = SequenceReport(seq.name, str(seq.path), frames=len(seq) + sum(seq.skipped.values()))
        rep.skipped.update(seq.skipped)
        rep.warnings.extend(getattr(seq, "warnings", []))
        reports.append(rep)
        entry = writer.entry(keys[k])
        why = _why_rebuild(writer, entry, seq, force)
        if entry is not None and why is None:
            rep.status = "already in store"
            if entry.get("skipped"):
                n = sum(entry["skipped"].values())
                rep.warnings.append(
                    f"{seq.path}: already in the store, built with {n} frame(s) skipped; pass --force to rebuild it"
                )
            if on_progress:
                on_progress(seq.name, len(seq), len(seq))
            continue
        if entry is not None:
            rep.status = "rebuilt"
            replace.add(k)
            if why:
                rep.warnings.append(why)
        todo.append(k)
    return reports, todo, replace


def _keys_once(sequences: list[Sequence], spec: ImageSpec) -> list[str]:
    """Each sequence's store key; SourceError naming a recording given twice (its frames would count twice)."""
    keys, seen = [], {}
    for seq in sequences:
        key = sequence_key(seq.tags(), seq.key_options(), spec)
        if key in seen:
            raise SourceError(
                f"{seq.path}: sequence {seq.name} is given twice (as argument {seen[key] + 1} and "
                f"{len(keys) + 1}); give each recording once"
            )
        seen[key] = len(keys)
        keys.append(key)
    return keys


def _why_rebuild(writer: StoreWriter, entry: dict | None, seq: Sequence, force: bool) -> str | None:
    """Why a stored sequence is built again ('' for --force), or None when it stays as it is."""
    if entry is None or force:
        return ""
    if entry.get("fingerprint") not in (None, seq.fingerprint()):
        return f"{seq.path}: changed since it was stored; rebuilt"
    problem = StoredSequence(writer.root, entry, writer.spec.shape, writer.image_dtype).problem()
    if problem:
        return f"{seq.path}: its stored copy is broken ({problem}); rebuilt"
    return None


def _times_where(seq: Sequence) -> str:
    times_file = getattr(seq, "times_file", None)
    return str(times_file) if times_file else f"{seq.path} (timestamps)"

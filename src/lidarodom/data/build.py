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
from lidarodom.image import ImageSpec
from lidarodom.sources.base import (
    LabelLimits,
    Sequence,
    SourceError,
    TransitionLabels,
    check_labels,
    check_scan_period,
)

__all__ = [
    "BuildPlan",
    "SequenceReport",
    "build_store",
    "execute_build",
    "plan_build",
    "report_table",
    "write_sequence",
]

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


def report_table(reports: list[SequenceReport]) -> dict:
    """The build summary, one row per sequence: a table's title, headers, rows (text), right-justified columns."""
    rows = []
    for r in reports:
        why = ", ".join(f"{n} {reason}" for reason, n in sorted(r.skipped.items())) or "-"
        stored, pairs = (str(r.stored), str(r.pairs)) if r.status != "already in store" else ("-", "-")
        counts = (str(r.no_label), str(r.nonfinite_points))
        rows.append((r.name, r.status, str(r.frames), stored, pairs, why, *counts, r.label_source or "-"))
    # short headers: the table must fit an 80-column terminal
    headers = ("seq", "status", "frames", "stored", "pairs", "skipped (why)", "no GT", "bad pts", "labels")
    title = "build summary (no GT: transitions without ground truth; bad pts: NaN/inf points dropped)"
    right = ("frames", "stored", "pairs", "no GT", "bad pts")
    return {"title": title, "headers": headers, "rows": rows, "right": right}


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


@dataclass
class BuildPlan:
    """What :func:`build_store` will do, decided before anything is written (:func:`plan_build`).

    ``reports`` has one row per sequence (status ``already in store`` for those kept as they
    are); ``todo`` are the indices of the sequences to build, ``replace`` those of them that
    replace a stored copy.  ``frames`` is the number of frames to read and ``image_bytes``
    the images they will write at most (the store's disk need, indexes and labels aside).
    """

    out: Path
    sequences: list[Sequence]
    keys: list[str]
    reports: list[SequenceReport]
    todo: list[int]
    replace: set[int]
    spec: ImageSpec
    image_dtype: str
    force: bool = False
    mix_sensors: bool = False
    flags: StoreFlags = DEFAULT_FLAGS

    @property
    def frames(self) -> int:
        return sum(len(self.sequences[k]) for k in self.todo)

    @property
    def image_bytes(self) -> int:
        per_image = int(np.prod(self.spec.shape)) * np.dtype(self.image_dtype).itemsize
        return self.frames * per_image


def plan_build(
    sequences: list[Sequence],
    out: str | Path,
    *,
    spec: ImageSpec = ImageSpec(),
    image_dtype: str = "float16",
    force: bool = False,
    mix_sensors: bool = False,
    flags: StoreFlags = DEFAULT_FLAGS,
) -> BuildPlan:
    """Which sequences a build of ``out`` makes, rebuilds or keeps, and what it will write; writes nothing.

    Every refusal is raised here (SourceError, StoreError): a scan period that is not in
    seconds, a recording given twice, a target that cannot take the store, sensors that
    would mix without ``mix_sensors``.
    """
    for seq in sequences:
        check_scan_period(seq.times, where=_times_where(seq), frames=seq.frame_numbers, sensor=seq.sensor)
    keys = _keys_once(sequences, spec)
    sensors = [seq.sensor for seq in sequences]
    existing = check_target(
        out, spec=spec, image_dtype=image_dtype, force=force, flags=flags, sensors=sensors, mix_sensors=mix_sensors
    )
    plan = BuildPlan(Path(out), sequences, keys, [], [], set(), spec, image_dtype, force, mix_sensors, flags)
    _decide(plan, existing.index["sequences"] if existing is not None else [])
    return plan


def execute_build(
    plan: BuildPlan,
    *,
    workers: int = 2,
    executor: str = "thread",
    strict: bool = False,
    limits: LabelLimits = LabelLimits(),
    on_progress: Callable[[str, int, int], None] | None = None,
) -> list[SequenceReport]:
    """Carry out ``plan``: build its sequences into the store and return its reports.

    The decisions are taken again under the store's lock, from the index as it is then (another
    build may have added a sequence since the plan was made).
    """
    with StoreWriter(
        plan.out,
        spec=plan.spec,
        image_dtype=plan.image_dtype,
        force=plan.force,
        mix_sensors=plan.mix_sensors,
        flags=plan.flags,
    ) as writer:
        writer.check_sensors([seq.sensor for seq in plan.sequences])
        _decide(plan, writer.index["sequences"])
        if on_progress:
            for k, rep in enumerate(plan.reports):
                if rep.status == "already in store":
                    on_progress(rep.name, len(plan.sequences[k]), len(plan.sequences[k]))
        if plan.todo:
            _build_todo(writer, plan, workers, executor, strict, limits, on_progress)
    return plan.reports


def _build_todo(writer: StoreWriter, plan: BuildPlan, workers, executor, strict, limits, on_progress) -> None:
    sequences = plan.sequences
    tasks = tasks_of(sequences, plan.todo)
    n_workers = min(workers, len(tasks))
    pool, fn = make_executor(executor, sequences, plan.spec, strict, n_workers)
    with pool:
        # inline: compute each chunk when it is consumed; pools: keep both workers busy
        stream = ordered(pool, fn, tasks, window=4 * n_workers if n_workers > 1 else 1)
        for k in plan.todo:
            seq, report = sequences[k], plan.reports[k]
            chunks = chunks_of(stream, k, seq, on_progress)
            write_sequence(writer, seq, chunks, report, limits, replace=k in plan.replace)
            for w in report.warnings[:20]:
                log.warning(w)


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
    The two steps are :func:`plan_build` (no writes) and :func:`execute_build`.
    """
    plan = plan_build(
        sequences, out, spec=spec, image_dtype=image_dtype, force=force, mix_sensors=mix_sensors, flags=flags
    )
    return execute_build(
        plan, workers=workers, executor=executor, strict=strict, limits=limits, on_progress=on_progress
    )


def _decide(plan: BuildPlan, entries: list[dict]) -> None:
    """Fill the plan's reports, ``todo`` and ``replace`` from the store's index ``entries``."""
    by_key = {e["key"]: e for e in entries}
    plan.reports, plan.todo, plan.replace = [], [], set()
    for k, seq in enumerate(plan.sequences):
        rep = SequenceReport(seq.name, str(seq.path), frames=len(seq) + sum(seq.skipped.values()))
        rep.skipped.update(seq.skipped)
        rep.warnings.extend(seq.warnings)
        plan.reports.append(rep)
        entry = by_key.get(plan.keys[k])
        why = _why_rebuild(plan, entry, seq)
        if entry is not None and why is None:
            rep.status = "already in store"
            if entry.get("skipped"):
                n = sum(entry["skipped"].values())
                rep.warnings.append(
                    f"{seq.path}: already in the store, built with {n} frame(s) skipped; pass --force to rebuild it"
                )
            continue
        if entry is not None:
            rep.status = "rebuilt"
            plan.replace.add(k)
            if why:
                rep.warnings.append(why)
        plan.todo.append(k)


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


def _why_rebuild(plan: BuildPlan, entry: dict | None, seq: Sequence) -> str | None:
    """Why a stored sequence is built again ('' for --force), or None when it stays as it is."""
    if entry is None or plan.force:
        return ""
    if entry.get("fingerprint") not in (None, seq.fingerprint()):
        return f"{seq.path}: changed since it was stored; rebuilt"
    problem = StoredSequence(plan.out, entry, plan.spec.shape, plan.image_dtype).problem()
    if problem:
        return f"{seq.path}: its stored copy is broken ({problem}); rebuilt"
    return None


def _times_where(seq: Sequence) -> str:
    return str(seq.times_file) if seq.times_file else f"{seq.path} (timestamps)"

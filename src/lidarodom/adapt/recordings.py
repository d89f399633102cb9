"""The recordings to adapt on, read scans only: data images, times and the teacher's poses, cached.

Every recording is opened with ``truth=False`` (:func:`lidarodom.sources.open_source`): its
poses, IMU or ground-truth files are never opened, even where it has them.  Each sequence's
data images and the KISS-ICP passes over its scans are cached in the run folder
(``RUN/cache/*.npz``, written atomically), so that a killed run continues where it stopped.
"""

from __future__ import annotations

import hashlib
import logging
import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lidarodom.image import ImageSpec, make_image
from lidarodom.io_utils import atomic_path

__all__ = ["RecordingData", "read_recordings"]

log = logging.getLogger(__name__)

CACHE_VERSION = 2
#: Σ n_x² over a pair's matched surface normals (at most 1,024 matches): how well the surfaces pin the
#: forward motion.  Open fields and rural roads give 50-56 on average, where KISS-ICP locks near zero;
#: towns and KITTI give 100-370 (a session measurement, BENCHMARKS.md "Adapting to a vehicle").
MIN_FORWARD_INFORMATION = 75.0


@dataclass
class RecordingData:
    """One sequence of a recording: its usable scans' images, times and the teacher's two passes."""

    recording: str  # the path given
    sequence: str
    sensor: str
    times: np.ndarray  # (N,) s, usable scans only
    frames: np.ndarray  # (N,) source frame numbers
    images: np.ndarray  # (N, H, W) float32
    forward: np.ndarray  # (N, 4, 4) KISS-ICP poses, scans in time order
    backward: np.ndarray  # (N, 4, 4) KISS-ICP poses of the pass from the last scan back
    forward_points: np.ndarray  # (N,) points KISS-ICP registered of each scan, forward
    backward_points: np.ndarray  # (N,) and backward
    teacher_ms_per_scan: float
    forward_information: np.ndarray  # (N-1,) Σ n_x² of each consecutive pair's matched normals
    skipped: list[str] = field(default_factory=list)  # "where: why" of unusable scans

    @property
    def label(self) -> str:
        return f"{self.recording}:{self.sequence}"

    def teacher_run(self):
        from lidarodom.adapt.teacher import TeacherRun

        return TeacherRun(
            self.forward, self.backward, self.forward_points, self.backward_points, self.teacher_ms_per_scan
        )


def _cache_path(cache: Path, recording: str, sequence: str, spec: ImageSpec, max_range_m: float) -> Path:
    key = f"{CACHE_VERSION}|{Path(recording).resolve()}|{sequence}|{spec.model_dump_json()}|{max_range_m}"
    digest = hashlib.sha256(key.encode()).hexdigest()[:12]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in sequence)
    return cache / f"{safe}-{digest}.npz"


def _usable_scans(sequence) -> tuple[list[int], list[str]]:
    """Indices of the scans that can be read and hold a finite point (build's rule), and why the others not."""
    from lidarodom.sources import SourceError
    from lidarodom.sources.base import clean_points

    usable, skipped = [], []
    for i in range(len(sequence)):
        try:
            points, _ = clean_points(sequence.read_points(i), where=sequence.describe(i))
        except (SourceError, OSError, ValueError) as exc:
            skipped.append(str(exc))
            continue
        if points.shape[0] == 0:
            skipped.append(f"{sequence.frame_path(i)}: empty scan, no point with finite coordinates")
            continue
        usable.append(i)
    return usable, skipped


def _read_sequence(
    recording: str, sequence, spec: ImageSpec, max_range_m: float, on_scan: Callable[[], None] | None
) -> RecordingData:
    from lidarodom.adapt.teacher import teacher_poses
    from lidarodom.sources.base import clean_points

    usable, skipped = _usable_scans(sequence)

    def read(k: int) -> np.ndarray:
        return clean_points(sequence.read_points(usable[k]), where=sequence.describe(usable[k]))[0]

    images = np.stack([make_image(read(k), spec=spec) for k in range(len(usable))]) if usable else None
    if len(usable) < 2:
        raise ValueError(
            f"{recording}: sequence {sequence.name} has {len(usable)} usable scan(s); adapting needs pairs"
        )
    run = teacher_poses(read, len(usable), max_range=max_range_m, on_scan=on_scan)
    times = np.asarray(sequence.times, np.float64)[usable]
    information = _forward_information(read, run.forward, times)
    return RecordingData(
        recording=str(recording),
        sequence=str(sequence.name),
        sensor=str(getattr(sequence, "sensor", "") or ""),
        times=times,
        frames=np.asarray(sequence.frame_numbers, np.int64)[usable],
        images=images.astype(np.float32),
        forward=run.forward,
        backward=run.backward,
        forward_points=run.forward_points,
        backward_points=run.backward_points,
        teacher_ms_per_scan=float(run.ms_per_scan),
        forward_information=information,
        skipped=skipped,
    )


def _forward_information(read: Callable[[int], np.ndarray], poses: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(N-1,) Σ n_x² of the surfaces each consecutive pair matched at the teacher's motion.

    A registration pins the forward motion only through surfaces that face forward or back
    (facades across a street, poles, cars' rears); the ground and walls along the road do
    not.  Where too few face that way, KISS-ICP's forward and backward passes both lock
    near zero and agree: the disagreement rule cannot see it, this can.
    """
    from lidarodom.adapt.geometric import pair_geometry

    out = np.zeros(len(times) - 1)
    previous = read(0)
    for i in range(1, len(times)):
        current, dt = read(i), float(times[i] - times[i - 1])
        d = np.linalg.solve(poses[i - 1], poses[i])
        speed, yaw = float(np.linalg.norm(d[:3, 3])) / dt, float(np.arctan2(d[1, 0], d[0, 0])) / dt
        geometry, _, _ = pair_geometry(previous, current, speed=speed, yaw_rate=yaw, dt=dt)
        out[i - 1] = float(np.sum(geometry.normals[:, 0].astype(np.float64) ** 2))
        previous = current
    return out


def _save(data: RecordingData, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
        np.savez(
            fh,
            recording=np.array(data.recording),
            sequence=np.array(data.sequence),
            sensor=np.array(data.sensor),
            times=data.times,
            frames=data.frames,
            images=data.images.astype(np.float16),  # the store's precision: [0, 1] values to 5e-4
            forward=data.forward,
            backward=data.backward,
            forward_points=data.forward_points,
            backward_points=data.backward_points,
            teacher_ms_per_scan=np.array(data.teacher_ms_per_scan),
            forward_information=data.forward_information,
            skipped=np.array(data.skipped, dtype=str),
        )


def _load(path: Path) -> RecordingData:
    with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:  # a cut file must not stay open
        return RecordingData(
            recording=str(z["recording"]),
            sequence=str(z["sequence"]),
            sensor=str(z["sensor"]),
            times=z["times"],
            frames=z["frames"],
            images=z["images"].astype(np.float32),
            forward=z["forward"],
            backward=z["backward"],
            forward_points=z["forward_points"],
            backward_points=z["backward_points"],
            teacher_ms_per_scan=float(z["teacher_ms_per_scan"]),
            forward_information=z["forward_information"],
            skipped=[str(s) for s in z["skipped"]],
        )


def read_recordings(
    recordings: list[str | os.PathLike],
    *,
    spec: ImageSpec,
    cache: Path,
    fmt: str = "auto",
    max_range_m: float = 100.0,
    on_sequence: Callable[[str, int], None] | None = None,
    on_scan: Callable[[], None] | None = None,
) -> list[RecordingData]:
    """Every sequence of every recording, scans only; cached sequences are loaded, not read again.

    ``on_sequence(label, registrations)`` before each sequence that is read (2 per scan: the teacher
    runs forward and backward), ``on_scan()`` after each registration: a progress bar.
    """
    from lidarodom.sources import open_source

    opened = [(str(r), open_source(r, fmt, truth=False)) for r in recordings]  # all opened before any work
    out = []
    for recording, sequences in opened:
        for sequence in sequences:
            path = _cache_path(cache, recording, str(sequence.name), spec, max_range_m)
            if path.is_file():
                try:
                    out.append(_load(path))
                    log.info("%s: sequence %s from the run's cache", recording, sequence.name)
                    continue
                except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:  # cut by a crash: read again
                    log.warning("%s: unreadable (%s); reading the scans again", path, exc)
            if on_sequence:
                on_sequence(f"{recording}:{sequence.name}", 2 * len(sequence))
            data = _read_sequence(recording, sequence, spec, max_range_m, on_scan)
            _save(data, path)
            out.append(data)
    return out

"""KITTI raw drives (``YYYY_MM_DD_drive_NNNN_sync``) with OXTS ground truth.

::

    DRIVE/velodyne_points/data/NNNNNNNNNN.bin     float32 x, y, z, reflectance
    DRIVE/velodyne_points/timestamps.txt          'YYYY-MM-DD HH:MM:SS.fffffffff' per frame
    DRIVE/velodyne_points/timestamps_start.txt    sweep start (optional)
    DRIVE/velodyne_points/timestamps_end.txt      sweep end (optional)
    DRIVE/oxts/data/NNNNNNNNNN.txt                30 numbers; vf, vl, vu = 8, 9, 10; wu = 22
    DRIVE/oxts/timestamps.txt

Times (``time=``): ``sync`` (default) is ``timestamps.txt``, the instant the scanner
faces forward, on which KITTI synchronises cameras and OXTS; ``end`` and ``start``
use the sweep end or start files.  Times are seconds since the Unix epoch (UTC as
written, float64: sub-microsecond resolution).

Labels: speed = |(vf, vl, vu)| (the magnitude, as pose labels use) and yaw rate =
``wu`` (rotation about the up axis, counter-clockwise positive), averaged over each
transition.  The OXTS unit sits near the LiDAR; the lever arm is neglected.

Scans only (``truth=False``): ``oxts/`` is never looked at (it may be absent); labels are NaN.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from lidarodom.sources.base import NO_TRUTH, Sequence, SourceError, check_times
from lidarodom.sources.kitti import read_kitti_bin
from lidarodom.sources.streams import GroundTruthStream

__all__ = ["KittiRawDrive", "open_kitti_raw", "read_kitti_timestamps"]

log = logging.getLogger(__name__)
_TIME_FILES = {"sync": "timestamps.txt", "start": "timestamps_start.txt", "end": "timestamps_end.txt"}


def read_kitti_timestamps(path: Path) -> np.ndarray:
    """KITTI raw timestamp file -> float64 seconds since the epoch (NaT lines -> NaN)."""
    lines = [ln.strip() for ln in Path(path).read_text().splitlines()]
    out = np.full(len(lines), np.nan)
    for k, line in enumerate(lines):
        if not line:
            continue
        try:
            ns = np.datetime64(line.replace(" ", "T"), "ns").astype(np.int64)
        except ValueError:
            raise SourceError(f"{path}: line {k + 1}: unreadable timestamp {line!r}") from None
        out[k] = ns // 1_000_000_000 + (ns % 1_000_000_000) * 1e-9
    return out


def _read_oxts(drive: Path) -> GroundTruthStream:
    folder = drive / "oxts"
    t_all = read_kitti_timestamps(folder / "timestamps.txt")
    rows_t, rows = [], []
    for k, t in enumerate(t_all):
        path = folder / "data" / f"{k:010d}.txt"
        if not path.is_file() or not np.isfinite(t):
            continue  # a missing packet is a hole in the stream; labels across it become NaN
        values = np.array(path.read_text().split(), dtype=np.float64)
        if values.size < 23:
            raise SourceError(f"{path}: {values.size} numbers, an OXTS record has 30")
        rows_t.append(t)
        rows.append(values)
    if len(rows) < 2:
        raise SourceError(f"{folder}: fewer than two OXTS records")
    data = np.array(rows)
    t = check_times(np.array(rows_t), where=f"{folder / 'timestamps.txt'}")
    speed = np.linalg.norm(data[:, 8:11], axis=1)
    return GroundTruthStream(t, speed, data[:, 22], "oxts", max_gap_s=0.25)


class KittiRawDrive(Sequence):
    """One KITTI raw drive folder."""

    sensor = "hdl64e"  # the KITTI car's Velodyne
    format = "kitti-raw"
    truth_names = ("oxts",)

    def __init__(self, drive: str | os.PathLike, *, time: str = "sync", truth: bool = True) -> None:
        """``truth=False``: scans only, the OXTS folder is never read."""
        super().__init__()
        self.truth = truth
        self.path = Path(drive)
        self.name = self.path.name
        if time not in _TIME_FILES:
            raise SourceError(f"{self.path}: time must be one of {sorted(_TIME_FILES)}, not {time!r}")
        self.time_mode = time
        self.time_reference = {
            "sync": "scanner facing forward (KITTI sync)",
            "start": "start of sweep",
            "end": "end of sweep",
        }[time]
        velo = self.path / "velodyne_points"
        self.bins = sorted((velo / "data").glob("*.bin"))
        if not self.bins:
            raise SourceError(f"{velo / 'data'}: no .bin scans")
        numbers = np.array([int(b.stem) for b in self.bins], dtype=np.int64)
        times_path = velo / _TIME_FILES[time]
        all_times = read_kitti_timestamps(times_path)
        if numbers.max() >= len(all_times):
            raise SourceError(f"{times_path}: {len(all_times)} lines, no timestamp for frame {int(numbers.max())}")
        times = all_times[numbers]
        have = np.isfinite(times)
        if not have.all():
            self.skipped["no timestamp"] = int(np.count_nonzero(~have))
        self.bins = [b for b, h in zip(self.bins, have) if h]
        self.frame_numbers, self.times = (
            numbers[have],
            check_times(times[have], where=str(times_path), frames=numbers[have]),
        )
        self.stream = _read_oxts(self.path) if truth else None

    def frame_path(self, i: int) -> str:
        return str(self.bins[i])

    def read_points(self, i: int) -> np.ndarray:
        return read_kitti_bin(self.bins[i])

    def key_options(self) -> dict:
        # labelled keys stay as they were; a scans-only one can never equal them
        return {"time": self.time_mode} if self.truth else {"time": self.time_mode, "labels": NO_TRUTH}


def open_kitti_raw(path: str | os.PathLike, *, time: str = "sync", truth: bool = True) -> list[KittiRawDrive]:
    """One drive folder, or a date folder holding several ``*_sync`` drives (``truth=False``: no OXTS read)."""
    root = Path(path)
    if (root / "velodyne_points").is_dir():
        return [KittiRawDrive(root, time=time, truth=truth)]
    drives = sorted(d for d in root.iterdir() if (d / "velodyne_points").is_dir()) if root.is_dir() else []
    if not drives:
        raise SourceError(f"{root}: no KITTI raw drive (expected DRIVE/velodyne_points/data/*.bin)")
    return [KittiRawDrive(d, time=time, truth=truth) for d in drives]

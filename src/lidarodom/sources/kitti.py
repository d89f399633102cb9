"""KITTI Odometry layout (and the simulator's output, which uses the same layout).

::

    ROOT/[dataset/]sequences/NN/velodyne/NNNNNN.bin   float32 x, y, z, reflectance
    ROOT/[dataset/]sequences/NN/times.txt             one time [s] per frame (line = frame)
    ROOT/[dataset/]sequences/NN/calib.txt             ``Tr:`` = T_cam0_velo (3x4)
    ROOT/[dataset/]poses/NN.txt                       cam0 pose of each frame (3x4)
    ROOT/[dataset/]sequences/NN/imu.csv               simulator only: t, speed, yaw_rate (SI)
    ROOT/manifest.json                                simulator only: roles and areas (sources/manifest.py)

Scans and poses are matched by frame number (the file name), so a partial download
works.  Poses come from ``poses/NN.txt``, else ``sequences/NN/poses.txt``, else the
single ``poses*.txt`` in the sequence folder.

Labels (``labels=``): ``auto`` takes ``imu.csv`` when present (the instruments, as in
the paper) and the poses otherwise; ``imu`` and ``poses`` force one; ``imu-true``
takes the simulator's noise-free ``speed_true``/``yaw_rate_true`` columns.  Pose labels need
``Tr`` from calib.txt; its absence is an error.

Scans only (``truth=False``): neither ``imu.csv`` nor a pose file (nor calib.txt, which
only serves the poses) is looked at, so a folder of scans, times.txt and calib.txt reads;
labels are NaN (source ``none``) and ``labels=``/``poses=`` are refused.

Times: ``times.txt`` is used as given.  KITTI derives it from the scanner's
synchronisation with the cameras, i.e. the moment the scanner faces forward, which
for KITTI's rear-starting sweeps is mid-sweep; labels from poses use the same times,
so every label matches its scans.  The simulator writes the end of each sweep.
"""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import numpy as np

from lidarodom.io_utils import atomic_write_bytes
from lidarodom.sources.base import (
    NO_TRUTH,
    Sequence,
    SourceError,
    TransitionLabels,
    check_times,
    read_number_column,
    refuse_truth_options,
)
from lidarodom.sources.manifest import check_manifest, find_manifest, read_manifest, sequence_tags
from lidarodom.sources.streams import read_gt_csv

__all__ = ["read_kitti_bin", "write_kitti_bin", "read_kitti_calib", "KittiOdometrySequence", "open_kitti"]

log = logging.getLogger(__name__)
LABEL_CHOICES = ("auto", "imu", "imu-true", "poses")


def read_kitti_bin(path: str | os.PathLike) -> np.ndarray:
    """Read one KITTI ``.bin`` scan -> float32 (N, 4): x, y, z [m], reflectance.

    Raises ``ValueError`` naming the file when its size is not a multiple of
    16 bytes (a truncated download).
    """
    path = Path(path)
    size = path.stat().st_size
    if size % 16:
        raise ValueError(
            f"{path}: size {size} bytes is not a multiple of 16 (4 float32 per point); "
            "the file is truncated or not a KITTI Velodyne scan"
        )
    return np.fromfile(path, dtype="<f4").reshape(-1, 4)


def write_kitti_bin(path: str | os.PathLike, points: np.ndarray, *, atomic: bool = True) -> None:
    """Write float32 (N, 4) points as a KITTI ``.bin`` (atomically: temp file, then rename).

    ``atomic=False`` writes in place (about half the cost): for a writer whose folder
    only counts as complete once a later marker is written (the simulator's manifest).
    """
    pts = np.ascontiguousarray(points, dtype="<f4")
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"{path}: expected points of shape (N, 4), got {pts.shape}")
    path = Path(path)
    if atomic:
        atomic_write_bytes(path, pts.tobytes())
    else:
        pts.tofile(path)


def read_kitti_calib(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """``calib.txt`` -> {key: float64 array}; e.g. ``Tr`` (12,), ``P0`` (12,)."""
    out: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        key, sep, rest = line.partition(":")
        try:
            out[key.strip()] = np.array(rest.split(), dtype=np.float64)
        except ValueError:
            raise SourceError(f"{path}: line {lineno}: unreadable numbers for '{key.strip()}'") from None
        if not sep:
            raise SourceError(f"{path}: line {lineno}: expected 'KEY: numbers'")
    return out


def _read_poses(path: Path) -> np.ndarray:
    from lidarodom.geometry import kitti_line_to_transform

    rows = []
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 12:
            raise SourceError(f"{path}: line {lineno}: {len(fields)} numbers, expected 12 per line (3x4 [R|t])")
        try:
            rows.append([float(v) for v in fields])
        except ValueError:
            raise SourceError(f"{path}: line {lineno}: not numbers (expected 12 per line, 3x4 [R|t])") from None
    if not rows:
        raise SourceError(f"{path}: empty pose file (one 3x4 [R|t] line per frame)")
    values = np.array(rows, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        raise SourceError(f"{path}: line {int(bad[0]) + 1} (frame {int(bad[0])}): non-finite pose")
    return kitti_line_to_transform(values)


def _find_poses(seq_dir: Path) -> Path | None:
    official = seq_dir.parent.parent / "poses" / f"{seq_dir.name}.txt"
    if official.is_file():
        return official
    if (seq_dir / "poses.txt").is_file():
        return seq_dir / "poses.txt"
    candidates = sorted(seq_dir.glob("poses*.txt"))
    if len(candidates) > 1:
        raise SourceError(f"{seq_dir}: several pose files {[c.name for c in candidates]}; pass poses=PATH")
    return candidates[0] if candidates else None


class KittiOdometrySequence(Sequence):
    """One ``sequences/NN`` folder; see the module docstring for layout and label choice."""

    format = "kitti"
    truth_names = ("imu.csv", "poses*.txt")

    def __init__(
        self,
        seq_dir: str | os.PathLike,
        *,
        labels: str = "auto",
        poses: str | os.PathLike | None = None,
        manifest: dict | None = None,
        manifest_path: str = "",
        truth: bool = True,
    ) -> None:
        """``manifest``: the simulator's manifest.json (read and checked by
        :func:`~lidarodom.sources.manifest.read_manifest`), read from ``manifest_path``.
        ``truth=False``: scans only, no label file is opened (module docstring)."""
        super().__init__()
        self.path = Path(seq_dir)
        self.name = self.path.name
        self.truth = truth
        refuse_truth_options(truth, where=self.path, labels=(labels, "auto"), poses=(poses, None))
        if labels not in LABEL_CHOICES:
            raise SourceError(f"{self.path}: labels must be one of {', '.join(LABEL_CHOICES)}, not {labels!r}")
        self.bins = sorted(self.path.glob("velodyne/*.bin"))
        if not self.bins:
            raise SourceError(f"{self.path}: no velodyne/*.bin scans")
        self._list_frames()
        self.stream = None
        self.poses = self.Tr = None
        if truth:
            self._load_truth(labels, poses)
        else:
            self.label_mode = NO_TRUTH
        self._apply_manifest(check_manifest(manifest or {}, where=manifest_path or "manifest.json"), manifest_path)

    def _load_truth(self, labels: str, poses: str | os.PathLike | None) -> None:
        imu = self.path / "imu.csv"
        self.label_mode = ("imu" if imu.is_file() else "poses") if labels == "auto" else labels
        if self.label_mode in ("imu", "imu-true"):
            if not imu.is_file():
                raise SourceError(
                    f"{imu}: no such file, and the labels were asked from it (--labels {self.label_mode}); "
                    "use --labels poses, or auto to take imu.csv where there is one"
                )
            suffix = "_true" if self.label_mode == "imu-true" else ""
            self.stream = read_gt_csv(imu, source=self.label_mode, columns=("speed" + suffix, "yaw_rate" + suffix))
        else:
            self._load_poses(poses)

    def _list_frames(self) -> None:
        numbers = []
        for b in self.bins:
            if not re.fullmatch(r"\d+", b.stem):
                raise SourceError(f"{b}: scan names must be frame numbers (NNNNNN.bin)")
            numbers.append(int(b.stem))
        self.frame_numbers = np.array(numbers, dtype=np.int64)
        times_path = self.path / "times.txt"
        if not times_path.is_file():
            raise SourceError(f"{times_path}: missing (one timestamp per frame)")
        self.times_file = times_path
        all_times = read_number_column(times_path)
        beyond = self.frame_numbers[self.frame_numbers >= len(all_times)]
        if beyond.size:
            raise SourceError(f"{times_path}: has {len(all_times)} lines, no timestamp for frame {int(beyond[0])}")
        check_times(all_times, where=str(times_path))
        self.times = all_times[self.frame_numbers]

    def _load_poses(self, poses: str | os.PathLike | None) -> None:
        pose_path = Path(poses) if poses else _find_poses(self.path)
        if pose_path is None:
            raise SourceError(f"{self.path}: labels from poses but no poses/{self.name}.txt or poses*.txt found")
        calib_path = self.path / "calib.txt"
        if not calib_path.is_file():
            raise SourceError(f"{calib_path}: missing; it must hold the Tr: line (T_cam0_velo)")
        calib = read_kitti_calib(calib_path)
        if "Tr" not in calib:
            raise SourceError(f"{calib_path}: no 'Tr:' line (T_cam0_velo), needed to put the poses in the LiDAR frame")
        if calib["Tr"].size != 12:
            raise SourceError(f"{calib_path}: Tr has {calib['Tr'].size} numbers, expected 12")
        from lidarodom.geometry import kitti_line_to_transform

        self.Tr = kitti_line_to_transform(calib["Tr"])
        self.poses = _read_poses(pose_path)
        self.pose_path = pose_path
        last = int(self.frame_numbers.max())
        if len(self.poses) <= last:
            uncovered = int(np.count_nonzero(self.frame_numbers >= len(self.poses)))
            self.warnings.append(
                f"{pose_path}: {len(self.poses)} poses (frames 0..{len(self.poses) - 1}) but scans up to frame "
                f"{last}: {uncovered} scan(s) have no pose, so their transitions get no label"
            )

    def _apply_manifest(self, manifest: dict, path: str) -> None:
        tags = sequence_tags(manifest, self.name, frames=self.frame_numbers, where=path or "manifest.json")
        self.sensor, self.role = tags.sensor, tags.role
        if tags.areas is not None:
            self.areas = tags.areas

    def frame_path(self, i: int) -> str:
        return str(self.bins[i])

    def read_points(self, i: int) -> np.ndarray:
        return read_kitti_bin(self.bins[i])

    def labels(self, kept: np.ndarray) -> TransitionLabels:
        # Its own: labels come from imu.csv (the default, a stream) or from the poses, which are no stream.
        kept = np.asarray(kept, dtype=np.int64)
        if not self.truth or self.stream is not None:
            return super().labels(kept)
        from lidarodom.labels import motion_from_poses

        frames = self.frame_numbers[kept]
        have = frames < len(self.poses)  # poses cover frames 0 .. len-1
        poses = self.poses[np.where(have, frames, 0)]
        speed, yaw = motion_from_poses(poses, self.times[kept], T_pose_sensor=self.Tr)
        missing = ~(have[:-1] & have[1:])
        speed[missing] = yaw[missing] = np.nan
        return TransitionLabels(speed, yaw, "poses")

    def key_options(self) -> dict:
        return {"labels": self.label_mode}

    def tags(self) -> dict:
        tags = super().tags()
        if not self.truth:
            return tags  # no label file: nothing of the ground truth in the fingerprint either
        tags["label_source_file"] = str(getattr(self, "pose_path", self.path / "imu.csv"))
        return tags


def _sequence_dirs(root: Path) -> list[Path]:
    if (root / "velodyne").is_dir():
        return [root]
    for base in (root / "dataset" / "sequences", root / "sequences", root):
        if base.is_dir():
            found = sorted(d for d in base.iterdir() if d.is_dir() and (d / "velodyne").is_dir())
            if found:
                return found
    raise SourceError(f"{root}: no KITTI odometry sequences (expected [dataset/]sequences/NN/velodyne/*.bin)")


def _find_manifest(seq_dir: Path) -> tuple[str, dict]:
    """(path, checked manifest) of the simulator's manifest.json at or above ``seq_dir``, or ("", {})."""
    path = find_manifest(seq_dir)
    return ("", {}) if path is None else (str(path), read_manifest(path))


def open_kitti(
    path: str | os.PathLike,
    *,
    labels: str = "auto",
    sequences: list[str] | None = None,
    poses: str | os.PathLike | None = None,
    truth: bool = True,
) -> list[KittiOdometrySequence]:
    """All sequences under a KITTI odometry root (or one sequence folder) that hold scans.

    ``truth=False``: scans only (no imu.csv, poses or calib.txt read), for commands that never use labels.
    """
    root = Path(path)
    refuse_truth_options(truth, where=root, labels=(labels, "auto"), poses=(poses, None))  # before any search
    dirs = _sequence_dirs(root)
    if sequences:
        wanted = set(sequences)
        dirs = [d for d in dirs if d.name in wanted]
        if not dirs:
            raise SourceError(f"{root}: none of the sequences {sorted(wanted)} has scans")
    where, manifest = _find_manifest(dirs[0])
    return [
        KittiOdometrySequence(d, labels=labels, poses=poses, manifest=manifest, manifest_path=where, truth=truth)
        for d in dirs
    ]

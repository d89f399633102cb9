"""A folder of PCD scans (via ``pypcd4``) plus CSV files of times and ground truth.

::

    FOLDER/*.pcd          one scan each, fields x, y, z [m] (others ignored); sorted by name
    FOLDER/times.csv      columns ``file,t`` (t [s] per scan file), or ``times.txt``: one
                          time per line in the sorted file order
    FOLDER/gt.csv         ground truth: t, speed, yaw_rate, units in the header
                          (``lidarodom.sources.streams``); ``imu.csv`` is accepted too

Scans only (``truth=False``): neither gt.csv nor imu.csv is looked at (``gt=`` is refused);
labels are NaN.

The frame number is the file's stem when it is an integer, else its position.
Times are taken as given (document your recorder's convention; the end of the
sweep is this project's default).
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from lidarodom.sources.base import (
    NO_TRUTH,
    Sequence,
    SourceError,
    check_times,
    read_number_column,
    refuse_truth_options,
    require_extra,
)
from lidarodom.sources.streams import read_gt_csv

__all__ = ["read_pcd", "write_pcd", "PcdFolder", "open_pcd"]


def read_pcd(path: str | os.PathLike) -> np.ndarray:
    """One PCD file -> float32 (N, 3 or 4): x, y, z [m] (+ intensity when present)."""
    pypcd4 = require_extra("pypcd4", "pcd")
    path = Path(path)
    try:
        cloud = pypcd4.PointCloud.from_path(path)
    except Exception as exc:  # pypcd4 raises a variety of types on corrupt files (pydantic's among them)
        raise SourceError(f"{path}: unreadable PCD file ({_short_reason(exc)})") from None
    fields = list(cloud.fields)
    if not {"x", "y", "z"} <= set(fields):
        raise SourceError(f"{path}: PCD fields {fields} lack x, y, z")
    wanted = ["x", "y", "z"] + [f for f in ("intensity",) if f in fields]
    return np.asarray(cloud.numpy(wanted), dtype=np.float32)


def _short_reason(exc: Exception) -> str:
    """One line: a pydantic error as 'field: reason' (not its multi-line dump), else the first line."""
    errors = getattr(exc, "errors", None)
    if callable(errors):
        try:
            parts = [f"{'.'.join(str(p) for p in e['loc']) or 'header'}: {e['msg']}" for e in errors()[:2]]
            return "bad header field " + "; ".join(parts)
        except Exception:
            pass
    first = (str(exc).strip().splitlines() or [""])[0][:160]
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def write_pcd(path: str | os.PathLike, points: np.ndarray) -> None:
    """Write (N, 3) or (N, 4: x, y, z, intensity) float32 points as a binary PCD."""
    pypcd4 = require_extra("pypcd4", "pcd")
    pts = np.asarray(points, dtype=np.float32)
    cloud = pypcd4.PointCloud.from_xyzi_points(pts) if pts.shape[1] == 4 else pypcd4.PointCloud.from_xyz_points(pts)
    cloud.save(Path(path))


def _read_times(folder: Path, files: list[Path], times: Path | None) -> np.ndarray:
    path = times or next((folder / n for n in ("times.csv", "times.txt") if (folder / n).is_file()), None)
    if path is None:
        raise SourceError(f"{folder}: no times.csv (file,t) or times.txt beside the PCD files")
    if path.suffix == ".txt":
        t = read_number_column(path)
        if len(t) != len(files):
            raise SourceError(f"{path}: {len(t)} times for {len(files)} PCD files")
        return t
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or not {"file", "t"} <= set(rows[0]):
        raise SourceError(f"{path}: expected columns file,t")
    by_name = {}
    for k, r in enumerate(rows, 2):
        try:
            by_name[Path(r["file"] or "").name] = float(r["t"])
        except (TypeError, ValueError):
            raise SourceError(f"{path}: line {k}: time {r.get('t')!r} is not a number") from None
    missing = [f.name for f in files if f.name not in by_name]
    if missing:
        raise SourceError(f"{path}: no time for {missing[0]} ({len(missing)} PCD files without a time)")
    return np.array([by_name[f.name] for f in files])


class PcdFolder(Sequence):
    """One folder of PCD scans."""

    format = "pcd"
    truth_names = ("gt.csv", "imu.csv")

    def __init__(
        self,
        folder: str | os.PathLike,
        *,
        times: str | os.PathLike | None = None,
        gt: str | os.PathLike | None = None,
        truth: bool = True,
    ) -> None:
        """``truth=False``: scans only, no ground-truth CSV is looked for or read."""
        super().__init__()
        self.path = Path(folder)
        self.name = self.path.name
        self.truth = truth
        refuse_truth_options(truth, where=self.path, gt=(gt, None))
        self.files = sorted(self.path.glob("*.pcd"))
        if not self.files:
            raise SourceError(f"{self.path}: no .pcd files")
        stems = [f.stem for f in self.files]
        self.frame_numbers = np.array(
            [int(s) for s in stems] if all(s.isdigit() for s in stems) else range(len(stems)), dtype=np.int64
        )
        t = _read_times(self.path, self.files, Path(times) if times else None)
        self.times = check_times(t, where=f"{self.path} (times)", frames=self.frame_numbers)
        self.gt_path, self.stream = None, None
        if truth:
            self._load_truth(gt)

    def _load_truth(self, gt: str | os.PathLike | None) -> None:
        gt_path = (
            Path(gt) if gt else next((self.path / n for n in ("gt.csv", "imu.csv") if (self.path / n).is_file()), None)
        )
        if gt_path is None:
            raise SourceError(f"{self.path}: no ground truth: put gt.csv (t, speed, yaw_rate) here or pass gt=PATH")
        self.gt_path = gt_path
        self.stream = read_gt_csv(gt_path, source="csv")

    def frame_path(self, i: int) -> str:
        return str(self.files[i])

    def read_points(self, i: int) -> np.ndarray:
        return read_pcd(self.files[i])

    def key_options(self) -> dict:
        return {} if self.truth else {"labels": NO_TRUTH}  # labelled keys stay as they were

    def tags(self) -> dict:
        if not self.truth:
            return super().tags()
        return {**super().tags(), "label_source_file": str(self.gt_path)}


def open_pcd(path: str | os.PathLike, *, truth: bool = True, **opts) -> list[PcdFolder]:
    """A PCD folder, or a folder of PCD folders (one sequence each); ``truth=False``: scans only."""
    root = Path(path)
    refuse_truth_options(truth, where=root, gt=(opts.get("gt"), None))  # before any folder is searched
    if any(root.glob("*.pcd")):
        return [PcdFolder(root, truth=truth, **opts)]
    subs = sorted(d for d in root.iterdir() if d.is_dir() and any(d.glob("*.pcd"))) if root.is_dir() else []
    if not subs:
        raise SourceError(f"{root}: no .pcd files here or in its subfolders")
    return [PcdFolder(d, truth=truth, **opts) for d in subs]

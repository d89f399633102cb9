"""Read a single scan file of any supported kind (for commands that look at one scan)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lidarodom.io_utils import npy_reason
from lidarodom.sources.base import SourceError
from lidarodom.sources.kitti import read_kitti_bin

__all__ = ["PLAUSIBLE_RANGE_M", "check_scan_points", "read_scan"]


# A point farther than this is not a measurement (spinning LiDARs reach 100-300 m): a file
# whose points mostly lie beyond it, or are not finite, is not a scan (random bytes are).
PLAUSIBLE_RANGE_M = 1000.0


def read_scan(path: str | os.PathLike) -> np.ndarray:
    """One scan -> float (N, >=3). KITTI ``.bin`` (float32 x, y, z, reflectance) or ``.npy`` (N, >=3).

    A file with no points, or whose points are mostly non-finite or beyond
    :data:`PLAUSIBLE_RANGE_M` (garbage), is a SourceError naming it.
    """
    path = Path(path)
    if path.is_dir():
        raise SourceError(f"{path}: is a folder; give one scan file")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such scan file")
    suffix = path.suffix.lower()
    if suffix == ".bin":
        points = read_kitti_bin(path)
    elif suffix == ".npy":
        try:
            points = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise SourceError(f"{path}: not a readable .npy array ({npy_reason(exc)})") from None
        if points.ndim != 2 or points.shape[1] < 3 or points.dtype.kind not in "fiu":
            raise SourceError(
                f"{path}: expected a numeric array (N, >=3) of x, y, z, got {points.dtype} {points.shape}"
            )
        points = points.astype(np.float64) if points.dtype not in (np.float32, np.float64) else points
    elif suffix == ".pcd":
        from lidarodom.sources import pcd  # optional dependency (pypcd4)

        points = pcd.read_pcd(path)
    else:
        raise SourceError(f"{path}: unknown scan format {suffix!r}; expected .bin (KITTI), .npy or .pcd")
    check_scan_points(points, where=str(path))
    return points


def check_scan_points(points: np.ndarray, *, where: str) -> None:
    """SourceError when ``points`` hold nothing a LiDAR could have measured."""
    if len(points) == 0:
        raise SourceError(f"{where}: no points (an empty scan file)")
    with np.errstate(invalid="ignore", over="ignore"):  # NaN and huge values are what is counted here
        xyz = np.asarray(points[:, :3], dtype=np.float64)
        r = np.sqrt((xyz * xyz).sum(axis=1))
    plausible = np.isfinite(r) & (r <= PLAUSIBLE_RANGE_M)
    share = float(plausible.mean())
    if share < 0.5:
        raise SourceError(
            f"{where}: does not look like a LiDAR scan: {1 - share:.0%} of its {len(points):,} points are "
            f"non-finite or farther than {PLAUSIBLE_RANGE_M:g} m (a corrupt file, or not x, y, z in metres)"
        )

"""KITTI Velodyne scans (``.bin``: float32 x, y, z, reflectance, little-endian)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

__all__ = ["read_kitti_bin", "write_kitti_bin"]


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


def write_kitti_bin(path: str | os.PathLike, points: np.ndarray) -> None:
    """Write float32 (N, 4) points as a KITTI ``.bin`` (atomically: temp file, then rename)."""
    pts = np.ascontiguousarray(points, dtype="<f4")
    if pts.ndim != 2 or pts.shape[1] != 4:
        raise ValueError(f"{path}: expected points of shape (N, 4), got {pts.shape}")
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    pts.tofile(tmp)
    os.replace(tmp, path)

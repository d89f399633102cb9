"""Read a single scan file of any supported kind (for commands that look at one scan)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lidarodom.sources.kitti import read_kitti_bin

__all__ = ["read_scan"]


def read_scan(path: str | os.PathLike) -> np.ndarray:
    """One scan -> float (N, >=3). KITTI ``.bin`` (float32 x, y, z, reflectance) or ``.npy`` (N, >=3)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such scan file")
    suffix = path.suffix.lower()
    if suffix == ".bin":
        return read_kitti_bin(path)
    if suffix == ".npy":
        points = np.load(path, allow_pickle=False)
        if points.ndim != 2 or points.shape[1] < 3:
            raise ValueError(f"{path}: expected an array (N, >=3) of x, y, z, got shape {points.shape}")
        return points.astype(np.float64) if points.dtype not in (np.float32, np.float64) else points
    if suffix == ".pcd":
        from lidarodom.sources import pcd  # optional dependency (pypcd4)

        return pcd.read_pcd(path)
    raise ValueError(f"{path}: unknown scan format {suffix!r}; expected .bin (KITTI), .npy or .pcd")

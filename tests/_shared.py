"""Helpers shared by the tests (importable as ``_shared``: pyproject puts tests/ on the path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
KITTI_MINI = (REPO_ROOT / ".." / "shared" / "data" / "real" / "kitti_odom_mini").resolve()
KITTI_MINI_SEQUENCES = ("01", "02", "04", "05", "07", "09", "10")


def polar_points(az_deg, el_deg, r) -> np.ndarray:
    """Points (N, 3) float64 at azimuth/elevation [deg] and range [m] in the sensor frame."""
    az, el, r = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (az_deg, el_deg, r))
    az, el, r = np.broadcast_arrays(np.radians(az), np.radians(el), r)
    return np.stack([r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)], axis=1)

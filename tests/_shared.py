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


def street_of_posts(seed: int) -> np.ndarray:
    """A street of posts and walls on both sides: vertical lines of points (x forward, y left, z up)."""
    rng = np.random.default_rng(seed)
    n = 160
    x = rng.uniform(-60.0, 60.0, n)
    y = rng.choice([-1.0, 1.0], n) * rng.uniform(4.0, 25.0, n)
    z = np.linspace(-1.7, 4.0, 60)
    posts = np.stack(np.broadcast_arrays(x[:, None], y[:, None], z[None, :]), axis=-1).reshape(-1, 3)
    offsets = rng.normal(0.0, 0.15, (len(posts), 2))  # each post 30 cm thick
    posts[:, :2] += offsets
    return posts


def street_seen_after(points: np.ndarray, forward_m: float, yaw_rad: float) -> np.ndarray:
    """The points in the sensor frame after the sensor moved ``forward_m`` and turned ``yaw_rad``."""
    from lidarodom.geometry import transform_from_xy_yaw

    T = np.linalg.inv(transform_from_xy_yaw(forward_m, 0.0, yaw_rad))
    return points @ T[:3, :3].T + T[:3, 3]


# A street of planes (ground, facades at +-8 m, walls ahead and behind, a pillar with a corner)
STREET_PLANES = [  # (corner, u, v, extent along u, extent along v) [m]
    ((-20, -8, -1.7), (1, 0, 0), (0, 1, 0), 50, 16),  # ground
    ((-20, 8, -1.7), (1, 0, 0), (0, 0, 1), 50, 6),  # left facade
    ((-20, -8, -1.7), (1, 0, 0), (0, 0, 1), 50, 6),  # right facade
    ((30, -8, -1.7), (0, 1, 0), (0, 0, 1), 16, 6),  # wall ahead
    ((-20, -8, -1.7), (0, 1, 0), (0, 0, 1), 16, 6),  # wall behind
    ((10, 2, -1.7), (1, 0, 0), (0, 0, 1), 3, 4),  # a pillar's face along the street
    ((10, 2, -1.7), (0, 1, 0), (0, 0, 1), 2, 4),  # and across it: a corner
]


def planar_street(rng: np.random.Generator, n: int, planes=None) -> np.ndarray:
    """``n`` points (N, 3) drawn uniformly over ``planes`` (default :data:`STREET_PLANES`), by area."""
    planes = STREET_PLANES if planes is None else planes
    area = np.array([eu * ev for *_, eu, ev in planes], dtype=float)
    parts = []
    for (origin, u, v, eu, ev), count in zip(planes, rng.multinomial(n, area / area.sum())):
        a, b = rng.uniform(0, eu, count), rng.uniform(0, ev, count)
        parts.append(np.array(origin) + a[:, None] * np.array(u) + b[:, None] * np.array(v))
    return np.concatenate(parts)

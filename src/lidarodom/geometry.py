"""Rigid-body helpers on 4x4 homogeneous transforms (numpy in, numpy out).

Transforms are named ``T_<to>_<from>``: ``T_world_sensor @ p_sensor`` gives the
point in the world frame.  Angles are radians.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "as_transforms",
    "invert_transforms",
    "relative_transforms",
    "yaw_of",
    "transform_from_xy_yaw",
    "transform_points",
    "kitti_line_to_transform",
    "warp_planar",
]


def as_transforms(poses: np.ndarray, *, name: str = "poses") -> np.ndarray:
    """Check and return ``poses`` as float64 (N, 4, 4); a single (4, 4) becomes (1, 4, 4)."""
    arr = np.asarray(poses, dtype=np.float64)
    if arr.shape == (4, 4):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"{name}: expected shape (N, 4, 4) or (4, 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values")
    return arr


def invert_transforms(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4), using R^T rather than a general inverse."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def relative_transforms(T_world_i: np.ndarray) -> np.ndarray:
    """``T_{i}_{i+1} = inv(T_world_i) @ T_world_{i+1}`` for consecutive poses: (N, 4, 4) -> (N-1, 4, 4)."""
    T = as_transforms(T_world_i)
    return invert_transforms(T[:-1]) @ T[1:]


def yaw_of(T: np.ndarray) -> np.ndarray:
    """Rotation about z (radians, counter-clockwise positive) of transforms (..., 4, 4) or (..., 3, 3)."""
    T = np.asarray(T, dtype=np.float64)
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def transform_from_xy_yaw(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, z: np.ndarray | float = 0.0) -> np.ndarray:
    """Planar poses (N,) -> (N, 4, 4) with rotation ``yaw`` about z and translation (x, y, z)."""
    x, y, yaw = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(yaw, float))
    z = np.broadcast_to(np.asarray(z, float), x.shape)
    T = np.zeros(x.shape + (4, 4))
    c, s = np.cos(yaw), np.sin(yaw)
    T[..., 0, 0], T[..., 0, 1], T[..., 1, 0], T[..., 1, 1] = c, -s, s, c
    T[..., 2, 2] = T[..., 3, 3] = 1.0
    T[..., 0, 3], T[..., 1, 3], T[..., 2, 3] = x, y, z
    return T


def transform_points(T_to_from: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply one (4, 4) transform to points (N, >=3); extra columns are kept unchanged."""
    T = np.asarray(T_to_from, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"T_to_from: expected shape (4, 4), got {T.shape}")
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"points: expected shape (N, >=3), got {pts.shape}")
    out = pts.copy()
    out[:, :3] = pts[:, :3] @ T[:3, :3].T + T[:3, 3]
    return out


def kitti_line_to_transform(values: np.ndarray) -> np.ndarray:
    """12 row-major numbers of a KITTI 3x4 [R|t] -> (4, 4); also (N, 12) -> (N, 4, 4)."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape[-1] != 12:
        raise ValueError(f"a KITTI pose line has 12 numbers, got {v.shape[-1]}")
    T = np.zeros(v.shape[:-1] + (4, 4))
    T[..., :3, :4] = v.reshape(v.shape[:-1] + (3, 4))
    T[..., 3, 3] = 1.0
    return T


def warp_planar(points: np.ndarray, *, distance: float, yaw: float) -> np.ndarray:
    """Points (N, >=3) of scan t-1 seen from scan t after a planar move -> (N, 3) float64.

    The move is an arc of chord ``distance`` [m] that turns by ``yaw`` [rad] (positive: left),
    so the chord points at ``yaw / 2``: ``p_t = R_z(yaw)^T (p_{t-1} - chord)``.  Forward
    motion moves static points backwards (-x); a left turn turns them clockwise.
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"points must be (N, >=3), got shape {p.shape}")
    p = p[:, :3].astype(np.float64)
    c, sn = np.cos(yaw), np.sin(yaw)
    q0 = p[:, 0] - distance * np.cos(yaw / 2)
    q1 = p[:, 1] - distance * np.sin(yaw / 2)
    return np.stack([c * q0 + sn * q1, -sn * q0 + c * q1, p[:, 2]], axis=1)

"""Trajectories from speed and yaw rate, and how far they drift (numpy in, numpy out).

Dead reckoning integrates per-transition mean speed v and yaw rate w exactly,
as a circular arc over each interval (a straight segment when w is ~0).  The
same integration of the ground-truth labels gives the reference trajectory,
so the drift measured is the drift caused by the errors in v and w alone.
Drift follows the KITTI odometry benchmark: relative pose errors over
segments of 100 ... 800 m, as % of the distance (translation) and deg/100 m
(rotation).  :func:`in_pose_frame` puts a dead-reckoned trajectory into a
recording's own pose frame (KITTI: cam0's, through ``Tr``), so it can be compared
with the recording's poses without an alignment.
"""

from __future__ import annotations

import numpy as np

from lidarodom.geometry import invert_transforms, transform_from_xy_yaw, yaw_of

__all__ = [
    "DEFAULT_SEGMENTS_M",
    "dead_reckon",
    "endpoint_error",
    "in_pose_frame",
    "kitti_text",
    "path_lengths",
    "segment_drift",
    "tum_text",
]

DEFAULT_SEGMENTS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
_STRAIGHT_EPS = 1e-9  # rad/s below which an interval is integrated as a straight line


def _check_motion(speed, yaw_rate, dt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v, w, dt = (np.asarray(a, dtype=np.float64) for a in (speed, yaw_rate, dt))
    v, w, dt = np.broadcast_arrays(v, w, dt)
    if v.ndim != 1:
        raise ValueError(f"speed, yaw_rate and dt must be 1-D (one per transition), got shape {v.shape}")
    if np.any(dt <= 0) or not np.all(np.isfinite(dt)):
        raise ValueError("dt must be finite and positive for every transition")
    return v, w, dt


def dead_reckon(speed, yaw_rate, dt, *, x0: float = 0.0, y0: float = 0.0, yaw0: float = 0.0) -> np.ndarray:
    """Planar poses (N+1, 3) = (x, y, yaw) after each of N transitions, starting at (x0, y0, yaw0).

    Each interval is an arc of constant speed ``v`` [m/s] and yaw rate ``w``
    [rad/s] lasting ``dt`` [s]; constant v and w trace a circle of radius v/w.
    """
    v, w, dt = _check_motion(speed, yaw_rate, dt)
    yaw = yaw0 + np.concatenate([[0.0], np.cumsum(w * dt)])
    a, b = yaw[:-1], yaw[1:]
    turning = np.abs(w) > _STRAIGHT_EPS
    safe_w = np.where(turning, w, 1.0)
    dx = np.where(turning, v / safe_w * (np.sin(b) - np.sin(a)), v * dt * np.cos(a))
    dy = np.where(turning, -v / safe_w * (np.cos(b) - np.cos(a)), v * dt * np.sin(a))
    x = x0 + np.concatenate([[0.0], np.cumsum(dx)])
    y = y0 + np.concatenate([[0.0], np.cumsum(dy)])
    return np.stack([x, y, yaw], axis=1)


def path_lengths(xy_yaw: np.ndarray) -> np.ndarray:
    """Cumulative distance travelled along a trajectory (N,) [m], 0 at the start."""
    p = np.asarray(xy_yaw, dtype=np.float64)
    steps = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))
    return np.concatenate([[0.0], np.cumsum(steps)])


def segment_drift(
    true_xy_yaw: np.ndarray, est_xy_yaw: np.ndarray, *, lengths_m=DEFAULT_SEGMENTS_M, step: int = 10
) -> dict:
    """KITTI-style relative errors over segments of each length, from every ``step``-th frame.

    Returns ``{"segments": [{"length_m", "n", "translation_pct", "rotation_deg_per_100m"}...],
    "translation_pct", "rotation_deg_per_100m"}`` with the averages over all
    segments (NaN when the drive is shorter than the shortest segment).
    """
    gt, est = np.asarray(true_xy_yaw, float), np.asarray(est_xy_yaw, float)
    if gt.shape != est.shape or gt.ndim != 2 or gt.shape[1] != 3:
        raise ValueError(f"expected two trajectories (N, 3) of the same shape, got {gt.shape} and {est.shape}")
    T_gt = transform_from_xy_yaw(gt[:, 0], gt[:, 1], gt[:, 2])
    T_est = transform_from_xy_yaw(est[:, 0], est[:, 1], est[:, 2])
    dist = path_lengths(gt)
    rows, t_all, r_all = [], [], []
    for length in lengths_m:
        starts = np.arange(0, len(gt), step)
        ends = np.searchsorted(dist, dist[starts] + length)
        ok = ends < len(gt)
        s, e = starts[ok], ends[ok]
        if len(s) == 0:
            continue
        rel_gt = invert_transforms(T_gt[s]) @ T_gt[e]
        rel_est = invert_transforms(T_est[s]) @ T_est[e]
        err = invert_transforms(rel_est) @ rel_gt
        t_err = np.linalg.norm(err[:, :2, 3], axis=1) / length
        r_err = np.abs(yaw_of(err)) / length
        rows.append(
            {
                "length_m": float(length),
                "n": int(len(s)),
                "translation_pct": float(100 * t_err.mean()),
                "rotation_deg_per_100m": float(np.degrees(r_err.mean()) * 100),
            }
        )
        t_all.append(t_err)
        r_all.append(r_err)
    if not rows:
        return {"segments": [], "translation_pct": float("nan"), "rotation_deg_per_100m": float("nan")}
    return {
        "segments": rows,
        "translation_pct": float(100 * np.concatenate(t_all).mean()),
        "rotation_deg_per_100m": float(np.degrees(np.concatenate(r_all).mean()) * 100),
    }


def endpoint_error(true_xy_yaw: np.ndarray, est_xy_yaw: np.ndarray) -> dict:
    """Distance between the final positions [m], also as % of the distance travelled, and final heading error."""
    gt, est = np.asarray(true_xy_yaw, float), np.asarray(est_xy_yaw, float)
    err = float(np.hypot(*(est[-1, :2] - gt[-1, :2])))
    travelled = float(path_lengths(gt)[-1])
    heading = float(np.degrees(np.angle(np.exp(1j * (est[-1, 2] - gt[-1, 2])))))
    return {
        "endpoint_error_m": err,
        "distance_m": travelled,
        "endpoint_error_pct": 100 * err / travelled if travelled > 0 else float("nan"),
        "heading_error_deg": heading,
    }


def _check_poses(xy_yaw: np.ndarray) -> np.ndarray:
    p = np.asarray(xy_yaw, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"expected planar poses (N, 3) = (x, y, yaw), got shape {p.shape}")
    return p


def tum_text(times: np.ndarray, xy_yaw: np.ndarray) -> str:
    """A trajectory in the TUM RGB-D format: ``t x y z qx qy qz qw`` per pose (what ``evo_ape tum`` reads).

    Positions in metres, z = 0, the orientation a rotation about z by yaw; the frame is the
    vehicle's at the first pose (x forward, y left, z up).
    """
    p, t = _check_poses(xy_yaw), np.asarray(times, dtype=np.float64).reshape(-1)
    if len(t) != len(p):
        raise ValueError(f"{len(t)} times for {len(p)} poses")
    lines = [
        f"{stamp:.9f} {x:.9f} {y:.9f} 0 0 0 {np.sin(yaw / 2):.12f} {np.cos(yaw / 2):.12f}"
        for stamp, (x, y, yaw) in zip(t, p)
    ]
    return "\n".join(lines) + "\n"


def in_pose_frame(xy_yaw: np.ndarray, *, start_pose: np.ndarray, T_pose_sensor: np.ndarray) -> np.ndarray:
    """A planar sensor trajectory from its first pose (N, 3) as the recording's poses (N, 4, 4).

    ``start_pose`` is the recording's pose at the trajectory's first pose (KITTI: the row of
    ``poses/NN.txt`` of that frame, ``T_cam0(0)_cam0(i)``) and ``T_pose_sensor`` takes sensor
    coordinates into the pose's (KITTI: ``Tr`` = ``T_cam0_velo``).  Pose ``i`` is
    ``start_pose @ T_pose_sensor @ D_i @ inv(T_pose_sensor)``, ``D_i`` the planar pose: the
    inverse of ``T_lidar_i = inv(Tr) P_i Tr`` (docs/conventions.md), so the true motion gives
    the recording's poses back and the first pose is ``start_pose`` itself.
    """
    D = transform_from_xy_yaw(*_check_poses(xy_yaw).T)
    start, T = _check_transform(start_pose, "start_pose"), _check_transform(T_pose_sensor, "T_pose_sensor")
    # the general inverse, not R^T: a calibration printed to 7-12 digits is orthonormal only to ~1e-8,
    # and T @ inv(T) must be the identity for the first pose to be start_pose itself
    return start @ T @ D @ np.linalg.inv(T)


def _check_transform(T, name: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be a finite 4x4 transform, got shape {T.shape}")
    return T


def kitti_text(poses: np.ndarray) -> str:
    """A trajectory in the KITTI odometry format: the 3x4 pose matrix, row-major, per line (no times).

    ``poses``: planar (N, 3) = (x, y, yaw), written as the same poses as :func:`tum_text` in
    the vehicle frame; or pose matrices (N, 4, 4) (e.g. :func:`in_pose_frame`'s), written as
    they are.
    """
    p = np.asarray(poses, dtype=np.float64)
    T = p if p.ndim == 3 and p.shape[1:] == (4, 4) else transform_from_xy_yaw(*_check_poses(p).T)
    return "\n".join(" ".join(f"{v:.9e}" for v in pose[:3, :4].reshape(12)) for pose in T) + "\n"

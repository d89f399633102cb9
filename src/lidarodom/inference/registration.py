"""Scan-to-scan registration of planar motion: point-to-plane agreement of two consecutive scans.

Scan t-1, moved by the right planar motion (v dt, w dt), lies on the surfaces of scan t.
:func:`pair_geometry` voxel-downsamples both scans, matches random source points of scan
t-1 to local planes of scan t (k nearest neighbours, PCA) and refines (v, w) by robust 2-DOF
Gauss-Newton, re-matching at every iteration with a shrinking threshold.  It returns the
matches at the refined motion (a :class:`PairGeometry`) and that motion.  Two users:
``adapt`` takes the motion as a pseudo-label and the matches for its loss
(:mod:`lidarodom.adapt.geometric`); inference polishes the network's estimate with it
(:mod:`lidarodom.inference.register`), and :func:`pair_information` says how well the
surfaces pin each of the two motions.

Motion model (see :mod:`lidarodom.labels`): the pose of the sensor at t in the frame of
t-1 is ``D = [R_z(theta), d]`` with ``theta = w dt`` and
``d = v dt (cos(theta/2), sin(theta/2), 0)``, the chord of a constant-curvature arc, so
``|d| / dt`` is the speed label.  A static point ``p`` of frame t-1 reads
``R_z(theta)^T (p - d)`` in frame t.  Only these two degrees of freedom are fitted, and
ground normals (near +z) are orthogonal to both: the share of ground among the matches is
capped so that facades and walls, which make the forward motion observable, dominate.

The scans are taken as they come: a spinning sensor's sweep is not deskewed (the points
carry no time), so the refined motion lags a change of speed or yaw rate by about half a
sweep.  Needs scipy (``scipy.spatial.cKDTree``) and numba.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from lidarodom.geometry import warp_planar
from lidarodom.inference._registration_kernel import local_planes as _planes
from lidarodom.inference._registration_kernel import voxel_first as _voxel_first

__all__ = [
    "FINAL_DISTANCE_M",
    "MIN_INLIER_FRACTION",
    "MIN_MATCHES",
    "PairGeometry",
    "pair_geometry",
    "pair_information",
    "planar_motion",
    "warp_points",
]

log = logging.getLogger(__name__)

MIN_INLIER_FRACTION = 0.6  # converged pairs >= 0.76 (KITTI, sim); off by 0.6 m or 1 deg per scan: median < 0.5
MIN_MATCHES = 30  # fewer matches than this cannot pin two parameters robustly; inlier_fraction is then 0
# A neighbourhood is a plane when its covariance's eigenvalues l0 <= l1 <= l2 satisfy:
FLATNESS_MAX = 0.1  # l0 / l1 at most: thin across (rejects blobs: foliage, corners, mixed surfaces)
LINE_RATIO_MIN = 0.02  # l1 / l2 at least: wide enough (rejects a single scan ring, whose normal is any)
GROUND_NZ = 0.9  # |n_z| above this (within ~26 deg of vertical) counts as ground
MIN_RANGE_M = 2.0  # nearer returns are the vehicle itself or its mount and move with the sensor
MAX_RANGE_M = 80.0  # farther returns are too sparse for a local plane
FINAL_DISTANCE_M = 0.33  # m: threshold of the returned matches; the iterations shrink toward it
_HUBER_ABOVE_M = 0.5  # Gauss-Newton weights: Huber at wider matching thresholds, Geman-McClure below
_CANDIDATES_PER_POINT = 4  # random source points examined per returned match (KITTI has few walls)
_POOL_PER_POINT = 1.5  # planar candidates kept after the first matching, per sampled point
_SETTLED_M = 0.005  # a Huber stage that moves points by less than this (at _LEVER_M) ends them
_LEVER_M = 30.0  # a typical range: turns a yaw change into a displacement
_GN_STEPS = 2  # Gauss-Newton steps per correspondence set (the residual is near linear in s, theta)


def planar_motion(speed, yaw_rate, dt) -> np.ndarray:
    """Transforms (..., 4, 4) of frame t in frame t-1 for a planar constant-curvature motion.

    ``speed`` [m/s], ``yaw_rate`` [rad/s] and ``dt`` [s] broadcast together.  The
    translation is the arc's chord, so its length is ``speed * dt`` as in the labels.
    """
    v, w, t = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (speed, yaw_rate, dt)))
    s, theta = v * t, w * t
    T = np.zeros(v.shape + (4, 4))
    c, sn = np.cos(theta), np.sin(theta)
    T[..., 0, 0], T[..., 0, 1], T[..., 1, 0], T[..., 1, 1] = c, -sn, sn, c
    T[..., 2, 2] = T[..., 3, 3] = 1.0
    T[..., 0, 3] = s * np.cos(theta / 2)
    T[..., 1, 3] = s * np.sin(theta / 2)
    return T


def warp_points(points: np.ndarray, *, speed: float, yaw_rate: float, dt: float) -> np.ndarray:
    """Points (N, >=3) of scan t-1 expressed in the frame of scan t -> (N, 3) float64.

    Forward motion moves static points backwards (-x); a left turn (positive yaw rate)
    turns them clockwise.
    """
    p = _check_points(points, "points")
    return warp_planar(p, distance=float(speed) * float(dt), yaw=float(yaw_rate) * float(dt))


@dataclass(frozen=True)
class PairGeometry:
    """Fixed correspondences of one scan pair, the input of :func:`point_to_plane_loss`.

    ``points`` (M, 3) float32: source points of scan t-1 in its own frame; ``targets``
    (M, 3): the centroid of the local plane of scan t each one matched (frame t);
    ``normals`` (M, 3): that plane's unit normal; ``dt`` [s] between the scans.
    ``inlier_fraction``: at the refined motion, the share of the sampled source points that
    land on a plane of scan t (ground capped as for the matches) whose nearest point lies
    within :data:`FINAL_DISTANCE_M` (0 when fewer than :data:`MIN_MATCHES` do);
    ``rms_residual`` [m]: point-to-plane RMS at the motion the matches were found at.
    """

    points: np.ndarray
    targets: np.ndarray
    normals: np.ndarray
    dt: float
    inlier_fraction: float
    rms_residual: float

    @property
    def usable(self) -> bool:
        """Whether the pair has enough matches to be trusted (the caller drops the rest)."""
        return self.inlier_fraction >= MIN_INLIER_FRACTION and len(self.points) >= MIN_MATCHES


def pair_geometry(
    points_prev: np.ndarray,
    points_next: np.ndarray,
    *,
    speed: float,
    yaw_rate: float,
    dt: float,
    max_points: int = 1024,
    voxel_m: float = 0.3,
    max_distance_m: float = 2.0,
    normal_neighbours: int = 8,
    iterations: int = 5,
    ground_share: float = 0.2,
    seed: int = 0,
) -> tuple[PairGeometry, float, float]:
    """Match scan t-1 to the surfaces of scan t and refine (speed, yaw_rate) from there.

    ``points_prev``/``points_next`` (N, >=3) in their own sensor frames (extra columns such
    as intensity are ignored; non-finite rows dropped); ``speed``/``yaw_rate`` the initial
    motion [m/s, rad/s]; ``dt`` [s].  The matching threshold shrinks geometrically from
    ``max_distance_m`` (wide enough for a start at zero motion at 50 km/h) to
    :data:`FINAL_DISTANCE_M` over the ``iterations``; the returned matches are found at
    the refined motion, at most ``max_points`` of them and ground at most ``ground_share``.
    Returns ``(geometry, speed, yaw_rate)``.  A pair without enough matches is not an error: the
    motion is left at its start and ``inlier_fraction`` is below :data:`MIN_INLIER_FRACTION`.
    """
    _check_options(
        speed, yaw_rate, dt, max_points, voxel_m, max_distance_m, normal_neighbours, iterations, ground_share
    )
    from scipy.spatial import cKDTree

    source_cloud = _prepare_cloud(points_prev, "points_prev", voxel_m)
    target_cloud = _prepare_cloud(points_next, "points_next", voxel_m)
    if len(source_cloud) <= normal_neighbours or len(target_cloud) <= normal_neighbours:
        return _empty_geometry(dt), float(speed), float(yaw_rate)
    order = np.random.default_rng(seed).permutation(len(source_cloud))
    candidates = source_cloud[order[: _CANDIDATES_PER_POINT * max_points]]  # random order matters, see _balanced
    target = (target_cloud, cKDTree(target_cloud), normal_neighbours)
    thresholds = np.geomspace(max_distance_m, min(max_distance_m, FINAL_DISTANCE_M), iterations + 1)
    refined = _refine(
        candidates, target, float(speed) * dt, float(yaw_rate) * dt, thresholds[:-1], max_points, ground_share
    )
    if refined is None:
        return _empty_geometry(dt), float(speed), float(yaw_rate)
    s, theta = refined
    geometry = _final_geometry(candidates, target, s, theta, thresholds[-1], dt, max_points, ground_share)
    return geometry, s / dt, theta / dt


def _refine(candidates, target, s, theta, thresholds, max_points, ground_share) -> tuple[float, float] | None:
    """(s, theta) after a matching and Gauss-Newton per threshold; None when too few points match.

    Once a Huber stage moves the motion by less than :data:`_SETTLED_M` the remaining
    Huber stages are skipped (a good start needs one): only the Geman-McClure ones follow.
    """
    pool, settled = candidates, False
    for i, thr in enumerate(thresholds):
        huber = thr > _HUBER_ABOVE_M
        if huber and settled:
            continue
        ok, plane, targets, normals = _match(target, _warp(pool, s, theta), thr)
        if i == 0:
            # From here on only the points that landed on a plane of scan t, whatever their
            # distance: those far off at a wrong start are the ones that will correct it.
            keep = _balanced(plane, normals, int(_POOL_PER_POINT * max_points), ground_share)
            pool, ok, targets, normals = pool[keep], ok[keep], targets[keep], normals[keep]
        pick = _balanced(ok, normals, max_points, ground_share)
        if len(pick) < MIN_MATCHES:
            log.debug("pair_geometry: %d matches within %.2f m, the motion is left at its start", len(pick), thr)
            return None
        before = (s, theta)
        s, theta = _gauss_newton(pool[pick], targets[pick], normals[pick], s, theta, scale=thr / 3.0, huber=huber)
        settled = abs(s - before[0]) + _LEVER_M * abs(theta - before[1]) < _SETTLED_M
    return s, theta


def _final_geometry(candidates, target, s, theta, max_distance_m, dt, max_points, ground_share) -> PairGeometry:
    """All candidates matched again at the refined motion, so that the loss on these matches is least there.

    The inlier fraction counts, among the candidates that land on a plane of scan t (ground
    capped as for the matches), those within ``max_distance_m``: all at the final motion,
    so that it does not depend on where the refinement started.
    """
    ok, plane, targets, normals = _match(target, _warp(candidates, s, theta), max_distance_m)
    sampled = _balanced(plane, normals, int(_POOL_PER_POINT * max_points), ground_share)
    n_ok = int(ok[sampled].sum())
    pick = _balanced(ok, normals, max_points, ground_share)
    points, targets, normals = candidates[pick], targets[pick], normals[pick]
    r = _residuals(np, points, targets, normals, s, theta)
    return PairGeometry(
        points=points.astype(np.float32),
        targets=targets.astype(np.float32),
        normals=normals.astype(np.float32),
        dt=float(dt),
        inlier_fraction=n_ok / len(sampled) if n_ok >= MIN_MATCHES else 0.0,
        rms_residual=float(np.sqrt(np.mean(r**2))) if len(r) else float("nan"),
    )


def _balanced(ok: np.ndarray, normals: np.ndarray, max_points: int, ground_share: float) -> np.ndarray:
    """Indices of at most ``max_points`` matched points, ground (by its normal) at most ``ground_share``.

    Ground normals are orthogonal to both fitted motions: ground matches add cost and
    dilute the loss without constraining it, while facades, walls and poles do the work.
    The points come in random order, so the first of each kind are a fair sample.
    """
    if ground_share >= 1.0:  # no cap: the matches as they come
        return np.flatnonzero(ok)[:max_points]
    flat = np.abs(normals[:, 2]) > GROUND_NZ
    walls, flats = np.flatnonzero(ok & ~flat), np.flatnonzero(ok & flat)
    n_flat = min(len(flats), int(ground_share * max_points))
    n_wall = min(len(walls), max_points - n_flat)
    n_flat = min(n_flat, int(np.ceil(ground_share / (1.0 - ground_share) * n_wall)))  # scarce walls: keep the share
    return np.sort(np.concatenate([walls[:n_wall], flats[:n_flat]]))


def _check_points(points: np.ndarray, name: str) -> np.ndarray:
    """(N, >=3) points as a C-contiguous float array, columns kept (the kernels read the first three).

    Not sliced to xyz: a strided view would compile the kernels once more for its layout.
    """
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise ValueError(f"{name}: expected shape (N, 3) or (N, 4+), got {arr.shape}")
    if arr.dtype not in (np.float32, np.float64):
        arr = arr.astype(np.float64)
    return np.ascontiguousarray(arr)


def _prepare_cloud(points: np.ndarray, name: str, voxel_m: float) -> np.ndarray:
    """Finite points within range, the first of each occupied voxel, in scan order -> float64 (N', 3).

    One raw return per voxel, not an average across surfaces.  A compiled hash (not a
    numpy sort) because this ran twice per pair over 120k HDL-64E points.
    """
    arr = _check_points(points, name)
    keep = _voxel_first(arr, float(voxel_m), MIN_RANGE_M, MAX_RANGE_M)
    return arr[keep, :3].astype(np.float64)


def _check_options(speed, yaw_rate, dt, max_points, voxel_m, max_distance_m, k, iterations, ground_share) -> None:
    checks = [
        (np.isfinite(speed), f"speed must be finite, got {speed}"),
        (np.isfinite(yaw_rate), f"yaw_rate must be finite, got {yaw_rate}"),
        (np.isfinite(dt) and dt > 0, f"dt must be positive, got {dt}"),
        (np.isfinite(max_distance_m) and max_distance_m > 0, f"max_distance_m must be positive, got {max_distance_m}"),
        # 1 mm at least: the voxel keys of points up to MAX_RANGE_M away must fit an int64
        (np.isfinite(voxel_m) and voxel_m >= 1e-3, f"voxel_m must be at least 0.001 m, got {voxel_m}"),
        (max_points >= MIN_MATCHES, f"max_points must be at least {MIN_MATCHES}, got {max_points}"),
        (k >= 3, f"normal_neighbours must be at least 3 (a plane), got {k}"),
        (iterations >= 1, f"iterations must be at least 1, got {iterations}"),
        (0.0 <= ground_share <= 1.0, f"ground_share must lie in [0, 1], got {ground_share}"),
    ]
    for ok, message in checks:
        if not ok:
            raise ValueError(message)


def _match(target, warped: np.ndarray, max_distance_m: float):
    """Local plane of the target cloud at each warped point -> (ok, plane, centroids, normals).

    ``target`` is (cloud (N, 3), its KD-tree, neighbours per plane).  ``plane`` (M,): the
    k nearest target points form a plane (:data:`FLATNESS_MAX`, :data:`LINE_RATIO_MIN`);
    ``ok``: that, and the nearest lies within ``max_distance_m``.  The match is the
    neighbourhood's centroid rather than the nearest return: it averages k returns' noise.
    """
    cloud, tree, k = target
    dist, idx = tree.query(warped, k=k)
    m = len(warped)
    centroids, normals, plane = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, dtype=np.bool_)
    _planes(cloud, idx, FLATNESS_MAX, LINE_RATIO_MIN, centroids, normals, plane)
    return (dist[:, 0] <= max_distance_m) & plane, plane, centroids, normals


def _warped_xy(lib, p, s, theta):
    """x and y in frame t of points ``p`` (..., 3) of frame t-1, ``R_z(theta)^T (p - d)``; numpy or torch."""
    c, sn = lib.cos(theta), lib.sin(theta)
    q0 = p[..., 0] - s * lib.cos(theta / 2)
    q1 = p[..., 1] - s * lib.sin(theta / 2)
    return c * q0 + sn * q1, -sn * q0 + c * q1


def _warp(p: np.ndarray, s: float, theta: float) -> np.ndarray:
    x, y = _warped_xy(np, p, s, theta)
    return np.stack([x, y, p[:, 2]], axis=1)


def _residuals(lib, p, targets, normals, s, theta):
    """Signed point-to-plane distances of the warped ``p`` from their planes (numpy or torch)."""
    x, y = _warped_xy(lib, p, s, theta)
    dz = p[..., 2] - targets[..., 2]
    return normals[..., 0] * (x - targets[..., 0]) + normals[..., 1] * (y - targets[..., 1]) + normals[..., 2] * dz


def _gauss_newton(p, targets, normals, s: float, theta: float, *, scale: float, huber: bool) -> tuple[float, float]:
    """A few robustly weighted Gauss-Newton steps on (s = v dt, theta = w dt).

    Huber (``huber``) while the matching threshold is wide: its bounded but never vanishing
    pull lets a far start (zero motion) travel to the truth, where Geman-McClure would
    ignore the very points that disagree with the start.  Geman-McClure at the end: wrong
    matches (moving cars, a facade's far side) then get a vanishing weight.  Speed is a
    forward magnitude, so ``s`` is kept at or above zero.
    """
    for _ in range(_GN_STEPS):
        r = _residuals(np, p, targets, normals, s, theta)
        J = _jacobian(p, normals, s, theta)
        w = np.minimum(1.0, scale / np.maximum(np.abs(r), 1e-12)) if huber else _geman_mcclure(r, scale)
        H = J.T @ (w[:, None] * J)
        g = J.T @ (w * r)
        # A little damping keeps an unobservable direction (a corridor without walls ahead) at its start.
        H += np.eye(2) * (1e-6 * np.trace(H) + 1e-12)
        ds, dtheta = -np.linalg.solve(H, g)
        s, theta = max(s + ds, 0.0), theta + dtheta
    return float(s), float(theta)


def _jacobian(p: np.ndarray, normals: np.ndarray, s: float, theta: float) -> np.ndarray:
    """(M, 2) derivatives of the point-to-plane residuals in (s, theta) at that motion."""
    x, u = _warp(p, s, theta), theta / 2
    j_s = -(normals[:, 0] * np.cos(u) - normals[:, 1] * np.sin(u))
    j_t = normals[:, 0] * (x[:, 1] - s / 2 * np.sin(u)) - normals[:, 1] * (x[:, 0] + s / 2 * np.cos(u))
    return np.stack([j_s, j_t], axis=1)


def _geman_mcclure(r: np.ndarray, scale: float) -> np.ndarray:
    return (scale**2 / (scale**2 + r**2)) ** 2


def pair_information(geometry: PairGeometry, *, speed: float, yaw_rate: float) -> tuple[np.ndarray, float]:
    """How well ``geometry``'s matches pin the motion (speed [m/s], yaw_rate [rad/s]) they were found at.

    Returns ``(information, residual_m)``: the robustly weighted (Geman-McClure, as the last
    Gauss-Newton steps) 2x2 information matrix ``J^T W J`` in (s = v dt [m], theta = w dt [rad]),
    and the weighted RMS point-to-plane residual [m].  ``residual_m**2 * inv(information)`` is
    the covariance of (s, theta) were the residuals independent; they are not (neighbouring
    matches share a surface, and neither scan is deskewed), so a user scales it.  Entry [0, 0]
    is the forward information: near zero where no surface faces the direction of travel
    (open fields, where a registration locks near zero motion).  Fewer than
    :data:`MIN_MATCHES` matches give zeros and NaN.
    """
    if len(geometry.points) < MIN_MATCHES:
        return np.zeros((2, 2)), float("nan")
    p, targets, normals = (np.asarray(a, np.float64) for a in (geometry.points, geometry.targets, geometry.normals))
    s, theta = float(speed) * geometry.dt, float(yaw_rate) * geometry.dt
    r = _residuals(np, p, targets, normals, s, theta)
    J = _jacobian(p, normals, s, theta)
    w = _geman_mcclure(r, FINAL_DISTANCE_M / 3.0)
    residual = float(np.sqrt(np.sum(w * r**2) / max(float(np.sum(w)) - 2.0, 1.0)))
    return J.T @ (w[:, None] * J), residual


def _empty_geometry(dt: float) -> PairGeometry:
    empty = np.zeros((0, 3), dtype=np.float32)
    return PairGeometry(empty, empty, empty, float(dt), inlier_fraction=0.0, rms_residual=float("nan"))

"""Registration of the raw scans: the network's estimate polished where the surfaces pin the motion.

The network reads motion from the paper's 8 x 300 data image: a few rows of two lateral
sectors.  Where those sectors show little that moves (a field on one side, far returns) it
falls back to a prior and is confidently wrong (issue 29's suburban drive: read at 21-44 km/h
while the car did 38-49).  The full scans hold more: facades ahead, poles, parked cars.  So
after the network (and the coarse-to-fine refinement) each pair's scan t-1 is registered to
scan t by point-to-plane Gauss-Newton in (v, w) (:func:`~lidarodom.inference.registration.pair_geometry`),
started from the network's estimate, and the registered motion replaces the estimate when:

* enough of scan t-1 lands on planes of scan t (``min_inlier_fraction``);
* the surfaces pin the forward motion (``min_forward_information``: the robustly weighted
  sum of the matched normals' forward components squared).  Open fields and bare roads have
  too little, and a registration there locks near zero motion: the ground and the scan's own
  rings move with the sensor;
* it did not collapse toward zero (``collapse_ratio``): a registered speed far below the
  network's is that lock, seen where the forward information is just above the threshold;
* it stayed within ``max_move_m`` of its start, the first matching threshold: beyond it the
  matches were found outside the window it searched (a row of posts a step further on).

An accepted registration's sigma is its own covariance (residual^2 x information^-1) scaled by
``sigma_factor`` (matches are not independent) and floored, with half the change since the
previous pair added (scans are not deskewed: the registration lags a change); its quality is
the inlier fraction.  A refused one keeps the network's estimate; where the
refusal is for want of forward information, the speed sigma grows by the gap between the two
readings: the scene shows no motion evidence, and the network's own sigma does not know it.
The settings were chosen on simulated validation drives and kitti_odom_mini's training part
(docs/realtime.md, "Registration").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.inference.registration import pair_geometry, pair_information

__all__ = [
    "RegisterConfig",
    "Registration",
    "accepted_motion",
    "register_estimates",
    "register_pair",
    "warm_up_registration",
]


class RegisterConfig(BaseModel):
    """When a registration of the raw scans replaces the network's estimate, and its sigma."""

    model_config = ConfigDict(extra="forbid")

    enabled: bool = Field(True, description="register each pair's raw scans, started from the network's estimate")
    max_distance_m: float = Field(1.0, gt=0, description="first matching threshold [m]: how far the start may be off")
    min_inlier_fraction: float = Field(0.6, ge=0, le=1, description="share of scan t-1 that must land on scan t")
    min_forward_information: float = Field(
        30.0, ge=0, description="weighted sum of the matched normals' forward components squared, at least"
    )
    collapse_ratio: float = Field(
        0.6, ge=0, le=1, description="a registered speed under this share of the network's, less 1 m/s, is refused"
    )
    max_move_m: float = Field(
        1.0, gt=0, description="a registration that moved the start further [m a scan] left its basin: refused"
    )
    sigma_factor: tuple[float, float] = Field(
        (3.0, 2.0), description="on the registration's own covariance (speed, yaw rate): correlated matches"
    )
    sigma_floor: tuple[float, float] = Field(
        (0.05, 0.002), description="least sigma of a registered estimate (m/s, rad/s)"
    )
    change_share: float = Field(
        0.5, ge=0, description="share of the change since the previous pair added to the sigma: the sweep's lag"
    )
    max_points: int = Field(1024, ge=30, description="matches kept per pair")


@dataclass(frozen=True)
class Registration:
    """One pair's registration, accepted or not."""

    speed: float  # m/s, registered
    yaw_rate: float  # rad/s
    sigma: tuple[float, float]  # (m/s, rad/s) of the registered motion, sigma_factor applied
    forward_information: float
    inlier_fraction: float
    accepted: bool
    reason: str  # why refused ('' when accepted)


def register_pair(
    points_prev: np.ndarray,
    points_next: np.ndarray,
    *,
    speed: float,
    yaw_rate: float,
    dt: float,
    config: RegisterConfig,
) -> Registration:
    """Register scan t-1 ``points_prev`` (N, >=3) to scan t ``points_next``, started from the
    network's (``speed`` [m/s], ``yaw_rate`` [rad/s]); ``dt`` [s] the time between their stamps."""
    geometry, v, w = pair_geometry(
        points_prev,
        points_next,
        speed=max(float(speed), 0.0),
        yaw_rate=float(yaw_rate),
        dt=float(dt),
        max_distance_m=config.max_distance_m,
        max_points=config.max_points,
    )
    information, residual = pair_information(geometry, speed=v, yaw_rate=w)
    forward = float(information[0, 0])
    sigma = _sigma(information, residual, float(dt), config)
    reason = ""
    if geometry.inlier_fraction < config.min_inlier_fraction or not np.all(np.isfinite(sigma)):
        reason = "few matches"
    elif forward < config.min_forward_information:
        reason = "forward motion unobservable"
    elif v < config.collapse_ratio * float(speed) - 1.0:
        reason = "locked near zero motion"
    elif abs(v - float(speed)) * float(dt) > config.max_move_m:
        reason = "moved beyond its basin"
    return Registration(v, w, sigma, forward, geometry.inlier_fraction, accepted=not reason, reason=reason)


def _sigma(information: np.ndarray, residual: float, dt: float, config: RegisterConfig) -> tuple[float, float]:
    if not np.isfinite(residual) or np.linalg.det(information) <= 0:
        return float("nan"), float("nan")
    per_scan = np.sqrt(np.diag(np.linalg.inv(information))) * residual * np.asarray(config.sigma_factor)
    floor = np.asarray(config.sigma_floor, np.float64)
    return tuple(float(x) for x in np.maximum(per_scan / dt, floor))


def register_estimates(
    previous_points: list[np.ndarray],
    current_points: list[np.ndarray],
    plain: tuple[np.ndarray, np.ndarray | None, np.ndarray],
    dts: np.ndarray,
    config: RegisterConfig | None,
    previous: np.ndarray | None = None,
    *,
    periods: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, list[Registration]]:
    """The SI ``plain`` (estimates (B, 2), sigmas (B, 2) or None, qualities (B,)) of B pairs, each
    registered on its raw scans -> (estimates, sigmas, qualities, registrations), new arrays.

    ``dts`` (B,) [s]: the time between each pair's stamps (the registration measures a
    distance; it is a speed over the real time, not the nominal period).  ``periods`` (B,) [s]:
    the nominal period each estimate was read at (None: ``dts``); the registration starts from
    the network's distance, ``estimate * period``, over the real ``dt``.  ``previous`` (B, 2): the
    accepted registration of the pair before each (NaN or None: none, or it was refused); a
    registration of scans that are not deskewed lags a change by about half a sweep, so
    ``change_share`` of the change between the two registrations joins an accepted estimate's sigma.
    """
    estimate, sigma, quality = (None if a is None else np.array(a, np.float64) for a in plain)
    if config is None or not config.enabled:
        return estimate, sigma, quality, []
    if not (len(previous_points) == len(current_points) == len(estimate) == len(dts)):
        raise ValueError(
            f"{len(estimate)} estimates need as many scan pairs and dts, got {len(previous_points)}, "
            f"{len(current_points)} and {len(dts)}"
        )
    dts = np.asarray(dts, np.float64).reshape(-1)
    scale = np.ones(len(dts)) if periods is None else np.asarray(periods, np.float64).reshape(-1) / dts
    found = []
    for b, (prev, cur) in enumerate(zip(previous_points, current_points)):
        start = estimate[b] * scale[b]  # the network's motion per scan, over the real time between the stamps
        reg = register_pair(prev, cur, speed=start[0], yaw_rate=start[1], dt=dts[b], config=config)
        found.append(reg)
        if reg.accepted:
            estimate[b] = (reg.speed, reg.yaw_rate)
            quality[b] = max(float(np.nan_to_num(quality[b], nan=0.0)), reg.inlier_fraction)
            if sigma is not None:
                change = 0.0 if previous is None else np.nan_to_num(np.abs(np.subtract(estimate[b], previous[b])))
                sigma[b] = np.hypot(reg.sigma, config.change_share * change)
        elif reg.reason == "forward motion unobservable" and sigma is not None:
            sigma[b, 0] = np.hypot(sigma[b, 0], reg.speed - start[0])
    return estimate, sigma, quality, found


def accepted_motion(registration: Registration) -> np.ndarray | None:
    """(1, 2) the registered motion when it was accepted, else None: the ``previous`` of the next pair."""
    return np.array([[registration.speed, registration.yaw_rate]]) if registration.accepted else None


def warm_up_registration(config: RegisterConfig) -> None:
    """One registration of a small synthetic pair (two walls and the ground, 0.5 m apart): the
    first of a process compiles (or loads) the kernels and imports scipy, hundreds of ms."""
    rng = np.random.default_rng(0)
    n = 1500
    u, v = rng.uniform(-10.0, 10.0, n), rng.uniform(-1.5, 2.0, n)
    scene = np.concatenate(
        [
            np.stack([u, np.full(n, 6.0), v], 1),
            np.stack([np.full(n, 12.0), u, v], 1),
            np.stack([u, 0.5 * u, v * 0 - 1.7], 1),
        ]
    ).astype(np.float32)
    moved = scene - np.array([0.5, 0.0, 0.0], np.float32)
    register_pair(scene, moved, speed=5.0, yaw_rate=0.0, dt=0.1, config=config)

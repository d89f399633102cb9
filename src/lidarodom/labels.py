"""Ground-truth labels of a transition: mean speed and mean yaw rate over (t-1, t].

Two ways to get them, both pure numpy:

* from poses (:func:`motion_from_poses`): the relative motion between two
  consecutive scans, its translation length and yaw angle divided by the time
  between them;
* from sampled instrument streams (:func:`mean_over_intervals`): the exact
  time average of the linearly interpolated signal over each interval, as the
  paper's speedometer and gyro give (also OXTS ``vf``/``wu``, CAN bus).

Units are SI: m/s and rad/s.

The scan rate (:func:`to_reference_period`, :func:`from_reference_period`): two scans
``P`` seconds apart show the scene moved by ``v * P`` and turned by ``w * P``, and the
motion distortion within a sweep of a spinning LiDAR scales the same way (a sweep lasts
one period).  A network therefore reads the motion per scan, not per second: it is
trained on labels expressed at the reference period (:data:`REFERENCE_PERIOD_S`, 10 Hz,
the rate of every training drive before scan rates varied) and its estimates are brought
back to SI at each recording's own period.  At 10 Hz both conversions are the identity.
"""

from __future__ import annotations

import numpy as np

from lidarodom.geometry import as_transforms, invert_transforms, relative_transforms, yaw_of

__all__ = [
    "REFERENCE_PERIOD_S",
    "check_times",
    "from_reference_period",
    "mean_over_intervals",
    "mirror_labels",
    "motion_from_poses",
    "nominal_period",
    "set_rate_period",
    "to_reference_period",
]

REFERENCE_PERIOD_S = 0.1  # s: the scan period a network's outputs are expressed at (10 Hz)


def check_times(
    times: np.ndarray,
    *,
    where: str = "times",
    frames: np.ndarray | None = None,
    error: type[ValueError] = ValueError,
) -> np.ndarray:
    """Return ``times`` as float64 (N,), raising ``error`` unless finite and strictly increasing.

    The message names ``where`` and the frame (``frames[i]``, else the index): an
    out-of-order timestamp makes every label around it wrong, so it is an error, not a skip.
    """
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1:
        raise error(f"{where}: expected one timestamp per frame, got an array of shape {t.shape}")
    frames = np.arange(len(t)) if frames is None else np.asarray(frames)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise error(f"{where}: frame {int(frames[bad[0]])}: timestamp is not finite ({float(t[bad[0]])})")
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        k = int(bad[0])
        kind = "duplicate" if step[k] == 0 else "non-monotonic"
        raise error(
            f"{where}: frame {int(frames[k + 1])}: {kind} timestamp {float(t[k + 1])!r} s "
            f"after {float(t[k])!r} s at frame {int(frames[k])}"
        )
    return t


def motion_from_poses(
    poses: np.ndarray, times: np.ndarray, *, T_pose_sensor: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Mean speed [m/s] and yaw rate [rad/s] of the sensor between consecutive poses.

    ``poses`` (N, 4, 4) give frame i in a fixed world frame (``T_world_pose_i``);
    ``T_pose_sensor`` (4, 4) maps sensor coordinates into the frame the poses
    describe (KITTI odometry: ``Tr`` = T_cam0_velo; identity when omitted).
    The sensor's relative motion is ``D = inv(T_i) @ T_{i+1}`` with
    ``T_i = inv(Tr) @ P_i @ Tr`` and gives speed ``|D[:3, 3]| / dt`` and yaw rate
    ``atan2(D[1, 0], D[0, 0]) / dt``.  Returns two (N-1,) arrays.
    """
    P = as_transforms(poses)
    t = check_times(times)
    if t.shape[0] != P.shape[0]:
        raise ValueError(f"got {P.shape[0]} poses but {t.shape[0]} times")
    if T_pose_sensor is not None:
        Tr = as_transforms(T_pose_sensor, name="T_pose_sensor")[0]
        P = invert_transforms(Tr) @ P @ Tr
    D = relative_transforms(P)
    dt = np.diff(t)
    speed = np.linalg.norm(D[:, :3, 3], axis=1) / dt
    yaw_rate = yaw_of(D) / dt
    return speed, yaw_rate


def _cumulative_integral(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Integral of the piecewise-linear signal from t[0] to each t[k] (trapezoids are exact)."""
    areas = 0.5 * (v[1:] + v[:-1]) * np.diff(t)[(...,) + (None,) * (v.ndim - 1)]
    return np.concatenate([np.zeros((1,) + v.shape[1:]), np.cumsum(areas, axis=0)])


def _integral_at(t: np.ndarray, v: np.ndarray, F: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Integral from t[0] to each query time tq (inside [t[0], t[-1]])."""
    k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    h = tq - t[k]
    frac = (h / (t[k + 1] - t[k]))[(...,) + (None,) * (v.ndim - 1)]
    v_q = v[k] + (v[k + 1] - v[k]) * frac
    return F[k] + 0.5 * (v[k] + v_q) * h[(...,) + (None,) * (v.ndim - 1)]


def mean_over_intervals(t_samples: np.ndarray, values: np.ndarray, t_edges: np.ndarray) -> np.ndarray:
    """Exact mean of a linearly interpolated signal over consecutive intervals.

    ``t_samples`` (M,) strictly increasing sample times [s], ``values`` (M,) or
    (M, K) the samples, ``t_edges`` (E,) increasing interval edges [s].
    Returns (E-1,) or (E-1, K): ``(1 / (b - a)) * integral_a^b v(t) dt`` for
    each interval [a, b].  Edges outside the sampled span raise ValueError
    rather than extrapolate: a label must never be silently invented.
    """
    t = check_times(t_samples, where="t_samples")
    v = np.asarray(values, dtype=np.float64)
    e = check_times(t_edges, where="t_edges")
    if t.shape[0] < 2:
        raise ValueError("t_samples: at least two samples are needed to interpolate")
    if v.shape[0] != t.shape[0]:
        raise ValueError(f"values: expected {t.shape[0]} samples along axis 0, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(
            f"values: non-finite sample at index {int(np.flatnonzero(~np.isfinite(v).reshape(len(v), -1).all(1))[0])}"
        )
    if e[0] < t[0] or e[-1] > t[-1]:
        raise ValueError(
            f"t_edges span [{e[0]:.6f}, {e[-1]:.6f}] s leaves the sampled span [{t[0]:.6f}, {t[-1]:.6f}] s"
        )
    F = _cumulative_integral(t, v)
    G = _integral_at(t, v, F, e)
    return np.diff(G, axis=0) / np.diff(e)[(...,) + (None,) * (v.ndim - 1)]


def mirror_labels(labels: np.ndarray) -> np.ndarray:
    """Labels (..., 2) = (speed, yaw rate) of the mirrored world: (speed, -yaw rate)."""
    out = np.array(labels, dtype=np.float64 if np.asarray(labels).dtype == np.float64 else np.float32, copy=True)
    if out.shape[-1] != 2:
        raise ValueError(f"expected labels (..., 2) = (speed, yaw rate), got shape {out.shape}")
    out[..., 1] *= -1
    return out


def nominal_period(times: np.ndarray) -> float:
    """The scan period of a sequence [s]: its sensor's set rate, in whole Hz, from the median step
    between its scans (NaN for < 2 scans).

    The median, not each pair's step: logged stamps jitter by milliseconds around the sensor's
    steady rotation, and a lost scan is a gap, not a new rate.  Whole Hz: spinning LiDARs are set
    in whole revolutions per second (a VLP-16 at 300-1200 RPM in steps of 60, an HDL-64E at
    5-15 Hz, an Ouster at 10 or 20), so a sequence whose steps average 0.1039 s (KITTI's) is a
    10 Hz sensor whose stamps are late, not a 9.6 Hz one (docs/conventions.md, "Decisions").
    """
    t = np.asarray(times, np.float64).reshape(-1)
    steps = np.diff(t)
    steps = steps[np.isfinite(steps) & (steps > 0)]
    return set_rate_period(float(np.median(steps))) if len(steps) else float("nan")


def set_rate_period(step_s: float) -> float:
    """The period of the whole-Hz rate nearest to one scan every ``step_s`` seconds (as is below 1 Hz)."""
    hz = 1.0 / step_s
    return 1.0 / round(hz) if hz >= 1.0 else float(step_s)


def _period_ratio(period, reference: float, n: int) -> np.ndarray:
    p = np.asarray(period, np.float64).reshape(-1)
    if len(p) not in (1, n):
        raise ValueError(f"period: one value or one per label ({n}), got {len(p)}")
    if not (np.all(np.isfinite(p)) and np.all(p > 0)) or not reference > 0:
        raise ValueError(f"scan periods must be finite and positive, got {p[~(np.isfinite(p) & (p > 0))][:3]}")
    return (p / reference)[:, None]


def to_reference_period(labels: np.ndarray, period, *, reference: float = REFERENCE_PERIOD_S) -> np.ndarray:
    """Labels (N, 2) SI over scans ``period`` s apart -> the same motion per scan at the reference period.

    ``period``: a scalar or (N,) seconds.  Speed and yaw rate both scale by period / reference:
    the pair's displacement and rotation, read as if they took one reference period.
    """
    y = np.asarray(labels, np.float64)
    if y.ndim != 2 or y.shape[1] != 2:
        raise ValueError(f"expected labels (N, 2) = (speed, yaw rate), got shape {y.shape}")
    return y * _period_ratio(period, reference, len(y))


def from_reference_period(values: np.ndarray, period, *, reference: float = REFERENCE_PERIOD_S) -> np.ndarray:
    """The inverse of :func:`to_reference_period`: network outputs (N, 2) (or sigmas) -> SI at ``period``."""
    y = np.asarray(values, np.float64)
    if y.ndim != 2 or y.shape[1] != 2:
        raise ValueError(f"expected values (N, 2) = (speed, yaw rate), got shape {y.shape}")
    return y / _period_ratio(period, reference, len(y))

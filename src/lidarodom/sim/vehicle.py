"""The ego vehicle (and the other cars): a route planner and a speed profile.

The route is a random walk over the directed street network (no U-turns,
turns weighted up to make drives curve-rich).  The speed profile along the
path respects a per-street target speed (30-50 km/h in a town, up to
:data:`MAX_STREET_SPEED_KMH` on a road of its own), a lateral
acceleration limit and a yaw-rate limit in bends, stops at some stop lines
and behind traffic, and accelerates/brakes within limits (forward/backward
passes on v^2).  With ``DriveStyle.jerk_window_s`` the profile is then made
jerk-limited: the speed is averaged over that window in time (a box filter of
v(t), so the acceleration is continuous and |jerk| <= (max_accel + max_brake) /
window), standstills are lengthened by the window so they keep their dwell, and
bends whose limit the smoothing overshoots are slowed and the profile redone.  A
linear filter of v(t) is a filter of s(t): positions move by centimetres, never
accumulate, and a standstill stays exactly where it was.  The result is a
:class:`Trajectory` that can be sampled at any time: position, heading, speed and
yaw rate (= speed x curvature); on a road with grade also height and pitch.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numba
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from lidarodom.sim.path import PathGeometry, build_path
from lidarodom.sim.streets import StreetNetwork

__all__ = ["MAX_STREET_SPEED_KMH", "DriveStyle", "Trajectory", "plan_trajectory", "profile_path", "random_walk"]

log = logging.getLogger(__name__)

# Nothing else caps the speed (bends, lane changes and the road's length follow the drive);
# the dataset store refuses labels above 252 km/h (LabelLimits), so targets stay below that.
MAX_STREET_SPEED_KMH = 240.0


class DriveStyle(BaseModel):
    """How a vehicle drives."""

    model_config = ConfigDict(extra="forbid")

    street_speed_kmh: tuple[float, float] = (30.0, 50.0)
    max_lateral_accel: float = Field(3.0, gt=0, description="m/s^2 in bends")
    max_yaw_rate_degs: float = Field(29.0, gt=0)
    max_accel: float = Field(2.2, gt=0, description="m/s^2")
    max_brake: float = Field(2.8, gt=0, description="m/s^2 (deceleration)")
    stop_probability: float = Field(0.3, ge=0, le=1, description="per stop line")
    stop_dwell_s: tuple[float, float] = (2.0, 12.0)
    traffic_stops_per_km: float = Field(0.6, ge=0, description="stops behind a car ahead")
    traffic_dwell_s: tuple[float, float] = (2.0, 8.0)
    turn_weight: float = Field(2.5, gt=0, description="weight of a turn vs. 1 for straight on")
    start_dwell_s: float = Field(1.0, ge=0)
    jerk_window_s: float = Field(
        0.0, ge=0, description="0: acceleration steps; > 0: v(t) averaged over this window (jerk-limited)"
    )

    @field_validator("street_speed_kmh")
    @classmethod
    def _speed_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not 0 < v[0] <= v[1] <= MAX_STREET_SPEED_KMH:
            raise ValueError(f"street_speed_kmh {v}: need 0 < low <= high <= {MAX_STREET_SPEED_KMH:g} km/h")
        return v


@dataclass
class Trajectory:
    """A vehicle's motion: samples in arc length, with duplicate samples for standstills."""

    t: np.ndarray
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    kappa: np.ndarray
    traffic_stops: list[tuple[float, float, float]] = field(default_factory=list)  # (s, t0, t1)
    z: np.ndarray | None = None  # road height under the vehicle (None: flat ground at 0)
    pitch: np.ndarray | None = None  # vehicle pitch, right-handed about its y axis (uphill < 0)
    # sample indices 0..n-1, cached by sample() (made again if t changes length)
    _index: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def sample(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """State at times ``t``: x, y, yaw, speed, yaw_rate, s (linear between samples)."""
        t = np.asarray(t, float)
        if self._index is None or len(self._index) != len(self.t):
            self._index = np.arange(len(self.t), dtype=float)
        pos = np.interp(t, self.t, self._index)
        i0 = np.minimum(pos.astype(np.int64), len(self.t) - 2)
        f = pos - i0  # fraction of the time step
        # Constant acceleration within a step (that is how the steps were timed), so the
        # distance covered grows quadratically: this keeps poses and speeds consistent
        # even when pulling away from a standstill, where one step lasts half a second.
        v0, v1 = self.v[i0], self.v[i0 + 1]
        dt = self.t[i0 + 1] - self.t[i0]
        ds = self.s[i0 + 1] - self.s[i0]
        covered = f * dt * (v0 + 0.5 * (v1 - v0) * f)
        g = np.clip(np.where(ds > 1e-12, covered / np.maximum(ds, 1e-12), f), 0.0, 1.0)  # fraction of the step's arc

        def along(a):
            return a[i0] * (1 - g) + a[i0 + 1] * g

        v = v0 * (1 - f) + v1 * f
        kappa = along(self.kappa)
        out = {
            "x": along(self.x),
            "y": along(self.y),
            "yaw": along(self.yaw),
            "speed": v,
            "yaw_rate": v * kappa,
            "s": along(self.s),
        }
        if self.z is not None:
            out["z"] = along(self.z)
            out["pitch"] = along(self.pitch)
        return out

    def state_at_s(self, s: np.ndarray) -> dict[str, np.ndarray]:
        """Position and heading at arc lengths ``s`` (for cars that follow this path)."""
        s = np.clip(np.asarray(s, float), 0.0, self.length)
        return {
            "x": np.interp(s, self.s, self.x),
            "y": np.interp(s, self.s, self.y),
            "yaw": np.interp(s, self.s, self.yaw),
        }


def random_walk(
    net: StreetNetwork,
    start: int,
    length_m: float,
    rng: np.random.Generator,
    areas: tuple[str, ...] = ("A", "B", "L"),
    turn_weight: float = 2.5,
    previous: int = -1,
) -> list[int]:
    """Nodes of a random drive of about ``length_m`` metres, staying in ``areas``."""
    route, dist = [start], 0.0
    prev = previous
    while dist < length_m:
        here = route[-1]
        options = [m for m, _ in net.out[here] if net.node_area[m] in areas and m != prev]
        if not options:
            options = [m for m, _ in net.out[here] if net.node_area[m] in areas]
        if not options:
            raise ValueError(f"node {here} has no exit inside areas {areas}")
        weights = []
        u_in = net.xy[here] - net.xy[prev] if prev >= 0 else None
        for m in options:
            u_out = net.xy[m] - net.xy[here]
            straight = u_in is not None and (u_in @ u_out) / (np.linalg.norm(u_in) * np.linalg.norm(u_out)) > 0.8
            weights.append(1.0 if straight else turn_weight)
        w = np.array(weights) / sum(weights)
        nxt = int(options[int(rng.choice(len(options), p=w))])
        dist += float(np.linalg.norm(net.xy[nxt] - net.xy[here]))
        prev = here
        route.append(nxt)
    return route


@numba.njit(cache=True)
def _limit_accel(v_lim: np.ndarray, ds: np.ndarray, a_acc: float, a_brk: float) -> np.ndarray:
    """Largest profile under v_lim with |dv/dt| bounded (v dv/ds = a)."""
    v = v_lim.copy()
    for i in range(1, len(v)):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2.0 * a_acc * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2.0 * a_brk * ds[i]))
    return v


def _speed_limits(path: PathGeometry, style: DriveStyle, rng) -> np.ndarray:
    """Per-sample speed limit: street target speed and bend limits."""
    lo, hi = (v / 3.6 for v in style.street_speed_kmh)
    edges = np.r_[path.node_s, np.inf]
    targets = rng.uniform(lo, hi, len(edges))
    v_street = targets[np.clip(np.searchsorted(edges, path.s, side="right") - 1, 0, len(targets) - 1)]
    seg = np.clip(np.searchsorted(edges, path.s, side="right") - 1, 0, len(targets) - 1)
    # Each corner is taken a little differently (drivers vary), so peak yaw rates spread
    # below the limits instead of piling up at them.
    a_lat = style.max_lateral_accel * rng.uniform(0.75, 1.0, len(edges))[seg]
    w_max = np.radians(style.max_yaw_rate_degs) * rng.uniform(0.8, 1.0, len(edges))[seg]
    k = np.maximum(np.abs(path.kappa), 1e-6)
    v_bend = np.minimum(np.sqrt(a_lat / k), w_max / k)
    return np.minimum(v_street, v_bend)


def _choose_stops(path: PathGeometry, style: DriveStyle, rng):
    """Indices of samples where the car stands still, their dwell times and which are traffic stops."""
    ds = path.s[1] - path.s[0]
    idx, dwell, traffic = [0], [style.start_dwell_s], [False]
    for s in path.stop_s:
        if rng.random() < style.stop_probability:
            idx.append(int(s / ds))
            dwell.append(rng.uniform(*style.stop_dwell_s))
            traffic.append(False)
    n_traffic = rng.poisson(style.traffic_stops_per_km * path.s[-1] / 1000.0)
    for s in rng.uniform(30.0, max(path.s[-1] - 30.0, 31.0), n_traffic):
        i = int(s / ds)
        if np.max(np.abs(path.kappa[max(i - 80, 0) : i + 80])) < 0.01:  # on a straight only
            idx.append(i)
            dwell.append(rng.uniform(*style.traffic_dwell_s))
            traffic.append(True)
    order = np.argsort(idx, kind="stable")
    stops, first = np.unique(np.minimum(np.array(idx)[order], len(path.s) - 1), return_index=True)
    return stops, np.array(dwell)[order][first], np.array(traffic)[order][first]


def plan_trajectory(net: StreetNetwork, route: list[int], style: DriveStyle, rng: np.random.Generator) -> Trajectory:
    """Path geometry + speed profile + timing for driving ``route``."""
    return profile_path(build_path(net, route, rng), style, rng)


def profile_path(
    path: PathGeometry,
    style: DriveStyle,
    rng: np.random.Generator,
    z: np.ndarray | None = None,
    pitch: np.ndarray | None = None,
) -> Trajectory:
    """Speed profile and timing along ``path`` (its ``s``: the distance driven, 3D on a grade).

    ``path.kappa`` is the yaw angle per metre about the vehicle's up axis; ``z`` and
    ``pitch`` (per path sample) give a road with grade.
    """
    v_lim = _speed_limits(path, style, rng)
    stop_idx, dwell, is_traffic = _choose_stops(path, style, rng)
    if style.jerk_window_s > 0:
        return _jerk_limited(
            path, style, v_lim=v_lim, stop_idx=stop_idx, dwell=dwell, is_traffic=is_traffic, z=z, pitch=pitch
        )
    v_lim[stop_idx] = 0.0
    ds = np.diff(path.s)
    v = _limit_accel(v_lim, ds, style.max_accel, style.max_brake)
    v_sum = v[:-1] + v[1:]
    dt = 2.0 * ds / np.maximum(v_sum, 1e-9)
    t = np.r_[0.0, np.cumsum(dt)]
    # Standstills: every stop sample appears twice, the second copy after the dwell.
    reps = np.ones(len(v), dtype=np.int64)
    reps[stop_idx] = 2
    shift = np.zeros(len(v))
    shift[stop_idx] = dwell
    t_shift = np.cumsum(shift)
    t_before = t + t_shift - shift  # time of arrival at each sample
    t_rep = np.repeat(t_before, reps)
    second = np.cumsum(reps) - 1
    t_rep[second[stop_idx]] = (t + t_shift)[stop_idx]
    traffic = [
        (float(path.s[i]), float(t_before[i]), float((t + t_shift)[i])) for i, flag in zip(stop_idx, is_traffic) if flag
    ]
    log.debug("planned %.0f m in %.0f s", path.s[-1], t_rep[-1])
    return Trajectory(
        t=t_rep,
        s=np.repeat(path.s, reps),
        x=np.repeat(path.x, reps),
        y=np.repeat(path.y, reps),
        yaw=np.repeat(path.yaw, reps),
        v=np.repeat(v, reps),
        kappa=np.repeat(path.kappa, reps),
        traffic_stops=traffic,
        z=None if z is None else np.repeat(z, reps),
        pitch=None if pitch is None else np.repeat(pitch, reps),
    )


_JERK_DT = 0.02  # time grid of a jerk-limited profile [s]


def _timed(path: PathGeometry, v_lim: np.ndarray, stop_idx, dwell, style: DriveStyle):
    """(t, v) samples of the acceleration-limited profile, standstills as repeated samples."""
    lim = v_lim.copy()
    lim[stop_idx] = 0.0
    v = _limit_accel(lim, np.diff(path.s), style.max_accel, style.max_brake)
    dt = 2.0 * np.diff(path.s) / np.maximum(v[:-1] + v[1:], 1e-9)
    t = np.r_[0.0, np.cumsum(dt)]
    shift = np.zeros(len(v))
    shift[stop_idx] = dwell
    t_after = t + np.cumsum(shift)
    t_before = t_after - shift
    order = np.argsort(np.r_[np.arange(len(v)), stop_idx + 0.5], kind="stable")
    return np.r_[t_before, t_after[stop_idx]][order], np.r_[v, np.zeros(len(stop_idx))][order]


@numba.njit(cache=True)
def _spread_minima(v: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """out[i] = min of v[j] over the j with |i - j| <= reach[j]: each limit holds ``reach`` samples early and late."""
    out = v.copy()
    n = len(v)
    for j in range(n):
        for i in range(max(j - reach[j], 0), min(j + reach[j] + 1, n)):
            if v[j] < out[i]:
                out[i] = v[j]
    return out


def _jerk_limited(path, style: DriveStyle, *, v_lim, stop_idx, dwell, is_traffic, z, pitch) -> Trajectory:
    """A jerk-limited profile on a uniform time grid (see the module docstring)."""
    window = style.jerk_window_s
    n_box = max(int(round(window / _JERK_DT)) | 1, 3)
    kernel = np.full(n_box, 1.0 / n_box)
    dwell = np.asarray(dwell, float) + window  # the average eats half a window at either end of a stop
    # A bend's limit holds for half a window before and after it (as far as the car goes at that
    # speed), so that averaging over the window does not lift the speed at its apex.
    ds = max(float(path.s[1] - path.s[0]), 1e-3)
    work = _spread_minima(v_lim, np.ceil(v_lim * window / 2 / ds).astype(np.int64))
    for _attempt in range(4):
        t_s, v_s = _timed(path, work, stop_idx, dwell, style)
        t = np.arange(0.0, t_s[-1] + _JERK_DT / 2, _JERK_DT)
        v = np.interp(t, t_s, v_s)
        half = n_box // 2
        v = np.convolve(np.pad(v, half, mode="edge"), kernel, "valid")
        s = np.r_[0.0, np.cumsum(0.5 * (v[:-1] + v[1:]) * _JERK_DT)]
        s = np.minimum(s, path.s[-1])
        limit = np.interp(s, path.s, v_lim)
        over = v > limit * 1.01 + 0.05
        if not over.any():
            break
        idx = np.clip(np.searchsorted(path.s, s[over]), 0, len(path.s) - 1)
        ratio = np.maximum(limit[over] / np.maximum(v[over], 1e-6), 0.5)
        for i, r in zip(idx, ratio):  # slow the bend a little before and after, too
            lo, hi = max(i - 8, 0), i + 9
            work[lo:hi] = np.minimum(work[lo:hi], r * work[i])
    traffic = []
    standing = v < 1e-9
    for i, flag in zip(stop_idx, is_traffic):
        if flag:
            here = standing & (np.abs(s - path.s[i]) < 0.5)
            if here.any():
                traffic.append((float(s[here][0]), float(t[here][0]), float(t[here][-1])))

    def at(a):
        return np.interp(s, path.s, a)

    return Trajectory(
        t=t,
        s=s,
        x=at(path.x),
        y=at(path.y),
        yaw=at(path.yaw),
        v=v,
        kappa=at(path.kappa),
        traffic_stops=traffic,
        z=None if z is None else at(z),
        pitch=None if pitch is None else at(pitch),
    )

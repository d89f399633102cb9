"""A causal Kalman filter over the network's estimates: smoother speed and yaw rate, no added latency.

Each scan's estimate is a measurement of the mean speed and yaw rate over its transition,
with the network's own sigma as its standard deviation.  Per signal, the state is the
value and its rate of change (a constant-rate model driven by white noise of power
spectral density ``q``): the filter trusts a new estimate more when its sigma is small or
when the signal is changing fast.  It only looks back, so the filtered value at scan t
is available at scan t, as on the vehicle (docs/evaluation.md, "The filtered estimate").

The process noise defaults were fitted on a simulated town no model was trained or
tested on (BENCHMARKS.md, "The causal filter"); a gap longer than ``max_gap_s`` (or time
running backwards) restarts the filter from the next estimate.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

__all__ = ["FilterConfig", "MotionFilter", "filter_drives", "filter_estimates", "per_drive"]


class FilterConfig(BaseModel):
    """Process noise of the two constant-rate models (SI) and when to restart."""

    model_config = ConfigDict(extra="forbid")

    speed_psd: float = Field(2.3, gt=0, description="(m/s^2)^2/s: how fast the acceleration may wander")
    yaw_rate_psd: float = Field(3.0, gt=0, description="(rad/s^2)^2/s: how fast the yaw acceleration may wander")
    max_gap_s: float = Field(0.5, gt=0, description="a longer gap between estimates restarts the filter")
    initial_rate_std: tuple[float, float] = Field(
        (3.0, 1.0), description="prior std of the acceleration (m/s^2) and yaw acceleration (rad/s^2) at a (re)start"
    )


class MotionFilter:
    """Streaming form: :meth:`update` with each estimate in time order; :meth:`reset` at a new drive."""

    def __init__(self, config: FilterConfig | None = None) -> None:
        self.config = config or FilterConfig()
        self._psd = np.array([self.config.speed_psd, self.config.yaw_rate_psd])
        self.reset()

    def reset(self) -> None:
        self._x: np.ndarray | None = None  # (2 signals, [value, rate])
        self._p: np.ndarray | None = None  # (2 signals, 2, 2) covariances
        self._t: float | None = None

    def update(self, t: float, estimate, sigma) -> tuple[np.ndarray, np.ndarray]:
        """Filtered (speed, yaw rate) and their filter sigmas at time ``t`` [s] (SI, shape (2,) each).

        ``estimate``: (speed, yaw rate); ``sigma``: their standard deviations (> 0).  A
        non-finite estimate or sigma is not used: the filter predicts through it.
        """
        z, s = np.asarray(estimate, np.float64).reshape(2), np.asarray(sigma, np.float64).reshape(2)
        usable = np.isfinite(z) & np.isfinite(s) & (s > 0)
        gap = None if self._t is None else t - self._t
        if self._x is None or gap is None or not 0 < gap <= self.config.max_gap_s:
            if not usable.all():
                self.reset()
                return np.full(2, np.nan), np.full(2, np.nan)
            self._start(t, z, s)
        else:
            self._predict(gap)
            self._t = t
            for k in np.flatnonzero(usable):
                self._correct(k, z[k], s[k] ** 2)
        return self._x[:, 0].copy(), np.sqrt(self._p[:, 0, 0])

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Copies of the state (2 signals, [value, rate]) and its covariances (2 signals, 2, 2); None
        before a start (what a smoother carries back)."""
        return None if self._x is None else (self._x.copy(), self._p.copy())

    @property
    def rates(self) -> np.ndarray:
        """The rates of change in the state (m/s^2 and rad/s^2), shape (2,); NaN before a start."""
        return np.full(2, np.nan) if self._x is None else self._x[:, 1].copy()

    def _start(self, t: float, z: np.ndarray, s: np.ndarray) -> None:
        self._t = t
        self._x = np.stack([z, np.zeros(2)], axis=1)
        rate_var = np.square(np.asarray(self.config.initial_rate_std, np.float64))
        self._p = np.zeros((2, 2, 2))
        self._p[:, 0, 0], self._p[:, 1, 1] = s**2, rate_var

    def _predict(self, dt: float) -> None:
        f = np.array([[1.0, dt], [0.0, 1.0]])
        q = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])  # white noise on the rate, integrated
        self._x = self._x @ f.T
        self._p = f @ self._p @ f.T + self._psd[:, None, None] * q

    def _correct(self, k: int, z: float, r: float) -> None:
        p = self._p[k]
        gain = p[:, 0] / (p[0, 0] + r)  # (2,)
        self._x[k] = self._x[k] + gain * (z - self._x[k, 0])
        self._p[k] = p - np.outer(gain, p[0])


def filter_estimates(
    t: np.ndarray, estimates: np.ndarray, sigmas: np.ndarray, *, config: FilterConfig | None = None
) -> np.ndarray:
    """(N, 2) filtered (speed, yaw rate) of one drive's estimates at times ``t`` (N,), in order.

    ``estimates`` and ``sigmas``: (N, 2) SI, the network's.  Causal: row i depends on
    rows 0..i only.  Rows before the first usable estimate (and after a restart with an
    unusable one) are NaN.
    """
    t = np.asarray(t, np.float64)
    estimates, sigmas = np.asarray(estimates, np.float64), np.asarray(sigmas, np.float64)
    if t.ndim != 1 or estimates.shape != (len(t), 2) or sigmas.shape != estimates.shape:
        raise ValueError(
            f"need t (N,), estimates (N, 2) and sigmas (N, 2); got {t.shape}, {estimates.shape}, {sigmas.shape}"
        )
    motion_filter = MotionFilter(config)
    out = np.empty_like(estimates)
    for i in range(len(t)):
        out[i] = motion_filter.update(float(t[i]), estimates[i], sigmas[i])[0]
    return out


def filter_drives(
    drives: np.ndarray, t: np.ndarray, estimates: np.ndarray, sigmas: np.ndarray, *, config: FilterConfig | None = None
) -> np.ndarray:
    """:func:`filter_estimates` of rows from several drives: each drive (its name in ``drives``, (N,))
    filtered on its own, its rows in the order given."""
    return per_drive(filter_estimates, drives, t, estimates, sigmas, config=config)


def per_drive(one_drive, drives: np.ndarray, t: np.ndarray, estimates: np.ndarray, sigmas: np.ndarray, *, config):
    """``one_drive(t, estimates, sigmas, config=config)`` over each drive's rows (named in ``drives``,
    (N,)) on its own, the rows of each in the order given; the (N, 2) results in the rows' places."""
    drives = np.asarray(drives)
    estimates = np.asarray(estimates, np.float64)
    out = np.empty_like(estimates)
    for name in dict.fromkeys(drives.tolist()):
        rows = np.flatnonzero(drives == name)
        out[rows] = one_drive(np.asarray(t)[rows], estimates[rows], np.asarray(sigmas)[rows], config=config)
    return out

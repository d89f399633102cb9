"""An offline smoother over the network's estimates: each scan's value from the scans before and after it.

The causal filter (:mod:`lidarodom.inference.motion_filter`) only looks back, so it can
neither average a scan's estimate with the next one nor undo the estimates' lag: two
scans show the motion between the middles of their sweeps, half a sweep before the
label's interval ends (docs/evaluation.md, "Lag").  Offline, with the whole drive at
hand, a Rauch-Tung-Striebel smoother over the same constant-rate model does both: the
forward pass is the causal filter, the backward pass carries later estimates back, and
each value is then read ``lead_periods`` of a scan period after its stamp, where the
smoothed rate of change makes that step well defined (extrapolating the causal filter's
rate forward was measured to be worse at every lead: BENCHMARKS.md).

Its defaults were fitted on the simulated town the bundled model was chosen on, never on
a test drive (BENCHMARKS.md, "The offline smoother").  For recordings and live use the
causal filter stays the one that describes what a vehicle has at each scan.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from lidarodom.inference.motion_filter import FilterConfig, MotionFilter, per_drive

__all__ = ["FixedLagSmoother", "SmootherConfig", "smooth_drives", "smooth_estimates"]

# The scan period of a row is the median of the (up to) this many latest steps of its segment up to
# it: a lost scan or jitter does not move it, and the streaming form knows the same steps in time.
PERIOD_WINDOW = 20
MAX_LAG_SCANS = 20  # a fixed lag costs O(lag) per scan on the live path


class SmootherConfig(BaseModel):
    """Process noise of the two constant-rate models (SI), the estimates' lag, and when to restart."""

    model_config = ConfigDict(extra="forbid")

    speed_psd: float = Field(2.3, gt=0, description="(m/s^2)^2/s: how fast the acceleration may wander")
    yaw_rate_psd: float = Field(1.5, gt=0, description="(rad/s^2)^2/s: how fast the yaw acceleration may wander")
    lead_periods: float = Field(
        0.3,
        ge=0,
        le=1,
        description="the estimates trail their labels by this fraction of the scan period (about half a sweep for "
        "scans stamped at the sweep's end; 0 for scans stamped mid-sweep); each smoothed value is read that much later",
    )
    max_gap_s: float = Field(0.5, gt=0, description="a longer gap between estimates starts a new segment")
    max_lag_scans: int | None = Field(
        None,
        ge=1,
        le=MAX_LAG_SCANS,
        description="each value uses at most this many later scans (what a smoother that may wait that many scans "
        "has: a fixed-lag smoother); None: the whole segment",
    )
    initial_rate_std: tuple[float, float] = Field(
        (3.0, 1.0),
        description="prior std of the acceleration (m/s^2) and yaw acceleration (rad/s^2) at a segment start",
    )

    @field_validator("initial_rate_std")
    @classmethod
    def _moderate_prior(cls, value: tuple[float, float]) -> tuple[float, float]:
        # a prior much wider than any vehicle's acceleration only loses precision (a singular covariance)
        if not all(np.isfinite(v) and 0 < v <= 1e3 for v in value):
            raise ValueError(f"initial_rate_std must be finite, > 0 and <= 1e3 (SI), got {value}")
        return value


def _transition(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The constant-rate model over ``dt``: F (2, 2) and Q per unit PSD (2, 2), as in the causal filter."""
    return np.array([[1.0, dt], [0.0, 1.0]]), np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])


def _predict(x: np.ndarray, p: np.ndarray, dt: float, psd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State (2 signals, 2) and covariances (2 signals, 2, 2) carried ``dt`` ahead."""
    f, q = _transition(dt)
    return x @ f.T, f @ p @ f.T + psd[:, None, None] * q


def _filter_config(c: SmootherConfig) -> FilterConfig:
    """The causal filter that is the smoother's forward pass: the same process noise and restarts."""
    return FilterConfig(
        speed_psd=c.speed_psd, yaw_rate_psd=c.yaw_rate_psd, max_gap_s=c.max_gap_s, initial_rate_std=c.initial_rate_std
    )


def _forward(t, z, s, config: SmootherConfig):
    """The causal filter over one segment (row 0 usable, no gap): its states x (n, 2 signals, 2) and
    covariances p (n, 2 signals, 2, 2) after each row."""
    motion_filter = MotionFilter(_filter_config(config))
    states = []
    for ti, zi, si in zip(t, z, s):
        motion_filter.update(float(ti), zi, si)
        states.append(motion_filter.state)
    return np.stack([x for x, _ in states]), np.stack([p for _, p in states])


def _predictions(t, x, p, psd) -> tuple[np.ndarray, np.ndarray]:
    """Each row's state and covariance predicted from the row before (row 0: its own), for the backward pass."""
    x_pred, p_pred = x.copy(), p.copy()
    for j in range(1, len(t)):
        x_pred[j], p_pred[j] = _predict(x[j - 1], p[j - 1], t[j] - t[j - 1], psd)
    return x_pred, p_pred


def _backward(t, x, p, x_pred, p_pred) -> np.ndarray:
    """Rauch-Tung-Striebel pass: the smoothed states (n, 2 signals, 2)."""
    smoothed = x.copy()
    for i in range(len(t) - 2, -1, -1):
        f, _ = _transition(t[i + 1] - t[i])
        # the smoother gain P_f F^T P_pred^-1, as a solve: P_pred is symmetric
        gain = np.linalg.solve(p_pred[i + 1], f @ p[i]).transpose(0, 2, 1)  # (2 signals, 2, 2)
        smoothed[i] = x[i] + np.einsum("kab,kb->ka", gain, smoothed[i + 1] - x_pred[i + 1])
    return smoothed


def _backward_fixed_lag(t, x, p, x_pred, p_pred, lag: int | None) -> np.ndarray:
    """:func:`_backward` over the whole segment (``lag`` None), or each row's state smoothed with only
    the ``lag`` rows after it, as a fixed-lag smoother would have it ``lag`` scans later."""
    if lag is None:
        return _backward(t, x, p, x_pred, p_pred)
    out = np.empty_like(x)
    for i in range(len(t)):
        window = slice(i, min(i + lag, len(t) - 1) + 1)
        out[i] = _backward(t[window], x[window], p[window], x_pred[window], p_pred[window])[0]
    return out


def _periods(t: np.ndarray) -> np.ndarray:
    """Each row's scan period (s) in a segment: the median of the up to PERIOD_WINDOW steps into
    rows 1..i (row 0: the step into row 1; 0 for a segment of one row)."""
    steps = np.diff(t)
    if steps.size == 0:
        return np.zeros(len(t))
    return np.array(
        [np.median(steps[max(0, last - PERIOD_WINDOW) : last]) for last in np.maximum(np.arange(len(t)), 1)]
    )


def _segments(t: np.ndarray, max_gap_s: float) -> list[np.ndarray]:
    """Row indices of the runs of ``t`` without a gap over ``max_gap_s`` or a step back in time."""
    gaps = np.diff(t)
    breaks = np.flatnonzero(~((gaps > 0) & (gaps <= max_gap_s))) + 1
    return np.split(np.arange(len(t)), breaks)


def smooth_estimates(
    t: np.ndarray, estimates: np.ndarray, sigmas: np.ndarray, *, config: SmootherConfig | None = None
) -> np.ndarray:
    """(N, 2) smoothed (speed, yaw rate) of one drive's estimates at times ``t`` (N,), in order.

    ``estimates`` and ``sigmas``: (N, 2) SI, the network's.  Not causal: row i depends on
    every row of its segment (a run without a gap over ``max_gap_s``), or with
    ``config.max_lag_scans`` k on the rows up to i + k only.  A non-finite
    estimate or sigma is not used (smoothed through); rows of a segment before its first
    row with both signals usable are NaN.
    """
    config = config or SmootherConfig()
    t = np.asarray(t, np.float64)
    estimates, sigmas = np.asarray(estimates, np.float64), np.asarray(sigmas, np.float64)
    if t.ndim != 1 or estimates.shape != (len(t), 2) or sigmas.shape != estimates.shape:
        raise ValueError(
            f"need t (N,), estimates (N, 2) and sigmas (N, 2); got {t.shape}, {estimates.shape}, {sigmas.shape}"
        )
    usable = np.isfinite(estimates) & np.isfinite(sigmas) & (sigmas > 0)
    psd = np.array([config.speed_psd, config.yaw_rate_psd])
    out = np.full_like(estimates, np.nan)
    for rows in _segments(t, config.max_gap_s):
        both = np.flatnonzero(usable[rows].all(axis=1))
        if both.size == 0:
            continue
        rows = rows[both[0] :]
        seg_t = t[rows]
        x, p = _forward(seg_t, estimates[rows], sigmas[rows], config)
        x_pred, p_pred = _predictions(seg_t, x, p, psd)
        smoothed = _backward_fixed_lag(seg_t, x, p, x_pred, p_pred, config.max_lag_scans)
        lead = config.lead_periods * _periods(seg_t)[:, None]  # (n, 1) s
        out[rows] = smoothed[:, :, 0] + lead * smoothed[:, :, 1]
    return out


def smooth_drives(
    drives: np.ndarray,
    t: np.ndarray,
    estimates: np.ndarray,
    sigmas: np.ndarray,
    *,
    config: SmootherConfig | None = None,
) -> np.ndarray:
    """:func:`smooth_estimates` of rows from several drives: each drive (its name in ``drives``, (N,))
    smoothed on its own, its rows in the order given."""
    return per_drive(smooth_estimates, drives, t, estimates, sigmas, config=config)


class FixedLagSmoother:
    """Streaming form of :func:`smooth_estimates` with ``max_lag_scans`` = ``lag_scans``, for a live sensor.

    :meth:`update` with each estimate in time order; from the ``lag_scans``-th on, it returns the
    smoothed value of the estimate that many updates back, with that estimate's stamp: the
    value arrives ``lag_scans`` scans late, each earlier scan weighed with the ones after it.
    The forward pass is the causal filter with the smoother's process noise.
    """

    def __init__(self, lag_scans: int = 1, config: SmootherConfig | None = None) -> None:
        if not isinstance(lag_scans, int) or not 1 <= lag_scans <= MAX_LAG_SCANS:
            raise ValueError(f"lag_scans must be a whole number from 1 to {MAX_LAG_SCANS}, got {lag_scans!r}")
        self.config = (config or SmootherConfig()).model_copy(update={"max_lag_scans": lag_scans})
        self._psd = np.array([self.config.speed_psd, self.config.yaw_rate_psd])
        self._filter = MotionFilter(_filter_config(self.config))
        self._window: deque[tuple[float, np.ndarray, np.ndarray]] = deque(maxlen=lag_scans + 1)  # filtered states
        self._steps: deque[float] = deque(maxlen=PERIOD_WINDOW + lag_scans)  # the segment's latest time steps

    def reset(self) -> None:
        self._filter.reset()
        self._new_segment()

    def _new_segment(self) -> None:
        self._window.clear()
        self._steps.clear()

    def update(self, t: float, estimate, sigma) -> tuple[float, np.ndarray] | None:
        """(stamp, smoothed (speed, yaw rate) SI) of the estimate ``lag_scans`` updates back, or None
        while there is none (the first updates, and after a gap or an unusable start)."""
        if self._window and not 0 < t - self._window[-1][0] <= self.config.max_gap_s:
            self._new_segment()  # the filter restarts here too: nothing is carried across
        self._filter.update(t, estimate, sigma)
        state = self._filter.state
        if state is None:
            self._new_segment()
            return None
        if self._window:
            self._steps.append(t - self._window[-1][0])
        self._window.append((t, *state))
        if len(self._window) < self._window.maxlen:
            return None
        t_w = np.array([w[0] for w in self._window])
        x, p = np.stack([w[1] for w in self._window]), np.stack([w[2] for w in self._window])
        smoothed = _backward(t_w, x, p, *_predictions(t_w, x, p, self._psd))[0]
        steps = list(self._steps)
        before = steps[: len(steps) - (len(t_w) - 1)]  # the steps into the rows up to the emitted one
        period = float(np.median(before[-PERIOD_WINDOW:] if before else steps[:1]))  # as _periods
        return float(t_w[0]), smoothed[:, 0] + self.config.lead_periods * period * smoothed[:, 1]

"""What the node publishes for each estimate: twist, covariance, dead-reckoned pose (pure numpy).

The numbers are those of the MCAP writer (:mod:`lidarodom.inference.ros_output`), built
with the same helpers of :mod:`lidarodom.inference.uncertainty`, so a recording and the
live node agree message for message:

* twist: ``linear.x`` = speed [m/s], ``angular.z`` = yaw rate [rad/s]; covariance
  (:func:`~lidarodom.inference.uncertainty.twist_covariance`) var(speed) at [0, 0],
  var(yaw rate) at [5, 5], ``UNOBSERVED_VARIANCE`` on the other four axes;
* an estimate that is not valid (``Estimate.valid``) is published all the same, with its
  variances times ``INVALID_VARIANCE_FACTOR`` (sigma x 100,
  :func:`~lidarodom.inference.uncertainty.output_sigma`): the covariance carries the flag;
* an estimate whose value or sigma is not finite and positive is not published (counted
  in :attr:`OutputTrack.flagged`, logged);
* pose: the exact arcs from the origin at the first estimate, its first-order covariance
  (:func:`~lidarodom.inference.uncertainty.propagate_pose`, a lower bound).

``smoothing``: ``"none"`` publishes each estimate; ``"filter"`` the causal Kalman filter's
value at the same scan, with the filter's own sigma (inflated in the same way when the scan's
estimate is not valid); ``"smooth"`` the fixed-lag smoother's value of the scan ``lag`` scans
back, stamped with that scan's time and with that estimate's own sigma (an upper bound: the
smoother averages it with its neighbours).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from lidarodom.inference.motion_filter import MotionFilter
from lidarodom.inference.motion_smoother import FixedLagSmoother
from lidarodom.inference.uncertainty import (
    ModelSigma,
    inflated_sigma,
    output_sigma,
    pose_covariance,
    propagate_pose,
    twist_covariance,
    usable_sigma,
)

__all__ = ["SMOOTHING", "OutputTrack", "Published"]

log = logging.getLogger(__name__)

SMOOTHING = ("none", "filter", "smooth")


@dataclass(frozen=True)
class Published:
    """One twist and one odometry message's numbers (SI)."""

    stamp: float  # s, the scan's (as given to the predictor; the node keeps the exact ROS time beside it)
    speed: float  # m/s
    yaw_rate: float  # rad/s
    speed_sigma: float  # m/s, as written into the covariance (inflated when not valid)
    yaw_rate_sigma: float  # rad/s, likewise
    valid: bool
    twist_covariance: np.ndarray  # (36,)
    pose: tuple[float, float, float]  # x [m], y [m], yaw [rad] in the odom frame
    pose_covariance: np.ndarray  # (36,)


class OutputTrack:
    """Estimates in stamp order -> :class:`Published` (see the module docstring)."""

    def __init__(self, *, fallback_sigma: ModelSigma | None, smoothing: str = "none", smooth_lag: int = 1) -> None:
        """``fallback_sigma``: the sigma of estimates without their own (the model's validation RMS)."""
        if smoothing not in SMOOTHING:
            raise ValueError(f"smoothing must be one of {', '.join(SMOOTHING)}, got {smoothing!r}")
        self.fallback_sigma, self.smoothing = fallback_sigma, smoothing
        self._filter = MotionFilter() if smoothing == "filter" else None
        self._smoother = FixedLagSmoother(smooth_lag) if smoothing == "smooth" else None
        # the estimates the smoother may still hand back: (stamp, estimate, sigma as written)
        self._recent: deque = deque(maxlen=smooth_lag + 1)
        self._state, self._cov = np.zeros(3), np.zeros((3, 3))
        self.flagged = 0  # estimates not published: value or sigma not finite and positive

    def add(self, estimate) -> Published | None:
        """The numbers to publish for ``estimate`` (an :class:`~lidarodom.inference.estimate.Estimate`);
        None when there is nothing to publish yet (the smoother's first scans) or it was flagged."""
        sigma = output_sigma(estimate, self.fallback_sigma)
        if sigma is None:
            raise ValueError(
                "no sigma for the covariance: the model has no sigma head and its checkpoint no validation RMS "
                "(metrics val_rms_speed_kmh, val_rms_yaw_degs)"
            )
        s_v, s_w, _ = sigma
        v, w, dt = float(estimate.speed), float(estimate.yaw_rate), float(estimate.dt)
        usable = usable_sigma(s_v, s_w) and all(math.isfinite(a) for a in (v, w, dt))
        if not usable:
            self.flagged += 1
            log.warning(
                "estimate at t=%.6f not published: sigma (%r, %r) or a value not finite", estimate.stamp, s_v, s_w
            )
            s_v = s_w = math.nan  # the filter and the smoother predict through it
        t, valid = float(estimate.stamp), bool(estimate.valid)
        if self._filter is not None:
            value, filter_sigma = self._filter.update(t, (v, w), (s_v, s_w))
            if not usable or not np.isfinite(value).all():
                return None
            return self._publish(t, value, inflated_sigma(*filter_sigma, valid), valid, dt)
        if self._smoother is not None:
            return self._smoothed(t, estimate, (v, w), (s_v, s_w), usable)
        return self._publish(t, (v, w), (s_v, s_w), valid, dt) if usable else None

    def _smoothed(self, t: float, estimate, value, sigma, usable: bool) -> Published | None:
        self._recent.append((t, estimate, sigma, usable))
        back = self._smoother.update(t, value, sigma)
        if back is None:
            return None
        for stamp, earlier, earlier_sigma, earlier_usable in self._recent:
            if stamp == back[0]:
                if not earlier_usable or not np.isfinite(back[1]).all():
                    return None
                return self._publish(stamp, back[1], earlier_sigma, bool(earlier.valid), float(earlier.dt))
        return None  # the smoother handed back a scan from before a restart: not ours to stamp

    def _publish(self, t: float, value, sigma, valid: bool, dt: float) -> Published:
        v, w = (float(x) for x in value)
        s_v, s_w = (float(x) for x in sigma)
        self._state, self._cov = propagate_pose(self._state, self._cov, v, w, dt, s_v**2, s_w**2)
        x, y, yaw = (float(a) for a in self._state)
        return Published(
            stamp=t,
            speed=v,
            yaw_rate=w,
            speed_sigma=s_v,
            yaw_rate_sigma=s_w,
            valid=valid,
            twist_covariance=twist_covariance(s_v, s_w),
            pose=(x, y, yaw),
            pose_covariance=pose_covariance(self._cov),
        )

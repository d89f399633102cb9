"""One estimate of the motion between two scans, and the small conversions the predictor shares."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from lidarodom.units import to_kmh

__all__ = ["VALID_QUALITY", "Estimate", "reported_quality"]

#: an estimate is valid when its quality is at least this (docs/realtime.md, "Quality and the valid flag")
VALID_QUALITY = 0.5


@dataclass(frozen=True)
class Estimate:
    """The motion over the transition ending at ``stamp`` (SI units)."""

    speed: float  # m/s, mean over (t-1, t]
    yaw_rate: float  # rad/s, positive counter-clockwise (left turn)
    stamp: float  # s, the scan's timestamp (end of its sweep)
    latency_s: float  # data image + network, measured around update()
    dt: float  # s, time since the previous scan
    # A model's own standard deviation of this estimate (m/s, rad/s); None: the model has no sigma
    # head, and a writer takes the model's constant instead (Predictor.model_sigma).
    speed_sigma: float | None = None
    yaw_rate_sigma: float | None = None
    # How far the pair is one the network can be trusted on, in [0, 1] (the Predictor's measure,
    # docs/realtime.md "How quality is measured"); None: not known (an estimate built by hand).
    quality: float | None = None

    @property
    def valid(self) -> bool:
        """True unless a quality is known and below :data:`VALID_QUALITY` (a NaN quality is not valid)."""
        return self.quality is None or float(self.quality) >= VALID_QUALITY

    @property
    def speed_kmh(self) -> float:
        return to_kmh(self.speed)

    @property
    def yaw_rate_dps(self) -> float:
        return float(np.degrees(self.yaw_rate))


def reported_quality(estimate) -> float | None:
    """The quality an output writes for ``estimate``: a finite float, else None (unknown, or not finite)."""
    quality = getattr(estimate, "quality", None)
    return float(quality) if quality is not None and math.isfinite(float(quality)) else None


def is_tensor(value) -> bool:
    torch = sys.modules.get("torch")  # without torch imported, nothing is a tensor
    return torch is not None and isinstance(value, torch.Tensor)


def as_vector2(values) -> np.ndarray:
    if is_tensor(values):
        values = values.detach().cpu().numpy()
    return np.asarray(values, np.float64).reshape(2)

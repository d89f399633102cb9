"""The reference instruments: a speedometer and a yaw-rate gyro sampled at 100 Hz.

They play the part of the paper's ground truth ("a speedometer and ... a high
accurate gyro").  Each reading is the true value times (1 + scale error) plus a
constant bias plus white noise; the speedometer never reads below zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from lidarodom.sim.vehicle import Trajectory

__all__ = ["InstrumentConfig", "InstrumentStreams", "measure"]


class InstrumentConfig(BaseModel):
    """Noise and bias of the 100 Hz reference instruments (SI units)."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(100.0, gt=0)
    speed_noise_std: float = Field(0.02, ge=0, description="m/s")
    speed_bias: float = Field(0.0, description="m/s")
    speed_scale_error: float = Field(0.0, description="relative, e.g. 0.01 = reads 1% high")
    yaw_rate_noise_std: float = Field(0.0017, ge=0, description="rad/s (0.1 deg/s)")
    yaw_rate_bias: float = Field(0.0, description="rad/s")


@dataclass
class InstrumentStreams:
    """Measured and true speed [m/s] and yaw rate [rad/s] at times t [s]."""

    t: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    speed_true: np.ndarray
    yaw_rate_true: np.ndarray

    def as_table(self) -> np.ndarray:
        """(N, 5) in the column order of ``imu.csv``: t, speed, yaw_rate, speed_true, yaw_rate_true."""
        return np.c_[self.t, self.speed, self.yaw_rate, self.speed_true, self.yaw_rate_true]


def measure(trajectory: Trajectory, t_end: float, cfg: InstrumentConfig, rng: np.random.Generator) -> InstrumentStreams:
    """Sample both instruments from t = 0 to ``t_end`` (inclusive) at ``cfg.rate_hz``."""
    n = int(np.floor(t_end * cfg.rate_hz + 1e-6)) + 1
    t = np.arange(n) / cfg.rate_hz
    state = trajectory.sample(t)
    v, w = state["speed"], state["yaw_rate"]
    speed = np.maximum(v * (1 + cfg.speed_scale_error) + cfg.speed_bias + rng.normal(0, cfg.speed_noise_std, n), 0.0)
    yaw_rate = w + cfg.yaw_rate_bias + rng.normal(0, cfg.yaw_rate_noise_std, n)
    return InstrumentStreams(t, speed, yaw_rate, v, w)

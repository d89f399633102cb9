"""How ``lidarodom adapt`` adapts a model: one pydantic model, working defaults (docs/adapt.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from lidarodom.errors import LidarodomError

__all__ = ["AdaptConfig", "AdaptError", "MIN_RECORDING_PAIRS", "MIN_TOTAL_PAIRS"]

#: The fewest usable one-scan teacher pairs a recording must give: a recording with fewer is refused.
#: Eight: a KITTI odometry snippet of 10 scans gives 9, and below that its held-out tail is one pair.
MIN_RECORDING_PAIRS = 8
#: The fewest usable one-scan teacher pairs over all recordings: fewer fit the head to noise.
MIN_TOTAL_PAIRS = 24


class AdaptError(LidarodomError, ValueError):
    """An adaptation cannot run as asked; the message names the recording, folder or option."""


class AdaptConfig(BaseModel):
    """Labels, what is kept of simulation, the fit and its validation (defaults: docs/adapt.md)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    labels: Literal["teacher", "geometric"] = Field(
        "teacher",
        description="teacher: KISS-ICP forward and backward over the scans; geometric: the point-to-plane "
        "residual of scan t-1 warped by the predicted motion against scan t",
    )
    steps: list[int] = Field(
        [1, 2, 3], description="pairs (t, t-k) for these k: a slow drive's k-scan pairs show the model faster motion"
    )
    max_displacement_m: float = Field(1.7, gt=0, description="pairs that move further are dropped (the envelope)")
    holdout_fraction: float = Field(
        0.2, gt=0, lt=1, description="the last share of each recording's time: validation and sigma calibration"
    )
    rehearsal_frames: int = Field(600, ge=20, description="simulated frames rehearsed alongside (truth labels)")
    validation_frames: int = Field(300, ge=20, description="a simulated drive unlike the recordings, to validate on")
    rehearsal_weight: float = Field(1.0, ge=0, description="the rehearsal pairs' loss weight against the adaptation's")
    anchors: list[float] = Field(
        [100.0, 30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01],
        min_length=1,
        description="the pulls toward the initial last layer tried, strongest first (the initial layer is always "
        "a candidate too)",
    )
    sim_tolerance: float = Field(
        0.10,
        ge=0,
        description="a candidate is eligible if its simulated validation score is at most (1 + this) x zero-shot",
    )
    max_range_m: float = Field(100.0, gt=0, description="KISS-ICP's range")

"""Helpers shared by the live tests."""

from __future__ import annotations

import numpy as np

TARGET_MEAN, TARGET_STD = [8.0, 0.0], [4.0, 0.2]


def make_predictor(backend: str = "torch"):
    import torch

    from lidarodom.image import PAPER_SPEC
    from lidarodom.infer import Predictor
    from lidarodom.models import create_model

    torch.manual_seed(0)
    return Predictor(create_model("paper"), spec=PAPER_SPEC, target_mean=TARGET_MEAN, target_std=TARGET_STD,
                     backend=backend)


def feed_all(pipeline, datagrams):
    """Estimates of a pipeline fed ``datagrams`` in order (arrival = the send time)."""
    out = [pipeline.feed(payload, stamp) for stamp, payload in datagrams]
    return [o for o in out if o is not None]


def motion(estimates) -> np.ndarray:
    return np.array([[e.sensor_time, e.estimate.speed, e.estimate.yaw_rate] for e in estimates])

"""The node's cloud handling, transport aside: exact stamps, bad and empty clouds, counters."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from lidarodom.image import PAPER_SPEC
from lidarodom.inference.estimate import Estimate
from lidarodom.ros2.config import Ros2Config
from lidarodom.ros2.convert import CLOUD_LAYOUTS, pack_points
from lidarodom.ros2.process import CloudProcessor


class _Predictor:
    """Stands in for the Predictor: one estimate per cloud after the first, 10 m/s, valid."""

    spec, model_sigma = PAPER_SPEC, None

    def __init__(self) -> None:
        self.previous, self.resets, self.points = None, 0, []

    def reset(self) -> None:
        self.previous = None
        self.resets += 1

    def update(self, points: np.ndarray, stamp: float):
        self.points.append(points)
        previous, self.previous = self.previous, stamp
        if previous is None:
            return None
        return Estimate(10.0, 0.0, stamp, 0.0, stamp - previous, 0.5, 0.02, quality=0.9)


def _cloud(sec: int, nanosec: int, points: np.ndarray, *, fields=None):
    layout_fields, step, data = pack_points(points)
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id="velodyne"),
        height=1,
        width=len(points),
        fields=list(fields if fields is not None else layout_fields),
        is_bigendian=False,
        point_step=step,
        row_step=step * len(points),
        data=list(data),  # as cyclonedds gives a sequence<uint8>
    )


def test_clouds_become_estimates_with_the_clouds_exact_stamps() -> None:
    processor = CloudProcessor(_Predictor(), Ros2Config())
    points = np.array([[10.0, 5.0, 0.0], [np.nan, 1.0, 1.0], [-4.0, 8.0, -1.0]])
    times = [(1_700_000_000, 0), (1_700_000_000, 100_000_001), (1_700_000_000, 200_000_003)]
    out = [processor.handle(_cloud(s, ns, points)) for s, ns in times]
    assert out[0] is None
    assert [item[0] for item in out[1:]] == times[1:]  # to the nanosecond, though a float cannot hold it
    assert out[2][1].speed == 10.0 and out[2][1].twist_covariance[0] == 0.25
    np.testing.assert_array_equal(processor.predictor.points[0], points[[0, 2]].astype(np.float32))  # NaN dropped
    assert processor.counters.as_dict() == {
        "clouds": 3,
        "empty_clouds": 0,
        "bad_clouds": 0,
        "sequence_starts": 1,
        "estimates": 2,
        "invalid_estimates": 0,
        "published": 2,
        "flagged": 0,
    }


def test_a_bad_or_empty_cloud_is_counted_and_the_pairing_starts_over() -> None:
    predictor = _Predictor()
    processor = CloudProcessor(predictor, Ros2Config())
    good = np.array([[10.0, 5.0, 0.0]])
    no_x = [f for f in CLOUD_LAYOUTS["velodyne"][0] if f.name != "x"]
    processor.handle(_cloud(1, 0, good))
    resets = predictor.resets
    assert processor.handle(_cloud(1, 100_000_000, good, fields=no_x)) is None
    assert processor.handle(_cloud(1, 200_000_000, np.full((2, 3), np.nan))) is None
    assert processor.handle(_cloud(1, 300_000_000, good)) is None  # a new pair sequence starts here
    assert predictor.resets == resets + 2
    counters = processor.counters
    assert (counters.bad_clouds, counters.empty_clouds, counters.sequence_starts) == (1, 1, 2)

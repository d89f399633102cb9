"""From a PointCloud2 to the numbers of a twist and an odometry message, whatever carries them.

:class:`CloudProcessor` is what both transports share (cyclonedds in
:mod:`lidarodom.ros2.node`, rclpy in :mod:`lidarodom.ros2.rclpy_node`): the cloud's points
go through the :class:`~lidarodom.inference.predictor.Predictor` and the
:class:`~lidarodom.ros2.output.OutputTrack`; a cloud that cannot be read, or whose estimate
is refused, is counted and logged and the predictor starts over, so one bad message never
stops the node.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import asdict, dataclass

import numpy as np

from lidarodom.image import row_point_counts
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.recording import ROW_CHECK_SCANS, ElevationBandError, check_elevation_band
from lidarodom.ros2.config import Ros2Config
from lidarodom.ros2.convert import cloud_to_points, seconds_to_time, time_to_seconds
from lidarodom.ros2.output import OutputTrack, Published
from lidarodom.sensors import sensor_rule

__all__ = ["CloudProcessor", "NodeCounters", "load_predictor"]

log = logging.getLogger(__name__)


@dataclass
class NodeCounters:
    clouds: int = 0  # PointCloud2 messages received
    empty_clouds: int = 0  # without a finite point: no scan (the predictor starts over)
    bad_clouds: int = 0  # unreadable, or the predictor refused them (logged)
    sequence_starts: int = 0  # clouds that started a pair sequence (the first, after a gap or a step back)
    estimates: int = 0
    invalid_estimates: int = 0  # of those, not valid (published with inflated covariances)
    published: int = 0  # twist + odometry pairs sent
    flagged: int = 0  # estimates not published: value or sigma not finite

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def load_predictor(config: Ros2Config) -> tuple[Predictor, list[str]]:
    """The config's model, held to the sensor rule when ``config.sensor`` names the LiDAR; the
    predictor (warmed up) and the rule's warnings.  SensorMismatchError (a ValueError) when a
    single-sensor model meets another sensor without ``any_sensor``."""
    predictor = Predictor.load(config.model, backend=config.backend, threads=config.threads)
    predictor.use_refinement(config.refine)
    warnings: list[str] = []
    if config.sensor is not None:
        name = config.sensor
        where = f"the clouds on {config.input_topic}"
        warnings = sensor_rule(predictor.sensors, [name], where=where, any_sensor=config.any_sensor)
    predictor.warm_up()  # the first cloud must not pay for compilation
    return predictor, warnings


class CloudProcessor:
    """PointCloud2 messages in stamp order -> (exact ROS stamp, :class:`Published`) to send."""

    def __init__(self, predictor: Predictor, config: Ros2Config) -> None:
        self.predictor, self.config = predictor, config
        self.track = OutputTrack(
            fallback_sigma=predictor.model_sigma, smoothing=config.smoothing, smooth_lag=config.smooth_lag
        )
        self.counters = NodeCounters()
        self.warnings: list[str] = []
        # float stamp -> the cloud's own (sec, nanosec): a float cannot hold an epoch time to the nanosecond
        self._times: OrderedDict[float, tuple[int, int]] = OrderedDict()
        self._rows = np.zeros(predictor.spec.n_rows, np.int64)
        self._rows_checked = 0
        predictor.reset()

    def handle(self, cloud) -> tuple[tuple[int, int], Published] | None:
        """One PointCloud2 (any object with its fields); what to publish for it, if anything."""
        counters = self.counters
        counters.clouds += 1
        time = (int(cloud.header.stamp.sec), int(cloud.header.stamp.nanosec))
        stamp = time_to_seconds(*time)
        try:
            points = cloud_to_points(cloud)[:, :3]
            points = points[np.isfinite(points).all(axis=1)]
            if len(points) == 0:
                counters.empty_clouds += 1
                self.predictor.reset()  # the next cloud must not pair with the one before the hole
                return None
            self._check_rows(points)
            estimate = self.predictor.update(points, stamp)
        except ValueError as exc:  # a malformed cloud, or a non-finite estimate: this cloud, not the node
            counters.bad_clouds += 1
            log.warning("cloud at t=%.9f on %s: %s", stamp, self.config.input_topic, exc)
            self.predictor.reset()
            return None
        if estimate is None:
            counters.sequence_starts += 1
            return None
        counters.estimates += 1
        counters.invalid_estimates += not estimate.valid
        self._times[float(estimate.stamp)] = time
        while len(self._times) > self.config.smooth_lag + 2:
            self._times.popitem(last=False)
        flagged = self.track.flagged
        out = self.track.add(estimate)
        counters.flagged += self.track.flagged - flagged
        if out is None:
            return None
        counters.published += 1
        return self._times.get(out.stamp) or seconds_to_time(out.stamp), out

    def _check_rows(self, points: np.ndarray) -> None:
        """The elevation-band check of ``predict`` over the first clouds, as a warning: a live node
        keeps running (``predict`` refuses the recording instead)."""
        if self._rows_checked >= ROW_CHECK_SCANS:
            return
        self._rows += row_point_counts(points, spec=self.predictor.spec)
        self._rows_checked += 1
        if self._rows_checked == ROW_CHECK_SCANS:
            try:
                check_elevation_band(
                    self._rows, self.predictor.spec, where=self.config.input_topic, scans=ROW_CHECK_SCANS
                )
            except ElevationBandError as exc:
                self.warnings.append(str(exc))
                log.warning("%s", exc)

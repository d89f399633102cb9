"""The ROS 2 node's messages: PointCloud2 round trip, ROS 2's wire bytes, the covariance rules."""

from __future__ import annotations

import numpy as np
import pytest

from lidarodom.inference.estimate import Estimate
from lidarodom.inference.uncertainty import INVALID_VARIANCE_FACTOR, UNOBSERVED_VARIANCE, ModelSigma
from lidarodom.ros2.config import Ros2Config
from lidarodom.ros2.convert import cloud_to_points, pack_points, seconds_to_time, time_to_seconds
from lidarodom.ros2.output import OutputTrack

pytest.importorskip("cyclonedds")
from lidarodom.ros2 import messages as m

# four points with exact float32 values, intensity in column 3
CLOUD = np.array([[1.5, -2.25, 0.125, 7.0], [10.0, 0.5, -1.75, 0.0], [-3.0, 4.0, 2.5, 255.0], [0.0, 0.0, 0.0, 1.0]])


def _estimate(stamp: float, *, quality: float = 0.9, sigma=(0.5, 0.02), speed: float = 10.0) -> Estimate:
    return Estimate(speed, 0.1, stamp, 0.0, 0.1, sigma[0], sigma[1], quality=quality)


@pytest.mark.parametrize("layout, step", [("velodyne", 22), ("ouster", 48)])
def test_point_cloud_round_trips_through_xcdr1(layout: str, step: int) -> None:
    msg = m.point_cloud(CLOUD, stamp=(1_700_000_000, 123_456_789), frame_id="velodyne", layout=layout)
    wire = msg.serialize(use_version_2=False)
    assert wire[:4] == b"\x00\x01\x00\x00"  # CDR little endian: XCDR1, what ROS 2 writes
    back = m.PointCloud2.deserialize(wire)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert (back.header.frame_id, back.width, back.height, back.point_step) == ("velodyne", 4, 1, step)
    np.testing.assert_array_equal(cloud_to_points(back), CLOUD.astype(np.float32))


def test_cloud_rows_with_padding_and_a_short_cloud() -> None:
    fields, step, data = pack_points(CLOUD[:, :3], layout="velodyne")
    rows = data[: 2 * step] + b"\xff" * 6 + data[2 * step :] + b"\xff" * 6  # an organised 2x2 cloud, padded rows
    msg = m.PointCloud2(
        height=2,
        width=2,
        fields=[m.PointField(f.name, f.offset, f.datatype, f.count) for f in fields],
        point_step=step,
        row_step=2 * step + 6,
        data=rows,
    )
    np.testing.assert_array_equal(cloud_to_points(msg)[:, :3], CLOUD[:, :3].astype(np.float32))
    msg.data = rows[:-10]
    with pytest.raises(ValueError, match="fewer than its header says"):
        cloud_to_points(msg)


def test_twist_and_odometry_bytes_are_ros2_cdr() -> None:
    typesys = pytest.importorskip("rosbags.typesys")
    ts = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    out = OutputTrack(fallback_sigma=None).add(_estimate(12.000000345))
    twist = m.twist_message(out, stamp=(12, 345), frame_id="base_link")
    odom = m.odometry_message(out, stamp=(12, 345), odom_frame="odom", frame_id="base_link")
    for ours, ros_type in ((twist, "geometry_msgs/msg/TwistWithCovarianceStamped"), (odom, "nav_msgs/msg/Odometry")):
        wire = ours.serialize(use_version_2=False)
        ros = ts.deserialize_cdr(wire, ros_type)  # what a ROS 2 subscriber decodes
        assert bytes(ts.serialize_cdr(ros, ros_type)) == wire
    ros = ts.deserialize_cdr(twist.serialize(use_version_2=False), "geometry_msgs/msg/TwistWithCovarianceStamped")
    assert (ros.header.stamp.sec, ros.header.stamp.nanosec, ros.header.frame_id) == (12, 345, "base_link")
    assert (ros.twist.twist.linear.x, ros.twist.twist.angular.z) == (10.0, 0.1)
    assert ros.twist.covariance[0] == 0.5**2 and ros.twist.covariance[35] == 0.02**2


def test_an_invalid_estimate_is_published_with_inflated_variances() -> None:
    valid = OutputTrack(fallback_sigma=None).add(_estimate(1.0, quality=0.9))
    invalid = OutputTrack(fallback_sigma=None).add(_estimate(1.0, quality=0.2))
    assert valid.valid and not invalid.valid
    assert valid.twist_covariance[0] == pytest.approx(0.5**2, rel=1e-12)
    assert valid.twist_covariance[35] == pytest.approx(0.02**2, rel=1e-12)
    for k in (0, 35):
        assert invalid.twist_covariance[k] == pytest.approx(valid.twist_covariance[k] * INVALID_VARIANCE_FACTOR)
    for k in (7, 14, 21, 28):  # y, z, roll, pitch rates: never observed
        assert valid.twist_covariance[k] == invalid.twist_covariance[k] == UNOBSERVED_VARIANCE
    assert invalid.pose_covariance[0] == pytest.approx(valid.pose_covariance[0] * INVALID_VARIANCE_FACTOR)
    # the filter weighs it by that sigma, and what it publishes for that scan is inflated as well
    track = OutputTrack(fallback_sigma=None, smoothing="filter")
    first = track.add(_estimate(1.0))
    second = track.add(_estimate(1.1, quality=0.2))
    assert first.valid and not second.valid
    assert second.speed_sigma > 50 * first.speed_sigma


def test_sigma_falls_back_to_the_model_and_unusable_ones_are_not_published() -> None:
    fallback = ModelSigma(0.3, 0.01, "validation_rms")
    out = OutputTrack(fallback_sigma=fallback).add(Estimate(5.0, 0.0, 1.0, 0.0, 0.1, quality=0.9))
    assert out.twist_covariance[0] == pytest.approx(0.09) and out.twist_covariance[35] == pytest.approx(1e-4)
    track = OutputTrack(fallback_sigma=None)
    assert track.add(_estimate(1.0, sigma=(float("nan"), 0.02))) is None
    assert track.flagged == 1
    with pytest.raises(ValueError, match="no sigma"):
        track.add(Estimate(5.0, 0.0, 1.1, 0.0, 0.1))


def test_the_smoother_publishes_the_earlier_scan_with_its_stamp() -> None:
    track = OutputTrack(fallback_sigma=None, smoothing="smooth", smooth_lag=1)
    assert track.add(_estimate(1.0, speed=10.0)) is None
    out = track.add(_estimate(1.1, speed=12.0))
    assert out.stamp == 1.0
    assert 10.0 < out.speed < 12.0  # the first scan's value, pulled toward the next one


def test_ros_times_and_the_config() -> None:
    assert seconds_to_time(1.5) == (1, 500_000_000)
    assert time_to_seconds(1, 500_000_000) == 1.5
    with pytest.raises(ValueError, match="not negative"):
        seconds_to_time(-0.1)
    assert m.dds_topic("/lidarodom/twist") == "rt/lidarodom/twist"
    with pytest.raises(ValueError, match="must differ"):
        Ros2Config(twist_topic="/points")
    with pytest.raises(ValueError, match="Extra inputs"):
        Ros2Config(topic="/points")
    with pytest.raises(ValueError, match="not a ROS 2 topic name"):
        Ros2Config(input_topic="points")

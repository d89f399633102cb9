"""The ROS 2 messages as DDS types (cyclonedds IDL), their QoS, and the node's message builders.

The struct and type names are those rosidl generates, so a stock ROS 2 graph on
``rmw_cyclonedds`` matches them: a message ``pkg/msg/Name`` is the DDS type
``pkg::msg::dds_::Name_`` on the DDS topic ``rt/<ROS topic>``, serialised as XCDR1 (plain
CDR, "final" structs: what ROS 2 writes).  ``PointCloud2.data`` (``sequence<uint8>``) is
given as ``bytes`` when sent and comes back as a list of ints (cyclonedds' form of a sequence;
:func:`~lidarodom.ros2.convert.cloud_to_points` reads either): about 15 ms for a 2 MB KITTI cloud.

Importing this module needs the ``ros2`` extra (cyclonedds): ImportError with the pip command
otherwise.  The rest of :mod:`lidarodom.ros2` imports it inside the functions that need it.
"""

# no "from __future__ import annotations": cyclonedds reads the field annotations as types
from dataclasses import dataclass, field

import numpy as np

from lidarodom.optional import require
from lidarodom.ros2.convert import pack_points
from lidarodom.ros2.output import Published

require("cyclonedds.idl", extra="ros2", purpose="the ROS 2 node needs the 'ros2' extra (cyclonedds)")

from cyclonedds.core import Policy, Qos  # noqa: E402 - after the install hint above
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

__all__ = [
    "Header",
    "Odometry",
    "PointCloud2",
    "PointField",
    "Time",
    "TwistWithCovarianceStamped",
    "dds_topic",
    "odometry_message",
    "point_cloud",
    "publication_qos",
    "subscription_qos",
    "twist_message",
]

_COV = 36  # a row-major 6x6 covariance


def _zeros36() -> list[float]:
    return [0.0] * _COV


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class PointField(IdlStruct, typename="sensor_msgs::msg::dds_::PointField_"):
    name: str = ""
    offset: uint32 = 0
    datatype: uint8 = 0
    count: uint32 = 1


@dataclass
class PointCloud2(IdlStruct, typename="sensor_msgs::msg::dds_::PointCloud2_"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    fields: sequence[PointField] = field(default_factory=list)
    is_bigendian: bool = False
    point_step: uint32 = 0
    row_step: uint32 = 0
    data: sequence[uint8] = field(default_factory=list)  # bytes when sent (see the module docstring)
    is_dense: bool = False


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=_zeros36)


@dataclass
class TwistWithCovarianceStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovarianceStamped_"):
    header: Header = field(default_factory=Header)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=_zeros36)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


# -- names and QoS ----------------------------------------------------------------------------
def dds_topic(ros_topic: str) -> str:
    """The DDS topic name of a ROS 2 topic: ``/points`` -> ``rt/points``."""
    return "rt/" + ros_topic.lstrip("/")


_XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)


def subscription_qos(profile: str = "sensor_data") -> Qos:
    """``sensor_data`` (rclcpp's SensorDataQoS: best effort, keep last 5, volatile) or ``reliable``
    (keep last 10, volatile: the default of a ROS 2 publisher), XCDR1."""
    if profile == "sensor_data":
        return Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile, _XCDR1)
    if profile == "reliable":
        return publication_qos()
    raise ValueError(f"unknown QoS profile {profile!r}; known: sensor_data, reliable")


def publication_qos() -> Qos:
    """Reliable, keep last 10, volatile, XCDR1: the default QoS of a ROS 2 publisher."""
    return Qos(
        Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.History.KeepLast(10),
        Policy.Durability.Volatile,
        _XCDR1,
    )


# -- builders ---------------------------------------------------------------------------------
def point_cloud(
    points: np.ndarray,
    *,
    stamp: tuple[int, int],
    frame_id: str,
    layout: str = "velodyne",
    ring: np.ndarray | None = None,
) -> PointCloud2:
    """An unorganised PointCloud2 of ``points`` (N, >=3) in a driver's ``layout``
    (:data:`~lidarodom.ros2.convert.CLOUD_LAYOUTS`), stamped ``stamp`` = (sec, nanosec)."""
    fields, step, data = pack_points(points, layout=layout, ring=ring)
    n = len(data) // step
    return PointCloud2(
        header=Header(Time(*stamp), frame_id),
        height=1,
        width=n,
        fields=[PointField(f.name, f.offset, f.datatype, f.count) for f in fields],
        is_bigendian=False,
        point_step=step,
        row_step=step * n,
        data=data,
        is_dense=bool(np.isfinite(np.asarray(points)[:, :3]).all()),
    )


def _twist(out: Published) -> TwistWithCovariance:
    return TwistWithCovariance(
        Twist(Vector3(out.speed, 0.0, 0.0), Vector3(0.0, 0.0, out.yaw_rate)),
        [float(c) for c in out.twist_covariance],
    )


def twist_message(out: Published, *, stamp: tuple[int, int], frame_id: str) -> TwistWithCovarianceStamped:
    """The TwistWithCovarianceStamped of ``out`` in the vehicle frame ``frame_id``."""
    return TwistWithCovarianceStamped(Header(Time(*stamp), frame_id), _twist(out))


def odometry_message(out: Published, *, stamp: tuple[int, int], odom_frame: str, frame_id: str) -> Odometry:
    """The Odometry of ``out``: its pose in ``odom_frame``, its twist in ``frame_id`` (child_frame_id)."""
    x, y, yaw = out.pose
    pose = Pose(Point(x, y, 0.0), Quaternion(0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))))
    return Odometry(
        Header(Time(*stamp), odom_frame),
        frame_id,
        PoseWithCovariance(pose, [float(c) for c in out.pose_covariance]),
        _twist(out),
    )

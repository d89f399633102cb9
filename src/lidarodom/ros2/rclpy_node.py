"""The same node on rclpy, for a machine with ROS 2 installed (``transport='rclpy'``).

Only the transport differs from :mod:`lidarodom.ros2.node`: the processing is the shared
:class:`~lidarodom.ros2.process.CloudProcessor`, the QoS the same (sensor data in, reliable
keep last 10 out).  ``network_interface`` does not apply (the RMW's own configuration does,
e.g. ``CYCLONEDDS_URI``).  rclpy comes with ROS 2, not from pip: this path is not covered by
the test suite, which runs without ROS.
"""

from __future__ import annotations

import importlib.util
import logging
import math
from collections.abc import Callable

from lidarodom.inference.predictor import Predictor
from lidarodom.ros2.config import Ros2Config
from lidarodom.ros2.output import Published
from lidarodom.ros2.process import CloudProcessor, NodeCounters, load_predictor

__all__ = ["rclpy_available", "run_rclpy"]

log = logging.getLogger(__name__)


def rclpy_available() -> bool:
    """Whether rclpy can be imported here (a sourced ROS 2 installation)."""
    return importlib.util.find_spec("rclpy") is not None


def run_rclpy(
    config: Ros2Config,
    *,
    predictor: Predictor | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    on_ready: Callable[[list[str]], None] | None = None,
) -> tuple[NodeCounters, list[str]]:
    """Run the node on rclpy until ``should_stop()`` or ROS shutdown; the counters and warnings.
    ``on_ready(warnings)`` once the model is loaded and the subscription made."""
    if not rclpy_available():
        raise ImportError("transport 'rclpy' needs a ROS 2 installation (source its setup.bash); or use 'dds'")
    import rclpy
    from geometry_msgs.msg import TwistWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import QoSProfile, qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    warnings: list[str] = []
    if predictor is None:
        predictor, warnings = load_predictor(config)
    processor = CloudProcessor(predictor, config)
    processor.warnings.extend(warnings)
    if config.network_interface is not None:
        log.warning("network_interface is not applied with rclpy: configure the RMW instead")
    rclpy.init(domain_id=config.domain_id)
    node = rclpy.create_node("lidarodom")
    reliable = QoSProfile(depth=10)
    twist_pub = node.create_publisher(TwistWithCovarianceStamped, config.twist_topic, reliable)
    odom_pub = node.create_publisher(Odometry, config.odom_topic, reliable)

    def on_cloud(cloud) -> None:
        item = processor.handle(cloud)
        if item is not None:
            twist, odom = _messages(item, config, TwistWithCovarianceStamped, Odometry)
            twist_pub.publish(twist)
            odom_pub.publish(odom)

    qos = qos_profile_sensor_data if config.input_qos == "sensor_data" else reliable
    node.create_subscription(PointCloud2, config.input_topic, on_cloud, qos)
    if on_ready is not None:
        on_ready(processor.warnings)
    try:
        while rclpy.ok() and not should_stop():
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return processor.counters, processor.warnings


def _messages(item: tuple[tuple[int, int], Published], config: Ros2Config, twist_type, odom_type):
    """The rclpy TwistWithCovarianceStamped and Odometry of one published estimate."""
    (sec, nanosec), out = item
    twist = twist_type()
    twist.header.stamp.sec, twist.header.stamp.nanosec = sec, nanosec
    twist.header.frame_id = config.frame_id
    twist.twist.twist.linear.x, twist.twist.twist.angular.z = out.speed, out.yaw_rate
    twist.twist.covariance = [float(c) for c in out.twist_covariance]
    odom = odom_type()
    odom.header.stamp, odom.header.frame_id = twist.header.stamp, config.odom_frame
    odom.child_frame_id = config.frame_id
    x, y, yaw = out.pose
    odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
    odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    odom.pose.covariance = [float(c) for c in out.pose_covariance]
    odom.twist = twist.twist
    return twist, odom

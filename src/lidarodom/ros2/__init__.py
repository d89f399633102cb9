"""A ROS 2 node: PointCloud2 in, TwistWithCovarianceStamped and Odometry out (docs/ros2.md).

:class:`~lidarodom.ros2.node.Ros2Node` speaks DDS itself (cyclonedds, the ``ros2`` extra), so
it needs no ROS installation; :func:`~lidarodom.ros2.rclpy_node.run_rclpy` is the same
processing on rclpy, for a machine with ROS 2 installed.  Import the submodules:
``from lidarodom.ros2.node import Ros2Node``; ``from lidarodom.ros2.config import Ros2Config``.
"""

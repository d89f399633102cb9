"""The ROS 2 node's parameters: one pydantic model, every default a working one."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from lidarodom.inference.backends import BACKENDS
from lidarodom.inference.motion_smoother import MAX_LAG_SCANS
from lidarodom.inference.refine import REFINE_HELP
from lidarodom.inference.ros_names import (
    DEFAULT_FRAME_ID,
    DEFAULT_ODOM_FRAME,
    DEFAULT_ODOM_TOPIC,
    DEFAULT_TWIST_TOPIC,
    check_frame_id,
    check_topic,
)
from lidarodom.sensors import get_sensor

__all__ = ["DEFAULT_INPUT_TOPIC", "Ros2Config"]

DEFAULT_INPUT_TOPIC = "/points"
#: the highest DDS domain id a ROS 2 graph uses (ROS_DOMAIN_ID 0-232 keeps the UDP ports valid)
MAX_DOMAIN_ID = 232


class Ros2Config(BaseModel):
    """Topics, frames, model and DDS settings of :class:`~lidarodom.ros2.node.Ros2Node`."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    input_topic: str = Field(DEFAULT_INPUT_TOPIC, description="The sensor_msgs/PointCloud2 topic to read.")
    twist_topic: str = Field(DEFAULT_TWIST_TOPIC, description="Topic of the TwistWithCovarianceStamped.")
    odom_topic: str = Field(DEFAULT_ODOM_TOPIC, description="Topic of the nav_msgs/Odometry.")
    frame_id: str = Field(DEFAULT_FRAME_ID, description="The vehicle frame (the twist's, the Odometry's child).")
    odom_frame: str = Field(DEFAULT_ODOM_FRAME, description="Frame of the dead-reckoned Odometry pose.")
    model: str = Field("default", description="A checkpoint (.pt), an exported graph (.onnx), or 'default'.")
    backend: str = Field("torch", description="torch | onnx | onnx-int8 (a .onnx file runs as it was exported).")
    threads: int | None = Field(None, ge=1, description="CPU threads of the network (None: the backend's default).")
    refine: bool = Field(True, description=REFINE_HELP)
    smoothing: Literal["none", "filter", "smooth"] = Field(
        "none",
        description="none: each estimate; filter: the causal Kalman filter; smooth: the fixed-lag smoother "
        "(published smooth_lag scans late, stamped with its scan's time).",
    )
    smooth_lag: int = Field(1, ge=1, le=MAX_LAG_SCANS, description="Scans the smoother waits (smoothing smooth).")
    input_qos: Literal["sensor_data", "reliable"] = Field(
        "sensor_data", description="sensor_data: best effort, keep last 5 (drivers' QoS); reliable: keep last 10."
    )
    domain_id: int = Field(0, ge=0, le=MAX_DOMAIN_ID, description="The DDS domain (default: $ROS_DOMAIN_ID, else 0).")
    network_interface: str | None = Field(
        None,
        description="Network interface for DDS, e.g. lo (this machine only, unicast discovery) or eth0; "
        "default: Cyclone DDS's own choice (or CYCLONEDDS_URI).",
    )
    sensor: str | None = Field(
        None, description="The LiDAR (e.g. vlp16), to hold the model to the sensor rule; default: not checked."
    )
    any_sensor: bool = Field(False, description="Run a single-sensor model on another sensor's clouds anyway.")
    transport: Literal["auto", "dds", "rclpy"] = Field(
        "auto",
        description="dds (cyclonedds, no ROS needed) | rclpy (a ROS 2 installation's) | auto (rclpy where importable).",
    )

    @field_validator("input_topic", "twist_topic", "odom_topic")
    @classmethod
    def _topic(cls, value: str, info) -> str:
        return check_topic(value, option=info.field_name)

    @field_validator("frame_id", "odom_frame")
    @classmethod
    def _frame(cls, value: str, info) -> str:
        return check_frame_id(value, option=info.field_name)

    @field_validator("backend")
    @classmethod
    def _backend(cls, value: str) -> str:
        if value not in BACKENDS:
            raise ValueError(f"backend {value!r}: known backends are {', '.join(BACKENDS)}")
        return value

    @field_validator("network_interface")
    @classmethod
    def _interface(cls, value: str | None) -> str | None:
        # the name goes into an XML attribute: refuse what would break out of it
        if value is not None and (not value or any(c in value for c in "<>&\"' ")):
            raise ValueError(f"network_interface {value!r}: not an interface name (e.g. lo, eth0)")
        return value

    @field_validator("sensor")
    @classmethod
    def _sensor(cls, value: str | None) -> str | None:
        return None if value is None else get_sensor(value).name  # its table name (kitti -> hdl64e)

    @model_validator(mode="after")
    def _distinct_topics(self) -> Ros2Config:
        topics = [self.input_topic, self.twist_topic, self.odom_topic]
        if len(set(topics)) < 3:
            raise ValueError(f"input_topic, twist_topic and odom_topic must differ, got {topics}")
        return self

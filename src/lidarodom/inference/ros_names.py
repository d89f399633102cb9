"""The ROS names of :mod:`lidarodom.inference.ros_output`: default topics and frames, and their checks."""

from __future__ import annotations

import re

__all__ = [
    "DEFAULT_FRAME_ID",
    "DEFAULT_ODOM_FRAME",
    "DEFAULT_ODOM_TOPIC",
    "DEFAULT_TWIST_TOPIC",
    "check_frame_id",
    "check_topic",
    "sequence_topic",
]

DEFAULT_TWIST_TOPIC = "/lidarodom/twist"
DEFAULT_ODOM_TOPIC = "/lidarodom/odometry"
DEFAULT_FRAME_ID = "base_link"
DEFAULT_ODOM_FRAME = "odom"
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_FRAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_./-]*")


def check_topic(topic: str, *, option: str = "topic") -> str:
    """``topic`` if it is a fully qualified ROS 2 topic name (``/a/b``), else ValueError naming ``option``."""
    tokens = topic.split("/")[1:] if topic.startswith("/") else []
    if not tokens or not all(_TOKEN.fullmatch(t) for t in tokens):
        raise ValueError(
            f"{option} {topic!r}: not a ROS 2 topic name; use '/name/other' (letters, digits and '_', "
            "each part starting with a letter or '_')"
        )
    return topic


def check_frame_id(frame: str, *, option: str = "frame_id") -> str:
    """``frame`` if it is a usable tf2 frame id (no spaces, no leading '/'), else ValueError naming ``option``."""
    if not _FRAME.fullmatch(frame or ""):
        raise ValueError(
            f"{option} {frame!r}: not a tf2 frame id; use letters, digits, '_', '.', '-' or '/' without spaces "
            "and not starting with '/' (e.g. base_link)"
        )
    return frame


def sequence_topic(topic: str, sequence: str) -> str:
    """``topic`` under a namespace for ``sequence`` (``/sequence_00/lidarodom/twist``): one drive per namespace."""
    token = re.sub(r"[^A-Za-z0-9_]", "_", sequence)
    return f"/sequence_{token}{topic}"

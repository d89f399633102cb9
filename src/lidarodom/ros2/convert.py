"""PointCloud2 bytes <-> points, and ROS time <-> seconds: pure numpy, no DDS needed.

A cloud is read by field name (x, y, z, and intensity when present), so any layout a
driver publishes works: the Velodyne driver's ``x y z intensity ring time`` (22 bytes a
point) and the Ouster driver's ``x y z intensity t reflectivity ring ambient range``
(48 bytes, with padding) alike.  :func:`pack_points` writes those two layouts (the test
publisher's, and a way to feed the node from Python).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from lidarodom.sources.rosbag import pointcloud2_to_points

__all__ = [
    "CLOUD_LAYOUTS",
    "FLOAT32",
    "UINT8",
    "UINT16",
    "UINT32",
    "CloudField",
    "cloud_to_points",
    "pack_points",
    "seconds_to_time",
    "time_to_seconds",
]

# sensor_msgs/msg/PointField datatypes (the constants of the message definition)
UINT8, UINT16, UINT32, FLOAT32 = 2, 4, 6, 7
_NUMPY = {UINT8: "u1", UINT16: "u2", UINT32: "u4", FLOAT32: "f4"}


@dataclass(frozen=True)
class CloudField:
    """One PointField: name, byte offset within a point, datatype constant, count."""

    name: str
    offset: int
    datatype: int
    count: int = 1


#: layout name -> (fields, point_step): what the common drivers publish
CLOUD_LAYOUTS: dict[str, tuple[tuple[CloudField, ...], int]] = {
    "velodyne": (
        (
            CloudField("x", 0, FLOAT32),
            CloudField("y", 4, FLOAT32),
            CloudField("z", 8, FLOAT32),
            CloudField("intensity", 12, FLOAT32),
            CloudField("ring", 16, UINT16),
            CloudField("time", 18, FLOAT32),
        ),
        22,
    ),
    "ouster": (
        (
            CloudField("x", 0, FLOAT32),
            CloudField("y", 4, FLOAT32),
            CloudField("z", 8, FLOAT32),
            CloudField("intensity", 16, FLOAT32),
            CloudField("t", 20, UINT32),
            CloudField("reflectivity", 24, UINT16),
            CloudField("ring", 26, UINT16),
            CloudField("ambient", 28, UINT16),
            CloudField("range", 32, UINT32),
        ),
        48,
    ),
}


def cloud_to_points(msg) -> np.ndarray:
    """A PointCloud2 (any object with its fields: ``fields``, ``height``, ``width``, ``point_step``,
    ``row_step``, ``is_bigendian``, ``data`` as bytes or uint8 values) -> float32 (N, 3 or 4):
    x, y, z (+ intensity), in the cloud's order.

    Raises ValueError (a SourceError) when x, y or z is missing or ``data`` is shorter than the
    header says.
    """
    data = msg.data
    if not isinstance(data, (bytes, bytearray, memoryview, np.ndarray)):
        data = bytes(data)  # a list of ints (cyclonedds' sequence<uint8>): C speed, unlike np.asarray
    raw = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data.astype(np.uint8, copy=False)
    need = int(msg.height) * int(msg.row_step)
    if raw.size < need or int(msg.row_step) < int(msg.width) * int(msg.point_step):
        raise ValueError(
            f"PointCloud2 ({msg.height}x{msg.width}, point_step {msg.point_step}, row_step {msg.row_step}) "
            f"holds {raw.size} bytes of data, fewer than its header says ({need})"
        )
    # the rosbag reader's decoder, given the bytes as an array (it reads messages of the same fields)
    view = SimpleNamespace(
        fields=msg.fields,
        is_bigendian=bool(msg.is_bigendian),
        point_step=int(msg.point_step),
        row_step=int(msg.row_step),
        height=int(msg.height),
        width=int(msg.width),
        data=raw.astype(np.uint8, copy=False),
    )
    return pointcloud2_to_points(view)


def pack_points(
    points: np.ndarray, *, layout: str = "velodyne", ring: np.ndarray | None = None
) -> tuple[tuple[CloudField, ...], int, bytes]:
    """(fields, point_step, data) of an unorganised little-endian cloud of ``points`` (N, >=3):
    x, y, z, and intensity from column 3 when there is one (else 0); ``ring`` per point (else 0);
    the other fields (per-point time, reflectivity, ...) are 0."""
    if layout not in CLOUD_LAYOUTS:
        raise ValueError(f"unknown cloud layout {layout!r}; known: {', '.join(CLOUD_LAYOUTS)}")
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"points must be (N, >=3), got {points.shape}")
    fields, step = CLOUD_LAYOUTS[layout]
    dtype = np.dtype(
        {
            "names": [f.name for f in fields],
            "formats": ["<" + _NUMPY[f.datatype] for f in fields],
            "offsets": [f.offset for f in fields],
            "itemsize": step,
        }
    )
    cloud = np.zeros(len(points), dtype)
    for k, name in enumerate(("x", "y", "z")):
        cloud[name] = points[:, k]
    if points.shape[1] > 3:
        cloud["intensity"] = points[:, 3]
    if ring is not None:
        cloud["ring"] = np.asarray(ring)
    return fields, step, cloud.tobytes()


def seconds_to_time(stamp: float) -> tuple[int, int]:
    """(sec, nanosec) of a builtin_interfaces/Time for ``stamp`` [s], rounded to the nanosecond."""
    if not math.isfinite(stamp) or stamp < 0:
        raise ValueError(f"a ROS time must be finite and not negative, got {stamp!r} s")
    ns = int(round(stamp * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def time_to_seconds(sec: int, nanosec: int) -> float:
    """Seconds of a builtin_interfaces/Time."""
    return int(sec) + int(nanosec) * 1e-9

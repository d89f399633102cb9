"""ROS bags via ``rosbags`` (no ROS install): ROS1 ``.bag``, ROS2 ``.db3`` and ``.mcap``.

Scans: ``sensor_msgs/PointCloud2`` (fields x, y, z as float32/float64) or
``velodyne_msgs/VelodyneScan`` (decoded with ``velodyne-decoder``; pass ``model=``,
e.g. ``VLP16``).  Ground truth: ``nav_msgs/Odometry`` or ``geometry_msgs/TwistStamped``
give speed = |linear| and yaw rate = angular.z; ``sensor_msgs/Imu`` (angular_velocity.z)
can supply the yaw rate (``yaw_topic=``), never the speed.

Topics are chosen by ``scan_topic=`` / ``gt_topic=`` / ``yaw_topic=``, or auto-detected
when exactly one topic of a suitable type exists (an error lists the candidates
otherwise).  Times are the messages' header stamps (the driver's convention; the ROS
Velodyne driver stamps a scan with its last packet, i.e. the end of the sweep).
The frame number is the message's index on the scan topic.

Scans only (``truth=False``): no ground-truth topic is picked and none of its messages is
read or deserialised (``gt_topic=`` and ``yaw_topic=`` are refused); labels are NaN.  A bag
with no Odometry/TwistStamped topic, or several, then reads as well.
"""

from __future__ import annotations

import logging
import os
import struct
import threading
from pathlib import Path

import numpy as np

from lidarodom.sensors import sensor_of_model
from lidarodom.sources.base import (
    NO_TRUTH,
    Sequence,
    SourceError,
    TransitionLabels,
    check_times,
    no_labels,
    refuse_truth_options,
    require_extra,
)
from lidarodom.sources.streams import GroundTruthStream

__all__ = ["RosbagSequence", "bag_paths", "open_rosbag", "pointcloud2_to_points"]

log = logging.getLogger(__name__)
SCAN_TYPES = ("sensor_msgs/msg/PointCloud2", "velodyne_msgs/msg/VelodyneScan")
GT_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped")
IMU_TYPE = "sensor_msgs/msg/Imu"
_PF_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def pointcloud2_to_points(msg) -> np.ndarray:
    """A deserialised PointCloud2 -> float32 (N, 3 or 4): x, y, z (+ intensity)."""
    fields = {f.name: f for f in msg.fields}
    missing = {"x", "y", "z"} - set(fields)
    if missing:
        raise SourceError(f"PointCloud2 lacks field(s) {sorted(missing)} (has {sorted(fields)})")
    names = ["x", "y", "z"] + [n for n in ("intensity",) if n in fields]
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": names,
            "offsets": [fields[n].offset for n in names],
            "formats": [order + _PF_DTYPES[fields[n].datatype] for n in names],
            "itemsize": msg.point_step,
        }
    )
    data = np.asarray(msg.data, dtype=np.uint8)
    rows = data[: msg.height * msg.row_step].reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step]
    cloud = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    return np.stack([cloud[n].astype(np.float32) for n in names], axis=1)


def bag_paths(path: str | os.PathLike) -> list[Path]:
    """What ``rosbags``' AnyReader opens for the bag at ``path``, for every reader of a bag.

    A ROS 2 bag folder (``metadata.yaml``, which lists its one or several ``.db3``/``.mcap``
    files) is itself; a ``.db3``/``.mcap`` inside such a folder is that folder (the bag is the
    folder: all its files, its metadata); a bare ``.mcap``/``.db3`` or a ROS 1 ``.bag`` file is
    itself; a folder without ``metadata.yaml`` holding ROS 1 ``.bag`` files (a split bag) is
    those files, in name order, or its only ``.mcap``/``.db3``.  SourceError otherwise.
    """
    path = Path(path)
    if path.is_dir():
        return _folder_bag_paths(path)
    if path.suffix == ".bag":
        return [path]
    if path.suffix in (".db3", ".mcap"):
        return [path.parent] if (path.parent / "metadata.yaml").is_file() else [path]
    raise SourceError(f"{path}: not a ROS bag (.bag, .db3, .mcap or a ROS 2 bag folder)")


def _folder_bag_paths(folder: Path) -> list[Path]:
    if (folder / "metadata.yaml").is_file():
        return [folder]
    bags = sorted(folder.glob("*.bag"))
    ros2 = sorted(p for p in folder.iterdir() if p.suffix in (".db3", ".mcap") and p.is_file())
    if bags and not ros2:
        return bags  # AnyReader reads several ROS 1 bags as one recording
    if len(ros2) == 1 and not bags:
        return ros2
    if not bags and not ros2:
        raise SourceError(f"{folder}: not a ROS bag folder (no metadata.yaml, no .bag, .db3 or .mcap file)")
    names = [p.name for p in bags + ros2]
    raise SourceError(
        f"{folder}: no metadata.yaml and several bag files {names}, which do not make one bag; give one file"
    )


_bag_paths = bag_paths  # the old private name, kept while callers move to bag_paths


def _open_reader(path: Path):
    rosbags = require_extra("rosbags.highlevel", "ros")
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = rosbags.AnyReader(bag_paths(path), default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except SourceError:
        raise
    except Exception as exc:  # rosbags raises its own error types for corrupt files
        raise SourceError(f"{path}: cannot open as a ROS bag ({type(exc).__name__}: {exc})") from None
    return reader


def _pick(reader, path: Path, wanted: str | None, types: tuple[str, ...], what: str) -> str | None:
    topics = {c.topic: c.msgtype for c in reader.connections}
    if wanted is not None:
        if wanted not in topics:
            raise SourceError(f"{path}: no topic {wanted!r}; topics: {sorted(topics)}")
        if topics[wanted] not in types:
            raise SourceError(f"{path}: topic {wanted!r} is {topics[wanted]}, expected one of {types} for {what}")
        return wanted
    found = sorted(t for t, ty in topics.items() if ty in types)
    if len(found) > 1:
        raise SourceError(f"{path}: several {what} topics {found}; choose one with the {what}_topic option")
    return found[0] if found else None


def _stamp(raw: bytes) -> float:
    # ROS1 Header: seq u32, then stamp (u32 s, u32 ns); CDR: 4-byte encapsulation, then
    # stamp (i32 s, u32 ns).  Either way the stamp sits at bytes 4..12, little-endian.
    sec, nsec = struct.unpack_from("<iI", raw, 4)
    return sec + nsec * 1e-9


class RosbagSequence(Sequence):
    """The scans on one topic of one bag, with ground truth from other topics."""

    format = "rosbag"

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        scan_topic: str | None = None,
        gt_topic: str | None = None,
        yaw_topic: str | None = None,
        model: str | None = None,
        truth: bool = True,
    ) -> None:
        """``truth=False``: scans only, no ground-truth topic is picked or read."""
        super().__init__()
        self.path = Path(path)
        self.truth = truth
        refuse_truth_options(truth, where=self.path, gt_topic=(gt_topic, None), yaw_topic=(yaw_topic, None))
        self.model = model
        self.sensor = sensor_of_model(model)
        self.gt_topic = self.yaw_topic = None
        self.speed_stream = self.yaw_stream = None
        reader = _open_reader(self.path)
        try:
            self.scan_topic = _pick(reader, self.path, scan_topic, SCAN_TYPES, "scan")
            if self.scan_topic is None:
                raise SourceError(f"{self.path}: no PointCloud2 or VelodyneScan topic")
            self.name = f"{self.path.stem}{self.scan_topic.replace('/', '_')}"
            if truth:
                self._pick_truth(reader, gt_topic, yaw_topic)
            self._index_scans(reader)
            if truth:
                self.speed_stream = self._read_gt(reader, self.gt_topic)
                self.yaw_stream = self._read_gt(reader, self.yaw_topic) if self.yaw_topic else self.speed_stream
        finally:
            reader.close()
        self._readers: dict[int, object] = {}  # one open reader per thread, for random access

    def _pick_truth(self, reader, gt_topic: str | None, yaw_topic: str | None) -> None:
        self.gt_topic = _pick(reader, self.path, gt_topic, GT_TYPES, "gt")
        self.yaw_topic = _pick(reader, self.path, yaw_topic, (IMU_TYPE,), "yaw") if yaw_topic else None
        if self.gt_topic is None:
            raise SourceError(
                f"{self.path}: no Odometry or TwistStamped topic for the speed; "
                f"topics: {sorted({c.topic for c in reader.connections})}"
            )

    def _index_scans(self, reader) -> None:
        conns = [c for c in reader.connections if c.topic == self.scan_topic]
        self.msgtype = conns[0].msgtype
        log_ns, stamps = [], []
        try:
            for _, ns, raw in reader.messages(connections=conns):
                log_ns.append(ns)
                stamps.append(_stamp(raw))
        except Exception as exc:
            raise SourceError(
                f"{self.path}: topic {self.scan_topic}: message {len(log_ns)}: unreadable "
                f"({type(exc).__name__}: {exc}); the bag is corrupt"
            ) from None
        if not stamps:
            raise SourceError(f"{self.path}: topic {self.scan_topic} has no messages")
        self.log_ns = np.array(log_ns, dtype=np.int64)
        self.frame_numbers = np.arange(len(stamps), dtype=np.int64)
        self.times = check_times(np.array(stamps), where=f"{self.path} topic {self.scan_topic} (header stamps)")

    def _read_gt(self, reader, topic: str) -> GroundTruthStream:
        conns = [c for c in reader.connections if c.topic == topic]
        t, speed, yaw = [], [], []
        for k, (conn, _, raw) in enumerate(reader.messages(connections=conns)):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise SourceError(f"{self.path}: topic {topic}: message {k}: unreadable ({exc})") from None
            if conn.msgtype == IMU_TYPE:
                twist = None  # yaw rate only
            else:
                twist = msg.twist.twist if conn.msgtype == GT_TYPES[0] else msg.twist  # Odometry | TwistStamped
            lin = (twist.linear.x, twist.linear.y, twist.linear.z) if twist else (np.nan,) * 3
            t.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            speed.append(float(np.linalg.norm(lin)))
            yaw.append(twist.angular.z if twist else msg.angular_velocity.z)
        if len(t) < 2:
            raise SourceError(f"{self.path}: topic {topic}: fewer than two ground-truth messages")
        times = check_times(np.array(t), where=f"{self.path} topic {topic} (header stamps)")
        return GroundTruthStream(times, np.array(speed), np.array(yaw), f"topic:{topic}")

    def __getstate__(self) -> dict:  # an open reader does not cross processes
        return {**self.__dict__, "_readers": {}}

    def close(self) -> None:
        """Close the readers kept open for random access (reopened on the next read)."""
        readers, self._readers = getattr(self, "_readers", {}), {}
        for reader in readers.values():
            reader.close()

    def __del__(self) -> None:
        self.close()

    def read_points(self, i: int) -> np.ndarray:
        reader = self._readers.get(threading.get_ident())
        if reader is None:
            reader = self._readers[threading.get_ident()] = _open_reader(self.path)
        conns = [c for c in reader.connections if c.topic == self.scan_topic]
        ns = int(self.log_ns[i])
        ordinal = int(i - np.searchsorted(self.log_ns, ns))  # several messages may share a log time
        try:
            msgs = [(c, raw) for c, _, raw in reader.messages(connections=conns, start=ns, stop=ns + 1)]
            conn, raw = msgs[ordinal]
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype == SCAN_TYPES[0]:
                return pointcloud2_to_points(msg)
            return self._decode_velodyne(msg)
        except SourceError as exc:
            raise SourceError(f"{self.describe(i)}: {exc}") from None
        except Exception as exc:
            raise SourceError(f"{self.describe(i)}: unreadable scan message ({type(exc).__name__}: {exc})") from None

    def _decode_velodyne(self, msg) -> np.ndarray:
        # The packets are handed over explicitly: decode_message expects rospy's classes.
        vd = require_extra("velodyne_decoder", "pcap")
        if self.model is None:
            raise SourceError(
                f"{self.path}: topic {self.scan_topic} holds VelodyneScan packets; pass model= "
                f"(one of {list(vd.Model.__members__)})"
            )
        config = vd.Config()
        try:
            config.model = getattr(vd.Model, self.model.upper().replace("-", "_"))
        except AttributeError:
            raise SourceError(f"unknown Velodyne model {self.model!r}; known: {list(vd.Model.__members__)}") from None
        packets = vd.PacketVector()
        for p in msg.packets:
            packets.append(vd.VelodynePacket(p.stamp.sec + p.stamp.nanosec * 1e-9, bytes(p.data)))
        _, points = vd.ScanDecoder(config).decode(packets)
        return np.asarray(points[:, :4], dtype=np.float32)

    def describe(self, i: int) -> str:
        return f"{self.path}, topic {self.scan_topic}, frame {int(self.frame_numbers[i])}"

    def labels(self, kept: np.ndarray) -> TransitionLabels:
        # Its own: the speed and the yaw rate may come from two topics (yaw_topic=), two streams.
        kept = np.asarray(kept, dtype=np.int64)
        if not self.truth:
            return no_labels(kept)
        t = self.times[kept]
        a = self.speed_stream.labels_for(t)
        b = self.yaw_stream.labels_for(t) if self.yaw_stream is not self.speed_stream else a
        src = a.source if b is a else f"{a.source}+{b.source}"
        return TransitionLabels(a.speed, b.yaw_rate, src)

    def key_options(self) -> dict:
        if not self.truth:
            return {"scan_topic": self.scan_topic, "labels": NO_TRUTH}
        return {"scan_topic": self.scan_topic, "gt_topic": self.gt_topic, "yaw_topic": self.yaw_topic}


def open_rosbag(path: str | os.PathLike, *, truth: bool = True, **opts) -> list[RosbagSequence]:
    """The one bag at ``path`` as one sequence (``truth=False``: scans only, no ground-truth topic read)."""
    return [RosbagSequence(path, truth=truth, **opts)]

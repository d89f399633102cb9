"""Estimates as ROS 2 messages in a rosbag2 (MCAP storage): what a fusion filter (robot_localization, an EKF) reads.

Per estimate, two messages stamped with the scan time (``header.stamp``; the MCAP log
time is the same instant):

* ``geometry_msgs/msg/TwistWithCovarianceStamped`` on ``twist_topic`` (frame ``frame_id``,
  e.g. ``base_link``): ``linear.x`` = speed [m/s], ``angular.z`` = yaw rate [rad/s], the
  6x6 covariance from sigma (:mod:`lidarodom.inference.uncertainty`);
* ``nav_msgs/msg/Odometry`` on ``odom_topic``: the dead-reckoned pose in ``odom_frame``
  (the exact arcs of :func:`lidarodom.evaluation.trajectory.dead_reckon`, from the origin at
  the first estimate), its first-order covariance (independent errors assumed: a lower
  bound), and the same twist with ``child_frame_id`` = ``frame_id``.

An estimate that is not valid (``Estimate.valid``: its quality below ``VALID_QUALITY``) is
written as any other, at the scan rate, but with its twist variances (in both messages, and
those its pose covariance grows by) times ``INVALID_VARIANCE_FACTOR``
(:func:`~lidarodom.inference.uncertainty.output_sigma`): the covariance is what carries the
flag, as neither message has a field for a quality; a filter that trusts covariances gives
it no weight.  An estimate whose sigma (or value) is not finite and positive is never
written: it is flagged, counted (:attr:`McapEstimateWriter.flagged`) and logged.

The output is a rosbag2 folder (:mod:`lidarodom.inference.ros_bag`): ``drive.mcap`` gives
``drive/drive.mcap`` and ``drive/metadata.yaml``, with the MCAP ``ros2`` profile's records (QoS
on every channel, ``ROS_DISTRO``).  The folder is built under a temporary name beside the
target and renamed by :meth:`McapEstimateWriter.close`; a failure (or :meth:`discard`) removes
it, so no complete-looking bag is left behind.  Streaming (the default, ``live``'s recording)
the temporary folder is ``drive.partial`` and every estimate is flushed to its MCAP as its own
chunk, so a killed process leaves a readable recording of all but its last estimate
(:func:`~lidarodom.inference.ros_bag.recover_bag`); a batch writer (``predict``,
``streaming=False``) uses a hidden name and one chunk per megabyte.

Stamps are the scans' own.  Drives of one recording share one timeline: a drive whose first
stamp is not after the last stamp of the drives written before it (KITTI: every sequence's
``times.txt`` starts at 0) has all its stamps moved later by whole seconds, the fewest that
start it at least 1 s after them; the first drive, and drives that do not overlap, keep theirs.
The metadata record ``lidarodom`` says what was moved (``time_offset_s.SEQUENCE``), where sigma
came from (``sigma_source``), the frames, how many estimates were written, flagged and written
as not valid (``invalid``), and the rule (``valid_quality``, ``invalid_variance_factor``).

Serialisation and the message definitions come from ``rosbags`` (its ROS 2 Humble type
store), the container from ``mcap``: both in the ``ros`` extra.  With :meth:`copy_bag`
the input ROS bag's own messages go into the same file (ROS 1 messages converted to CDR).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lidarodom.inference.estimate import VALID_QUALITY
from lidarodom.inference.ros_bag import ROS_DISTRO, BagFolder, cdr_converter, channel_metadata, ros2_typestore
from lidarodom.inference.ros_names import (
    DEFAULT_FRAME_ID,
    DEFAULT_ODOM_FRAME,
    DEFAULT_ODOM_TOPIC,
    DEFAULT_TWIST_TOPIC,
    check_frame_id,
    check_topic,
    sequence_topic,
)
from lidarodom.inference.uncertainty import (
    INVALID_VARIANCE_FACTOR,
    ModelSigma,
    output_sigma,
    pose_covariance,
    propagate_pose,
    twist_covariance,
    usable_sigma,
)
from lidarodom.optional import require

__all__ = [
    "DEFAULT_FRAME_ID",
    "DEFAULT_ODOM_FRAME",
    "DEFAULT_ODOM_TOPIC",
    "DEFAULT_TWIST_TOPIC",
    "McapEstimateWriter",
    "check_frame_id",
    "check_topic",
    "sequence_topic",
]

log = logging.getLogger(__name__)

TWIST_TYPE = "geometry_msgs/msg/TwistWithCovarianceStamped"
ODOM_TYPE = "nav_msgs/msg/Odometry"


def _ns(stamp: float) -> int:
    return int(round(stamp * 1e9))


@dataclass
class _Track:
    """One drive's channels and dead-reckoned pose."""

    twist_channel: int
    odom_channel: int
    state: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cov: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    sequence: int = 0
    offset_ns: int = 0  # added to its stamps: whole seconds that keep it off the drives before it
    last_ns: int = -1  # its latest stamp as written (offset included)


class McapEstimateWriter:
    """Writes estimates (and optionally an input bag) to ``path``; see the module docstring."""

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        sigma: ModelSigma | None,
        frame_id: str = DEFAULT_FRAME_ID,
        odom_frame: str = DEFAULT_ODOM_FRAME,
        twist_topic: str = DEFAULT_TWIST_TOPIC,
        odom_topic: str = DEFAULT_ODOM_TOPIC,
        metadata: dict[str, str] | None = None,
        streaming: bool = True,
        force: bool = False,
    ) -> None:
        """``streaming``: write to ``PATH.partial``, flushed per estimate (see the module docstring);
        ``force``: record over a ``PATH.partial`` left by an earlier run (else FileExistsError)."""
        self.frame_id = check_frame_id(frame_id, option="--frame-id")
        self.odom_frame = check_frame_id(odom_frame, option="--odom-frame")
        self.twist_topic = check_topic(twist_topic, option="--twist-topic")
        self.odom_topic = check_topic(odom_topic, option="--odom-topic")
        if self.twist_topic == self.odom_topic:
            raise ValueError(f"--twist-topic and --odom-topic are both {twist_topic!r}; give them different names")
        self.sigma = sigma
        self.metadata = dict(metadata or {})
        mcap_writer = require("mcap.writer", extra="ros", purpose="writing MCAP needs the 'ros' extra (mcap)")
        require("rosbags.typesys", extra="ros", purpose="writing ROS 2 messages needs the 'ros' extra (rosbags)")
        from rosbags.typesys import Stores, get_typestore

        self._ts = get_typestore(Stores.ROS2_HUMBLE)
        self.streaming = bool(streaming)
        self._file = BagFolder(path, streaming=self.streaming, force=force)
        self.bag, self.path = self._file.bag, self._file.final_mcap  # the rosbag2 folder, the MCAP in it
        # an mcap without Writer.flush() cannot end a chunk on demand: one chunk per message then
        chunk_size = 1 if self.streaming and not hasattr(mcap_writer.Writer, "flush") else 1024 * 1024
        try:
            self._writer = mcap_writer.Writer(
                self._file.file, chunk_size=chunk_size, compression=_compression(mcap_writer)
            )
            self._writer.start(profile="ros2", library="lidarodom")
            self._writer.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})  # as rosbag2's own MCAP plugin
            if self.streaming:  # a valid MCAP start on disk from the first moment
                self._file.flush()
        except BaseException:
            self._file.discard()
            raise
        self._schemas: dict[str, int] = {}
        self._topics: set[str] = set()
        self._tracks: dict[str, _Track] = {}
        self.written = 0
        self.invalid = 0  # of those written, estimates that are not valid (written with inflated covariances)
        self._kept = False
        self.flagged: list[str] = []  # "where: why" of each estimate not written
        self.copied = 0  # messages of the input bag
        self.sigma_sources: set[str] = set()
        self._closed = False

    # -- channels ---------------------------------------------------------------------------
    def _schema(self, msgtype: str, typestore=None) -> int:
        if msgtype not in self._schemas:
            text, _ = (typestore or self._ts).generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", text.encode())
        return self._schemas[msgtype]

    def _channel(self, topic: str, msgtype: str, typestore=None, qos: str | None = None) -> int:
        if topic in self._topics:
            raise ValueError(f"topic {topic!r} is written twice (an input topic of the same name?); rename ours")
        self._topics.add(topic)
        try:
            type_hash = (typestore or self._ts).hash_rihs01(msgtype)
        except Exception:  # a type rosbags cannot hash (an odd input definition): the hash is optional
            type_hash = ""
        meta = channel_metadata(qos, type_hash)
        return self._writer.register_channel(topic, "cdr", self._schema(msgtype, typestore), meta)

    def _track(self, sequence: str | None, first_ns: int) -> _Track:
        """The drive's channels; a new drive that would start before the earlier ones end is moved later."""
        key = sequence or ""
        if key not in self._tracks:
            twist, odom = self.twist_topic, self.odom_topic
            if sequence is not None:
                twist, odom = sequence_topic(twist, sequence), sequence_topic(odom, sequence)
            track = _Track(self._channel(twist, TWIST_TYPE), self._channel(odom, ODOM_TYPE))
            end = max((t.last_ns for t in self._tracks.values()), default=-1)
            if self._tracks and first_ns <= end:  # e.g. KITTI: every sequence's times.txt starts at 0
                shift_ns = end + 1_000_000_000 - first_ns  # what starts it 1 s after them
                track.offset_ns = -(-shift_ns // 1_000_000_000) * 1_000_000_000  # rounded up to whole seconds
                log.info("%s: stamps moved %d s later, after the drives before it", key, track.offset_ns // 10**9)
            self._tracks[key] = track
        return self._tracks[key]

    @property
    def time_offsets(self) -> dict[str, int]:
        """Whole seconds added to the stamps of each drive that was moved (module docstring), by sequence."""
        return {key: t.offset_ns // 1_000_000_000 for key, t in self._tracks.items() if t.offset_ns}

    # -- estimates --------------------------------------------------------------------------
    def add(self, estimate, *, sequence: str | None = None, where: str | None = None) -> bool:
        """Write one :class:`~lidarodom.inference.predictor.Estimate`; False when it was flagged instead.

        ``sequence`` (None: the plain topics) puts the drive under its own namespace
        (:func:`sequence_topic`), with its own dead-reckoned pose from the origin.
        """
        where = where or f"t={estimate.stamp:.6f}"
        try:
            return self._add(estimate, sequence, where)
        except BaseException:
            self._abandon()
            raise

    def _add(self, estimate, sequence: str | None, where: str) -> bool:
        sigma = output_sigma(estimate, self.sigma)  # inflated when the estimate is not valid
        if sigma is None:
            raise ValueError(
                "no sigma for the covariance: the model carries no validation RMS (checkpoint metrics "
                "val_rms_speed_kmh, val_rms_yaw_degs) and no sigma of its own; give it explicitly"
            )
        s_v, s_w, source = sigma
        v, w, dt = float(estimate.speed), float(estimate.yaw_rate), float(estimate.dt)
        if not usable_sigma(s_v, s_w) or not all(math.isfinite(a) for a in (v, w, dt)):
            reason = f"sigma ({s_v!r} m/s, {s_w!r} rad/s)" if not usable_sigma(s_v, s_w) else "a non-finite value"
            self.flagged.append(f"{where}: {reason}; not written")
            log.warning("estimate at %s not written to %s: %s", where, self.path, reason)
            return False
        stamp_ns = _ns(float(estimate.stamp))
        if stamp_ns < 0:
            raise ValueError(f"{where}: the scan time {estimate.stamp} s is negative; MCAP log times start at 0")
        track = self._track(sequence, stamp_ns)
        stamp_ns += track.offset_ns
        track.last_ns = max(track.last_ns, stamp_ns)
        self.sigma_sources.add(source)
        track.state, track.cov = propagate_pose(track.state, track.cov, v, w, dt, s_v**2, s_w**2)
        self._write_messages(track, stamp_ns, self._twist(v, w, twist_covariance(s_v, s_w)))
        self.written += 1
        self.invalid += not getattr(estimate, "valid", True)
        if self.streaming:  # this estimate's chunk onto the disk now: a crash keeps it
            if hasattr(self._writer, "flush"):
                self._writer.flush()
            self._file.flush()
        return True

    def _write_messages(self, track: _Track, stamp_ns: int, twist) -> None:
        """The twist and the odometry (``track``'s pose, the same ``twist``) at ``stamp_ns``."""
        ts = self._ts.types
        msg = ts[TWIST_TYPE](header=self._header(stamp_ns, self.frame_id), twist=twist)
        self._writer.add_message(
            track.twist_channel, stamp_ns, self._ts.serialize_cdr(msg, TWIST_TYPE), stamp_ns, track.sequence
        )
        x, y, yaw = track.state
        pose = ts["geometry_msgs/msg/PoseWithCovariance"](
            pose=ts["geometry_msgs/msg/Pose"](
                position=ts["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                orientation=ts["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
            ),
            covariance=pose_covariance(track.cov),
        )
        odom = ts[ODOM_TYPE](
            header=self._header(stamp_ns, self.odom_frame), child_frame_id=self.frame_id, pose=pose, twist=twist
        )
        self._writer.add_message(
            track.odom_channel, stamp_ns, self._ts.serialize_cdr(odom, ODOM_TYPE), stamp_ns, track.sequence
        )
        track.sequence += 1

    def _header(self, stamp_ns: int, frame: str):
        ts = self._ts.types
        stamp = ts["builtin_interfaces/msg/Time"](sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        return ts["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def _twist(self, v: float, w: float, covariance: np.ndarray):
        ts = self._ts.types
        vec = ts["geometry_msgs/msg/Vector3"]
        twist = ts["geometry_msgs/msg/Twist"](linear=vec(x=v, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=w))
        return ts["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=covariance)

    # -- the input bag ----------------------------------------------------------------------
    def copy_bag(self, path: str | os.PathLike, *, bag_paths: list[Path] | None = None) -> int:
        """Copy every message of the ROS bag at ``path`` (ROS 1 or 2) into this file; the number copied."""
        try:
            return self._copy_bag(Path(path), bag_paths)
        except BaseException:
            self.discard()
            raise

    def _copy_bag(self, path: Path, bag_paths: list[Path] | None) -> int:
        from rosbags.highlevel import AnyReader

        paths = bag_paths or [path]
        try:
            reader = AnyReader(paths, default_typestore=self._ts)
            reader.open()
        except Exception as exc:
            raise ValueError(f"{path}: cannot open as a ROS bag ({type(exc).__name__}: {exc})") from None
        try:
            target, converters = ros2_typestore(reader), {}
            channels = {}
            for conn in reader.connections:
                channels[conn.id] = self._channel(conn.topic, conn.msgtype, target, _offered_qos(conn))
                converters[conn.id] = cdr_converter(reader, target, conn.msgtype)
            for conn, log_ns, raw in reader.messages():
                data = bytes(converters[conn.id](raw))
                self._writer.add_message(channels[conn.id], int(log_ns), data, int(log_ns))
                self.copied += 1
        finally:
            reader.close()
        return self.copied

    # -- the end ----------------------------------------------------------------------------
    def close(self) -> Path:
        """Write the metadata, the index and metadata.yaml, and rename the bag folder into place; the folder."""
        if self._closed:  # a second close gives what the first did: the bag folder
            return self.bag
        try:
            meta = {
                "frame_id": self.frame_id,
                "odom_frame": self.odom_frame,
                "twist_topic": self.twist_topic,
                "odom_topic": self.odom_topic,
                "written": str(self.written),
                "flagged": str(len(self.flagged)),
                "invalid": str(self.invalid),
                "valid_quality": repr(VALID_QUALITY),
                "invalid_variance_factor": repr(INVALID_VARIANCE_FACTOR),
                "copied_input_messages": str(self.copied),
                **(self.sigma.as_metadata() if self.sigma else {}),
                **self.metadata,
            }
            if self.sigma_sources:
                meta["sigma_source"] = ",".join(sorted(self.sigma_sources))
            meta |= {f"time_offset_s.{key}": str(offset) for key, offset in self.time_offsets.items()}
            self._writer.add_metadata("lidarodom", meta)
            self._writer.finish()
            self._closed = True
            return self._file.commit()
        except BaseException:
            self._abandon()
            raise

    @property
    def kept_partial(self) -> Path | None:
        """The ``BAG.partial`` folder a failed streaming recording left for recovery (None: nothing kept)."""
        return self._file.folder if self._kept else None

    def _abandon(self) -> None:
        """After a failed write: drop a recording that holds nothing yet; keep a streaming one that does,
        as ``PATH.partial`` (a crash would have kept it too: a disk-full flush must not lose the drive)."""
        if self.streaming and self.written > 0:
            self._closed = self._kept = True
            self._file.keep()
        else:
            self.discard()

    def discard(self) -> None:
        """Drop everything written so far (the target path is untouched)."""
        self._closed = True
        self._file.discard()

    def __enter__(self) -> McapEstimateWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.discard()


def _offered_qos(conn) -> str | None:
    """A ROS 2 input connection's own offered QoS, as rosbag2 writes it (None: the default profile)."""
    profiles = getattr(getattr(conn, "ext", None), "offered_qos_profiles", None)
    if not profiles:
        return None
    from rosbags.rosbag2.metadata import dump_qos_v8

    return dump_qos_v8(list(profiles)) if not isinstance(profiles, str) else profiles


def _compression(mcap_writer):
    """zstd when zstandard is installed (mcap's default), else none."""
    try:
        import zstandard  # noqa: F401 - only whether it imports
    except ImportError:
        return mcap_writer.CompressionType.NONE
    return mcap_writer.CompressionType.ZSTD

"""A streaming recording: on disk estimate by estimate in the BAG.partial folder, recoverable after a crash."""

from __future__ import annotations

import math
import shutil

import pytest

from lidarodom.inference.predictor import Estimate
from lidarodom.inference.uncertainty import ModelSigma

pytest.importorskip("rosbags", reason="needs the 'ros' extra")
pytest.importorskip("mcap", reason="needs the 'ros' extra (mcap)")
mcap_ros2_reader = pytest.importorskip("mcap_ros2.reader", reason="needs the 'ros' extra (mcap-ros2-support)")

from lidarodom.inference.mcap_recovery import PartialRecordingExists, partial_path, recover_mcap  # noqa: E402
from lidarodom.inference.ros_bag import recover_bag  # noqa: E402
from lidarodom.inference.ros_output import McapEstimateWriter  # noqa: E402

SIGMA = ModelSigma(1.0, math.radians(2.0), "validation_rms")
TWIST = "/lidarodom/twist"


def _estimate(k: int) -> Estimate:
    return Estimate(10.0 + k, 0.1, 100.0 + 0.1 * k, 0.0, 0.1)


def _linear_twists(path) -> list[float]:
    """Speeds of the twists the mcap readers get out of ``path`` read linearly, up to where it ends."""
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    speeds = []
    with open(path, "rb") as fh:
        reader = NonSeekingReader(fh, decoder_factories=[DecoderFactory()])
        try:
            for _s, channel, _m, msg in reader.iter_decoded_messages(log_time_order=False):
                if channel.topic == TWIST:
                    speeds.append(msg.twist.twist.linear.x)
        except Exception:  # the end of a file without a footer
            pass
    return speeds


def _indexed_twists(path) -> list[float]:
    return [m.ros_msg.twist.twist.linear.x for m in mcap_ros2_reader.read_ros2_messages(str(path), topics=[TWIST])]


def _writing(writer):
    """The MCAP a streaming writer is writing: BAG.partial/NAME.mcap."""
    return partial_path(writer.bag) / writer.path.name


def _crash(tmp_path, n: int):
    """A streaming writer after ``n`` estimates, copied as a kill -9 would leave it (never closed)."""
    writer = McapEstimateWriter(tmp_path / "drive.mcap", sigma=SIGMA)
    for k in range(n):
        writer.add(_estimate(k))
    left = tmp_path / "left.mcap.partial"
    shutil.copy(_writing(writer), left)
    return writer, left


def test_every_estimate_is_on_disk_as_soon_as_it_is_added(tmp_path):
    writer, left = _crash(tmp_path, 5)
    assert not writer.bag.exists() and _writing(writer) == tmp_path / "drive.partial" / "drive.mcap"
    assert _linear_twists(left) == [10.0, 11.0, 12.0, 13.0, 14.0]
    writer.close()
    assert writer.path == tmp_path / "drive" / "drive.mcap" and (tmp_path / "drive" / "metadata.yaml").is_file()
    assert _indexed_twists(writer.path) == [10.0, 11.0, 12.0, 13.0, 14.0]
    assert not partial_path(writer.bag).exists()


def test_recovery_writes_a_complete_indexed_copy(tmp_path):
    writer, left = _crash(tmp_path, 4)
    writer.discard()
    assert list(tmp_path.iterdir()) == [left]  # discard removes its partial file
    recovery = recover_mcap(left, tmp_path / "recovered.mcap")
    assert recovery.messages == 8 and not recovery.complete and "summary" in recovery.stopped_by
    assert _indexed_twists(recovery.path) == [10.0, 11.0, 12.0, 13.0]
    odometry = list(mcap_ros2_reader.read_ros2_messages(str(recovery.path), topics=["/lidarodom/odometry"]))
    assert odometry[-1].ros_msg.pose.pose.position.x > 0  # the dead-reckoned pose came along


def test_a_cut_last_chunk_costs_only_its_estimate(tmp_path):
    writer, left = _crash(tmp_path, 5)
    five = left.stat().st_size
    writer.add(_estimate(5))
    data = _writing(writer).read_bytes()
    left.write_bytes(data[: (five + len(data)) // 2])  # killed in the middle of writing the sixth estimate
    writer.discard()
    assert len(_linear_twists(left)) >= 5
    recovery = recover_mcap(left, tmp_path / "recovered.mcap")
    assert _indexed_twists(recovery.path) == [10.0, 11.0, 12.0, 13.0, 14.0]
    assert not recovery.complete and recovery.messages == 10


def test_a_complete_file_is_copied_whole(tmp_path):
    with McapEstimateWriter(tmp_path / "drive.mcap", sigma=SIGMA) as writer:
        writer.add(_estimate(0))
    recovery = recover_mcap(writer.path, tmp_path / "copy.mcap")
    assert recovery.complete and recovery.messages == 2 and _indexed_twists(recovery.path) == [10.0]


def test_a_partial_recording_is_never_recorded_over_without_force(tmp_path):
    left = tmp_path / "drive.partial" / "drive.mcap"
    left.parent.mkdir()
    left.write_bytes(b"the only copy of a crashed drive")
    with pytest.raises(PartialRecordingExists, match=r"drive\.partial: exists.*recover_bag.*--force"):
        McapEstimateWriter(tmp_path / "drive.mcap", sigma=SIGMA)
    assert left.read_bytes() == b"the only copy of a crashed drive" and not (tmp_path / "drive").exists()
    with McapEstimateWriter(tmp_path / "drive.mcap", sigma=SIGMA, force=True) as writer:
        writer.add(_estimate(0))
    assert _indexed_twists(writer.path) == [10.0] and not left.parent.exists()


def test_a_batchwriter_uses_no_partial_folder(tmp_path):
    (tmp_path / "e.partial").write_bytes(b"mine")
    with McapEstimateWriter(tmp_path / "e.mcap", sigma=SIGMA, streaming=False) as writer:
        writer.add(_estimate(0))
    assert (tmp_path / "e.partial").read_bytes() == b"mine" and _indexed_twists(writer.path) == [10.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e", "e.partial"]


def test_a_crashed_recording_is_recovered_into_a_rosbag2(tmp_path):
    writer, _ = _crash(tmp_path, 3)
    crashed = partial_path(writer.bag)  # what kill -9 leaves: the folder, its MCAP without a summary
    shutil.copytree(crashed, tmp_path / "drive.partial.copy")
    writer.discard()  # (the crash)
    shutil.copytree(tmp_path / "drive.partial.copy", crashed)
    recovery = recover_bag(crashed)
    assert recovery.path == tmp_path / "drive" / "drive.mcap" and recovery.messages == 6 and not recovery.complete
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(tmp_path / "drive") as reader:  # a rosbag2: metadata.yaml, QoS on every connection
        assert all(c.ext.offered_qos_profiles for c in reader.connections) and reader.ros_distro == "humble"
        speeds = [
            ts.deserialize_cdr(raw, c.msgtype).twist.twist.linear.x
            for c, _, raw in reader.messages()
            if c.topic == TWIST
        ]
    assert speeds == [10.0, 11.0, 12.0] and crashed.is_dir()  # the partial stays until the user removes it
    with pytest.raises(FileExistsError, match="drive: exists"):
        recover_bag(crashed)


def test_recovery_refuses_what_it_cannot_read_or_must_not_overwrite(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap at all")
    with pytest.raises(ValueError, match=r"junk\.mcap: not an MCAP file"):
        recover_mcap(tmp_path / "junk.mcap", tmp_path / "out.mcap")
    (tmp_path / "out.mcap").write_text("mine")
    with pytest.raises(FileExistsError, match="out.mcap: exists"):
        recover_mcap(tmp_path / "junk.mcap", tmp_path / "out.mcap")
    assert (tmp_path / "out.mcap").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == [
        "junk.mcap",
        "out.mcap",
    ]


def test_a_failed_write_keeps_what_was_recorded(tmp_path):
    """One bad estimate (or a full disk) after hours of driving must not delete the recording: the
    partial file stays, as a crash would have left it; a recording that holds nothing yet is dropped."""
    writer = McapEstimateWriter(tmp_path / "drive.mcap", sigma=SIGMA)
    for k in range(3):
        writer.add(_estimate(k))
    with pytest.raises(ValueError):
        writer.add(Estimate(10.0, 0.1, -5.0, 0.0, 0.1))  # a stamp before the epoch: no ROS time
    assert writer.kept_partial == tmp_path / "drive.partial" and not writer.bag.exists()
    assert _linear_twists(writer.kept_partial / "drive.mcap") == [10.0, 11.0, 12.0]
    empty = McapEstimateWriter(tmp_path / "empty.mcap", sigma=SIGMA)
    with pytest.raises(ValueError):
        empty.add(Estimate(10.0, 0.1, -5.0, 0.0, 0.1))
    assert empty.kept_partial is None and not (tmp_path / "empty.partial").exists()

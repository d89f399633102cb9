"""The rosbag2 `--mcap` writes: its folder, the MCAP ros2 profile's records, metadata.yaml, stamps on one timeline.

Read back with rosbags (as a rosbag2: metadata.yaml, QoS on every connection) and checked against
the MCAP ros2 profile with the mcap reader.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _ros_bags import mcap_file as _file
from _ros_bags import read_mcap_ros2 as _read_mcap_ros2
from _ros_bags import read_rosbags
from _synthetic import write_kitti_sequence
from lidarodom.cli import app
from lidarodom.image import PAPER_SPEC
from lidarodom.inference.predictor import Estimate
from lidarodom.inference.uncertainty import ModelSigma
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

pytest.importorskip("rosbags", reason="needs the 'ros' extra")
pytest.importorskip("mcap", reason="needs the 'ros' extra (mcap)")
pytest.importorskip("mcap_ros2.reader", reason="needs the 'ros' extra (mcap-ros2-support)")

from lidarodom.inference.ros_bag import bag_layout
from lidarodom.inference.ros_output import McapEstimateWriter

SIGMA_V, SIGMA_W = 1.0, math.radians(2.0)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}
    model = create_model("odonet", **kwargs).eval()
    path = tmp_path_factory.mktemp("ckpt") / "model.pt"
    ckpt = Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [8.0, 0.0], [4.0, 0.2], model.state_dict())
    ckpt.metrics = {"val_rms_speed_kmh": 3.6, "val_rms_yaw_degs": 2.0, "val_loss": 1.0}
    save_checkpoint(ckpt, path)
    return path


def _predict(*args: str):
    return CliRunner().invoke(app, ["predict", *args, "--no-row-check"])


def _read_rosbags(path) -> dict[str, list[int]]:
    """Log times by topic, read by rosbags as a rosbag2 (its metadata.yaml, QoS on every connection)."""
    return {topic: [ns for ns, _ in messages] for topic, messages in read_rosbags(path).items()}


def _lidarodom_metadata(path) -> dict[str, str]:
    from mcap.reader import make_reader

    with open(_file(path), "rb") as fh:
        return next(m.metadata for m in make_reader(fh).iter_metadata() if m.name == "lidarodom")


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def test_the_output_path_names_a_rosbag2_folder():
    assert bag_layout("out/estimates.mcap") == (Path("out/estimates"), "estimates.mcap")
    assert bag_layout("out/est_bag") == (Path("out/est_bag"), "est_bag_0.mcap")  # rosbag2's own file name
    with pytest.raises(ValueError, match="give the recording a name"):
        bag_layout("out/.mcap")


def _check_ros2_profile(path) -> None:
    """The MCAP ros2 profile (mcap.dev/spec/registry): header profile, schema and message encodings,
    offered_qos_profiles on every channel (rosbag2's YAML), the ROS distro as rosbag2 records it."""
    from mcap.reader import make_reader
    from rosbags.rosbag2.metadata import parse_qos
    from ruamel.yaml import YAML

    with open(_file(path), "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        records = [(m.name, m.metadata) for m in reader.iter_metadata()]
    assert summary.channels and all(s.encoding == "ros2msg" for s in summary.schemas.values())
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr", channel.topic
        qos = YAML(typ="safe").load(channel.metadata["offered_qos_profiles"])
        assert set(qos[0]) == {
            "history",
            "depth",
            "reliability",
            "durability",
            "deadline",
            "lifespan",
            "liveliness",
            "liveliness_lease_duration",
            "avoid_ros_namespace_conventions",
        }, channel.topic
        assert parse_qos(channel.metadata["offered_qos_profiles"])  # what rosbags and rosbag2 parse
    assert ("rosbag2", {"ROS_DISTRO": "humble"}) in records


def test_predict_writes_a_rosbag2_that_follows_the_mcap_ros2_profile(tmp_path, checkpoint):
    root = tmp_path / "rec"
    write_kitti_sequence(root, "00", n=5)
    mcap = tmp_path / "est.mcap"
    result = _predict(str(root), "--model", str(checkpoint), "--out", str(tmp_path / "e.csv"), "--mcap", str(mcap))
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "est").iterdir()) == ["est.mcap", "metadata.yaml"]
    _check_ros2_profile(mcap)
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "est") as bag:  # rosbags' rosbag2 reader: metadata.yaml, QoS, the distro
        assert bag.ros_distro == "humble" and bag.message_count == 8
        assert {c.topic: c.msgcount for c in bag.connections} == {"/lidarodom/twist": 4, "/lidarodom/odometry": 4}
        assert all(len(c.ext.offered_qos_profiles) == 1 for c in bag.connections)
    with open(tmp_path / "e.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert _read_rosbags(mcap)["/lidarodom/twist"] == [round(float(r["t"]) * 1e9) for r in rows]


def test_stamps_are_the_recordings_and_later_sequences_do_not_overlap(tmp_path, checkpoint):
    """KITTI: each sequence's times.txt starts at 0. The first keeps its stamps as they are; the second is
    moved later by whole seconds (recorded in the metadata), so it starts at least 1 s after the first ends."""
    root = tmp_path / "rec"
    write_kitti_sequence(root, "00", n=5)
    write_kitti_sequence(root, "01", n=4)
    mcap = tmp_path / "e.mcap"
    result = _predict(str(root), "--model", str(checkpoint), "--out", str(tmp_path / "e.csv"), "--mcap", str(mcap))
    assert result.exit_code == 0, result.output
    times = {n: np.loadtxt(root / "dataset" / "sequences" / n / "times.txt") for n in ("00", "01")}
    offset = int(_lidarodom_metadata(mcap)["time_offset_s.01"])
    assert "time_offset_s.00" not in _lidarodom_metadata(mcap)
    stamps = {}
    for name, shift in (("00", 0), ("01", offset)):
        for kind in ("twist", "odometry"):
            messages = _read_mcap_ros2(mcap)[f"/sequence_{name}/lidarodom/{kind}"]
            got = [_stamp(m.ros_msg.header) for m in messages]
            np.testing.assert_allclose(got, times[name][1:] + shift, atol=1e-9)  # scans 1.. have an estimate
            assert [m.log_time_ns for m in messages] == [round((t + shift) * 1e9) for t in times[name][1:]]
        stamps[name] = got
    assert stamps["01"][0] >= stamps["00"][-1] + 1.0 and offset == 2  # 0.1 s .. 0.4 s, then from 2.1 s
    read = _read_rosbags(mcap)  # rosbags sees one timeline: the second drive after the first
    assert max(read["/sequence_00/lidarodom/twist"]) < min(read["/sequence_01/lidarodom/twist"])


def test_the_writer_keeps_stamps_that_start_at_zero_and_drives_that_do_not_overlap(tmp_path):
    sigma = ModelSigma(SIGMA_V, SIGMA_W, "validation_rms")
    with McapEstimateWriter(tmp_path / "e.mcap", sigma=sigma, streaming=False) as writer:
        writer.add(Estimate(10.0, 0.1, 0.0, 0.0, 0.1), sequence="a")  # at the epoch: written as it is
        writer.add(Estimate(10.0, 0.1, 0.1, 0.0, 0.1), sequence="a")
        writer.add(Estimate(10.0, 0.1, 0.1, 0.0, 0.1), sequence="b")  # not after a's end: moved 1 s, to 1.1 s
        writer.add(Estimate(10.0, 0.1, 50.0, 0.0, 0.1), sequence="c")  # after them all: kept
        writer.add(Estimate(10.0, 0.1, 50.05, 0.0, 0.1), sequence="d")  # after c, if only just: kept
    assert writer.time_offsets == {"b": 1}
    topics = _read_mcap_ros2(tmp_path / "e.mcap")
    got = {t.split("/")[1]: [m.log_time_ns for m in ms] for t, ms in topics.items() if t.endswith("twist")}
    assert got == {
        "sequence_a": [0, 100_000_000],
        "sequence_b": [1_100_000_000],
        "sequence_c": [50_000_000_000],
        "sequence_d": [50_050_000_000],
    }


def test_force_replaces_only_a_bag_lidarodom_wrote(tmp_path):
    sigma = ModelSigma(SIGMA_V, SIGMA_W, "validation_rms")
    for speed in (10.0, 12.0):  # the second write replaces the first with --force
        with McapEstimateWriter(tmp_path / "e.mcap", sigma=sigma, streaming=False, force=True) as writer:
            writer.add(Estimate(speed, 0.1, 1.0, 0.0, 0.1))
    assert [m.ros_msg.twist.twist.linear.x for m in _read_mcap_ros2(tmp_path / "e.mcap")["/lidarodom/twist"]] == [12.0]
    with pytest.raises(FileExistsError, match=r"e: exists .*pass --force"):
        McapEstimateWriter(tmp_path / "e.mcap", sigma=sigma, streaming=False)
    mine = tmp_path / "drive"
    mine.mkdir()
    (mine / "metadata.yaml").write_text("a user's bag")
    with pytest.raises(FileExistsError, match="not a bag lidarodom wrote"):
        McapEstimateWriter(tmp_path / "drive.mcap", sigma=sigma, streaming=False, force=True)
    assert (mine / "metadata.yaml").read_text() == "a user's bag"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drive", "e"]

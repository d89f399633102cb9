"""`predict --mcap`: a rosbag2 of ROS 2 messages written with rosbags + mcap, read back with mcap-ros2-support
and rosbags; the MCAP ros2 profile's rules checked with the mcap reader."""

from __future__ import annotations

import csv
import math
import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _ros_bags import bag_folder as _bag
from _ros_bags import mcap_file as _file
from _ros_bags import read_mcap_ros2 as _read_mcap_ros2
from _ros_bags import read_rosbags as _read_rosbags
from _synthetic import synthetic_scan, write_kitti_sequence
from lidarodom.cli import app
from lidarodom.evaluation.trajectory import dead_reckon
from lidarodom.image import PAPER_SPEC
from lidarodom.inference.predictor import Estimate
from lidarodom.inference.uncertainty import (
    INVALID_VARIANCE_FACTOR,
    UNOBSERVED_VARIANCE,
    ModelSigma,
    propagate_pose,
    sigma_from_metrics,
)
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

pytest.importorskip("rosbags", reason="needs the 'ros' extra")
pytest.importorskip("mcap", reason="needs the 'ros' extra (mcap)")
pytest.importorskip("mcap_ros2.reader", reason="needs the 'ros' extra (mcap-ros2-support)")

from lidarodom.inference.ros_output import McapEstimateWriter, check_frame_id, check_topic

VAL_RMS = {"val_rms_speed_kmh": 3.6, "val_rms_yaw_degs": 2.0}  # 1 m/s, 0.0349 rad/s
SIGMA_V, SIGMA_W = 1.0, math.radians(2.0)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}
    model = create_model("odonet", **kwargs).eval()
    path = tmp_path_factory.mktemp("ckpt") / "model.pt"
    ckpt = Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [8.0, 0.0], [4.0, 0.2], model.state_dict())
    ckpt.metrics = {**VAL_RMS, "val_loss": 1.0}
    save_checkpoint(ckpt, path)
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec")
    write_kitti_sequence(root, "00", n=8)
    return root


def _predict(*args: str):
    result = CliRunner().invoke(app, ["predict", *args, "--no-row-check"])
    return result


def _csv(path) -> list[dict]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _lidarodom_metadata(path) -> dict[str, str]:
    from mcap.reader import make_reader

    with open(_file(path), "rb") as fh:
        return next(m.metadata for m in make_reader(fh).iter_metadata() if m.name == "lidarodom")


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _factor(row: dict) -> float:
    """What a row's variances are multiplied by in the MCAP: INVALID_VARIANCE_FACTOR where ``valid`` is 0."""
    assert row["valid"] in ("0", "1") and "quality" in row
    return 1.0 if row["valid"] == "1" else INVALID_VARIANCE_FACTOR


def test_sigma_from_the_checkpoints_validation_rms_in_si():
    sigma = sigma_from_metrics(VAL_RMS)
    assert sigma.source == "validation_rms"
    assert sigma.speed == pytest.approx(SIGMA_V) and sigma.yaw_rate == pytest.approx(SIGMA_W)
    assert sigma_from_metrics({}) is None and sigma_from_metrics({**VAL_RMS, "val_rms_yaw_degs": float("nan")}) is None


def test_predict_mcap_reads_back_with_both_libraries_and_equals_the_csv(recording, checkpoint, tmp_path):
    out, mcap = tmp_path / "est.csv", tmp_path / "est.mcap"
    result = _predict(str(recording), "--model", str(checkpoint), "--out", str(out), "--mcap", str(mcap))
    assert result.exit_code == 0, result.output
    rows = _csv(out)
    assert len(rows) == 7

    # mcap-ros2-support: its own CDR decoder, from the schemas in the file
    topics = _read_mcap_ros2(mcap)
    assert set(topics) == {"/lidarodom/twist", "/lidarodom/odometry"}
    twists, odoms = topics["/lidarodom/twist"], topics["/lidarodom/odometry"]
    assert len(twists) == len(odoms) == len(rows)
    assert twists[0].schema.name == "geometry_msgs/msg/TwistWithCovarianceStamped"
    for row, m in zip(rows, twists):
        msg = m.ros_msg
        assert msg.header.frame_id == "base_link"
        assert _stamp(msg.header) == pytest.approx(float(row["t"]), abs=1e-6)
        assert m.log_time_ns == round(float(row["t"]) * 1e9)
        assert msg.twist.twist.linear.x * 3.6 == pytest.approx(float(row["speed_kmh"]), abs=1e-4)
        assert math.degrees(msg.twist.twist.angular.z) == pytest.approx(float(row["yaw_rate_degs"]), abs=1e-4)
        cov = np.reshape(msg.twist.covariance, (6, 6))
        var_v, var_w = (float(row["speed_kmh_sigma"]) / 3.6) ** 2, np.radians(float(row["yaw_rate_degs_sigma"])) ** 2
        expected = np.array([var_v, *[UNOBSERVED_VARIANCE] * 4, var_w])
        expected[[0, 5]] *= _factor(row)  # an estimate that is not valid: variances x 1e4
        np.testing.assert_allclose(np.diag(cov), expected, rtol=1e-3)
        assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0

    # the dead-reckoned path: the evaluation's integration of the CSV's values
    t = np.array([0.0] + [float(r["t"]) for r in rows])
    t[0] = t[1] - 0.1  # the first transition starts at the scan before
    v = np.array([float(r["speed_kmh"]) for r in rows]) / 3.6
    w = np.radians([float(r["yaw_rate_degs"]) for r in rows])
    track = dead_reckon(v, w, np.diff(t))[1:]
    for (x, y, yaw), m in zip(track, odoms):
        msg = m.ros_msg
        assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        assert (p.x, p.y) == pytest.approx((x, y), abs=1e-3)
        assert 2 * math.atan2(q.z, q.w) == pytest.approx(yaw, abs=1e-5)
    pos_var = [np.reshape(m.ros_msg.pose.covariance, (6, 6))[0, 0] for m in odoms]
    assert all(b > a for a, b in zip(pos_var, pos_var[1:]))  # the uncertainty of the path grows

    # rosbags: the other reader, reading the folder as a rosbag2, the same values
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est", "est.csv"]  # no temporary left
    other = _read_rosbags(mcap)
    assert len(other["/lidarodom/twist"]) == len(rows)
    for row, (ns, msg) in zip(rows, other["/lidarodom/twist"]):
        assert msg.twist.twist.linear.x * 3.6 == pytest.approx(float(row["speed_kmh"]), abs=1e-4)
        assert ns == round(float(row["t"]) * 1e9)

    meta = _lidarodom_metadata(mcap)
    assert meta["sigma_source"] == "validation_rms" and meta["written"] == "7" and meta["flagged"] == "0"
    assert float(meta["speed_sigma_mps"]) == pytest.approx(SIGMA_V)


def test_a_sigma_head_gives_each_message_its_own_covariance_equal_to_the_csv(recording, tmp_path):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "sigma": True, "input_shape": [2, 8, 300]}
    model = create_model("odonet", **kwargs).eval()
    ckpt = Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [8.0, 0.0], [4.0, 0.2], model.state_dict())
    ckpt.metrics = dict(VAL_RMS)
    path = save_checkpoint(ckpt, tmp_path / "sigma.pt")
    out, mcap = tmp_path / "est.csv", tmp_path / "est.mcap"
    result = _predict(str(recording), "--model", str(path), "--out", str(out), "--mcap", str(mcap))
    assert result.exit_code == 0, result.output
    rows = _csv(out)
    twists = _read_mcap_ros2(mcap)["/lidarodom/twist"]
    assert len(twists) == len(rows) == 7
    speed_var = [np.reshape(m.ros_msg.twist.covariance, (6, 6))[0, 0] for m in twists]
    for row, m, var in zip(rows, twists, speed_var):
        cov = np.reshape(m.ros_msg.twist.covariance, (6, 6)) / _factor(row)
        assert math.sqrt(var / _factor(row)) * 3.6 == pytest.approx(float(row["speed_kmh_sigma"]), abs=1e-4)
        assert math.degrees(math.sqrt(cov[5, 5])) == pytest.approx(float(row["yaw_rate_degs_sigma"]), abs=1e-4)
    assert len(set(np.round(speed_var, 12))) > 1, "a sigma per estimate, not one per model"
    assert _lidarodom_metadata(mcap)["sigma_source"] == "model"


def test_frames_and_topics_are_configurable_and_the_user_sigma_is_recorded(recording, checkpoint, tmp_path):
    mcap = tmp_path / "est.mcap"
    result = _predict(
        str(recording),
        "--model",
        str(checkpoint),
        "--out",
        str(tmp_path / "est.csv"),
        "--mcap",
        str(mcap),
        "--frame-id",
        "vehicle",
        "--twist-topic",
        "/car/lidar_twist",
        "--sigma-speed-kmh",
        "7.2",
        "--sigma-yaw-degs",
        "4",
    )
    assert result.exit_code == 0, result.output
    twists = _read_mcap_ros2(mcap)["/car/lidar_twist"]
    assert twists[0].ros_msg.header.frame_id == "vehicle"
    first = _csv(tmp_path / "est.csv")[0]
    speed_sigma = float(first["speed_kmh_sigma"]) / 3.6  # 2 m/s (7.2 km/h) unless the predictor raised it
    assert twists[0].ros_msg.twist.covariance[0] == pytest.approx(speed_sigma**2 * _factor(first), rel=1e-3)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--frame-id", "base link"], "--frame-id 'base link': not a tf2 frame id"),
        (["--odom-frame", "/odom"], "--odom-frame '/odom': not a tf2 frame id"),
        (["--twist-topic", "twist"], "--twist-topic 'twist': not a ROS 2 topic name"),
        (["--odom-topic", "/a/0b"], "--odom-topic '/a/0b': not a ROS 2 topic name"),
        (["--mcap-with-input"], "is a kitti recording, not a ROS bag"),
        (["--sigma-speed-kmh", "1"], "go together"),
        (["--sigma-speed-kmh", "nan", "--sigma-yaw-degs", "1"], "must be finite and positive"),
    ],
)
@pytest.mark.slow
def test_bad_mcap_options_are_clear_errors_and_write_nothing(recording, checkpoint, tmp_path, args, message):
    mcap = tmp_path / "est.mcap"
    result = _predict(str(recording), "--model", str(checkpoint), "--out", str(tmp_path / "e.csv"), "--mcap", str(mcap))
    assert result.exit_code == 0
    shutil.rmtree(_bag(mcap))
    result = _predict(
        str(recording),
        "--model",
        str(checkpoint),
        "--out",
        str(tmp_path / "e.csv"),
        "--mcap",
        str(mcap),
        "--force",
        *args,
    )
    assert result.exit_code == 1 and message in " ".join(result.output.split()), result.output
    assert not mcap.exists() and not _bag(mcap).exists()


def test_a_model_without_validation_rms_needs_an_explicit_sigma(recording, tmp_path):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}
    model = create_model("odonet", **kwargs).eval()
    bare = tmp_path / "bare.pt"
    save_checkpoint(
        Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [8, 0], [4, 0.2], model.state_dict()), bare
    )
    result = _predict(str(recording), "--model", str(bare), "--mcap", str(tmp_path / "e.mcap"))
    assert result.exit_code == 1 and "no validation RMS" in result.output


def _estimate(k: int, **sigma) -> Estimate:
    return Estimate(10.0, 0.1, 100.0 + 0.1 * k, 0.0, 0.1, **sigma)


def test_a_non_finite_sigma_is_flagged_counted_and_never_written(tmp_path):
    path = tmp_path / "e.mcap"
    with McapEstimateWriter(path, sigma=ModelSigma(SIGMA_V, SIGMA_W, "validation_rms")) as writer:
        assert writer.add(_estimate(0))
        assert not writer.add(_estimate(1, speed_sigma=float("nan"), yaw_rate_sigma=0.01))
        assert not writer.add(_estimate(2, speed_sigma=0.5, yaw_rate_sigma=float("inf")))
        assert not writer.add(_estimate(3, speed_sigma=0.0, yaw_rate_sigma=0.01))  # a zero variance, too
        assert writer.add(_estimate(4, speed_sigma=0.5, yaw_rate_sigma=0.01))  # a per-estimate sigma (model head)
    assert writer.written == 2 and len(writer.flagged) == 3 and "t=100.100000" in writer.flagged[0]
    twists = _read_mcap_ros2(path)["/lidarodom/twist"]
    assert [round(_stamp(m.ros_msg.header), 3) for m in twists] == [100.0, 100.4]
    assert twists[1].ros_msg.twist.covariance[0] == pytest.approx(0.25)
    assert all(np.isfinite(m.ros_msg.twist.covariance).all() for m in twists)
    meta = _lidarodom_metadata(path)
    assert meta["flagged"] == "3" and meta["sigma_source"] == "model,validation_rms"


def test_an_invalid_estimate_is_written_with_inflated_covariances_and_counted(tmp_path):
    """quality 0.2: written, its twist variances (twist and odometry) x 1e4 and its pose covariance grown by
    those; quality 0.9 and unknown: the covariance unchanged."""
    path = tmp_path / "e.mcap"
    qualities = [0.9, 0.2, None, 0.2]
    with McapEstimateWriter(path, sigma=ModelSigma(SIGMA_V, SIGMA_W, "validation_rms"), streaming=False) as writer:
        for k, quality in enumerate(qualities):
            assert writer.add(Estimate(10.0, 0.1, 100.0 + 0.1 * k, 0.0, 0.1, quality=quality))
    assert writer.written == 4 and writer.invalid == 2 and not writer.flagged
    topics = _read_mcap_ros2(path)
    twists, odoms = topics["/lidarodom/twist"], topics["/lidarodom/odometry"]
    assert len(twists) == len(odoms) == 4  # the scan rate kept: a gap in quality, no hole
    state, cov = np.zeros(3), np.zeros((3, 3))
    for quality, twist, odom in zip(qualities, twists, odoms):
        factor = INVALID_VARIANCE_FACTOR if quality is not None and quality < 0.5 else 1.0
        want = np.array([SIGMA_V**2 * factor, *[UNOBSERVED_VARIANCE] * 4, SIGMA_W**2 * factor])
        for msg in (twist.ros_msg.twist, odom.ros_msg.twist):
            np.testing.assert_allclose(np.diag(np.reshape(msg.covariance, (6, 6))), want, rtol=1e-12)
        assert twist.ros_msg.twist.twist.linear.x == 10.0  # the value as it is: the covariance carries the flag
        state, cov = propagate_pose(state, cov, 10.0, 0.1, 0.1, want[0], want[5])
        pose_cov = np.reshape(odom.ros_msg.pose.covariance, (6, 6))
        np.testing.assert_allclose(pose_cov[np.ix_([0, 1, 5], [0, 1, 5])], cov, rtol=1e-9, atol=1e-15)
    var_x = [np.reshape(m.ros_msg.pose.covariance, (6, 6))[0, 0] for m in odoms]
    assert var_x[1] > 1e3 * var_x[0] and var_x[2] < 1.01 * var_x[1]  # the invalid step is what grew it
    meta = _lidarodom_metadata(path)
    assert meta["invalid"] == "2" and meta["written"] == "4"
    assert float(meta["valid_quality"]) == 0.5 and float(meta["invalid_variance_factor"]) == INVALID_VARIANCE_FACTOR


@pytest.mark.parametrize("streaming", [True, False])
def test_a_write_that_fails_midway(tmp_path, monkeypatch, streaming):
    """A full disk midway: a live (streaming) recording keeps what reached the disk as PATH.partial, as a
    crash would; a file written whole at the end (predict's) leaves nothing."""
    path = tmp_path / "e.mcap"
    writer = McapEstimateWriter(path, sigma=ModelSigma(SIGMA_V, SIGMA_W, "validation_rms"), streaming=streaming)
    writer.add(_estimate(0))
    calls = {"n": 0}
    real = writer._ts.serialize_cdr

    def failing(msg, typename):
        calls["n"] += 1
        if calls["n"] > 3:
            raise OSError(28, "No space left on device")
        return real(msg, typename)

    monkeypatch.setattr(writer._ts, "serialize_cdr", failing)
    with pytest.raises(OSError, match="No space"):
        for k in range(1, 10):
            writer.add(_estimate(k))
    assert not path.exists() and not _bag(path).exists()
    kept = [p.name for p in tmp_path.iterdir()]
    assert kept == (["e.partial"] if streaming else [])  # no other temporary either
    if streaming:
        assert [p.name for p in (tmp_path / "e.partial").iterdir()] == ["e.mcap"]
    assert (writer.kept_partial is not None) == streaming


def test_names_are_checked():
    assert check_topic("/lidarodom/twist") == "/lidarodom/twist"
    assert check_frame_id("base_link") == "base_link"
    for bad in ("", "/", "/a//b", "/a b", "a/b", "/a/"):
        with pytest.raises(ValueError, match="not a ROS 2 topic name"):
            check_topic(bad)
    for bad in ("", "base link", "/base_link", "base\tlink"):
        with pytest.raises(ValueError, match="not a tf2 frame id"):
            check_frame_id(bad)


def test_several_sequences_go_under_one_namespace_each(tmp_path, checkpoint):
    root = tmp_path / "rec"
    write_kitti_sequence(root, "00", n=5)
    write_kitti_sequence(root, "01", n=4)
    mcap = tmp_path / "e.mcap"
    result = _predict(str(root), "--model", str(checkpoint), "--out", str(tmp_path / "e.csv"), "--mcap", str(mcap))
    assert result.exit_code == 0, result.output
    topics = _read_mcap_ros2(mcap)
    assert {t: len(m) for t, m in topics.items()} == {
        "/sequence_00/lidarodom/twist": 4,
        "/sequence_00/lidarodom/odometry": 4,
        "/sequence_01/lidarodom/twist": 3,
        "/sequence_01/lidarodom/odometry": 3,
    }


# -- a ROS bag in, the bag plus the estimates out -------------------------------------------------
N_SCANS, DT, T0 = 6, 0.1, 1_700_000_000


def _write_bag(path, kind: str):
    """/velodyne_points (PointCloud2) and /vehicle/twist (TwistStamped) at 50 Hz, written with rosbags."""
    from rosbags.typesys import Stores, get_typestore

    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        ts, writer, ser = get_typestore(Stores.ROS1_NOETIC), Writer(path), "serialize_ros1"
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        ts, writer, ser = (
            get_typestore(Stores.ROS2_HUMBLE),
            Writer(path, version=9, storage_plugin=StoragePlugin.MCAP),
            "serialize_cdr",
        )
    T = ts.types
    has_seq = any(name == "seq" for name, _ in ts.fielddefs["std_msgs/msg/Header"][1])

    def header(t, frame):
        stamp = T["builtin_interfaces/msg/Time"](sec=int(T0 + t), nanosec=int(round((t % 1) * 1e9)))
        extra = {"seq": 0} if has_seq else {}
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **extra)

    def cloud(t, pts):
        PF = T["sensor_msgs/msg/PointField"]
        fields = [PF(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(("x", "y", "z", "intensity"))]
        data = np.ascontiguousarray(pts, dtype="<f4").view(np.uint8).reshape(-1)
        return T["sensor_msgs/msg/PointCloud2"](
            header=header(t, "velodyne"),
            height=1,
            width=len(pts),
            fields=fields,
            is_bigendian=False,
            point_step=16,
            row_step=16 * len(pts),
            data=data,
            is_dense=True,
        )

    def twist(t):
        V3 = T["geometry_msgs/msg/Vector3"]
        tw = T["geometry_msgs/msg/Twist"](linear=V3(x=7.5, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.4))
        return T["geometry_msgs/msg/TwistStamped"](header=header(t, "base_link"), twist=tw)

    msgs = [
        ("/velodyne_points", "sensor_msgs/msg/PointCloud2", k * DT, cloud(k * DT, synthetic_scan(k)))
        for k in range(N_SCANS)
    ]
    msgs += [("/vehicle/twist", "geometry_msgs/msg/TwistStamped", k * 0.02, twist(k * 0.02)) for k in range(28)]
    conns = {}
    with writer:
        for topic, msgtype, t, msg in sorted(msgs, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], int((T0 + t) * 1e9), getattr(ts, ser)(msg, msgtype))
    return path


@pytest.mark.parametrize("kind", ["ros1", "ros2-mcap"])
@pytest.mark.slow
def test_a_bag_in_gives_the_bag_plus_the_estimates(tmp_path, checkpoint, kind):
    bag = _write_bag(tmp_path / ("drive.bag" if kind == "ros1" else "drive"), kind)
    out, mcap = tmp_path / "e.csv", tmp_path / "e.mcap"
    result = _predict(str(bag), "--model", str(checkpoint), "--out", str(out), "--mcap", str(mcap), "--mcap-with-input")
    assert result.exit_code == 0, result.output
    rows = _csv(out)
    assert len(rows) == N_SCANS - 1
    topics = _read_mcap_ros2(mcap)
    assert {t: len(m) for t, m in topics.items()} == {
        "/velodyne_points": N_SCANS,
        "/vehicle/twist": 28,
        "/lidarodom/twist": N_SCANS - 1,
        "/lidarodom/odometry": N_SCANS - 1,
    }
    cloud = topics["/velodyne_points"][2].ros_msg  # a ROS 1 message converted to CDR, decoded from its schema
    assert cloud.width == len(synthetic_scan(2)) and _stamp(cloud.header) == pytest.approx(T0 + 0.2)
    for row, m in zip(rows, topics["/lidarodom/twist"]):
        assert _stamp(m.ros_msg.header) == pytest.approx(float(row["t"]), abs=1e-6)
    assert {t: len(m) for t, m in _read_rosbags(mcap).items()} == {t: len(m) for t, m in topics.items()}
    from mcap.reader import make_reader

    with open(_file(mcap), "rb") as fh:  # the ros2 profile's QoS on the copied channels too
        assert all("offered_qos_profiles" in c.metadata for c in make_reader(fh).get_summary().channels.values())
    # and the whole bag is itself a bag lidarodom reads: the estimates of the copy equal the original's
    again = tmp_path / "again.csv"
    result = _predict(str(_bag(mcap)), "--model", str(checkpoint), "--out", str(again))
    assert result.exit_code == 0, result.output
    assert [r["speed_kmh"] for r in _csv(again)] == [r["speed_kmh"] for r in rows]


def test_an_absent_topic_is_a_clear_error(tmp_path, checkpoint):
    bag = _write_bag(tmp_path / "drive.bag", "ros1")
    mcap = tmp_path / "e.mcap"
    result = _predict(str(bag), "--model", str(checkpoint), "--mcap", str(mcap), "--scan-topic", "/points")
    assert result.exit_code == 1
    assert "no topic '/points'; topics: ['/vehicle/twist', '/velodyne_points']" in " ".join(result.output.split())
    assert not mcap.exists() and not _bag(mcap).exists()

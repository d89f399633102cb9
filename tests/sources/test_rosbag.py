"""ROS bag source: ROS1 .bag and ROS2 (sqlite3 and mcap) bags written here with rosbags."""

from __future__ import annotations

import numpy as np
import pytest

from _synthetic import synthetic_scan
from lidarodom.data.build import build_store
from lidarodom.sources import SourceError, guess_format, open_source

rosbags = pytest.importorskip("rosbags")
from rosbags.typesys import Stores, get_typestore  # noqa: E402 - only once rosbags is known to be installed

N_SCANS, DT, SPEED, YAW = 5, 0.1, 7.5, 0.4
T0 = 1_700_000_000


def _stamp(ts, t):
    Time = ts.types["builtin_interfaces/msg/Time"]
    return Time(sec=int(T0 + t), nanosec=int(round((t % 1) * 1e9)))


def _header(ts, t, frame="velodyne"):
    Header = ts.types["std_msgs/msg/Header"]
    has_seq = any(name == "seq" for name, _ in ts.fielddefs["std_msgs/msg/Header"][1])  # ROS1 only
    return (
        Header(seq=0, stamp=_stamp(ts, t), frame_id=frame) if has_seq else Header(stamp=_stamp(ts, t), frame_id=frame)
    )


def _cloud(ts, t, pts):
    PF = ts.types["sensor_msgs/msg/PointField"]
    fields = [PF(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(("x", "y", "z", "intensity"))]
    data = np.ascontiguousarray(pts, dtype="<f4").view(np.uint8).reshape(-1)
    return ts.types["sensor_msgs/msg/PointCloud2"](
        header=_header(ts, t),
        height=1,
        width=len(pts),
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=16 * len(pts),
        data=data,
        is_dense=True,
    )


def _twist(ts, t):
    V3 = ts.types["geometry_msgs/msg/Vector3"]
    twist = ts.types["geometry_msgs/msg/Twist"](linear=V3(x=SPEED, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=YAW))
    return ts.types["geometry_msgs/msg/TwistStamped"](header=_header(ts, t, "base_link"), twist=twist)


def _messages(ts):
    for k in range(N_SCANS):
        yield "/velodyne_points", "sensor_msgs/msg/PointCloud2", k * DT, _cloud(ts, k * DT, synthetic_scan(k))
    for k in range(int(N_SCANS * DT / 0.02) + 2):
        yield "/vehicle/twist", "geometry_msgs/msg/TwistStamped", k * 0.02 - 0.01, _twist(ts, k * 0.02 - 0.01)


def write_bag(path, kind: str):
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        ts, writer, ser = get_typestore(Stores.ROS1_NOETIC), Writer(path), "serialize_ros1"
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        ts, writer, ser = (
            get_typestore(Stores.ROS2_HUMBLE),
            Writer(path, version=9, storage_plugin=plugin),
            "serialize_cdr",
        )
    conns = {}
    with writer:
        for topic, msgtype, t, msg in sorted(_messages(ts), key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], int((T0 + t) * 1e9), getattr(ts, ser)(msg, msgtype))
    return path


@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_bag_round_trip(tmp_path, kind):
    path = write_bag(tmp_path / ("drive.bag" if kind == "ros1" else "drive"), kind)
    assert guess_format(path) == "rosbag"
    (seq,) = open_source(path)
    assert seq.scan_topic == "/velodyne_points" and seq.gt_topic == "/vehicle/twist"
    assert len(seq) == N_SCANS
    np.testing.assert_allclose(np.diff(seq.times), DT, atol=1e-6)
    for k in (3, 0, 4):  # random access
        np.testing.assert_array_equal(seq[k].points, synthetic_scan(k))
    lab = seq.labels(np.arange(N_SCANS))
    np.testing.assert_allclose(lab.speed, SPEED)
    np.testing.assert_allclose(lab.yaw_rate, YAW)
    (rep,) = build_store([seq], tmp_path / "s", workers=1)
    assert rep.pairs == N_SCANS - 1 and rep.label_source == "topic:/vehicle/twist"


def test_unknown_topic_is_an_error_listing_topics(tmp_path):
    path = write_bag(tmp_path / "drive.bag", "ros1")
    with pytest.raises(SourceError, match=r"no topic '/points'; topics: \['/vehicle/twist', '/velodyne_points'\]"):
        open_source(path, scan_topic="/points")
    with pytest.raises(SourceError, match="is geometry_msgs/msg/TwistStamped, expected"):
        open_source(path, scan_topic="/vehicle/twist")


def test_corrupted_bag_is_an_error_naming_the_file(tmp_path):
    path = write_bag(tmp_path / "drive.bag", "ros1")
    data = bytearray(path.read_bytes())
    bad = tmp_path / "cut.bag"
    bad.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(SourceError, match="cut.bag"):
        open_source(bad)
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + bytes(200))
    with pytest.raises(SourceError, match="garbage.bag: cannot open as a ROS bag"):
        open_source(garbage)


VELODYNE_MSGS = {
    "velodyne_msgs/msg/VelodynePacket": "time stamp\nuint8[1206] data\n",
    "velodyne_msgs/msg/VelodyneScan": "std_msgs/Header header\nvelodyne_msgs/VelodynePacket[] packets\n",
}


def test_velodyne_scan_packets_decode_like_the_pcap(tmp_path):
    pytest.importorskip("velodyne_decoder")
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import get_types_from_msg

    from _synthetic import known_vlp16_scan
    from lidarodom.sim import pcap as sim_pcap

    ts = get_typestore(Stores.ROS1_NOETIC)
    for name, text in VELODYNE_MSGS.items():
        ts.register(get_types_from_msg(text, name))
    ranges, az, t, expected = known_vlp16_scan(2 * 1800)
    payloads, first = sim_pcap.encode_vlp16_packets(ranges, np.full(ranges.shape, 9, np.uint8), az, t)
    Packet, Scan = ts.types["velodyne_msgs/msg/VelodynePacket"], ts.types["velodyne_msgs/msg/VelodyneScan"]
    per_rev = len(payloads) // 2
    with Writer(tmp_path / "v.bag") as writer:
        scans = writer.add_connection("/velodyne_packets", "velodyne_msgs/msg/VelodyneScan", typestore=ts)
        twist = writer.add_connection("/vehicle/twist", "geometry_msgs/msg/TwistStamped", typestore=ts)
        for r in range(2):
            pk = [Packet(stamp=_stamp(ts, first[k]), data=payloads[k]) for k in range(r * per_rev, (r + 1) * per_rev)]
            t_end = first[(r + 1) * per_rev - 1]
            writer.write(
                scans,
                int((T0 + t_end) * 1e9),
                ts.serialize_ros1(Scan(header=_header(ts, t_end), packets=pk), Scan.__msgtype__),
            )
        for k in range(12):
            tk = k * 0.02
            raw = ts.serialize_ros1(_twist(ts, tk), "geometry_msgs/msg/TwistStamped")
            writer.write(twist, int((T0 + tk) * 1e9), raw)
    with pytest.raises(SourceError, match="pass model="):
        open_source(tmp_path / "v.bag")[0][0]
    (seq,) = open_source(tmp_path / "v.bag", model="VLP16")
    decoded = np.concatenate([seq[i].points for i in range(len(seq))])
    assert decoded.shape == (len(expected), 4)
    assert np.linalg.norm(decoded[:, :3] - expected, axis=1).max() < 0.002


def test_bag_paths_name_what_rosbags_opens_for_each_layout(tmp_path):
    from lidarodom.sources.rosbag import _bag_paths, bag_paths

    folder = write_bag(tmp_path / "ros2", "sqlite3")  # metadata.yaml and its .db3
    (db3,) = folder.glob("*.db3")
    assert bag_paths(folder) == [folder] and bag_paths(db3) == [folder]  # the bag is its folder
    split = tmp_path / "split"
    split.mkdir()
    for name in ("b.bag", "a.bag"):
        (split / name).write_bytes(b"")
    assert bag_paths(split) == [split / "a.bag", split / "b.bag"]  # a split ROS 1 bag, in name order
    assert bag_paths(tmp_path / "x.bag") == [tmp_path / "x.bag"] and _bag_paths is bag_paths
    (split / "c.mcap").write_bytes(b"")
    several = r"split: no metadata.yaml and several bag files \['a.bag', 'b.bag', 'c.mcap'\]"
    with pytest.raises(SourceError, match=several):
        bag_paths(split)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SourceError, match="empty: not a ROS bag folder"):
        bag_paths(tmp_path / "empty")
    with pytest.raises(SourceError, match="scan.txt: not a ROS bag"):
        bag_paths(tmp_path / "scan.txt")


def test_a_bare_mcap_file_and_one_in_a_folder_without_metadata_read(tmp_path):
    folder = write_bag(tmp_path / "ros2", "mcap")
    (mcap,) = folder.glob("*.mcap")
    alone = tmp_path / "alone"
    alone.mkdir()
    bare = alone / "drive.mcap"
    bare.write_bytes(mcap.read_bytes())  # no metadata.yaml beside it: the file is the bag
    for path in (bare, alone):
        (seq,) = open_source(path, "rosbag")
        assert len(seq) == N_SCANS
        np.testing.assert_allclose(seq.labels(np.arange(N_SCANS)).speed, SPEED)
        np.testing.assert_array_equal(seq[2].points, synthetic_scan(2))

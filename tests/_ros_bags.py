"""Reading back the rosbag2 that `--mcap PATH` writes: shared by the writer's and the bag folder's tests."""

from __future__ import annotations

from pathlib import Path


def bag_folder(path) -> Path:
    """The rosbag2 folder `--mcap PATH` writes: est.mcap -> est/ (holding est.mcap and metadata.yaml)."""
    return Path(path).with_name(Path(path).stem)


def mcap_file(path) -> Path:
    """The MCAP file inside that folder: est.mcap -> est/est.mcap."""
    return bag_folder(path) / Path(path).name


def read_mcap_ros2(path) -> dict[str, list]:
    """Every message by topic, decoded by mcap-ros2-support from the file's own schemas (`path`: the --mcap)."""
    from mcap_ros2 import reader

    out: dict[str, list] = {}
    for m in reader.read_ros2_messages(str(mcap_file(path))):
        out.setdefault(m.channel.topic, []).append(m)
    return out


def read_rosbags(path) -> dict[str, list]:
    """Every (log time ns, message) by topic, read by rosbags as a rosbag2: its metadata.yaml, QoS on every
    connection and the ROS distro are asserted on the way."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    out: dict[str, list] = {}
    assert (bag_folder(path) / "metadata.yaml").is_file()
    with AnyReader([bag_folder(path)]) as reader:
        assert reader.is2 and all(conn.ext.offered_qos_profiles for conn in reader.connections)
        for conn, ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((ns, reader.deserialize(raw, conn.msgtype)))
    with Reader(bag_folder(path)) as bag:
        assert bag.ros_distro == "humble"  # metadata.yaml's ros_distro
    return out

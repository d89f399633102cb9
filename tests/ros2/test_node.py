"""The ROS 2 node end to end over DDS: real KITTI scans in as PointCloud2, twists and odometry out."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from lidarodom import open_source
from lidarodom.inference.uncertainty import UNOBSERVED_VARIANCE, output_sigma, propagate_pose
from lidarodom.ros2.config import Ros2Config

pytest.importorskip("cyclonedds")
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from lidarodom.ros2 import messages as m
from lidarodom.ros2.node import Ros2Node

SCANS = 6
EPOCH = 1_700_000_000  # seconds: stamps as a driver's, too large for a float to hold to the nanosecond


def _wait(condition, what: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


class _Peer:
    """The rest of the ROS 2 graph: a LiDAR driver publishing clouds, a fusion filter reading the outputs."""

    def __init__(self, config: Ros2Config) -> None:
        self.participant = DomainParticipant(config.domain_id)
        sensor, reliable = m.subscription_qos(), m.publication_qos()
        self.cloud_topic = Topic(self.participant, "rt/points", m.PointCloud2, qos=sensor)
        self.twist_topic = Topic(self.participant, "rt/lidarodom/twist", m.TwistWithCovarianceStamped, qos=reliable)
        self.odom_topic = Topic(self.participant, "rt/lidarodom/odometry", m.Odometry, qos=reliable)
        self.writer = DataWriter(self.participant, self.cloud_topic, qos=sensor)
        self.twists = DataReader(self.participant, self.twist_topic, qos=reliable)
        self.odoms = DataReader(self.participant, self.odom_topic, qos=reliable)

    def close(self) -> None:
        for entity in (self.odoms, self.twists, self.writer, self.odom_topic, self.twist_topic, self.cloud_topic):
            entity.__del__()
        self.participant.__del__()


@pytest.fixture
def node_and_peer():
    config = Ros2Config(
        domain_id=1 + os.getpid() % 200,  # apart from other test runs on this machine
        network_interface="lo",  # this machine only
        sensor="hdl64e",
        any_sensor=True,  # the bundled model is a VLP-16 model: a zero-shot estimate, as predict --any-sensor
    )
    node = Ros2Node(config)  # first: it configures the process's DDS domain
    thread = threading.Thread(target=node.spin, name="ros2-node", daemon=True)
    thread.start()
    peer = _Peer(config)
    try:
        yield node, peer
    finally:
        peer.close()
        node.close()
        thread.join(timeout=10)
        assert not thread.is_alive(), "the node's spin did not stop on close()"


@pytest.mark.slow
def test_node_publishes_one_twist_and_odometry_per_kitti_cloud(kitti_mini, node_and_peer) -> None:
    node, peer = node_and_peer
    sequence = open_source(kitti_mini)[0]
    scans = [sequence.read_points(i) for i in range(SCANS)]
    stamps = [(EPOCH + int(round(t * 1e9)) // 10**9, int(round(t * 1e9)) % 10**9) for t in sequence.times[:SCANS]]
    assert "another beam layout" in " ".join(node.warnings)
    _wait(lambda: len(peer.writer.get_matched_subscriptions()) > 0, "the node's cloud subscription")
    _wait(lambda: len(peer.twists.get_matched_publications()) > 0, "the node's twist publication")
    for i, (points, stamp) in enumerate(zip(scans, stamps)):
        peer.writer.write(m.point_cloud(points, stamp=stamp, frame_id="velodyne"))
        _wait(lambda i=i: node.counters.clouds == i + 1, f"cloud {i} to be handled")  # lock step: none dropped
    twists, odoms = [], []

    def received() -> bool:
        twists.extend(peer.twists.take(N=16))
        odoms.extend(peer.odoms.take(N=16))
        return len(twists) >= SCANS - 1 and len(odoms) >= SCANS - 1

    _wait(received, "the twists and odometry")
    assert len(twists) == len(odoms) == SCANS - 1  # the first cloud has no predecessor
    assert node.counters.published == SCANS - 1 and node.counters.bad_clouds == 0

    # the same scans through the node's predictor offline: the values and sigmas it must have published
    predictor = node.processor.predictor
    float_stamps = [s + ns * 1e-9 for s, ns in stamps]
    expected = [e for e in predictor.predict_scans([p[:, :3] for p in scans], float_stamps) if e is not None]
    state, cov = np.zeros(3), np.zeros((3, 3))
    for twist, odom, stamp, estimate in zip(twists, odoms, stamps[1:], expected):
        for header in (twist.header, odom.header):
            assert (header.stamp.sec, header.stamp.nanosec) == stamp  # the cloud's stamp, to the nanosecond
        assert (twist.header.frame_id, odom.header.frame_id, odom.child_frame_id) == ("base_link", "odom", "base_link")
        s_v, s_w, _ = output_sigma(estimate, predictor.model_sigma)
        cov_t = np.asarray(twist.twist.covariance)
        assert np.isfinite(cov_t).all() and cov_t[0] > 0 and cov_t[35] > 0
        assert cov_t[0] == pytest.approx(s_v**2, rel=1e-9) and cov_t[35] == pytest.approx(s_w**2, rel=1e-9)
        assert cov_t[7] == cov_t[14] == UNOBSERVED_VARIANCE
        assert twist.twist.twist.linear.x == pytest.approx(estimate.speed, rel=1e-6)
        assert twist.twist.twist.angular.z == pytest.approx(estimate.yaw_rate, rel=1e-6, abs=1e-9)
        assert odom.twist == twist.twist
        state, cov = propagate_pose(state, cov, estimate.speed, estimate.yaw_rate, estimate.dt, s_v**2, s_w**2)
    pose = odoms[-1].pose.pose
    assert (pose.position.x, pose.position.y) == pytest.approx((state[0], state[1]), rel=1e-6)
    assert 2.0 < pose.position.x < 10.0  # KITTI 01 drives forward at about 9 m/s for half a second

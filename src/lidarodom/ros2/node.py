"""The ROS 2 node on plain DDS (cyclonedds): no ROS installation needed.

    node = Ros2Node(Ros2Config(input_topic="/velodyne_points"))
    try:
        node.spin()                # until close() (from a signal handler or another thread)
    finally:
        node.close()

It joins DDS domain ``domain_id`` as a ROS 2 graph on ``rmw_cyclonedds`` does: the DDS topic
of ``/points`` is ``rt/points``, the types are rosidl's (:mod:`lidarodom.ros2.messages`),
XCDR1; the subscription is best effort, keep last 5, volatile (``input_qos='sensor_data'``,
what LiDAR drivers publish with), the publications reliable, keep last 10, volatile.  ROS 2
tools list its topics (``ros2 topic list``/``echo``) but not a node: it does not publish
ROS 2's own node-discovery topic.

:meth:`Ros2Node.spin` waits for clouds on a DDS wait set (``poll_s`` at a time, so a stop
request or a deadline is seen within it), handles them in stamp order
(:class:`~lidarodom.ros2.process.CloudProcessor`) and publishes one
``TwistWithCovarianceStamped`` and one ``Odometry`` per estimate.  It may run in a thread:
:meth:`close` stops it, waits for the cloud in hand, then deletes the DDS entities.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from lidarodom.inference.predictor import Predictor
from lidarodom.optional import require
from lidarodom.ros2.config import Ros2Config
from lidarodom.ros2.process import CloudProcessor, NodeCounters, load_predictor

__all__ = ["Ros2Node", "domain_xml", "node_errors", "ready_line", "serve"]

log = logging.getLogger(__name__)

_TAKE = 16  # clouds taken per wake-up at most (the history holds 5 or 10)


def domain_xml(network_interface: str) -> str:
    """A Cyclone DDS configuration that binds DDS to ``network_interface``; on ``lo``, without
    multicast (a loopback interface has none) and with unicast discovery on 127.0.0.1."""
    discovery = ""
    multicast = ""
    if network_interface == "lo":
        multicast = "<AllowMulticast>false</AllowMulticast>"
        discovery = (
            "<Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>100"
            '</MaxAutoParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers></Discovery>'
        )
    return (
        '<CycloneDDS><Domain id="any"><General><Interfaces>'
        f'<NetworkInterface name="{network_interface}"/></Interfaces>{multicast}</General>{discovery}'
        "</Domain></CycloneDDS>"
    )


class _Endpoints:
    """The node's DDS entities: participant, cloud reader (with its wait set), two writers."""

    def __init__(self, config: Ros2Config) -> None:
        from cyclonedds.core import DDSException, InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.internal import InvalidSample
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from lidarodom.ros2 import messages as m

        self._invalid = InvalidSample
        self._entities: list = []  # in creation order; deleted in reverse
        if config.network_interface is not None:
            try:
                self._entities.append(Domain(config.domain_id, config=domain_xml(config.network_interface)))
            except DDSException as exc:  # this process already joined the domain: its settings hold
                log.warning(
                    "DDS domain %d exists in this process; network_interface not applied (%s)", config.domain_id, exc
                )
        participant = DomainParticipant(config.domain_id)
        sub_qos, pub_qos = m.subscription_qos(config.input_qos), m.publication_qos()
        clouds = Topic(participant, m.dds_topic(config.input_topic), m.PointCloud2, qos=sub_qos)
        twist = Topic(participant, m.dds_topic(config.twist_topic), m.TwistWithCovarianceStamped, qos=pub_qos)
        odom = Topic(participant, m.dds_topic(config.odom_topic), m.Odometry, qos=pub_qos)
        self.reader = DataReader(participant, clouds, qos=sub_qos)
        self.twist_writer = DataWriter(participant, twist, qos=pub_qos)
        self.odom_writer = DataWriter(participant, odom, qos=pub_qos)
        self._condition = ReadCondition(self.reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        self._waitset = WaitSet(participant)
        self._waitset.attach(self._condition)
        self._entities += [participant, clouds, twist, odom, self.reader, self.twist_writer, self.odom_writer]
        self._entities += [self._condition, self._waitset]

    def take(self, timeout_s: float) -> list:
        """The clouds that arrived (waiting up to ``timeout_s`` for the first), oldest stamp first."""
        self._waitset.wait(int(timeout_s * 1e9))
        # an InvalidSample is a state change (a publisher gone), not a cloud
        clouds = [c for c in self.reader.take(N=_TAKE) if not isinstance(c, self._invalid)]
        return sorted(clouds, key=lambda c: (c.header.stamp.sec, c.header.stamp.nanosec))

    def close(self) -> None:
        if self._entities:
            self._waitset.detach(self._condition)  # else the wait set's own deletion detaches it again
        for entity in reversed(self._entities):
            entity.__del__()  # cyclonedds has no close(): this deletes the entity now, once
        self._entities.clear()


class Ros2Node:
    """PointCloud2 in, TwistWithCovarianceStamped and Odometry out (see the module docstring)."""

    def __init__(self, config: Ros2Config | None = None, *, predictor: Predictor | None = None) -> None:
        """``predictor``: a loaded one (else ``config.model`` is loaded, held to the sensor rule)."""
        require("cyclonedds", extra="ros2", purpose="the ROS 2 node needs the 'ros2' extra (cyclonedds)")  # first
        self.config = config or Ros2Config()
        warnings: list[str] = []
        if predictor is None:
            predictor, warnings = load_predictor(self.config)
        self.processor = CloudProcessor(predictor, self.config)
        self.processor.warnings.extend(warnings)
        self._stop = threading.Event()
        self._busy = threading.Lock()  # held while a cloud is handled: close() waits for it
        self._dds = _Endpoints(self.config)

    @property
    def counters(self) -> NodeCounters:
        return self.processor.counters

    @property
    def warnings(self) -> list[str]:
        """The sensor rule's and the elevation-band check's warnings (also logged)."""
        return self.processor.warnings

    def spin_once(self, timeout_s: float = 0.1) -> int:
        """Handle the clouds that arrive within ``timeout_s``; how many there were."""
        with self._busy:
            if self._dds is None:
                raise RuntimeError("the ROS 2 node is closed")
            clouds = self._dds.take(timeout_s)
            for cloud in clouds:
                self._publish(self.processor.handle(cloud))
        return len(clouds)

    def spin(
        self, *, until: Callable[[], bool] | None = None, timeout_s: float | None = None, poll_s: float = 0.1
    ) -> int:
        """Handle clouds until ``until()`` is true, ``timeout_s`` has passed or :meth:`close` is called;
        the number handled.  A stop is seen within ``poll_s``."""
        deadline = time.monotonic() + timeout_s if timeout_s is not None else float("inf")
        handled = 0
        while not self._stop.is_set() and time.monotonic() < deadline and not (until and until()):
            try:
                handled += self.spin_once(poll_s)
            except RuntimeError:
                if self._stop.is_set():  # closed from another thread between two checks
                    break
                raise
        return handled

    def _publish(self, item) -> None:
        if item is None:
            return
        from lidarodom.ros2 import messages as m

        stamp, out = item
        cfg = self.config
        self._dds.twist_writer.write(m.twist_message(out, stamp=stamp, frame_id=cfg.frame_id))
        self._dds.odom_writer.write(
            m.odometry_message(out, stamp=stamp, odom_frame=cfg.odom_frame, frame_id=cfg.frame_id)
        )

    def close(self) -> None:
        """Stop :meth:`spin`, wait for the cloud in hand, delete the DDS entities (idempotent).

        With ``network_interface`` set the node created the DDS domain of this process: deleting it
        also deletes any other participant of that domain in this process, so close those first.
        """
        self._stop.set()
        with self._busy:
            if self._dds is not None:
                self._dds.close()
                self._dds = None

    def __enter__(self) -> Ros2Node:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def serve(
    config: Ros2Config,
    *,
    should_stop: Callable[[], bool],
    on_ready: Callable[[str, list[str]], None] | None = None,
) -> tuple[str, NodeCounters, list[str]]:
    """Run the node on ``config.transport`` (auto: rclpy where importable, else DDS) until
    ``should_stop()``; (transport, counters, warnings).  ``on_ready(transport, warnings)``
    once it listens."""
    from lidarodom.ros2.rclpy_node import rclpy_available, run_rclpy

    transport = config.transport
    if transport == "auto":
        transport = "rclpy" if rclpy_available() else "dds"
    if transport == "rclpy":
        ready = (lambda warnings: on_ready("rclpy", warnings)) if on_ready else None
        counters, warnings = run_rclpy(config, should_stop=should_stop, on_ready=ready)
        return transport, counters, warnings
    with Ros2Node(config) as node:
        if on_ready is not None:
            on_ready(transport, node.warnings)
        node.spin(until=should_stop)
        return transport, node.counters, node.warnings


def node_errors() -> tuple[type[BaseException], ...]:
    """What a node's start reports as a clear error: bad input, a missing extra, and DDS's own failures."""
    errors: tuple[type[BaseException], ...] = (ImportError, ValueError, OSError, RuntimeError)
    try:
        from cyclonedds.core import DDSException
    except ImportError:
        return errors
    return (*errors, DDSException)


def ready_line(config, used: str) -> str:
    """What a started node listens on (``used``: the backend) and publishes."""
    listening = f"listening on {config.input_topic} ({used}, domain {config.domain_id})"
    return f"{listening}; publishing {config.twist_topic}, {config.odom_topic}"

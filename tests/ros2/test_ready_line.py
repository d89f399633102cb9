"""What ``lidarodom ros2`` says once its node is up, and the errors it reports plainly: known answers."""

from __future__ import annotations

from types import SimpleNamespace

from lidarodom.ros2.node import node_errors, ready_line


def test_the_ready_line_and_the_clear_errors() -> None:
    config = SimpleNamespace(input_topic="/points", domain_id=3, twist_topic="/t", odom_topic="/o")
    assert ready_line(config, "cyclonedds") == "listening on /points (cyclonedds, domain 3); publishing /t, /o"
    assert {ImportError, ValueError, OSError, RuntimeError} <= set(node_errors())

"""``lidarodom ros2``: a ROS 2 node, PointCloud2 in, TwistWithCovarianceStamped and Odometry out."""

from __future__ import annotations

import json
import signal
import threading
import time

import typer
from rich.markup import escape

import lidarodom.cli.ros_options as ros
from lidarodom.cli.app import app, console, fail


@app.command("ros2")
def ros2_command(
    model: str = typer.Argument("default", help="A checkpoint (.pt), an exported graph (.onnx), or 'default'."),
    input_topic: str = typer.Option("/points", help="The sensor_msgs/PointCloud2 topic."),
    twist_topic: str = ros.TWIST_TOPIC_OPTION,
    odom_topic: str = ros.ODOM_TOPIC_OPTION,
    frame_id: str = ros.FRAME_ID_OPTION,
    odom_frame: str = ros.ODOM_FRAME_OPTION,
    backend: str = typer.Option("torch", help="torch | onnx | onnx-int8."),
    smoothing: str = typer.Option("none", help="none | filter (causal Kalman) | smooth (fixed lag, late)."),
    smooth_lag: int = typer.Option(1, min=1, max=20, help="Scans the smoother waits (--smoothing smooth)."),
    input_qos: str = typer.Option("sensor_data", help="sensor_data (best effort, keep last 5) | reliable."),
    domain_id: int = typer.Option(0, envvar="ROS_DOMAIN_ID", help="DDS domain (default: $ROS_DOMAIN_ID, else 0)."),
    interface: str = typer.Option(None, help="Network interface for DDS, e.g. lo or eth0 (default: Cyclone's)."),
    sensor: str = typer.Option(None, help="The LiDAR (e.g. vlp16), to hold the model to the sensor rule."),
    any_sensor: bool = typer.Option(False, "--any-sensor", help="Run a single-sensor model on another sensor."),
    transport: str = typer.Option("auto", help="dds (no ROS needed) | rclpy | auto (rclpy where importable)."),
    duration: float = typer.Option(None, min=0, help="Stop after this many seconds (default: until Ctrl-C)."),
) -> None:
    """Run the model as a ROS 2 node: one twist and one odometry message per PointCloud2.

    Speaks DDS directly (the 'ros2' extra: cyclonedds), so it needs no ROS installation; a ROS 2 graph on
    rmw_cyclonedds sees its topics. Estimates that are not valid go out with their variances x 1e4 (docs/ros2.md).
    Ctrl-C or SIGTERM stops it once the cloud in hand is done.

    Example:

        lidarodom ros2 default --input-topic /velodyne_points --sensor vlp16 --smoothing filter

        ros2 topic echo /lidarodom/twist   # on any machine of the ROS 2 graph
    """
    from pydantic import ValidationError

    from lidarodom.ros2.config import Ros2Config
    from lidarodom.ros2.node import serve

    options = dict(input_topic=input_topic, twist_topic=twist_topic, odom_topic=odom_topic, frame_id=frame_id)
    options.update(odom_frame=odom_frame, model=model, backend=backend, smoothing=smoothing, smooth_lag=smooth_lag)
    options.update(input_qos=input_qos, domain_id=domain_id, network_interface=interface, sensor=sensor)
    try:
        config = Ros2Config(**options, any_sensor=any_sensor, transport=transport)
    except ValidationError as exc:
        raise fail(_option_errors(exc), code=2) from None
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    deadline = time.monotonic() + duration if duration is not None else float("inf")

    def ready(used: str, warnings: list[str]) -> None:
        for warning in warnings:
            console.print(f"[yellow]warning:[/] {escape(warning)}")
        console.print(
            f"listening on {input_topic} ({used}, domain {domain_id}); publishing {twist_topic}, {odom_topic}",
            highlight=False,
        )

    try:
        used, counters, _ = serve(
            config, should_stop=lambda: stop.is_set() or time.monotonic() > deadline, on_ready=ready
        )
    except _node_errors() as exc:
        raise fail(str(exc)) from None
    console.print(f"stopped ({used}): {json.dumps(counters.as_dict())}", highlight=False)


def _node_errors() -> tuple[type[BaseException], ...]:
    """What a node's start reports as a clear error: bad input, a missing extra, and DDS's own failures."""
    errors: tuple[type[BaseException], ...] = (ImportError, ValueError, OSError, RuntimeError)
    try:
        from cyclonedds.core import DDSException
    except ImportError:
        return errors
    return (*errors, DDSException)


_FLAGS = {"network_interface": "--interface"}  # the config fields whose option is named otherwise


def _option_errors(exc) -> str:
    """A pydantic ValidationError as one line naming each bad option (without pydantic's URL)."""
    parts = []
    for error in exc.errors():
        field = str(error["loc"][0]) if error["loc"] else ""
        flag = _FLAGS.get(field, "--" + field.replace("_", "-")) if field else "options"
        parts.append(f"{flag}: {error['msg'].removeprefix('Value error, ')}")
    return "; ".join(parts)

"""``lidarodom ros2``: a ROS 2 node, PointCloud2 in, TwistWithCovarianceStamped and Odometry out."""

from __future__ import annotations

import json

import typer
from rich.markup import escape

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import build, options_from
from lidarodom.ros2.config import Ros2Config

_FLAGS = {"network_interface": "--interface", "any_sensor": "--any-sensor"}  # fields whose flag is named otherwise


@cli.app.command("ros2")
@options_from(Ros2Config, exclude=("model", "threads"), flags=_FLAGS, envvar={"domain_id": "ROS_DOMAIN_ID"})
def ros2_command(
    model: str = typer.Argument("default", help="A checkpoint (.pt), an exported graph (.onnx), or 'default'."),
    duration: float = typer.Option(None, min=0, help="Stop after this many seconds (default: until Ctrl-C)."),
    **config_fields,
) -> None:
    """Run the model as a ROS 2 node: one twist and one odometry message per PointCloud2.

    Speaks DDS directly (the 'ros2' extra: cyclonedds), so it needs no ROS installation; a ROS 2 graph on
    rmw_cyclonedds sees its topics. Estimates that are not valid go out with their variances x 1e4 (docs/ros2.md).
    Ctrl-C or SIGTERM stops it once the cloud in hand is done.

    Example:

        lidarodom ros2 default --input-topic /velodyne_points --sensor vlp16 --smoothing filter

        ros2 topic echo /lidarodom/twist   # on any machine of the ROS 2 graph
    """
    from lidarodom.ros2.node import node_errors, ready_line, serve

    config = build(Ros2Config, _FLAGS, model=model, **config_fields)
    should_stop = cli.stop_signal(duration)

    def ready(used: str, warnings: list[str]) -> None:
        for warning in warnings:  # on stdout, beside the ready line
            cli.console.print(f"[yellow]warning:[/] {escape(warning)}")
        cli.console.print(ready_line(config, used), highlight=False)

    with cli.handle_errors(*node_errors()):
        used, counters, _ = serve(config, should_stop=should_stop, on_ready=ready)
    cli.console.print(f"stopped ({used}): {json.dumps(counters.as_dict())}", highlight=False)

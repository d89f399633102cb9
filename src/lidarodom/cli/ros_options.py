"""What `predict --mcap`, `live --mcap` and `ros2` share: the ROS frames and topics, checked up front, and sigma."""

from __future__ import annotations

from pathlib import Path

import typer

from lidarodom.cli.app import handle_errors

# The options the commands take, defined once (typer reads a parameter's default Option object)
FRAME_ID_OPTION = typer.Option("base_link", help="The vehicle frame (the twist's, the Odometry's child).")
ODOM_FRAME_OPTION = typer.Option("odom", help="Frame of the dead-reckoned Odometry pose.")
TWIST_TOPIC_OPTION = typer.Option("/lidarodom/twist", help="Topic of the TwistWithCovarianceStamped.")
ODOM_TOPIC_OPTION = typer.Option("/lidarodom/odometry", help="Topic of the Odometry.")
SIGMA_SPEED_OPTION = typer.Option(
    None, help="Sigma of the speed, km/h, of estimates without their own (no sigma head); default: the validation RMS."
)
SIGMA_YAW_OPTION = typer.Option(
    None, help="Sigma of the yaw rate, deg/s, of estimates without their own; default: the validation RMS."
)


def mcap_options(
    mcap: Path | None, frame_id: str, odom_frame: str, twist_topic: str, odom_topic: str
) -> dict[str, str]:
    """The writer's options, checked before any work starts (a clear error, nothing written); {} without --mcap."""
    from lidarodom.inference.mcap_options import check_mcap_options

    if mcap is None:
        return {}
    with handle_errors():
        return check_mcap_options(
            frame_id=frame_id, odom_frame=odom_frame, twist_topic=twist_topic, odom_topic=odom_topic
        )


def user_sigma(speed_kmh: float | None, yaw_degs: float | None):
    """The sigma given on the command line (a ModelSigma in SI), checked; None when not given."""
    from lidarodom.inference.mcap_options import given_sigma

    with handle_errors():
        return given_sigma(speed_kmh, yaw_degs)


def model_sigma(predictor, speed_kmh: float | None, yaw_degs: float | None, *, required: bool = True):
    """The sigma given on the command line, else the model's (its validation RMS); ``required``: an MCAP needs one."""
    from lidarodom.inference.mcap_options import resolve_sigma

    with handle_errors():
        return resolve_sigma(predictor.model_sigma, speed_kmh, yaw_degs, required=required)

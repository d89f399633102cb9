"""What `predict --mcap` and `live --mcap` share: the ROS frames and topics, checked up front, and sigma."""

from __future__ import annotations

from pathlib import Path

import typer

from lidarodom.cli.app import fail, handle_errors

# The options both commands take, defined once (typer reads a parameter's default Option object)
FRAME_ID_OPTION = typer.Option("base_link", help="MCAP: frame of the twist (the vehicle's).")
ODOM_FRAME_OPTION = typer.Option("odom", help="MCAP: frame of the dead-reckoned Odometry pose.")
TWIST_TOPIC_OPTION = typer.Option("/lidarodom/twist", help="MCAP: topic of the TwistWithCovarianceStamped.")
ODOM_TOPIC_OPTION = typer.Option("/lidarodom/odometry", help="MCAP: topic of the Odometry.")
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
    from lidarodom.inference.ros_output import check_frame_id, check_topic

    if mcap is None:
        return {}
    with handle_errors():
        check_frame_id(frame_id, option="--frame-id")
        check_frame_id(odom_frame, option="--odom-frame")
        check_topic(twist_topic, option="--twist-topic")
        check_topic(odom_topic, option="--odom-topic")
    if twist_topic == odom_topic:
        raise fail(f"--twist-topic and --odom-topic are both {twist_topic!r}; give them different names")
    return {"frame_id": frame_id, "odom_frame": odom_frame, "twist_topic": twist_topic, "odom_topic": odom_topic}


def user_sigma(speed_kmh: float | None, yaw_degs: float | None):
    """The sigma given on the command line (a ModelSigma in SI), checked; None when not given."""
    from lidarodom.inference.uncertainty import ModelSigma, usable_sigma
    from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

    if (speed_kmh is None) != (yaw_degs is None):
        raise fail("--sigma-speed-kmh and --sigma-yaw-degs go together; give both or neither")
    if speed_kmh is None:
        return None
    if not usable_sigma(speed_kmh, yaw_degs):
        raise fail(f"--sigma-speed-kmh {speed_kmh}, --sigma-yaw-degs {yaw_degs}: must be finite and positive")
    return ModelSigma(speed_kmh / MPS_TO_KMH, yaw_degs / RADS_TO_DEGS, "user")


def model_sigma(predictor, speed_kmh: float | None, yaw_degs: float | None, *, required: bool = True):
    """The model's sigma (its validation RMS), or the one given on the command line.

    ``required``: fail when there is none (an MCAP needs a covariance); else None.
    """
    given = user_sigma(speed_kmh, yaw_degs)
    if given is not None:
        return given
    if predictor.model_sigma is None and required:
        raise fail(
            "--mcap: the model records no validation RMS to take sigma from (a checkpoint from "
            "`lidarodom train` or `lidarodom calibrate` does); give --sigma-speed-kmh and --sigma-yaw-degs"
        )
    return predictor.model_sigma

"""The options of an MCAP output (its ROS frames and topics) and the sigma its covariances take, checked up front.

Each check raises ValueError naming the command-line option at fault, before any work starts.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from lidarodom.inference.ros_names import DEFAULT_FRAME_ID, DEFAULT_ODOM_FRAME, DEFAULT_ODOM_TOPIC, DEFAULT_TWIST_TOPIC
from lidarodom.inference.uncertainty import ModelSigma, usable_sigma
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

__all__ = ["McapNames", "check_mcap_options", "given_sigma", "resolve_sigma"]


class McapNames(BaseModel):
    """The frames and topics of an MCAP output and the sigma of estimates without their own (the options)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    frame_id: str = Field(DEFAULT_FRAME_ID, description="The vehicle frame (the twist's, the Odometry's child).")
    odom_frame: str = Field(DEFAULT_ODOM_FRAME, description="Frame of the dead-reckoned Odometry pose.")
    twist_topic: str = Field(DEFAULT_TWIST_TOPIC, description="Topic of the TwistWithCovarianceStamped.")
    odom_topic: str = Field(DEFAULT_ODOM_TOPIC, description="Topic of the Odometry.")
    sigma_speed_kmh: float | None = Field(
        None,
        description="Sigma of the speed, km/h, of estimates without their own (no sigma head); "
        "default: the validation RMS.",
    )
    sigma_yaw_degs: float | None = Field(
        None, description="Sigma of the yaw rate, deg/s, of estimates without their own; default: the validation RMS."
    )


def check_mcap_options(*, frame_id: str, odom_frame: str, twist_topic: str, odom_topic: str) -> dict[str, str]:
    """The writer's frames and topics, each a valid tf2 frame id or ROS 2 topic name, the topics distinct."""
    from lidarodom.inference.ros_output import check_frame_id, check_topic

    check_frame_id(frame_id, option="--frame-id")
    check_frame_id(odom_frame, option="--odom-frame")
    check_topic(twist_topic, option="--twist-topic")
    check_topic(odom_topic, option="--odom-topic")
    if twist_topic == odom_topic:
        raise ValueError(f"--twist-topic and --odom-topic are both {twist_topic!r}; give them different names")
    return {"frame_id": frame_id, "odom_frame": odom_frame, "twist_topic": twist_topic, "odom_topic": odom_topic}


def given_sigma(speed_kmh: float | None, yaw_degs: float | None) -> ModelSigma | None:
    """The sigma given in report units (a ModelSigma in SI, source ``user``); None when neither is given."""
    if (speed_kmh is None) != (yaw_degs is None):
        raise ValueError("--sigma-speed-kmh and --sigma-yaw-degs go together; give both or neither")
    if speed_kmh is None:
        return None
    if not usable_sigma(speed_kmh, yaw_degs):
        raise ValueError(f"--sigma-speed-kmh {speed_kmh}, --sigma-yaw-degs {yaw_degs}: must be finite and positive")
    return ModelSigma(speed_kmh / MPS_TO_KMH, yaw_degs / RADS_TO_DEGS, "user")


def resolve_sigma(
    model_sigma: ModelSigma | None, speed_kmh: float | None, yaw_degs: float | None, *, required: bool = True
) -> ModelSigma | None:
    """The sigma given, else the model's (its validation RMS); ``required``: refuse to go on with neither."""
    given = given_sigma(speed_kmh, yaw_degs)
    if given is not None:
        return given
    if model_sigma is None and required:
        raise ValueError(
            "--mcap: the model records no validation RMS to take sigma from (a checkpoint from "
            "`lidarodom train` or `lidarodom calibrate` does); give --sigma-speed-kmh and --sigma-yaw-degs"
        )
    return model_sigma

"""What `predict --mcap` and `live --mcap` share: the ROS frames and topics, checked up front, and sigma."""

from __future__ import annotations

from pathlib import Path

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.inference.mcap_options import McapNames

#: the options (McapNames' fields), handed to the command as one dict, ``mcap_names``
ROS_OPTIONS = options_from(McapNames, into="mcap_names")


def mcap_options(mcap: Path | None, ros: dict) -> dict[str, str]:
    """The writer's options, checked before any work starts (a clear error, nothing written); {} without --mcap."""
    from lidarodom.inference.mcap_options import check_mcap_options

    if mcap is None:
        return {}
    with cli.handle_errors():
        names = ("frame_id", "odom_frame", "twist_topic", "odom_topic")
        return check_mcap_options(**{name: ros[name] for name in names})


def user_sigma(ros: dict):
    """The sigma given on the command line (a ModelSigma in SI), checked; None when not given."""
    from lidarodom.inference.mcap_options import given_sigma

    with cli.handle_errors():
        return given_sigma(ros["sigma_speed_kmh"], ros["sigma_yaw_degs"])


def model_sigma(predictor, ros: dict, *, required: bool = True):
    """The sigma given on the command line, else the model's (its validation RMS); ``required``: an MCAP needs one."""
    from lidarodom.inference.mcap_options import resolve_sigma

    with cli.handle_errors():
        return resolve_sigma(predictor.model_sigma, ros["sigma_speed_kmh"], ros["sigma_yaw_degs"], required=required)

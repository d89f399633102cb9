"""The options several commands take, each declared once (typer reads a parameter's default Option object).

The part of a recording (``--sequence``, ``--n-scans``, ``--jump``: :data:`PART_OPTIONS`, one dict ``part``)
becomes one :class:`~lidarodom.sources.selection.Selection` with :func:`selection_from_options`, handed to
the library function; :func:`apply_selection` cuts a list of opened sequences.  What ``predict --mcap`` and
``live --mcap`` share (:data:`ROS_OPTIONS`: the ROS frames and topics, checked up front, and sigma) is here too.
"""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.inference.mcap_options import McapNames
from lidarodom.inference.predict_options import PredictOptions, RecordingPart
from lidarodom.sources.selection import Selection, select_sequences

PART_OPTIONS = options_from(RecordingPart, into="part")
#: the options (McapNames' fields), handed to the command as one dict, ``mcap_names``
ROS_OPTIONS = options_from(McapNames, into="mcap_names")


def predict_options(*names: str):
    """Some of ``predict``'s options (:class:`PredictOptions` fields, e.g. mirror, any_sensor), for another command."""
    return options_from(PredictOptions, only=names, plain=("any_sensor",))


ROLE_OPTION = typer.Option(None, help="Only sequences with this role (default: every sequence).")


def selection_from_options(part: dict) -> Selection:
    """The :class:`Selection` the three options ask for; a bad value exits naming its flag."""
    try:
        return Selection(**part)
    except ValueError as exc:
        flag = "--n-scans" if "n_scans" in str(exc) else "--jump"
        raise cli.fail(f"{flag}: {exc}") from None


def apply_selection(sequences, part: dict, *, where: str = "") -> list:
    """``sequences`` cut to what the three options keep; an unknown sequence or a jump past the end exits."""
    try:
        return select_sequences(sequences, selection_from_options(part), where=where)
    except ValueError as exc:  # SourceError: the message names the sequence, its length or the names there are
        raise cli.fail(str(exc)) from None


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

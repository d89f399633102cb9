"""The options several commands take, each declared once (typer reads a parameter's default Option object).

The part of a recording (``--sequence``, ``--n-scans``, ``--jump``: :data:`PART_OPTIONS`, one dict ``part``)
becomes one :class:`~lidarodom.sources.selection.Selection` with :func:`selection_from_options`, handed to
the library function; :func:`apply_selection` cuts a list of opened sequences.
"""

from __future__ import annotations

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.inference.predict_options import PredictOptions, RecordingPart
from lidarodom.sources.selection import Selection, select_sequences

PART_OPTIONS = options_from(RecordingPart, into="part")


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

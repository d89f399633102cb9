"""The options several commands take, each declared once (typer reads a parameter's default Option object).

The part of a recording (``--sequence``, ``--n-scans``, ``--jump``, as kiss-icp's pipeline) becomes one
:class:`~lidarodom.sources.selection.Selection` with :func:`selection_from_options`, handed to the
library function; :func:`apply_selection` cuts a list of opened sequences.
"""

from __future__ import annotations

import typer

from lidarodom.cli.app import fail
from lidarodom.sources.selection import Selection, select_sequences

SEQUENCE_OPTION = typer.Option(
    None,
    "--sequence",
    help="Only this sequence of the recording: its name (e.g. 07) or its index (0 = the first). Default: all.",
)
N_SCANS_OPTION = typer.Option(
    None,
    "--n-scans",
    min=1,
    help="Only the first N scans of each sequence after --jump (N scans give N-1 estimates). Default: all.",
)
JUMP_OPTION = typer.Option(0, "--jump", min=0, help="Skip the first J scans of each sequence.")
FORMAT_OPTION = typer.Option("auto", "--format", help="Format of the recording (see `lidarodom build --help`).")
ANY_SENSOR_OPTION = typer.Option(
    False, "--any-sensor", help="Run anyway when a single-sensor model meets another sensor's scans (recorded)."
)
MIRROR_OPTION = typer.Option(False, help="Test-time mirror averaging: each estimate with that of the mirrored pair.")
ROLE_OPTION = typer.Option(None, help="Only sequences with this role (default: every sequence).")
MIX_SENSORS_OPTION = typer.Option(False, "--mix-sensors", help="Allow sequences of different sensors in one store.")


def selection_from_options(sequence: str | None, n_scans: int | None, jump: int) -> Selection:
    """The :class:`Selection` the three options ask for; a bad value exits naming its flag."""
    try:
        return Selection(sequence=sequence, n_scans=n_scans, jump=jump)
    except ValueError as exc:
        flag = "--n-scans" if "n_scans" in str(exc) else "--jump"
        raise fail(f"{flag}: {exc}") from None


def apply_selection(sequences, sequence: str | None, n_scans: int | None, jump: int, *, where: str = "") -> list:
    """``sequences`` cut to what the three options keep; an unknown sequence or a jump past the end exits."""
    try:
        return select_sequences(sequences, selection_from_options(sequence, n_scans, jump), where=where)
    except ValueError as exc:  # SourceError: the message names the sequence, its length or the names there are
        raise fail(str(exc)) from None

"""The Typer application that every command module registers itself on."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

import lidarodom
from lidarodom.errors import LidarodomError

app = typer.Typer(
    name="lidarodom",
    help="Vehicle speed and yaw rate from 3D LiDAR with a convolutional network.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
)
console = Console()  # summaries; set_output_mode() sends it to stderr, or silences it
err_console = Console(stderr=True)  # errors, warnings, progress bars
_mode = {"quiet": False}


def _version_callback(value: bool) -> None:
    if value:
        set_output_mode(quiet=False, data_on_stdout=False)
        console.print(f"lidarodom {lidarodom.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Show the version and exit."
    ),
) -> None:
    """Vehicle speed and yaw rate from 3D LiDAR with a convolutional network."""
    set_output_mode(quiet=False, data_on_stdout=False)  # each invocation starts afresh (tests run many)


@dataclass(frozen=True)
class OutputFile:
    """One file a command will write: its flag, its path (None: not asked for), the suffixes its format takes
    (empty: any), and a file name for the hint when the path is a folder."""

    flag: str
    path: Path | None
    suffixes: tuple[str, ...] = ()
    example: str = ""


def check_outputs(*outputs: OutputFile, force: bool) -> None:
    """The one output-path check every command runs before it writes anything.

    Refuses two outputs on one path (the last written would silently replace the others), a folder
    where a file goes, a suffix its format does not take, and an existing file (for an MCAP output: its
    rosbag2 folder) unless ``--force`` (a file lidarodom did not write must never be lost to a repeated command).
    """
    seen: dict[Path, str] = {}
    for out in outputs:
        if out.path is None:
            continue
        path = Path(out.path)
        key = Path(os.path.abspath(path))
        if key in seen:
            raise fail(f"{seen[key]} and {out.flag} both name {path}: give each output its own file")
        seen[key] = out.flag
        if path.is_dir():
            hint = f", e.g. {out.flag} {path / out.example}" if out.example else ""
            raise fail(f"{out.flag} {path}: is a folder; give a file name{hint}")
        if path.exists() and not force:  # before the suffix: a user's file is what matters most
            raise fail(f"{out.flag} {path}: exists; pass --force to overwrite it, or choose another name")
        if out.suffixes == MCAP_SUFFIXES and not force:
            _refuse_existing_bag(out.flag, path)
        if out.suffixes and path.suffix.lower() not in out.suffixes:
            wanted = " or ".join(out.suffixes)
            raise fail(f"{out.flag} {path}: this output is written as {wanted}; give a file name ending in {wanted}")


def _refuse_existing_bag(flag: str, path: Path) -> None:
    """An MCAP output is written as a rosbag2 folder: one already there is refused before any work starts.

    With ``--force`` the writer decides: it replaces a bag lidarodom wrote, never a user's folder.
    """
    from lidarodom.inference.ros_bag import bag_layout

    with handle_errors(flag=flag):
        bag = bag_layout(path)[0]
    if bag.exists():
        hint = "pass --force to replace a bag lidarodom wrote, or choose another name"
        raise fail(f"{flag} {path}: its rosbag2 folder {bag} exists; {hint}")


def check_new_file(path, flag: str, *, force: bool, example: str = "", suffixes: tuple[str, ...] = ()) -> None:
    """:func:`check_outputs` for a single output."""
    check_outputs(OutputFile(flag, path, suffixes, example), force=force)


FORCE_HELP = "Overwrite output files that exist."
FORCE_OPTION = typer.Option(False, "--force", help=FORCE_HELP)  # the one --force: each command's default help


def _quiet(value: bool) -> bool:
    """--quiet takes effect as it is parsed: a command whose data goes to stdout says so in its body."""
    set_output_mode(quiet=value, data_on_stdout=False)
    return value


QUIET_OPTION = typer.Option(
    False, "--quiet", "-q", callback=_quiet, help="Print nothing but errors (the data still goes out)."
)
# the suffixes each output format takes (what check_outputs compares a path's suffix with)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")  # matplotlib picks the format from the suffix
ONNX_SUFFIXES = (".onnx",)
CHECKPOINT_SUFFIXES = (".pt",)
CSV_SUFFIXES = (".csv",)
MCAP_SUFFIXES = (".mcap",)
JSON_SUFFIXES = (".json",)
JSON_LINES_SUFFIXES = (".jsonl", ".ndjson", ".json")
NPY_SUFFIXES = (".npy",)
STDOUT = "-"  # a data output given as "-" goes to stdout


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print a clear error on stderr and return the Exit to raise (non-zero)."""
    # Escape: messages quote paths and install hints such as "lidarodom[onnx]".
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True)  # one line: greppable
    return typer.Exit(code)


def warn(message: str) -> None:
    """A warning on stderr (escaped: it quotes paths and units in brackets); nothing when ``--quiet``."""
    if not _mode["quiet"]:
        err_console.print(f"[yellow]warning:[/] {escape(message)}", soft_wrap=True, highlight=False)


def set_output_mode(*, quiet: bool, data_on_stdout: bool) -> None:
    """Where :data:`console` writes: stderr when a command's data goes to stdout, nowhere when ``quiet``.

    Errors (:func:`fail`) always reach stderr.  The root callback resets the mode at the start of
    every invocation, so a command run after another in the same process never inherits it.
    """
    _mode["quiet"] = quiet
    console.quiet = quiet
    console.stderr = data_on_stdout  # resolved at each print: follows a replaced sys.stderr (tests)


def is_quiet() -> bool:
    """Whether the invocation asked for ``--quiet``."""
    return _mode["quiet"]


def open_data_output(path: str | os.PathLike) -> TextIO | Path:
    """A data output: ``-`` is stdout (a text stream; never a file named ``-``), anything else a Path.

    The Path is for an atomic writer (:mod:`lidarodom.io_utils`); the stream is the process's own,
    not to be closed.
    """
    if str(path) == STDOUT:
        return sys.stdout
    return Path(path)


def progress_bar(description: str, total: int | None = None, *, columns: Sequence = (), **fields) -> Progress:
    """The one progress bar: on stderr (data may be on stdout), off when ``--quiet``.

    It starts with one task, ``description`` (``progress.task_ids[0]``; ``total`` None: not yet known),
    carrying ``fields`` for custom ``columns`` (default: description, bar, done/total, elapsed).
    """
    progress = Progress(
        *(columns or (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())),
        console=err_console,
        disable=_mode["quiet"],
    )
    progress.add_task(description, total=total, **fields)
    return progress


@contextmanager
def handle_errors(*also: type[BaseException], flag: str = "", code: int = 1) -> Iterator[None]:
    """The one error mapper: a library error becomes its message on stderr and exit code 1.

    Maps :class:`LidarodomError`, the ``ValueError``/``ImportError`` of bad input and missing extras
    (their messages name the file, field or pip command), ``OSError`` (its path named) and the
    classes in ``also``; ``flag`` prefixes the message (the option whose value failed); ``code``: 2
    for a usage error.
    """
    try:
        yield
    except typer.Exit:
        raise
    except (LidarodomError, ValueError, ImportError, *also) as exc:
        raise fail(f"{flag} {exc}" if flag else str(exc), code) from None
    except OSError as exc:
        raise fail(_os_message(exc, flag), code) from None


def _os_message(exc: OSError, flag: str) -> str:
    text = str(exc)
    if exc.filename is not None and str(exc.filename) not in text:
        text = f"{exc.filename}: {text}"
    return f"{flag} {text}" if flag else text


def summary_table(title: str, headers: Sequence[str], rows: Iterable[Sequence[str]] = (), *, right=()) -> Table:
    """A summary table: the headers escaped (``[km/h]`` is a unit, not markup), the columns in ``right``
    right-justified (``right=True``: all but the first)."""
    table = Table(title=title)
    for i, header in enumerate(headers):
        justify = "right" if (right is True and i > 0) or (right is not True and header in right) else "left"
        table.add_column(escape(header), justify=justify)
    for row in rows:
        table.add_row(*row)
    return table

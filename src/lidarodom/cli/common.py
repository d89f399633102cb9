"""The Typer application that every command module registers itself on."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

import lidarodom
from lidarodom import output_paths
from lidarodom.errors import LidarodomError
from lidarodom.output_paths import OutputFile, Suffixes

app = typer.Typer(
    name="lidarodom",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
)
console = Console()  # summaries; set_output_mode() sends it to stderr, or silences it
err_console = Console(stderr=True)  # errors, warnings, progress bars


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


def check_outputs(*outputs: OutputFile, force: bool) -> None:
    """The one output-path check every command runs before it writes anything
    (:func:`lidarodom.output_paths.check_outputs`, an MCAP output's rosbag2 folder included): a refusal exits 1."""
    from lidarodom.inference.ros_bag import bag_layout

    with handle_errors():
        output_paths.check_outputs(*outputs, force=force, bag_folder=lambda path: bag_layout(path)[0])


FORCE_OPTION = typer.Option(False, "--force", help="Overwrite output files that exist.")  # the one --force


def _quiet(value: bool) -> bool:
    """--quiet takes effect as it is parsed: a command whose data goes to stdout says so in its body."""
    set_output_mode(quiet=value, data_on_stdout=False)
    return value


QUIET_OPTION = typer.Option(
    False, "--quiet", "-q", callback=_quiet, help="Print nothing but errors (the data still goes out)."
)
MCAP_SUFFIXES = Suffixes.MCAP  # the outputs written as a rosbag2 folder (Suffixes: each format's suffixes)
STDOUT = "-"  # a data output given as "-" goes to stdout


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print a clear error on stderr and return the Exit to raise (non-zero)."""
    # Escape: messages quote paths and install hints such as "lidarodom[onnx]".
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True)  # one line: greppable
    return typer.Exit(code)


def warn(*messages: str, limit: int | None = None) -> None:
    """Warnings on stderr (escaped: they quote paths and units in brackets), past ``limit`` one line that says
    how many more; nothing when ``--quiet``."""
    more = len(messages) - limit if limit is not None else 0
    shown = (*messages[:limit], f"... {more} more warnings") if more > 0 else messages
    for message in shown if not console.quiet else ():
        err_console.print(f"[yellow]warning:[/] {escape(message)}", soft_wrap=True, highlight=False)


def set_output_mode(*, quiet: bool, data_on_stdout: bool) -> None:
    """Where :data:`console` writes: stderr when a command's data goes to stdout, nowhere when ``quiet``.

    Errors (:func:`fail`) always reach stderr.  The root callback resets the mode at the start of
    every invocation, so a command run after another in the same process never inherits it.
    """
    console.quiet = quiet  # also what is_quiet() says, and what silences warnings and progress bars
    console.stderr = data_on_stdout  # resolved at each print: follows a replaced sys.stderr (tests)


def is_quiet() -> bool:
    """Whether the invocation asked for ``--quiet``."""
    return console.quiet


def open_data_output(path: str | os.PathLike) -> TextIO | Path:
    """A data output: ``-`` is stdout (a text stream; never a file named ``-``), anything else a Path.

    The Path is for an atomic writer (:mod:`lidarodom.io_utils`); the stream is the process's own,
    not to be closed.
    """
    if str(path) == STDOUT:
        return sys.stdout
    return Path(path)


def stop_signal(duration: float | None = None) -> Callable[[], bool]:
    """``should_stop()`` of a long-running command: true after Ctrl-C (SIGINT), SIGTERM, or ``duration`` seconds."""
    stop, deadline = threading.Event(), time.monotonic() + duration if duration is not None else float("inf")
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return lambda: stop.is_set() or time.monotonic() > deadline


BAR_COLUMNS = {"bar": BarColumn, "m/n": MofNCompleteColumn, "elapsed": TimeElapsedColumn, "left": TimeRemainingColumn}


def progress_bar(description: str, total: int | None = None, *, columns: Sequence = (), **fields) -> Progress:
    """The one progress bar: on stderr (data may be on stdout), off when ``--quiet``.

    It starts with one task, ``description`` (``progress.task_ids[0]``; ``total`` None: not yet known),
    carrying ``fields`` for custom ``columns`` (default: description, bar, done/total, elapsed): each a name
    of :data:`BAR_COLUMNS`, or a text template such as ``"{task.fields[info]}"``.
    """
    columns = columns or ("{task.description}", "bar", "m/n", "elapsed")
    progress = Progress(
        *(BAR_COLUMNS[c]() if c in BAR_COLUMNS else TextColumn(c) for c in columns),
        console=err_console,
        disable=console.quiet,
    )
    progress.add_task(description, total=total, **fields)
    return progress


@contextmanager
def handle_errors(
    *also: type[BaseException], flag: str = "", flags: dict[type[BaseException], str] | None = None, code: int = 1
) -> Iterator[None]:
    """The one error mapper: a library error becomes its message on stderr and exit code 1.

    Maps :class:`LidarodomError`, the ``ValueError``/``ImportError`` of bad input and missing extras
    (their messages name the file, field or pip command), ``OSError`` (its path named) and the
    classes in ``also``; ``flag`` prefixes the message (the option whose value failed), ``flags`` the
    message of an error of one class (e.g. ``{CalibrationError: "--calibration"}``); ``code``: 2
    for a usage error.
    """
    try:
        yield
    except typer.Exit:
        raise
    except (LidarodomError, ValueError, ImportError, OSError, *also) as exc:
        flag, text = next((f for kind, f in (flags or {}).items() if isinstance(exc, kind)), flag), str(exc)
        if isinstance(exc, OSError) and exc.filename is not None and str(exc.filename) not in text:
            text = f"{exc.filename}: {text}"  # the path, where the message leaves it out
        raise fail(f"{flag} {text}" if flag else text, code) from None


def summary_table(
    title: str, headers: Sequence[str], rows: Iterable[Sequence[str]] = (), *, right=(), total=None
) -> Table:
    """A summary table: the headers escaped (``[km/h]`` is a unit, not markup), the columns in ``right``
    right-justified (``right=True``: all but the first), a ``total`` row last in bold."""
    table = Table(title=title)
    for i, header in enumerate(headers):
        justify = "right" if (right is True and i > 0) or (right is not True and header in right) else "left"
        table.add_column(escape(header), justify=justify)
    for row in rows:
        table.add_row(*row)
    if total:
        table.add_row(*total, style="bold")
    return table


def show(*items: dict | str | None) -> None:
    """The one renderer of the library's summaries: a dict is a table (:func:`summary_table`'s arguments),
    a string a line, printed as it is (no markup, never wrapped: greppable); None nothing."""
    for item in items:
        if isinstance(item, dict):
            console.print(summary_table(**item))
        elif item:
            console.print(item, markup=False, soft_wrap=True)

"""The Typer application that every command module registers itself on."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.markup import escape

import lidarodom

app = typer.Typer(
    name="lidarodom",
    help="Vehicle speed and yaw rate from 3D LiDAR with a convolutional network.",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
)
console = Console()
err_console = Console(stderr=True)


def _version_callback(value: bool) -> None:
    if value:
        console.print(f"lidarodom {lidarodom.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Show the version and exit."
    ),
) -> None:
    """Vehicle speed and yaw rate from 3D LiDAR with a convolutional network."""


def check_new_file(path, flag: str, *, force: bool, example: str = "") -> None:
    """Refuse to write onto a folder, or over an existing file unless ``--force`` (a file lidarodom did not write
    must never be lost to a repeated command).  ``example``: a file name for the folder case's hint."""
    if path is None:
        return
    if path.is_dir():
        hint = f", e.g. {flag} {path / example}" if example else ""
        raise fail(f"{flag} {path}: is a folder; give a file name{hint}")
    if path.exists() and not force:
        raise fail(f"{flag} {path}: exists; pass --force to overwrite it, or choose another name")


FORCE_HELP = "Overwrite output files that exist."


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print a clear error on stderr and return the Exit to raise (non-zero)."""
    # Escape: messages quote paths and install hints such as "lidarodom[onnx]".
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True)  # one line: greppable
    return typer.Exit(code)

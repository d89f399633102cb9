"""The Typer application that every command module registers itself on."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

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
    where a file goes, a suffix its format does not take, and an existing file unless ``--force``
    (a file lidarodom did not write must never be lost to a repeated command).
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
        if out.suffixes and path.suffix.lower() not in out.suffixes:
            wanted = " or ".join(out.suffixes)
            raise fail(f"{out.flag} {path}: this output is written as {wanted}; give a file name ending in {wanted}")


def check_new_file(path, flag: str, *, force: bool, example: str = "", suffixes: tuple[str, ...] = ()) -> None:
    """:func:`check_outputs` for a single output."""
    check_outputs(OutputFile(flag, path, suffixes, example), force=force)


FORCE_HELP = "Overwrite output files that exist."
# the suffixes each output format takes (what check_outputs compares a path's suffix with)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")  # matplotlib picks the format from the suffix
ONNX_SUFFIXES = (".onnx",)
CHECKPOINT_SUFFIXES = (".pt",)
CSV_SUFFIXES = (".csv",)
MCAP_SUFFIXES = (".mcap",)
JSON_SUFFIXES = (".json",)
JSON_LINES_SUFFIXES = (".jsonl", ".ndjson", ".json")
NPY_SUFFIXES = (".npy",)


def fail(message: str, code: int = 1) -> typer.Exit:
    """Print a clear error on stderr and return the Exit to raise (non-zero)."""
    # Escape: messages quote paths and install hints such as "lidarodom[onnx]".
    err_console.print(f"[bold red]error:[/] {escape(message)}", soft_wrap=True)  # one line: greppable
    return typer.Exit(code)

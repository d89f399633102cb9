"""``lidarodom info``: what a dataset store holds."""

from __future__ import annotations

import json
from pathlib import Path

import typer

import lidarodom.cli.common as cli


@cli.app.command("info")
def info_command(
    store: Path = typer.Argument(..., help="A store folder written by `lidarodom build`."),
    as_json: bool = typer.Option(False, "--json", help="Print the full summary as JSON (SI units) on stdout."),
    quiet: bool = cli.QUIET_OPTION,
) -> None:
    """Frames, pairs, sequences, duration, distance, label ranges and image spec of a store.

    Example:

        lidarodom info kitti_mini.store --json
    """
    from lidarodom.data.store import open_store
    from lidarodom.data.store_summary import info_table, ranges_line

    cli.set_output_mode(quiet=quiet, data_on_stdout=as_json)
    with cli.handle_errors():
        info = open_store(store).info()
    if as_json:
        typer.echo(json.dumps(info, indent=2, ensure_ascii=False))  # the data: stdout, never silenced
        return
    cli.show(info_table(info), ranges_line(info))

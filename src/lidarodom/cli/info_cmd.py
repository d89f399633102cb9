"""``lidarodom info``: what a dataset store holds."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer
from rich.table import Table

from lidarodom.cli.app import QUIET_OPTION, app, console, handle_errors, set_output_mode, summary_table
from lidarodom.units import to_kmh


@app.command("info")
def info_command(
    store: Path = typer.Argument(..., help="A store folder written by `lidarodom build`."),
    as_json: bool = typer.Option(False, "--json", help="Print the full summary as JSON (SI units) on stdout."),
    quiet: bool = QUIET_OPTION,
) -> None:
    """Frames, pairs, sequences, duration, distance, label ranges and image spec of a store.

    Example:

        lidarodom info kitti_mini.store --json
    """
    from lidarodom.data.store import open_store

    set_output_mode(quiet=quiet, data_on_stdout=as_json)
    with handle_errors():
        info = open_store(store).info()
    if as_json:
        typer.echo(json.dumps(info, indent=2, ensure_ascii=False))  # the data: stdout, never silenced
        return
    console.print(_table(info))
    ranges = info["label_ranges"]
    if ranges:
        v, w = ranges["speed_mps"], ranges["yaw_rate_rads"]
        console.print(
            f"speed {to_kmh(v[0]):.2f} … {to_kmh(v[1]):.2f} km/h · yaw rate "
            f"{math.degrees(w[0]):.2f} … {math.degrees(w[1]):.2f} deg/s · "
            f"{info['size_bytes'] / 1e6:.1f} MB on disk"
        )


def _table(info: dict) -> Table:
    """One row per sequence and the totals."""
    title = f"{info['path']}  (store v{info['version']}, {info['image_dtype']} images, spec {info['spec'].get('name')})"
    numeric = ("frames", "pairs", "duration [s]", "distance [m]")
    table = summary_table(title, ("sequence", "role", "sensor", *numeric, "labels", "areas"), right=numeric)
    for s in info["sequences"]:
        areas = ", ".join(f"{a}:{n}" for a, n in s["areas"].items()) or "-"
        row = (s["name"], s["role"] or "-", s.get("sensor") or "-", str(s["frames"]), str(s["pairs"]))
        table.add_row(*row, f"{s['duration_s']:.1f}", f"{s['distance_m']:.1f}", s["label_source"] or "-", areas)
    total = (str(info["frames"]), str(info["pairs"]), f"{info['duration_s']:.1f}", f"{info['distance_m']:.1f}")
    table.add_row("total", "", "", *total, "", "", style="bold")
    return table

"""``lidarodom info``: what a dataset store holds."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer
from rich.table import Table

from lidarodom.cli.app import app, console, fail
from lidarodom.units import to_kmh


@app.command("info")
def info_command(
    store: Path = typer.Argument(..., help="A store folder written by `lidarodom build`."),
    as_json: bool = typer.Option(False, "--json", help="Print the full summary as JSON (SI units)."),
) -> None:
    """Frames, pairs, sequences, duration, distance, label ranges and image spec of a store.

    Example:

        lidarodom info kitti_mini.store --json
    """
    from lidarodom.data.store import open_store

    try:
        info = open_store(store).info()
    except (ValueError, OSError) as exc:
        raise fail(str(exc)) from None
    if as_json:
        console.print_json(json.dumps(info))
        return
    table = Table(
        title=f"{info['path']}  (store v{info['version']}, {info['image_dtype']} images, "
        f"spec {info['spec'].get('name')})"
    )
    for col in ("sequence", "role", "sensor", "frames", "pairs", "duration s", "distance m", "labels", "areas"):
        table.add_column(col, justify="right" if col in ("frames", "pairs", "duration s", "distance m") else "left")
    for s in info["sequences"]:
        areas = ", ".join(f"{a}:{n}" for a, n in s["areas"].items()) or "-"
        table.add_row(
            s["name"],
            s["role"] or "-",
            s.get("sensor") or "-",
            str(s["frames"]),
            str(s["pairs"]),
            f"{s['duration_s']:.1f}",
            f"{s['distance_m']:.1f}",
            s["label_source"] or "-",
            areas,
        )
    table.add_row(
        "total",
        "",
        "",
        str(info["frames"]),
        str(info["pairs"]),
        f"{info['duration_s']:.1f}",
        f"{info['distance_m']:.1f}",
        "",
        "",
        style="bold",
    )
    console.print(table)
    ranges = info["label_ranges"]
    if ranges:
        v, w = ranges["speed_mps"], ranges["yaw_rate_rads"]
        console.print(
            f"speed {to_kmh(v[0]):.2f} … {to_kmh(v[1]):.2f} km/h · yaw rate "
            f"{math.degrees(w[0]):.2f} … {math.degrees(w[1]):.2f} deg/s · "
            f"{info['size_bytes'] / 1e6:.1f} MB on disk"
        )

"""``lidarodom build``: recordings -> the training dataset store."""

from __future__ import annotations

import inspect
import logging
from pathlib import Path

import typer
from rich.table import Table

import lidarodom.cli.options as opt
from lidarodom.cli.app import QUIET_OPTION, app, console, handle_errors, progress_bar, summary_table, warn
from lidarodom.cli.model_options import build, options_from
from lidarodom.data.build_options import BuildOptions
from lidarodom.sources.open_many import format_choices, takers

# The reader options build offers: flag, type and help; which formats take each comes from FORMATS.
READER_FLAGS: dict[str, tuple[str, type, str]] = {
    "labels": ("--labels", str, "auto (imu.csv if present, else poses) | imu | imu-true | poses."),
    "gt": ("--gt", Path, "CSV of t, speed, yaw_rate (units in the header)."),
    "scan_topic": ("--scan-topic", str, "PointCloud2 or VelodyneScan topic (auto when unique)."),
    "gt_topic": ("--gt-topic", str, "Odometry or TwistStamped topic (auto when unique)."),
    "yaw_topic": ("--yaw-topic", str, "Imu topic for the yaw rate (optional)."),
    "model": ("--model", str, "sensor model, e.g. VLP16, HDL32E."),
    "gt_time_offset_s": ("--gt-time-offset", float, "seconds added to the --gt times (into the capture clock)."),
}

FLAG_NAMES = {"format": "--format", "sensor": "--sensor"}  # how open_sources's refusals name each option: its flag
FLAG_NAMES |= {option: flag for option, (flag, _, _) in READER_FLAGS.items()}


def with_reader_options(command):
    """Add one typer option per :data:`READER_FLAGS` entry to ``command`` (passed in its ``**reader_options``)."""
    signature = inspect.signature(command)
    params = [p for p in signature.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    for option, (flag, kind, text) in READER_FLAGS.items():
        help_text = f"{', '.join(takers(option))}: {text}"
        default = typer.Option(None, flag, help=help_text)
        params.append(inspect.Parameter(option, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=kind))
    command.__signature__ = signature.replace(parameters=params)
    return command


@app.command("build")
@options_from(BuildOptions, plain=("force", "mix_sensors"))
@opt.PART_OPTIONS
@with_reader_options
def build_command(
    sources: list[Path] = typer.Argument(
        ..., help="Recordings: KITTI folders, KITTI raw drives, .pcap, bags, PCD folders."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="The store folder (created, or appended to)."),
    format: str = typer.Option("auto", "--format", "-f", help=f"{' | '.join(format_choices())}."),
    quiet: bool = QUIET_OPTION,
    part: dict = None,
    **reader_options,
) -> None:
    """Build (or extend) a dataset store of data images and labels from recordings.

    Appendable and idempotent: sequences already in the store are not rebuilt (unless
    their files changed, or --force). A killed build leaves no half-written sequence,
    a failed one no empty folder; a folder that is not a store is refused (see docs/store.md).
    Each reader option names the formats that take it; one that none of the sources takes is refused.

    Example:

        lidarodom build ../shared/data/real/kitti_odom_mini --out kitti_mini.store

        lidarodom build drive.pcap --gt gt.csv --model VLP16 --out drive.store --n-scans 200
    """
    from lidarodom.data.build import build_store
    from lidarodom.image import get_spec
    from lidarodom.sources import open_sources

    logging.basicConfig(level=logging.ERROR)  # warnings are summarised after the table
    options = build(BuildOptions, **{name: reader_options.pop(name) for name in BuildOptions.model_fields})
    with handle_errors():
        image_spec = get_spec(options.spec)
        sequences = open_sources(sources, format, reader_options, sensor=options.sensor, names=FLAG_NAMES)
    sequences = opt.apply_selection(sequences, part)
    with handle_errors(), progress_bar("building") as progress:
        bars: dict[str, int] = {}

        def on_progress(name: str, done: int, total: int) -> None:
            if name not in bars:  # one bar a sequence, the first already there
                bars[name] = progress.add_task(name, total=total) if bars else progress.task_ids[0]
            progress.update(bars[name], description=name, total=total, completed=done)

        settings = options.model_dump(exclude={"spec", "sensor"})
        reports = build_store(sequences, out, spec=image_spec, on_progress=on_progress, **settings)
    console.print(_summary(reports))
    _print_warnings([w for r in reports for w in r.warnings])
    console.print(f"[green]store[/] {out}: run `lidarodom info {out}` for totals")


def _print_warnings(warnings: list[str], limit: int = 10) -> None:
    for w in warnings[:limit]:
        warn(w)
    if len(warnings) > limit:
        warn(f"... {len(warnings) - limit} more warnings")


def _summary(reports) -> Table:
    rows = []
    for r in reports:
        why = ", ".join(f"{n} {reason}" for reason, n in sorted(r.skipped.items())) or "-"
        stored, pairs = (str(r.stored), str(r.pairs)) if r.status != "already in store" else ("-", "-")
        counts = (str(r.no_label), str(r.nonfinite_points))
        rows.append((r.name, r.status, str(r.frames), stored, pairs, why, *counts, r.label_source or "-"))
    # short headers: the table must fit an 80-column terminal
    headers = ("seq", "status", "frames", "stored", "pairs", "skipped (why)", "no GT", "bad pts", "labels")
    title = "build summary (no GT: transitions without ground truth; bad pts: NaN/inf points dropped)"
    return summary_table(title, headers, rows, right=("frames", "stored", "pairs", "no GT", "bad pts"))

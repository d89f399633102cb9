"""``lidarodom build``: recordings -> the training dataset store."""

from __future__ import annotations

import logging
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from lidarodom.cli.app import app, console, err_console, fail
from lidarodom.sources import FORMATS

FORMAT_CHOICES = ("auto", *FORMATS)  # derived: the registry is the one list of formats


@app.command("build")
def build_command(
    sources: list[Path] = typer.Argument(
        ..., help="Recordings: KITTI folders, KITTI raw drives, .pcap, bags, PCD folders."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="The store folder (created, or appended to)."),
    format: str = typer.Option("auto", "--format", "-f", help=f"{' | '.join(FORMAT_CHOICES)}."),
    spec: str = typer.Option("paper", help="Image spec name (see `lidarodom image --help`)."),
    labels: str = typer.Option(
        "auto", help="KITTI layout: auto (imu.csv if present, else poses) | imu | imu-true | poses."
    ),
    gt: Path = typer.Option(None, help="pcap / PCD: CSV of t, speed, yaw_rate (units in the header)."),
    scan_topic: str = typer.Option(None, help="rosbag: PointCloud2 or VelodyneScan topic (auto when unique)."),
    gt_topic: str = typer.Option(None, help="rosbag: Odometry or TwistStamped topic (auto when unique)."),
    yaw_topic: str = typer.Option(None, help="rosbag: Imu topic for the yaw rate (optional)."),
    model: str = typer.Option(None, help="pcap / VelodyneScan: sensor model, e.g. VLP16, HDL32E."),
    gt_time_offset: float = typer.Option(None, help="pcap: seconds added to the --gt times (into the capture clock)."),
    image_dtype: str = typer.Option("float16", help="Stored image dtype: float16 | float32 | uint8."),
    workers: int = typer.Option(2, min=1, max=2, help="Processes (or threads) computing images (at most 2)."),
    executor: str = typer.Option(
        "thread", help="thread (default: no start-up cost; the kernels release the GIL) | process (spawned pool)."
    ),
    strict: bool = typer.Option(False, help="Stop at the first unreadable scan instead of skipping it."),
    sensor: str = typer.Option(
        None, help="The sensor that recorded the sources (vlp16, hdl64e, ...), where the format does not say."
    ),
    force: bool = typer.Option(
        False, "--force", help="Rebuild sequences already in the store; write into a folder that is not a store."
    ),
    mix_sensors: bool = typer.Option(False, "--mix-sensors", help="Allow sequences of different sensors in one store."),
) -> None:
    """Build (or extend) a dataset store of data images and labels from recordings.

    Appendable and idempotent: sequences already in the store are not rebuilt (unless
    their files changed, or --force). A killed build leaves no half-written sequence,
    a failed one no empty folder; a folder that is not a store is refused (see docs/store.md).

    Example:

        lidarodom build ../shared/data/real/kitti_odom_mini --out kitti_mini.store
    """
    from lidarodom.data.build import build_store
    from lidarodom.image import get_spec

    if format not in FORMAT_CHOICES:
        raise fail(f"--format must be one of {', '.join(FORMAT_CHOICES)}, not {format!r}")
    given = {
        "--labels": None if labels == "auto" else labels,  # auto: each format's own default
        "--gt": gt,
        "--gt-time-offset": gt_time_offset,
        "--model": model,
        "--scan-topic": scan_topic,
        "--gt-topic": gt_topic,
        "--yaw-topic": yaw_topic,
    }
    logging.basicConfig(level=logging.ERROR)  # warnings are summarised after the table
    try:
        image_spec = get_spec(spec)
        sequences = _open_all(sources, format, {flag: v for flag, v in given.items() if v is not None})
        if sensor:
            from lidarodom.sensors import get_sensor

            try:
                name = get_sensor(sensor).name
            except ValueError as exc:
                raise fail(f"--sensor: {exc}") from None
            for seq in sequences:
                seq.sensor = name
        with _progress() as progress:
            bars: dict[str, int] = {}

            def on_progress(name: str, done: int, total: int) -> None:
                if name not in bars:
                    bars[name] = progress.add_task(name, total=total)
                progress.update(bars[name], completed=done)

            reports = build_store(
                sequences,
                out,
                spec=image_spec,
                image_dtype=image_dtype,
                workers=workers,
                executor=executor,
                strict=strict,
                on_progress=on_progress,
                force=force,
                mix_sensors=mix_sensors,
            )
    except (ValueError, OSError, ImportError) as exc:
        raise fail(str(exc)) from None
    console.print(_summary(reports))
    _print_warnings([w for r in reports for w in r.warnings])
    console.print(f"[green]store[/] {out}: run `lidarodom info {out}` for totals")


# each format-specific flag -> the reader option it sets (FORMATS lists which formats take which)
FLAG_OPTIONS = {
    "--labels": "labels",
    "--gt": "gt",
    "--gt-time-offset": "gt_time_offset_s",
    "--model": "model",
    "--scan-topic": "scan_topic",
    "--gt-topic": "gt_topic",
    "--yaw-topic": "yaw_topic",
}


def _open_all(sources: list[Path], format: str, given: dict[str, object]) -> list:
    """Open every source with the flags its format takes; a flag that none of them takes is refused
    (it would be silently ignored), naming the flag, the sources' formats and those that take it."""
    from lidarodom.sources import guess_format, open_source

    formats = [guess_format(src) if format == "auto" else format for src in sources]
    for flag, value in given.items():
        takers = [fmt for fmt, (_, _, options) in FORMATS.items() if FLAG_OPTIONS[flag] in options]
        if not any(fmt in takers for fmt in formats):
            found = ", ".join(f"{src} (format {fmt})" for src, fmt in zip(sources, formats))
            raise fail(
                f"{flag} {value}: does not apply to {found}; it is for {' and '.join(takers)} recordings. "
                f"Leave {flag} out"
            )
    sequences = []
    for src, fmt in zip(sources, formats):
        options = FORMATS[fmt][2]
        kwargs = {FLAG_OPTIONS[flag]: v for flag, v in given.items() if FLAG_OPTIONS[flag] in options}
        sequences += open_source(src, fmt, **kwargs)
    return sequences


def _print_warnings(warnings: list[str], limit: int = 10) -> None:
    for w in warnings[:limit]:
        err_console.print(f"[yellow]warning:[/] {w}", soft_wrap=True)
    if len(warnings) > limit:
        err_console.print(f"[yellow]... {len(warnings) - limit} more warnings[/]")


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    )


def _summary(reports) -> Table:
    table = Table(title="build summary (no GT: transitions without ground truth; bad pts: NaN/inf points dropped)")
    # short headers: the table must fit an 80-column terminal
    for col in ("seq", "status", "frames", "stored", "pairs", "skipped (why)", "no GT", "bad pts", "labels"):
        table.add_column(col, justify="right" if col in ("frames", "stored", "pairs", "no GT", "bad pts") else "left")
    for r in reports:
        why = ", ".join(f"{n} {reason}" for reason, n in sorted(r.skipped.items())) or "-"
        table.add_row(
            r.name,
            r.status,
            str(r.frames),
            str(r.stored) if r.status != "already in store" else "-",
            str(r.pairs) if r.status != "already in store" else "-",
            why,
            str(r.no_label),
            str(r.nonfinite_points),
            r.label_source or "-",
        )
    return table

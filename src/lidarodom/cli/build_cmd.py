"""``lidarodom build``: recordings -> the training dataset store."""

from __future__ import annotations

import logging
from pathlib import Path

import typer

import lidarodom.cli.common as cli
import lidarodom.cli.options as opt
from lidarodom.cli.model_options import build, flag_of, options_from
from lidarodom.data.build_options import BuildOptions
from lidarodom.sources.open_many import format_choices
from lidarodom.sources.reader_options import ReaderOptions

_FLAGS = {"gt_time_offset_s": "--gt-time-offset"}  # the reader option whose flag is not --kebab-case of its name
FLAG_NAMES = {"format": "--format", "sensor": "--sensor"}  # how open_sources's refusals name each option: its flag
FLAG_NAMES |= {option: flag_of(option, _FLAGS) for option in ReaderOptions.model_fields}


@cli.app.command("build")
@options_from(ReaderOptions, flags=_FLAGS, last=True)  # each reader option names the formats that take it
@options_from(BuildOptions, plain=("force", "mix_sensors"))
@opt.PART_OPTIONS
def build_command(
    sources: list[Path] = typer.Argument(..., help="Recordings: KITTI (odometry or raw), .pcap, bags, PCD folders."),
    out: Path = typer.Option(..., "--out", "-o", help="The store folder (created, or appended to)."),
    format: str = typer.Option("auto", "--format", "-f", help=f"{' | '.join(format_choices())}."),
    quiet: bool = cli.QUIET_OPTION,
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
    from lidarodom.data.build import build_store, report_table
    from lidarodom.image import get_spec
    from lidarodom.sources import open_sources

    logging.basicConfig(level=logging.ERROR)  # warnings are summarised after the table
    options = build(BuildOptions, **{name: reader_options.pop(name) for name in BuildOptions.model_fields})
    with cli.handle_errors():
        image_spec = get_spec(options.spec)
        sequences = open_sources(sources, format, reader_options, sensor=options.sensor, names=FLAG_NAMES)
    sequences = opt.apply_selection(sequences, part)
    with cli.handle_errors(), cli.progress_bar("building") as progress:
        bars: dict[str, int] = {}

        def on_progress(name: str, done: int, total: int) -> None:
            if name not in bars:  # one bar a sequence, the first already there
                bars[name] = progress.add_task(name, total=total) if bars else progress.task_ids[0]
            progress.update(bars[name], description=name, total=total, completed=done)

        settings = options.model_dump(exclude={"spec", "sensor"})
        reports = build_store(sequences, out, spec=image_spec, on_progress=on_progress, **settings)
    cli.show(report_table(reports))
    cli.warn(*(w for r in reports for w in r.warnings), limit=10)
    cli.console.print(f"[green]store[/] {out}: run `lidarodom info {out}` for totals")

"""``lidarodom adapt``: adapt a model to a vehicle and sensor from recordings without ground truth."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli


@cli.app.command("adapt")
def adapt_command(
    recordings: list[Path] = typer.Argument(..., help="Recordings of scans (any format lidarodom reads)."),
    out: Path = typer.Option(..., "--out", "-o", help="The run folder: best.pt, adapt_report.md, plots/."),
    init: str = typer.Option("default", help="The model to adapt (a checkpoint, or default)."),
    fmt: str = typer.Option("auto", "--format", help="The recordings' format (default: guessed from the path)."),
    sim_tolerance: float = typer.Option(
        None, min=0.0, help="How much worse than zero-shot a refit may be on a simulated drive (default 0.1: 10 %)."
    ),
    force: bool = cli.FORCE_OPTION,
) -> None:
    """Adapt a model to your vehicle from its own drives: scans only, no ground truth read.

    A KISS-ICP teacher runs forward and backward over the scans and labels the pairs;
    the head is refitted on them with simulated pairs rehearsed alongside, and the sigma
    is calibrated on each recording's held-out tail.  Poses are never opened, even where
    a recording has them.  A killed run continues when given the same command.

    Example:

        lidarodom adapt my_drives/ --out runs/adapted

        lidarodom predict my_drives/ --model runs/adapted/best.pt --out estimates.csv
    """
    from lidarodom.adapt import AdaptConfig, adapt
    from lidarodom.adapt.report import summary_lines

    with cli.handle_errors(), cli.progress_bar("opening") as progress:
        task = progress.task_ids[0]
        result = adapt(
            recordings,
            out,
            init=init,
            config=AdaptConfig() if sim_tolerance is None else AdaptConfig(sim_tolerance=sim_tolerance),
            fmt=fmt,
            force=force,
            on_stage=lambda name, n: progress.reset(task, total=n, description=name),
            on_step=lambda: progress.advance(task),
        )
    cli.show(*summary_lines(result))

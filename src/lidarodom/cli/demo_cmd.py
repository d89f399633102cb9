"""``lidarodom demo``: the whole pipeline on the simulator's ``demo`` preset in under 10 minutes."""

from __future__ import annotations

import functools
from pathlib import Path

import typer

import lidarodom.cli.common as cli

COLUMNS = ("{task.description:<28}", "bar", "{task.fields[info]}", "elapsed", "ETA", "left")


def _on_event(bar, tasks: dict[str, int], event: dict) -> None:
    """One bar per stage, fed by :func:`lidarodom.demo.run_demo`'s events (:func:`lidarodom.demo.progress_view`)."""
    from lidarodom.demo import STAGES, progress_view

    if event["stage"] not in tasks:
        tasks[event["stage"]] = bar.add_task(STAGES[event["stage"]], total=1.0, info="")
    updates, line = progress_view(event)
    for stage, fields in updates:
        if stage in tasks:
            bar.update(tasks[stage], **fields)
    cli.show(line)


@cli.app.command("demo")
def demo_command(
    out: Path = typer.Option(
        Path("demo_out"),
        "--out",
        "-o",
        help="Folder for the store, run, plots and report: new, empty, or one the demo wrote (it holds "
        "lidarodom-demo.json), which it reuses.",
    ),
    budget: float = typer.Option(
        None, help="Fit the training into this many seconds in all (default: the demo recipe's fixed epochs)."
    ),
    seed: int = typer.Option(0, help="Seed of the simulation and the training."),
    preset: str = typer.Option("demo", help="Simulator preset: demo (default) or tiny (a quick check)."),
    config: str = typer.Option(
        "demo",
        "--config",
        help="Training recipe: demo (fine-tune the bundled model, one epoch) or demo-scratch (odonet, 50 epochs).",
    ),
    force: bool = typer.Option(
        False,
        "--force",
        help="Write into a folder the demo did not write: its report.md, metrics.json, speed.png, yaw_rate.png, "
        "store/, run/ and evaluation/ are replaced.",
    ),
    quiet: bool = cli.QUIET_OPTION,
) -> None:
    """Simulate the demo drives into a store, train (fine-tune the bundled model), evaluate on the unseen test drive.

    Prints the test RMS of speed (km/h) and yaw rate (deg/s) beside the paper's 3.61 km/h
    and 2.8 deg/s, and writes prediction-vs-truth plots (area B shaded) and a report.
    A folder that is not empty must be one the demo wrote (it reuses its store), else --force.

    Example:

        lidarodom demo --out demo_out

        lidarodom demo --out demo_scratch --config demo-scratch   # a network from nothing, 50 epochs
    """
    from lidarodom.demo import STAGES, check_demo_folder, comparison_table, run_demo, summary_lines
    from lidarodom.training.config import load_config

    with cli.handle_errors(RuntimeError):
        check_demo_folder(out, force=force)  # before the progress bars: a refusal is all the output
        recipe = load_config(config)
        with cli.progress_bar(STAGES["simulate"], None, columns=COLUMNS, info="") as bar:
            progress = functools.partial(_on_event, bar, {"simulate": bar.task_ids[0]})
            result = run_demo(
                out, budget_s=budget, seed=seed, preset=preset, config=recipe, progress=progress, force=force
            )
    cli.show(comparison_table(result), *summary_lines(result))

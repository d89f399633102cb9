"""``lidarodom demo``: the whole pipeline on the simulator's ``demo`` preset in under 10 minutes."""

from __future__ import annotations

import functools
from pathlib import Path

import typer
from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from lidarodom.cli.app import QUIET_OPTION, app, console, handle_errors, progress_bar, summary_table

_STAGES = {
    "simulate": "simulate the drives into the store",
    "train": "train",
    "evaluate": "evaluate on the test drive",
}


COLUMNS = (
    TextColumn("{task.description:<28}"),
    BarColumn(),
    TextColumn("{task.fields[info]}"),
    TimeElapsedColumn(),
    TextColumn("ETA"),
    TimeRemainingColumn(),
)


def _on_event(bar, tasks: dict[str, int], event: dict) -> None:
    """One bar per stage, fed by :func:`lidarodom.demo.run_demo`'s events."""
    stage, kind = event["stage"], event.get("event")
    if stage not in tasks:
        tasks[stage] = bar.add_task(_STAGES[stage], total=1.0, info="")
    if stage == "simulate":
        info = f"{event['done']:,}/{event['total']:,} frames"
        bar.update(tasks[stage], total=event["total"], completed=event["done"], info=info)
    elif stage == "train" and kind == "step":
        info = f"epoch {event['epoch']}, {event['samples_per_s']:.0f} samples/s, loss {event['loss']:.3f}"
        bar.update(tasks[stage], completed=event["progress"], info=info)
    elif stage == "train" and kind == "epoch":
        console.print(
            f"  epoch {event['epoch']}: validation RMS {event['val_rms_speed_kmh']:.2f} km/h, "
            f"{event['val_rms_yaw_degs']:.2f} deg/s"
        )
    elif stage == "evaluate":
        if "train" in tasks:
            bar.update(tasks["train"], completed=1.0)
        bar.update(tasks[stage], completed=0.5)


def _table(result) -> Table:
    from lidarodom.demo import comparison_rows

    headers = ("", "speed [km/h]", "yaw rate [deg/s]")
    table = summary_table("RMS error: this demo (simulated) beside the paper (real data)", headers, right=True)
    for label, speed, yaw, beats in comparison_rows(result):
        values = [f"{v:.2f}" for v in (speed, yaw)]
        if beats is not None:
            values = [f"[green]{v}[/]" if ok else f"[red]{v}[/]" for v, ok in zip(values, beats)]
        table.add_row(f"[bold]{label}" if label.endswith("test drive") else label, *values)
    return table


@app.command("demo")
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
    quiet: bool = QUIET_OPTION,
) -> None:
    """Simulate the demo drives into a store, train (fine-tune the bundled model), evaluate on the unseen test drive.

    Prints the test RMS of speed (km/h) and yaw rate (deg/s) beside the paper's 3.61 km/h
    and 2.8 deg/s, and writes prediction-vs-truth plots (area B shaded) and a report.
    A folder that is not empty must be one the demo wrote (it reuses its store), else --force.

    Example:

        lidarodom demo --out demo_out

        lidarodom demo --out demo_scratch --config demo-scratch   # a network from nothing, 50 epochs
    """
    from lidarodom.demo import check_demo_folder, run_demo
    from lidarodom.training.config import load_config

    with handle_errors(RuntimeError):
        check_demo_folder(out, force=force)  # before the progress bars: a refusal is all the output
        recipe = load_config(config)
        with progress_bar(_STAGES["simulate"], None, columns=COLUMNS, info="") as bar:
            progress = functools.partial(_on_event, bar, {"simulate": bar.task_ids[0]})
            result = run_demo(
                out, budget_s=budget, seed=seed, preset=preset, config=recipe, progress=progress, force=force
            )
    console.print(_table(result))
    verdict = (
        "[green]beats both of the paper's test figures[/]"
        if result.beats_paper
        else "[yellow]does not beat both of the paper's test figures[/]"
    )
    console.print(
        f"{verdict}; {result.timings_s['total']:.0f} s in all "
        f"(simulate into the store {result.timings_s['simulate']:.0f} s, "
        f"train {result.timings_s['train']:.0f} s)"
    )
    for name, path in result.files.items():
        console.print(f"  {name:<14} {path}")

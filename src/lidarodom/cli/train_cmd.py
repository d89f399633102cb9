"""``lidarodom train``: train a model on a store into a run folder (one GPU, CPU, or torchrun DDP)."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import typer
from rich.progress import BarColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from lidarodom.cli.app import QUIET_OPTION, app, console, fail, handle_errors, progress_bar, summary_table
from lidarodom.cli.model_options import build, options_from
from lidarodom.io_utils import one_line
from lidarodom.training.config import TrainShortcuts

COLUMNS = (
    TextColumn("[bold]epoch {task.fields[epoch]}"),
    BarColumn(),
    TextColumn("{task.percentage:>3.0f}%  step {task.fields[step]}"),
    TextColumn("{task.fields[rate]:>6.0f} samples/s  loss {task.fields[loss]:.4f}"),
    TimeElapsedColumn(),
    TextColumn("ETA"),
    TimeRemainingColumn(),
)
FIELDS = {"step": 0, "epoch": 1, "rate": 0.0, "loss": float("nan"), "visible": False}  # shown at "start"


def _on_event(bar, event: dict) -> None:
    """The bar (stderr) fed by :func:`lidarodom.training.loop.train`'s progress events."""
    kind, task = event["event"], bar.task_ids[0]
    if kind == "start":
        console.print(
            f"[bold]{event['model']}[/] ({event['parameters']:,} parameters) on {event['device']} "
            f"({event['precision']}, {event['world_size']} process(es)): "
            f"{event['train_samples']:,} training / {event['val_samples']:,} validation samples"
        )
        console.print(f"split {event['split']} ({event['test_pairs']:,} test pairs); recorded in split.json")
        done = event["step"] / max(event["total_steps"], 1)
        bar.update(task, completed=done, step=event["step"], epoch=event["start_epoch"] + 1, visible=True)
    elif kind == "step":  # the bar shows the run's progress: steps, or the clock of a time budget
        fields = {"step": event["step"], "epoch": event["epoch"], "rate": event["samples_per_s"], "loss": event["loss"]}
        bar.update(task, completed=event["progress"], **fields)
    elif kind == "epoch":
        mark = " [green]best[/]" if event["best"] else ""
        console.print(
            f"epoch {event['epoch']:>3}: loss {event['train_loss']:.4f}  val RMS "
            f"{event['val_rms_speed_kmh']:.2f} km/h, {event['val_rms_yaw_degs']:.2f} deg/s  "
            f"{event['samples_per_s']:.0f} samples/s{mark}"
        )


def _summary(result) -> Table:
    headers = ("", "epoch", "val RMS speed [km/h]", "val RMS yaw rate [deg/s]")
    table = summary_table(f"run {result.run_dir} ({result.stopped})", headers, right=True)
    for name, row in (("best", result.best), ("last", result.last)):
        if row:
            table.add_row(name, str(row["epoch"]), f"{row['val_rms_speed_kmh']:.2f}", f"{row['val_rms_yaw_degs']:.2f}")
    return table


@app.command("train")
@options_from(TrainShortcuts)
def train_command(
    store: Path = typer.Argument(..., help="A store made by `lidarodom build`."),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder: config.json, metrics.jsonl, best.pt, last.pt."),
    config: str = typer.Option("default", "--config", "-c", help="Recipe name (default, paper) or a .toml/.json file."),
    overrides: list[str] = typer.Option(
        [], "--set", "-s", help="Override any recipe field, KEY=VALUE (TOML value); repeatable: --set optim.lr=1e-3"
    ),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last.pt."),
    force: bool = typer.Option(False, "--force", help="Start a new run in --out even if it holds other files."),
    stop_after_epochs: int = typer.Option(None, hidden=True, help="End after so many epochs (resumable)."),
    quiet: bool = QUIET_OPTION,
    **shortcuts,
) -> None:
    """Train a network on a store; prints progress and a summary of the validation RMS.

    Examples:

        lidarodom train store --out runs/default --epochs 8

        lidarodom train store --out runs/small --set model.kwargs.width=8 --set optim.lr=1e-3 --set run.seed=1

        lidarodom train store --out runs/paper --config paper --epochs 20

        lidarodom train kitti.store --out runs/finetuned --init default --config finetune

        torchrun --nproc_per_node 2 -m lidarodom train store --out runs/ddp
    """
    from lidarodom.training.config import load_config, parse_overrides
    from lidarodom.training.loop import train

    short = build(TrainShortcuts, **shortcuts)
    try:
        dotted = {**short.dotted(), "run.stop_after_epochs": stop_after_epochs}
        cfg = load_config(config).with_overrides(**{**dotted, **parse_overrides(overrides)})
    except (OSError, ValueError) as exc:
        text = one_line(exc)  # a shortcut's check names its own flag; a recipe field is named as config's
        raise fail(text if text.startswith("--") else f"config: {text}") from None
    is_main = int(os.environ.get("RANK", "0")) == 0
    with handle_errors(RuntimeError):  # RuntimeError: a failed process group, a CUDA error
        if is_main:
            with progress_bar("train", 1.0, columns=COLUMNS, **FIELDS) as bar:
                progress = functools.partial(_on_event, bar)
                result = train(store, out, cfg, resume=resume, progress=progress, force=force, epochs=short.epochs)
        else:
            result = train(store, out, cfg, resume=resume, force=force, epochs=short.epochs)
    if is_main:
        console.print(_summary(result))
        written = [str(out / n) for n in ("best.pt", "last.pt") if (out / n).is_file()]  # only what is there
        console.print(f"checkpoints: {', '.join(written) or 'none'}; log: {out / 'metrics.jsonl'}")

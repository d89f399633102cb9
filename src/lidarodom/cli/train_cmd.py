"""``lidarodom train``: train a model on a store into a run folder (one GPU, CPU, or torchrun DDP)."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import build, options_from
from lidarodom.io_utils import one_line
from lidarodom.training.config import TrainShortcuts

COLUMNS = ("[bold]epoch {task.fields[epoch]}", "bar", "{task.percentage:>3.0f}%  step {task.fields[step]}")
COLUMNS += ("{task.fields[rate]:>6.0f} samples/s  loss {task.fields[loss]:.4f}", "elapsed", "ETA", "left")
FIELDS = {"step": 0, "epoch": 1, "rate": 0.0, "loss": float("nan"), "visible": False}  # shown at "start"


def _on_event(bar, event: dict) -> None:
    """The bar (stderr) fed by :func:`lidarodom.training.loop.train`'s progress events."""
    from lidarodom.training.progress_view import bar_fields, event_lines

    cli.show(*event_lines(event))
    if (fields := bar_fields(event)) is not None:
        bar.update(bar.task_ids[0], **fields)


@cli.app.command("train")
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
    quiet: bool = cli.QUIET_OPTION,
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
    from lidarodom.training.progress_view import checkpoint_line, run_table

    short = build(TrainShortcuts, **shortcuts)
    try:
        dotted = {**short.dotted(), "run.stop_after_epochs": stop_after_epochs}
        cfg = load_config(config).with_overrides(**{**dotted, **parse_overrides(overrides)})
    except (OSError, ValueError) as exc:
        text = one_line(exc)  # a shortcut's check names its own flag; a recipe field is named as config's
        raise cli.fail(text if text.startswith("--") else f"config: {text}") from None
    if int(os.environ.get("RANK", "0")) != 0:  # under torchrun, rank 0 alone shows the progress and the summary
        cli.set_output_mode(quiet=True, data_on_stdout=False)  # (errors still reach stderr from every rank)
    with cli.handle_errors(RuntimeError), cli.progress_bar("train", 1.0, columns=COLUMNS, **FIELDS) as bar:
        progress = functools.partial(_on_event, bar)  # RuntimeError: a failed process group, a CUDA error
        result = train(store, out, cfg, resume=resume, progress=progress, force=force, epochs=short.epochs)
    cli.show(run_table(result), checkpoint_line(out))

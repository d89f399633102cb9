"""``lidarodom refit-head``: refit a correlation network's head on the plain pairs of stores, the trunk frozen."""

from __future__ import annotations

import math
from pathlib import Path

import typer

import lidarodom.cli.common as cli
import lidarodom.cli.options as opt


@cli.app.command("refit-head")
@opt.predict_options("any_sensor")
def refit_head_command(
    checkpoint: str = typer.Argument(..., help="A corrnet checkpoint (RUN/best.pt, or default)."),
    stores: list[Path] = typer.Argument(..., help="Stores whose plain pairs refit the head (not your test data)."),
    out: Path = typer.Option(..., "--out", "-o", help="The refitted checkpoint to write."),
    epochs: int = typer.Option(40, min=1, help="Passes over the cached trunk features."),
    lr: float = typer.Option(1e-3, help="AdamW learning rate."),
    role: str = opt.ROLE_OPTION,
    seed: int = typer.Option(0, help="Shuffling and dropout seed."),
    force: bool = cli.FORCE_OPTION,
    **options,
) -> None:
    """Refit the head of a correlation network on frozen trunk features of plain (un-augmented) pairs.

    The trunk runs once per pair; the head and its sigma head then train on the cached
    features with the training's own loss (seconds an epoch).  The trunk's weights are
    kept; the old head's sigma factors go with it, so calibrate the result on held-out
    data next.

    Example:

        lidarodom refit-head default town66.store town67.store --out refitted.pt

        lidarodom calibrate refitted.pt unseen_town.store --out calibrated.pt
    """
    from lidarodom.training.head_refit import HeadRefitConfig, refit_head, summary_lines

    cli.check_outputs(cli.OutputFile("--out", out, cli.Suffixes.CHECKPOINT, "refitted.pt"), force=force)
    if not (math.isfinite(lr) and lr > 0):
        raise cli.fail(f"--lr {lr:g}: the learning rate must be a positive number, e.g. --lr 1e-3", code=2)
    config = HeadRefitConfig(epochs=epochs, lr=lr, seed=seed, roles=[role] if role else None, **options)
    with cli.console.status("trunk features ...") as status, cli.handle_errors():

        def on_epoch(epoch: int, loss: float) -> None:
            status.update(f"refitting the head: epoch {epoch}/{epochs}, loss {loss:.4f}")

        result = refit_head(checkpoint, stores, out, config=config, on_epoch=on_epoch)
    cli.show(*summary_lines(result, out))

"""``lidarodom calibrate``: refit a sigma head's factors on held-out data of the user's own domain."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
import lidarodom.cli.options as opt


@cli.app.command("calibrate")
@opt.predict_options("mirror", "any_sensor")
def calibrate_command(
    checkpoint: Path = typer.Argument(..., help="A checkpoint with a sigma head (RUN/best.pt, or default)."),
    data: Path = typer.Argument(..., help="Held-out data with ground truth: a store, or any readable recording."),
    out: Path = typer.Option(..., "--out", "-o", help="The recalibrated checkpoint to write."),
    role: str = opt.ROLE_OPTION,
    method: str = typer.Option(
        "two_sigma", help="two_sigma (the 2σ band holds 95 %), coverage (least squares over all bands) or nll."
    ),
    force: bool = cli.FORCE_OPTION,
    **options,
) -> None:
    """Refit the sigma factors of a model on held-out data, so that its sigmas hold on your domain.

    The network and its estimates stay as they are; only the two factors on its standard
    deviations change, fitted on DATA (which must not be data the model trained on), and
    the new checkpoint records what they were fitted on.

    Example:

        lidarodom calibrate default my_drives.store --out calibrated.pt --any-sensor
    """
    from lidarodom.evaluation.sigma_refit import factor_table, recalibrate_sigma

    cli.check_outputs(cli.OutputFile("--out", out, cli.Suffixes.CHECKPOINT, "calibrated.pt"), force=force)
    with cli.console.status("predicting ..."), cli.handle_errors():
        result = recalibrate_sigma(checkpoint, data, out, roles=[role] if role else None, method=method, **options)
    cli.show(factor_table(result, data))
    cli.console.print(f"written: [bold]{result.path}[/] (ideal: 68 % within 1σ, 95 % within 2σ)")

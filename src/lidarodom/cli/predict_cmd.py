"""``lidarodom predict``: the bundled (or any) model over a recording -> a CSV of estimates per scan."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from lidarodom.cli.app import app, console, fail


@app.command("predict")
def predict_command(
    recording: Path = typer.Argument(..., help="A recording (KITTI, pcap, bag, PCD folder, simulator) or a store."),
    out: Path = typer.Option(Path("estimates.csv"), "--out", "-o", help="CSV: sequence,frame,t,speed_kmh,..."),
    model: str = typer.Option("default", "--model", "-m", help="'default' (bundled), a checkpoint .pt or an .onnx."),
    format: str = typer.Option("auto", "--format", help="Format of RECORDING (see `lidarodom build --help`)."),
    plot: Path = typer.Option(None, "--plot", help="Also draw speed and yaw rate over time (PNG)."),
    mirror: bool = typer.Option(False, help="Average each estimate with that of the mirrored pair."),
    row_check: bool = typer.Option(True, help="Refuse a sensor whose elevation band misses the model's rows."),
) -> None:
    """Estimate speed and yaw rate for every scan of a recording with the bundled model (or --model).

    Example:

        lidarodom predict ../shared/data/real/kitti_odom_mini --out estimates.csv --plot estimates.png
    """
    from lidarodom.inference import Predictor
    from lidarodom.inference.recording import predict_recording
    from lidarodom.models.checkpoint import CheckpointError

    if out.is_dir():
        raise fail(f"--out {out}: is a folder; give a CSV file name")
    try:
        predictor = Predictor.load(model, mirror=mirror)
    except (CheckpointError, FileNotFoundError, ValueError, ImportError) as exc:
        raise fail(f"--model {model}: {exc}") from None
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    try:
        with Progress(*columns, console=console) as progress:
            task = progress.add_task("reading", total=None)

            def on_sequence(name: str, n: int) -> None:
                progress.reset(task, total=n, description=f"sequence {name}")

            run = predict_recording(
                recording,
                predictor,
                fmt=format,
                check_rows=row_check,
                on_sequence=on_sequence,
                on_frame=lambda: progress.advance(task),
            )
    except (ValueError, FileNotFoundError, OSError, ImportError) as exc:
        raise fail(str(exc)) from None
    if not run.rows:
        raise fail(f"{recording}: no estimate ({run.frames} frames read, {len(run.skipped)} unreadable)")
    run.write_csv(out)
    if plot is not None:
        from lidarodom.evaluation.plots import plot_estimates
        from lidarodom.io_utils import save_figure

        save_figure(plot_estimates(run), plot)
    console.print(
        f"{len(run.rows):,} estimates from {run.frames:,} frames -> [bold]{out}[/]"
        + (f", plot [bold]{plot}[/]" if plot else "")
    )
    if run.skipped:
        console.print(f"[yellow]{len(run.skipped)} unreadable frame(s) skipped[/], e.g. {run.skipped[0]}")

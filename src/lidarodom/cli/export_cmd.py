"""``lidarodom export``: a checkpoint as an ONNX graph (fp32) and its int8 fast path."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer

import lidarodom.cli.common as cli


@cli.app.command("export")
def export_command(
    checkpoint: Path = typer.Argument(..., help="A training checkpoint (.pt)."),
    onnx: Path = typer.Option(..., "--onnx", help="The fp32 ONNX graph to write (.onnx)."),
    int8: Path = typer.Option(None, "--int8", help="Also write the int8-quantised graph (the fast path, .onnx)."),
    calibration: Path = typer.Option(
        None, help="A dataset store whose pairs calibrate int8 (default: synthetic street scans)."
    ),
    n_calibration: int = typer.Option(
        64, min=1, help="Pairs that check both graphs against PyTorch and calibrate int8 (at least 1)."
    ),
    force: bool = cli.FORCE_OPTION,
) -> None:
    """Export a checkpoint to ONNX; check that ONNX Runtime reproduces PyTorch (within 1e-4 relative).

    The graph carries the ImageSpec and the target normalisation, so `lidarodom live` runs it alone.
    With --int8 the report gives the int8 graph's difference from fp32 on the calibration pairs.
    Both graphs are written only once every check has passed: a failed export leaves neither.

    Example:

        lidarodom export runs/paper/best.pt --onnx paper.onnx --int8 paper.int8.onnx --calibration sim.store
    """
    cli.check_outputs(
        cli.OutputFile("--onnx", onnx, cli.ONNX_SUFFIXES, "model.onnx"),
        cli.OutputFile("--int8", int8, cli.ONNX_SUFFIXES, "model.int8.onnx"),
        force=force,
    )
    from lidarodom.export.checkpoint_export import export_checkpoint, report_lines

    with cli.handle_errors(), _calibration_errors():
        report = export_checkpoint(checkpoint, onnx, int8, calibration=calibration, n_calibration=n_calibration)
    cli.show(*report_lines(report, onnx, int8))


@contextmanager
def _calibration_errors() -> Iterator[None]:
    """A calibration store's error is named as --calibration's."""
    from lidarodom.export import CalibrationError

    try:
        yield
    except CalibrationError as exc:
        raise ValueError(f"--calibration {exc}") from None

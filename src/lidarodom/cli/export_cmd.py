"""``lidarodom export``: a checkpoint as an ONNX graph (fp32) and its int8 fast path."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer

from lidarodom.cli.app import FORCE_OPTION, ONNX_SUFFIXES, OutputFile, app, check_outputs, console, handle_errors
from lidarodom.units import to_kmh


@app.command("export")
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
    force: bool = FORCE_OPTION,
) -> None:
    """Export a checkpoint to ONNX; check that ONNX Runtime reproduces PyTorch (within 1e-4 relative).

    The graph carries the ImageSpec and the target normalisation, so `lidarodom live` runs it alone.
    With --int8 the report gives the int8 graph's difference from fp32 on the calibration pairs.
    Both graphs are written only once every check has passed: a failed export leaves neither.

    Example:

        lidarodom export runs/paper/best.pt --onnx paper.onnx --int8 paper.int8.onnx --calibration sim.store
    """
    import numpy as np

    check_outputs(
        OutputFile("--onnx", onnx, ONNX_SUFFIXES, "model.onnx"),
        OutputFile("--int8", int8, ONNX_SUFFIXES, "model.int8.onnx"),
        force=force,
    )
    from lidarodom.export import export_checkpoint

    with handle_errors(), _calibration_errors():
        report = export_checkpoint(checkpoint, onnx, int8, calibration=calibration, n_calibration=n_calibration)

    def sigma(gap: float | None) -> str:
        return "" if gap is None else f", sigma within {gap:.1%}"

    console.print(
        f"[green]wrote[/] {onnx}  ·  {report.model_name} for spec {report.spec_name!r}  ·  ONNX vs PyTorch: "
        f"max relative difference {report.fp32['max_rel']:.1e}{sigma(report.fp32_sigma_gap)}"
    )
    if report.int8 is not None:
        q = report.int8
        console.print(
            f"[green]wrote[/] {int8}  ·  int8 vs fp32 on {report.n_pairs} calibration pairs: RMS "
            f"{to_kmh(q['rms'][0]):.3f} km/h ({q['rel_rms'][0]:.2%} of the label std), "
            f"{np.degrees(q['rms'][1]):.3f} deg/s ({q['rel_rms'][1]:.2%}){sigma(report.int8_sigma_gap)}"
        )


@contextmanager
def _calibration_errors() -> Iterator[None]:
    """A calibration store's error is named as --calibration's."""
    from lidarodom.export import CalibrationError

    try:
        yield
    except CalibrationError as exc:
        raise ValueError(f"--calibration {exc}") from None

"""``lidarodom export``: a checkpoint as an ONNX graph (fp32) and its int8 fast path."""

from __future__ import annotations

from pathlib import Path

import typer

import lidarodom.cli.common as cli
from lidarodom.cli.model_options import options_from
from lidarodom.export.options import ExportOptions


@cli.app.command("export")
@options_from(ExportOptions, plain=("force",))
def export_command(
    checkpoint: Path = typer.Argument(..., help="A training checkpoint (.pt)."),
    **o,
) -> None:
    """Export a checkpoint to ONNX; check that ONNX Runtime reproduces PyTorch (within 1e-4 relative).

    The graph carries the ImageSpec and the target normalisation, so `lidarodom live` runs it alone.
    With --int8 the report gives the int8 graph's difference from fp32 on the calibration pairs.
    Both graphs are written only once every check has passed: a failed export leaves neither.

    Example:

        lidarodom export runs/paper/best.pt --onnx paper.onnx --int8 paper.int8.onnx --calibration sim.store
    """
    onnx, int8 = o.pop("onnx"), o.pop("int8")
    cli.check_outputs(
        cli.OutputFile("--onnx", onnx, cli.Suffixes.ONNX, "model.onnx"),
        cli.OutputFile("--int8", int8, cli.Suffixes.ONNX, "model.int8.onnx"),
        force=o.pop("force"),
    )
    from lidarodom.export import CalibrationError
    from lidarodom.export.checkpoint_export import export_checkpoint, report_lines

    with cli.handle_errors(flags={CalibrationError: "--calibration"}):
        report = export_checkpoint(checkpoint, onnx, int8, **o)
    cli.show(*report_lines(report, onnx, int8))

"""``lidarodom export``: a checkpoint as an ONNX graph (fp32) and its int8 fast path."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from lidarodom.cli.app import FORCE_HELP, app, check_new_file, console, fail
from lidarodom.units import to_kmh


@app.command("export")
def export_command(
    checkpoint: Path = typer.Argument(..., help="A training checkpoint (.pt)."),
    onnx: Path = typer.Option(..., "--onnx", help="The fp32 ONNX graph to write."),
    int8: Path = typer.Option(None, "--int8", help="Also write the int8-quantised graph (the fast path)."),
    calibration: Path = typer.Option(
        None, help="A dataset store whose pairs calibrate int8 (default: synthetic street scans)."
    ),
    n_calibration: int = typer.Option(64, help="Pairs used to calibrate int8."),
    force: bool = typer.Option(False, "--force", help=FORCE_HELP),
) -> None:
    """Export a checkpoint to ONNX; check that ONNX Runtime reproduces PyTorch (within 1e-4 relative).

    The graph carries the ImageSpec and the target normalisation, so `lidarodom live` runs it alone.
    With --int8 the report gives the int8 graph's difference from fp32 on the calibration pairs.

    Example:

        lidarodom export runs/paper/best.pt --onnx paper.onnx --int8 paper.int8.onnx --calibration sim.store
    """
    import numpy as np

    for flag, path in (("--onnx", onnx), ("--int8", int8)):
        check_new_file(path, flag, force=force, example="model.onnx")
    try:
        from lidarodom.export import (
            compare_outputs,
            export_onnx,
            onnx_session,
            quantize_int8,
            run_onnx,
            store_calibration_pairs,
            synthetic_pairs,
        )
        from lidarodom.inference.uncertainty import sigma_to_si
        from lidarodom.models.checkpoint import CheckpointError, build_model, load_checkpoint

        ckpt = load_checkpoint(checkpoint)
        model, spec = build_model(ckpt), ckpt.image_spec
        graph = export_onnx(
            model,
            onnx,
            spec=spec,
            target_mean=ckpt.target_mean,
            target_std=ckpt.target_std,
            model_name=ckpt.model_name,
            model_kwargs=ckpt.model_kwargs,
            metrics=ckpt.metrics,
        )
        pairs = (
            store_calibration_pairs(calibration, spec, n_calibration)
            if calibration
            else synthetic_pairs(spec, n_calibration)
        )
    except (ImportError, ValueError, OSError, CheckpointError) as exc:
        raise fail(escape(str(exc))) from None  # rich would eat "[onnx]"
    import torch

    with torch.inference_mode():
        reference = model(torch.from_numpy(pairs)).numpy()
    std, mean = np.asarray(ckpt.target_std), np.asarray(ckpt.target_mean)

    def sigma_gap(outputs: np.ndarray) -> str:  # a sigma head: how far its sigmas (SI) are from PyTorch's
        if reference.shape[1] != 4:
            return ""
        ratio = sigma_to_si(outputs[:, 2:], std) / sigma_to_si(reference[:, 2:], std)
        return f", sigma within {np.abs(ratio - 1).max():.1%}"

    onnx_out = run_onnx(onnx_session(graph), pairs)
    fp32 = compare_outputs(reference[:, :2] * std + mean, onnx_out[:, :2] * std + mean, label_scale=std)
    console.print(
        f"[green]wrote[/] {onnx}  ·  {ckpt.model_name} for spec {spec.name!r}  ·  ONNX vs PyTorch: "
        f"max relative difference {fp32['max_rel']:.1e}{sigma_gap(onnx_out)}"
    )
    if fp32["max_rel"] > 1e-4:
        raise fail(f"ONNX Runtime differs from PyTorch by {fp32['max_rel']:.1e} (> 1e-4 relative)")
    if int8:
        quantised = quantize_int8(graph, pairs, int8)
        int8_out = run_onnx(onnx_session(quantised), pairs)
        q = compare_outputs(reference[:, :2] * std + mean, int8_out[:, :2] * std + mean, label_scale=std)
        console.print(
            f"[green]wrote[/] {int8}  ·  int8 vs fp32 on {len(pairs)} calibration pairs: RMS "
            f"{to_kmh(q['rms'][0]):.3f} km/h ({q['rel_rms'][0]:.2%} of the label std), "
            f"{np.degrees(q['rms'][1]):.3f} deg/s ({q['rel_rms'][1]:.2%}){sigma_gap(int8_out)}"
        )

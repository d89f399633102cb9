"""``lidarodom export`` as one call: a checkpoint to its fp32 graph (and int8 fast path), checked, then written.

Every check comes before the first write: the calibration pairs are drawn, the graph is exported
and compared with PyTorch, and the int8 graph quantised, all in memory; only then are the files
written (each atomically).  An export that fails therefore leaves neither file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lidarodom.export.calibration import store_calibration_pairs, synthetic_pairs
from lidarodom.export.onnx_graph import export_onnx
from lidarodom.export.quantise import quantize_int8
from lidarodom.export.session import compare_outputs, onnx_session, run_onnx
from lidarodom.io_utils import atomic_write_bytes

__all__ = ["FP32_TOLERANCE", "ExportMismatch", "ExportReport", "export_checkpoint"]

FP32_TOLERANCE = 1e-4  # largest relative difference of ONNX Runtime's fp32 outputs from PyTorch's


class ExportMismatch(ValueError):
    """ONNX Runtime does not reproduce PyTorch within :data:`FP32_TOLERANCE`."""


@dataclass
class ExportReport:
    """What :func:`export_checkpoint` wrote and how close each graph is (``compare_outputs``'s dicts)."""

    model_name: str
    spec_name: str
    n_pairs: int
    fp32: dict
    fp32_sigma_gap: float | None  # a sigma head: largest relative difference of its sigmas from PyTorch's
    int8: dict | None = None
    int8_sigma_gap: float | None = None
    written: tuple[Path, ...] = ()


def export_checkpoint(
    checkpoint: str | os.PathLike,
    onnx_path: str | os.PathLike,
    int8_path: str | os.PathLike | None = None,
    *,
    calibration: str | os.PathLike | None = None,
    n_calibration: int = 64,
) -> ExportReport:
    """Export ``checkpoint`` to ``onnx_path`` (fp32) and, if given, ``int8_path`` (int8).

    ``calibration``: a dataset store whose pairs calibrate int8 and check both graphs (default:
    ``n_calibration`` synthetic street scans).  Raises before writing anything when the options,
    the checkpoint or the calibration store are unusable, or when the fp32 graph differs from
    PyTorch by more than :data:`FP32_TOLERANCE` (:class:`ExportMismatch`).
    """
    import torch

    from lidarodom.models.checkpoint import build_model, load_checkpoint

    if int(n_calibration) < 1:
        raise ValueError(f"n_calibration {n_calibration}: at least one calibration pair is needed")
    ckpt = load_checkpoint(checkpoint)
    model, spec = build_model(ckpt), ckpt.image_spec
    if calibration is not None:
        pairs = store_calibration_pairs(calibration, spec, n_calibration)
    else:
        pairs = synthetic_pairs(spec, n_calibration)
    graph = export_onnx(
        model,
        None,
        spec=spec,
        target_mean=ckpt.target_mean,
        target_std=ckpt.target_std,
        model_name=ckpt.model_name,
        model_kwargs=ckpt.model_kwargs,
        metrics=ckpt.metrics,
        sensors=ckpt.sensors,
    )
    with torch.inference_mode():
        reference = model(torch.from_numpy(pairs)).numpy()
    std, mean = np.asarray(ckpt.target_std, float), np.asarray(ckpt.target_mean, float)

    def check(candidate: bytes) -> tuple[dict, float | None]:
        outputs = run_onnx(onnx_session(candidate), pairs)
        gap = compare_outputs(reference[:, :2] * std + mean, outputs[:, :2] * std + mean, label_scale=std)
        return gap, sigma_gap(reference, outputs)

    fp32, fp32_sigma = check(graph)
    report = ExportReport(ckpt.model_name, spec.name, len(pairs), fp32, fp32_sigma)
    if fp32["max_rel"] > FP32_TOLERANCE:
        raise ExportMismatch(
            f"{checkpoint}: ONNX Runtime differs from PyTorch by {fp32['max_rel']:.1e} "
            f"(> {FP32_TOLERANCE:.0e} relative); nothing written"
        )
    files = {Path(onnx_path): graph}
    if int8_path is not None:
        quantised = quantize_int8(graph, pairs)
        report.int8, report.int8_sigma_gap = check(quantised)
        files[Path(int8_path)] = quantised
    report.written = _write_all(files)
    return report


def sigma_gap(reference: np.ndarray, outputs: np.ndarray) -> float | None:
    """A sigma head's (4 outputs): the largest relative difference of its sigmas from PyTorch's.

    Outputs 2 and 3 are standardised log sigmas, so the ratio of two sigmas is exp of their difference
    (the target std cancels).
    """
    if reference.shape[1] != 4:
        return None
    ratio = np.exp(np.asarray(outputs[:, 2:], np.float64) - np.asarray(reference[:, 2:], np.float64))
    return float(np.abs(ratio - 1).max())


def _write_all(files: dict[Path, bytes]) -> tuple[Path, ...]:
    """Write each file atomically; if one fails, remove those this call wrote before it."""
    written: list[Path] = []
    try:
        for path, data in files.items():
            written.append(atomic_write_bytes(path, data))
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return tuple(written)

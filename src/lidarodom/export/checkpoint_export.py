"""The one export chain: a network to its fp32 ONNX graph (and int8 fast path), each checked against PyTorch.

:func:`export_model` exports, compares ONNX Runtime with PyTorch on calibration pairs (refused
beyond :data:`FP32_TOLERANCE`), quantises and compares again, all in memory;
:func:`checkpoint_graphs` does it for a checkpoint file (the graph cache and the ONNX backends
use these two); :func:`export_checkpoint` (``lidarodom export``) then writes the files, each
atomically, only once every check has passed, so an export that fails leaves neither file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lidarodom.errors import LidarodomError
from lidarodom.export.int8_inputs import store_calibration_pairs, synthetic_pairs
from lidarodom.export.onnx_graph import export_onnx
from lidarodom.export.quantise import quantize_int8
from lidarodom.export.session import compare_outputs, onnx_session, run_onnx
from lidarodom.io_utils import atomic_write_bytes
from lidarodom.units import to_kmh

__all__ = [
    "FP32_TOLERANCE",
    "ExportMismatch",
    "ExportReport",
    "ExportedGraphs",
    "checkpoint_graphs",
    "export_checkpoint",
    "export_model",
    "report_lines",
]

FP32_TOLERANCE = 1e-4  # largest relative difference of ONNX Runtime's fp32 outputs from PyTorch's
DEFAULT_CALIBRATION = 64  # synthetic pairs that check the graphs and calibrate int8 when no store is given


class ExportMismatch(LidarodomError, ValueError):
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


@dataclass
class ExportedGraphs:
    """The checked graphs of one export, in memory: fp32, the int8 one if asked for, and the report."""

    fp32: bytes
    int8: bytes | None
    report: ExportReport

    @property
    def graph(self) -> bytes:
        """The graph to run: the int8 one when there is one, else fp32."""
        return self.int8 if self.int8 is not None else self.fp32


def export_model(
    model,
    *,
    spec,
    target_mean,
    target_std,
    int8: bool = False,
    pairs: np.ndarray | None = None,
    n_calibration: int = DEFAULT_CALIBRATION,
    model_name: str = "",
    model_kwargs: dict | None = None,
    metrics: dict | None = None,
    sensors=(),
    where: str = "the model",
) -> ExportedGraphs:
    """Export ``model`` to ONNX, check it against PyTorch, quantise it (``int8``), check that too: in memory.

    ``pairs`` (N, 2, H, W) check both graphs and calibrate int8 (default: ``n_calibration`` synthetic
    street pairs).  Raises :class:`ExportMismatch` (naming ``where``) when the fp32 graph differs from
    PyTorch by more than :data:`FP32_TOLERANCE`; the int8 graph's difference is reported, not refused.
    """
    if pairs is None:
        if int(n_calibration) < 1:
            raise ValueError(f"n_calibration {n_calibration}: at least one calibration pair is needed")
        pairs = synthetic_pairs(spec, int(n_calibration))
    meta = {"model_name": model_name, "model_kwargs": model_kwargs, "metrics": metrics, "sensors": sensors}
    graph = export_onnx(model, None, spec=spec, target_mean=target_mean, target_std=target_std, **meta)
    reference = _torch_outputs(model, pairs)
    std, mean = np.asarray(target_std, float), np.asarray(target_mean, float)

    def check(candidate: bytes) -> tuple[dict, float | None]:
        outputs = run_onnx(onnx_session(candidate), pairs)
        gap = compare_outputs(reference[:, :2] * std + mean, outputs[:, :2] * std + mean, label_scale=std)
        return gap, sigma_gap(reference, outputs)

    fp32, fp32_sigma = check(graph)
    report = ExportReport(model_name, spec.name, len(pairs), fp32, fp32_sigma)
    if fp32["max_rel"] > FP32_TOLERANCE:
        raise ExportMismatch(
            f"{where}: ONNX Runtime differs from PyTorch by {fp32['max_rel']:.1e} "
            f"(> {FP32_TOLERANCE:.0e} relative); nothing written"
        )
    quantised = None
    if int8:
        quantised = quantize_int8(graph, pairs)
        report.int8, report.int8_sigma_gap = check(quantised)
    return ExportedGraphs(graph, quantised, report)


def checkpoint_graphs(
    checkpoint: str | os.PathLike,
    *,
    int8: bool = False,
    calibration: str | os.PathLike | None = None,
    n_calibration: int = DEFAULT_CALIBRATION,
) -> ExportedGraphs:
    """:func:`export_model` of a checkpoint file (read with ``weights_only=True``), its pairs from the
    ``calibration`` store if given; raises before any export when the checkpoint or the store is unusable."""
    from lidarodom.models.checkpoint import build_model, load_checkpoint

    if int(n_calibration) < 1:
        raise ValueError(f"n_calibration {n_calibration}: at least one calibration pair is needed")
    ckpt = load_checkpoint(checkpoint)
    model, spec = build_model(ckpt), ckpt.image_spec
    pairs = store_calibration_pairs(calibration, spec, n_calibration) if calibration is not None else None
    return export_model(
        model,
        spec=spec,
        target_mean=ckpt.target_mean,
        target_std=ckpt.target_std,
        int8=int8,
        pairs=pairs,
        n_calibration=n_calibration,
        model_name=ckpt.model_name,
        model_kwargs=ckpt.model_kwargs,
        metrics=ckpt.metrics,
        sensors=ckpt.sensors,
        where=str(checkpoint),
    )


def export_checkpoint(
    checkpoint: str | os.PathLike,
    onnx_path: str | os.PathLike,
    int8_path: str | os.PathLike | None = None,
    *,
    calibration: str | os.PathLike | None = None,
    n_calibration: int = DEFAULT_CALIBRATION,
) -> ExportReport:
    """Export ``checkpoint`` to ``onnx_path`` (fp32) and, if given, ``int8_path`` (int8), every check first.

    ``calibration``: a dataset store whose pairs calibrate int8 and check both graphs (default:
    ``n_calibration`` synthetic street scans).  Raises before writing anything when the options,
    the checkpoint or the calibration store are unusable, or when the fp32 graph differs from
    PyTorch by more than :data:`FP32_TOLERANCE` (:class:`ExportMismatch`).
    """
    graphs = checkpoint_graphs(
        checkpoint, int8=int8_path is not None, calibration=calibration, n_calibration=n_calibration
    )
    files = {Path(onnx_path): graphs.fp32}
    if int8_path is not None:
        files[Path(int8_path)] = graphs.int8
    graphs.report.written = _write_all(files)
    return graphs.report


def _torch_outputs(model, pairs: np.ndarray) -> np.ndarray:
    """The model's outputs for ``pairs`` in eval mode, on its own device; a model in training mode is put back."""
    import torch

    was_training = model.training
    model.eval()
    try:
        parameter = next(model.parameters(), None)
        device = parameter.device if parameter is not None else torch.device("cpu")
        with torch.inference_mode():
            return model(torch.from_numpy(pairs).to(device)).float().cpu().numpy()
    finally:
        model.train(was_training)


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


def report_lines(report: ExportReport, onnx: Path, int8: Path | None = None) -> list[str]:
    """What an export wrote and how close each graph is: fp32 to PyTorch, int8 to fp32 (km/h, deg/s)."""

    def sigma(gap: float | None) -> str:
        return "" if gap is None else f", sigma within {gap:.1%}"

    lines = [
        f"wrote {onnx}  ·  {report.model_name} for spec {report.spec_name!r}  ·  ONNX vs PyTorch: "
        f"max relative difference {report.fp32['max_rel']:.1e}{sigma(report.fp32_sigma_gap)}"
    ]
    if (q := report.int8) is not None:
        lines.append(
            f"wrote {int8}  ·  int8 vs fp32 on {report.n_pairs} calibration pairs: RMS "
            f"{to_kmh(q['rms'][0]):.3f} km/h ({q['rel_rms'][0]:.2%} of the label std), "
            f"{np.degrees(q['rms'][1]):.3f} deg/s ({q['rel_rms'][1]:.2%}){sigma(report.int8_sigma_gap)}"
        )
    return lines

"""ONNX Runtime sessions on CPU, and how far two sets of predictions are apart."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lidarodom.export.metadata import ONNX_INPUT, ONNX_OUTPUT
from lidarodom.optional import require

__all__ = ["compare_outputs", "onnx_session", "run_onnx"]


def onnx_session(model: str | os.PathLike | bytes, *, threads: int = 1):
    """An ONNX Runtime CPU session; ``threads`` intra-op threads (1 for predictable latency)."""
    require("onnxruntime", extra="onnx")  # running a graph needs ONNX Runtime alone, not onnx
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = max(1, int(threads))
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3  # warnings about unused initializers are noise here
    if not isinstance(model, bytes) and not Path(model).is_file():
        raise FileNotFoundError(f"{model}: no such ONNX file")
    source = model if isinstance(model, bytes) else str(model)
    try:
        return ort.InferenceSession(source, options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # ONNX Runtime's own error types: a file that is no (valid) ONNX graph
        raise ValueError(f"{'graph' if isinstance(model, bytes) else model}: not an ONNX graph ({exc})") from None


def run_onnx(session, pairs: np.ndarray) -> np.ndarray:
    """Standardised outputs (B, 2) of a session for pairs (B, 2, H, W)."""
    x = np.ascontiguousarray(pairs, dtype=np.float32)
    return session.run([ONNX_OUTPUT], {ONNX_INPUT: x})[0]


def compare_outputs(reference: np.ndarray, candidate: np.ndarray, *, label_scale: np.ndarray) -> dict:
    """How far ``candidate`` predictions (N, 2, SI) are from ``reference`` ones.

    ``label_scale`` (2,): the spread of the labels (the checkpoint's target std), so
    ``rel_rms`` is the RMS difference as a fraction of it; ``max_rel`` the largest
    element-wise difference relative to the reference's largest magnitude.
    """
    ref, cand = np.asarray(reference, float), np.asarray(candidate, float)
    if ref.shape != cand.shape:
        raise ValueError(f"shapes differ: {ref.shape} vs {cand.shape}")
    diff = cand - ref
    rms = np.sqrt((diff**2).mean(axis=0))
    scale = np.asarray(label_scale, float)
    return {
        "rms": rms.tolist(),
        "rel_rms": (rms / scale).tolist(),
        "max_abs": np.abs(diff).max(axis=0).tolist(),
        "max_rel": float(np.abs(diff).max() / max(np.abs(ref).max(), 1e-12)),
    }

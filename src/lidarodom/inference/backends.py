"""The runners behind :class:`lidarodom.inference.predictor.Predictor`: one callable per backend.

A runner maps network inputs (B, 2, H, W) float32 (C-contiguous numpy) to the
network's standardised outputs (B, 2); the predictor adds the normalisation, the
mirror averaging and the streaming state.  ``torch`` runs the model on any torch
device; the ONNX backends export it on the fly and run it in ONNX Runtime on CPU.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from lidarodom.image import ImageSpec

if TYPE_CHECKING:  # torch is imported where a model runs: an exported graph needs none of it
    import torch
    from torch import nn

__all__ = ["BACKENDS", "Runner", "export_graph", "make_runner", "model_device", "torch_runner"]

BACKENDS = ("torch", "onnx", "onnx-int8")
CALIBRATION_PAIRS = 32  # synthetic pairs for the int8 activation ranges when none are given

Runner = Callable[[np.ndarray], np.ndarray]  # (B, 2, H, W) float32 -> (B, 2) standardised


def model_device(model: nn.Module | None) -> torch.device:
    """Where ``model``'s parameters live (CPU for a model without parameters or no model)."""
    import torch

    if model is not None:
        for parameter in model.parameters():
            return parameter.device
    return torch.device("cpu")


def make_runner(
    model: nn.Module,
    backend: str,
    spec: ImageSpec,
    mean: np.ndarray,
    std: np.ndarray,
    *,
    device: torch.device,
    threads: int | None,
    calibration_pairs: np.ndarray | None,
) -> Runner:
    """The runner of ``model`` for ``backend`` (see the module docstring)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    if backend == "torch":
        return torch_runner(model, device, threads)
    if device.type != "cpu":
        raise ValueError(f"backend {backend!r} runs on the CPU (ONNX Runtime); device {device} needs backend 'torch'")
    from lidarodom.export import onnx_session, run_onnx

    graph = export_graph(model, backend, spec, mean, std, calibration_pairs=calibration_pairs)
    session = onnx_session(graph, threads=threads or 1)
    return lambda x: run_onnx(session, x)


def export_graph(
    model: nn.Module,
    backend: str,
    spec: ImageSpec,
    mean: np.ndarray,
    std: np.ndarray,
    *,
    calibration_pairs: np.ndarray | None = None,
    model_name: str = "",
    model_kwargs: dict | None = None,
    metrics: dict | None = None,
    sensors: Sequence[str] = (),
) -> bytes:
    """The ONNX graph of ``model`` for ``backend`` ``onnx`` (fp32) or ``onnx-int8`` (quantised), as bytes.

    ``metrics``: the checkpoint's; its validation RMS (the estimates' sigma) goes into the metadata, and so
    do its ``sensors`` (the sensor rule)."""
    from lidarodom.export import export_model

    return export_model(
        model,
        spec=spec,
        target_mean=mean,
        target_std=std,
        int8=backend == "onnx-int8",
        pairs=calibration_pairs,
        n_calibration=CALIBRATION_PAIRS,
        model_name=model_name,
        model_kwargs=model_kwargs,
        metrics=metrics,
        sensors=sensors,
    ).graph


def torch_runner(model: nn.Module, device: torch.device, threads: int | None) -> Runner:
    """``model`` (already on ``device``) in eval mode; a model in training mode is put back after each call.

    Putting it back matters for the trainer, which validates the very module it
    trains; a model built for inference is in eval mode and pays nothing.
    """
    import torch

    if threads and torch.get_num_threads() != threads:
        torch.set_num_threads(threads)  # process-wide in torch: only when asked for

    @torch.inference_mode()
    def run(x: np.ndarray) -> np.ndarray:
        was_training = model.training
        if was_training:
            model.eval()
        try:
            return model(torch.from_numpy(x).to(device)).float().cpu().numpy()
        finally:
            if was_training:
                model.train()

    return run

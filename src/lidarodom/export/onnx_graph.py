"""ONNX export of a trained network: the graph, its metadata, and the LRN rewrite.

``export_onnx`` writes the network as an ONNX graph whose outputs equal PyTorch's
within 1e-4 relative.  The graph carries the ImageSpec and the target
normalisation in its metadata, so an ``.onnx`` file alone rebuilds a streaming
predictor (:meth:`lidarodom.inference.Predictor.from_onnx`).

Two changes make the graph fast without changing its numbers (beyond fp32
rounding): local response normalisation is written as ``x / (sqrt(u) * sqrt(sqrt(u)))``
for the paper's beta 0.75 instead of ``pow(u, -0.75)`` (ONNX Runtime's scalar Pow is
slow; docs/realtime.md), and its constants ``alpha / size`` and ``k`` are folded into
the banded 1x1 convolution that sums the channel window.

Needs the ``onnx`` extra (``pip install 'lidarodom[onnx]'``).
"""

from __future__ import annotations

import copy
import io
import json
import os
import warnings
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from lidarodom.export.metadata import (
    META_KEY,
    ONNX_INPUT,
    ONNX_OUTPUT,
    OnnxModelInfo,
    read_onnx_info,
    require_onnx,
)
from lidarodom.export.passes import fold_even_pads
from lidarodom.image import ImageSpec
from lidarodom.io_utils import atomic_write_bytes

__all__ = [
    "ONNX_INPUT",
    "ONNX_OUTPUT",
    "ExportableLRN",
    "OnnxModelInfo",
    "export_onnx",
    "export_ready",
    "read_onnx_info",
    "require_onnx",
    "set_info",
]

OPSET = 17


class ExportableLRN(nn.Module):
    """Cross-channel LRN with the constants folded into one 1x1 convolution.

    ``u = k + alpha / size * sum_window(x^2)`` is ``conv1x1(x^2, band * alpha / size) + k``;
    ``x * u^-beta`` uses two square roots when ``beta == 0.75`` (vectorised in ONNX
    Runtime, unlike Pow).  Numerically the same as the training module up to fp32 rounding.
    """

    def __init__(self, size: int, alpha: float, beta: float, k: float, channels: int) -> None:
        super().__init__()
        c = torch.arange(channels)
        offset = c[None, :] - c[:, None]
        band = (offset >= -(size // 2)) & (offset <= (size - 1) // 2)
        self.register_buffer("weight", band.float()[:, :, None, None] * (alpha / size))
        self.register_buffer("bias", torch.full((channels,), float(k)))
        self.beta = float(beta)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        u = F.conv2d(x * x, self.weight, self.bias)
        if self.beta == 0.75:
            root = torch.sqrt(u)
            return x / (root * torch.sqrt(root))
        return x * torch.pow(u, -self.beta)


def _channels_before(seq: nn.Module, name: str) -> int:
    """Output channels of the last convolution before child ``name`` of a Sequential."""
    channels = None
    for child_name, child in seq.named_children():
        if child_name == name:
            break
        for m in child.modules():
            if isinstance(m, nn.Conv2d):
                channels = m.out_channels
    if channels is None:
        raise ValueError("an LRN layer without a convolution before it cannot be exported")
    return channels


def export_ready(model: nn.Module) -> nn.Module:
    """A copy of ``model`` in eval mode with every LRN replaced by :class:`ExportableLRN`."""
    from lidarodom.models import LocalResponseNorm

    model = copy.deepcopy(model).eval()
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if isinstance(child, (LocalResponseNorm, nn.LocalResponseNorm)):
                channels = _channels_before(parent, name)
                lrn = ExportableLRN(child.size, child.alpha, child.beta, child.k, channels)
                setattr(parent, name, lrn)
    return model


# what of a checkpoint's metrics a graph carries: the validation RMS (the sigma of a model without a
# sigma head) and the validation-fitted factors on a sigma head's sigmas (inference.uncertainty)
EXPORTED_METRICS = ("val_rms_speed_kmh", "val_rms_yaw_degs", "val_sigma_scale_speed", "val_sigma_scale_yaw")


def export_onnx(
    model: nn.Module,
    path: str | os.PathLike | None,
    *,
    spec: ImageSpec,
    target_mean,
    target_std,
    model_name: str = "",
    model_kwargs: dict | None = None,
    metrics: dict | None = None,
    sensors: Sequence[str] = (),
) -> bytes:
    """Export ``model`` to ONNX (dynamic batch); write it to ``path`` if given; return the bytes.

    ``metrics``: the checkpoint's; its validation RMS and sigma factors travel in the metadata (the sigma a
    covariance is built from, :mod:`lidarodom.inference.uncertainty`).  ``sensors``: the checkpoint's, so
    that a graph meets the sensor rule (:func:`lidarodom.sensors.sensor_rule`) as its checkpoint does.
    """
    require_onnx()
    import onnx

    net = export_ready(model)
    example = torch.zeros((1, 2, *spec.shape), dtype=torch.float32)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of torch.export, which needs
        # onnxscript; it is still the one that works without extra packages.
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net,
            (example,),
            buffer,
            input_names=[ONNX_INPUT],
            output_names=[ONNX_OUTPUT],
            dynamic_axes={ONNX_INPUT: {0: "batch"}, ONNX_OUTPUT: {0: "batch"}},
            opset_version=OPSET,
            dynamo=False,
            do_constant_folding=True,
        )
    proto = onnx.load_from_string(buffer.getvalue())
    fold_even_pads(proto, net)
    onnx.checker.check_model(proto)
    info = {
        "spec": spec.model_dump(mode="json"),
        "target_mean": [float(v) for v in target_mean],
        "target_std": [float(v) for v in target_std],
        "model": model_name,
        "model_kwargs": model_kwargs or {},
        "precision": "fp32",
    }
    if sensors:
        info["sensors"] = sorted(sensors)
    kept = {k: float(v) for k, v in (metrics or {}).items() if k in EXPORTED_METRICS}
    if kept:
        info["metrics"] = kept
    set_info(proto, info)
    data = proto.SerializeToString()
    if path is not None:
        atomic_write_bytes(path, data)
    return data


def set_info(proto: Any, info: dict) -> None:
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(info)

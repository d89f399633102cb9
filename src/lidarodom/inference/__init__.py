"""Inference: the streaming and offline :class:`Predictor` and the backends it runs on (torch, ONNX, int8)."""

from lidarodom._lazy import lazy_exports

_EXPORTS = {"Predictor": "lidarodom.inference.predictor", "Estimate": "lidarodom.inference.predictor"}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

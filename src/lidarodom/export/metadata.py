"""What an exported graph carries, readable without torch: its input/output names and lidarodom metadata.

Kept apart from :mod:`.onnx_graph` (which needs torch to export) so that running an
exported graph -- ``lidarodom live model.onnx``, or a checkpoint's cached graph --
never imports torch: that import alone is ~2 s of a 2-core machine's start-up.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from lidarodom.image import ImageSpec
from lidarodom.optional import require

__all__ = ["ONNX_INPUT", "ONNX_OUTPUT", "META_KEY", "OnnxModelInfo", "read_onnx_info", "require_onnx", "session_info"]

ONNX_INPUT = "pair"  # (B, 2, H, W) float32, channel 0 = t
ONNX_OUTPUT = "motion"  # (B, 2) standardised (speed, yaw rate)
META_KEY = "lidarodom"
_NOT_OURS = "this ONNX graph was not exported by lidarodom (no spec / normalisation metadata)"


def require_onnx() -> None:
    """Raise an ImportError with the install hint when onnx / onnxruntime are missing."""
    require("onnx", extra="onnx")
    require("onnxruntime", extra="onnx")


class OnnxModelInfo(dict):
    """The metadata an exported graph carries: spec, target_mean, target_std, model, precision."""

    @property
    def spec(self) -> ImageSpec:
        return ImageSpec(**self["spec"])


def read_onnx_info(model: str | os.PathLike | bytes) -> OnnxModelInfo:
    """The lidarodom metadata of an exported graph (file path or bytes)."""
    require_onnx()
    import onnx

    if not isinstance(model, bytes) and not Path(model).is_file():
        raise FileNotFoundError(f"{model}: no such ONNX file")
    try:
        proto = onnx.load_from_string(model) if isinstance(model, bytes) else onnx.load(str(model))
    except Exception as exc:
        raise ValueError(f"{'graph' if isinstance(model, bytes) else model}: not an ONNX graph ({exc})") from None
    for entry in proto.metadata_props:
        if entry.key == META_KEY:
            return OnnxModelInfo(json.loads(entry.value))
    raise ValueError(_NOT_OURS)


def session_info(session) -> OnnxModelInfo:
    """:func:`read_onnx_info` of the graph an ONNX Runtime session runs (no second parse of the file)."""
    value = session.get_modelmeta().custom_metadata_map.get(META_KEY)
    if value is None:
        raise ValueError(_NOT_OURS)
    return OnnxModelInfo(json.loads(value))

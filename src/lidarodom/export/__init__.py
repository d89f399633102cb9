"""Export a trained network: ONNX graph, int8 quantisation, runtime sessions, calibration inputs.

- :mod:`.onnx_graph`: the ONNX graph and its lidarodom metadata (spec, target normalisation);
- :mod:`.passes`: graph rewrites that keep the numbers;
- :mod:`.quantise`: static int8 QDQ quantisation;
- :mod:`.calibration`: the pairs that calibrate it;
- :mod:`.session`: ONNX Runtime sessions and output comparison.

Needs the ``onnx`` extra (``pip install 'lidarodom[onnx]'``); importing this package does not.
"""

from lidarodom.export.calibration import store_calibration_pairs, synthetic_pairs, synthetic_scan
from lidarodom.export.onnx_graph import (
    ONNX_INPUT,
    ONNX_OUTPUT,
    ExportableLRN,
    OnnxModelInfo,
    export_onnx,
    export_ready,
    read_onnx_info,
    require_onnx,
)
from lidarodom.export.quantise import DEFAULT_FP32_GROUPS, FP32_GROUPS, fp32_node_names, quantize_int8
from lidarodom.export.session import compare_outputs, onnx_session, run_onnx

__all__ = [
    "DEFAULT_FP32_GROUPS",
    "FP32_GROUPS",
    "ONNX_INPUT",
    "ONNX_OUTPUT",
    "ExportableLRN",
    "OnnxModelInfo",
    "compare_outputs",
    "export_onnx",
    "export_ready",
    "fp32_node_names",
    "onnx_session",
    "quantize_int8",
    "read_onnx_info",
    "require_onnx",
    "run_onnx",
    "store_calibration_pairs",
    "synthetic_pairs",
    "synthetic_scan",
]

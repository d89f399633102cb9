"""Export a trained network: ONNX graph, int8 quantisation, runtime sessions, calibration inputs.

- :mod:`.onnx_graph`: the ONNX graph (needs torch);
- :mod:`.metadata`: its lidarodom metadata (spec, target normalisation), readable without torch;
- :mod:`.passes`: graph rewrites that keep the numbers;
- :mod:`.quantise`: static int8 QDQ quantisation;
- :mod:`.calibration`: the pairs that calibrate it;
- :mod:`.session`: ONNX Runtime sessions and output comparison;
- :mod:`.checkpoint_export`: the one export chain (export, check, quantise, check), and ``lidarodom export``.

Needs the ``onnx`` extra (``pip install 'lidarodom[onnx]'``); importing this package does not, and
its names are imported on first use (running a graph never imports torch).
"""

from lidarodom._lazy import lazy_exports

_EXPORTS = {
    "CalibrationError": "lidarodom.export.int8_inputs",
    "store_calibration_pairs": "lidarodom.export.int8_inputs",
    "synthetic_pairs": "lidarodom.export.int8_inputs",
    "synthetic_scan": "lidarodom.export.int8_inputs",
    "ONNX_INPUT": "lidarodom.export.metadata",
    "ONNX_OUTPUT": "lidarodom.export.metadata",
    "OnnxModelInfo": "lidarodom.export.metadata",
    "read_onnx_info": "lidarodom.export.metadata",
    "require_onnx": "lidarodom.export.metadata",
    "session_info": "lidarodom.export.metadata",
    "ExportMismatch": "lidarodom.export.checkpoint_export",
    "ExportReport": "lidarodom.export.checkpoint_export",
    "ExportedGraphs": "lidarodom.export.checkpoint_export",
    "checkpoint_graphs": "lidarodom.export.checkpoint_export",
    "export_checkpoint": "lidarodom.export.checkpoint_export",
    "export_model": "lidarodom.export.checkpoint_export",
    "ExportableLRN": "lidarodom.export.onnx_graph",
    "export_onnx": "lidarodom.export.onnx_graph",
    "export_ready": "lidarodom.export.onnx_graph",
    "DEFAULT_FP32_GROUPS": "lidarodom.export.quantise",
    "FP32_GROUPS": "lidarodom.export.quantise",
    "fp32_node_names": "lidarodom.export.quantise",
    "quantize_int8": "lidarodom.export.quantise",
    "compare_outputs": "lidarodom.export.session",
    "onnx_session": "lidarodom.export.session",
    "run_onnx": "lidarodom.export.session",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

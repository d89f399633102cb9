"""int8 fast path of an exported graph for one CPU core: static QDQ quantisation.

Static QDQ quantisation (per-channel int8 weights, uint8 activations) with ONNX
Runtime, calibrated on data images.  Two parts stay fp32 by default: the last
512 x 2 layer (free) and the tail of each LRN (two square roots, a product, a
division: ONNX Runtime has no int8 kernels for them, so in int8 each would sit
between a Dequantize and a Quantize).  The measured costs of keeping more in fp32
are in docs/realtime.md; :func:`lidarodom.export.compare_outputs` reports what the
quantisation costs in accuracy.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from lidarodom.export.onnx_graph import ONNX_INPUT, read_onnx_info, require_onnx, set_info
from lidarodom.io_utils import atomic_write_bytes

__all__ = ["DEFAULT_FP32_GROUPS", "FP32_GROUPS", "fp32_node_names", "quantize_int8"]

FP32_GROUPS = ("first_conv", "lrn", "lrn_tail", "last_fc", "fc", "correlation")
# docs/realtime.md: the LRN's roots and division in fp32 are faster than int8 with
# Quantize/Dequantize pairs between them; first_conv / lrn / fc in fp32 cost time, bought nothing
# corrnet's correlation (a Slice, a Mul and a ReduceMean per column shift) in fp32: int8 would put a
# Quantize / Dequantize pair around each of its ~75 small nodes (docs/training.md); other models have none
DEFAULT_FP32_GROUPS = ("lrn_tail", "last_fc", "correlation")


def quantize_int8(
    fp32_model: bytes,
    calibration_pairs: np.ndarray,
    path: str | os.PathLike | None = None,
    *,
    keep_fp32: tuple[str, ...] = DEFAULT_FP32_GROUPS,
) -> bytes:
    """Static int8 QDQ quantisation (per-channel weights) of an exported graph.

    ``calibration_pairs`` (N, 2, H, W) float32: realistic network inputs (data images of
    real or simulated scans; a few dozen suffice) that set the activation ranges.
    ``keep_fp32``: the groups of nodes left in fp32, any of :data:`FP32_GROUPS`:
    ``first_conv`` (it reads the image, whose log-range steps int8 would coarsen),
    ``lrn`` (all the LRN arithmetic), ``lrn_tail`` (its square roots, product and division), ``last_fc``
    (the output layers, 512 x 2 and a sigma head's: free in fp32),
    ``fc`` (every fully connected layer), ``correlation`` (each ReduceMean, the
    Mul it reduces, that Mul's Slice inputs and the Gathers and Pad that feed them: corrnet's
    correlation over column shifts).
    """
    require_onnx()
    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    pairs = np.ascontiguousarray(calibration_pairs, dtype=np.float32)
    if pairs.ndim != 4 or len(pairs) == 0:
        raise ValueError(f"calibration pairs: expected (N, 2, H, W) with N >= 1, got {pairs.shape}")

    class _Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter(pairs[i : i + 1] for i in range(len(pairs)))

        def get_next(self):
            batch = next(self._it, None)
            return None if batch is None else {ONNX_INPUT: batch}

    info = read_onnx_info(fp32_model)
    with tempfile.TemporaryDirectory(prefix="lidarodom-quant-") as tmp:
        src, pre, out = (Path(tmp) / n for n in ("fp32.onnx", "pre.onnx", "int8.onnx"))
        src.write_bytes(fp32_model)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
            excluded = fp32_node_names(onnx.load(str(pre)), keep_fp32)
            quantize_static(
                str(pre),
                str(out),
                _Reader(),
                quant_format=QuantFormat.QDQ,
                per_channel=True,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                # 7-bit weights: on an x86 CPU without VNNI (AVX2 only), ONNX Runtime's u8 x s8 kernels add
                # pairs of products in int16 (vpmaddubsw) and saturate with full-range weights (255*127*2 >
                # 32767); with 7 bits 255*64*2 fits (tests/live/test_end_to_end_truth.py caught it).
                reduce_range=True,
                nodes_to_exclude=excluded,
            )
        proto = onnx.load(str(out))
    info["precision"] = "int8"
    info["fp32_groups"] = list(keep_fp32)
    set_info(proto, info)
    data = proto.SerializeToString()
    if path is not None:
        atomic_write_bytes(path, data)
    return data


def fp32_node_names(proto: Any, groups: tuple[str, ...]) -> list[str]:
    """Names of the nodes of ``groups`` (see :func:`quantize_int8`) in an exported graph.

    An LRN's nodes are its elementwise ops plus the Conv whose weight is a folded
    LRN band: an initializer (C, C, 1, 1) holding only 0 and alpha / size.
    """
    from onnx import numpy_helper

    unknown = set(groups) - set(FP32_GROUPS)
    if unknown:
        raise ValueError(f"unknown fp32 groups {sorted(unknown)}; known: {', '.join(FP32_GROUPS)}")
    inits = {t.name: t for t in proto.graph.initializer}
    for node in proto.graph.node:  # the exporter shares equal weights through Identity nodes
        if node.op_type == "Identity" and node.input[0] in inits:
            inits[node.output[0]] = inits[node.input[0]]
    convs = [n for n in proto.graph.node if n.op_type == "Conv"]
    gemms = [n for n in proto.graph.node if n.op_type in ("Gemm", "MatMul")]
    keep = []
    if "first_conv" in groups and convs:
        keep.append(convs[0].name)
    if "lrn" in groups:
        for node in convs[1:]:
            w = inits.get(node.input[1])
            if w is not None and len(w.dims) == 4 and w.dims[0] == w.dims[1] and tuple(w.dims[2:]) == (1, 1):
                arr = numpy_helper.to_array(w)
                if (arr >= 0).all() and len(np.unique(arr)) <= 2:
                    keep.append(node.name)
        keep += [n.name for n in proto.graph.node if n.op_type in ("Mul", "Div", "Sqrt", "Pow", "Add")]
    if "lrn_tail" in groups and "lrn" not in groups:
        keep += _lrn_tail_nodes(proto)
    if "correlation" in groups:
        keep += _correlation_nodes(proto)
    if "fc" in groups:
        keep += [n.name for n in gemms]
    elif "last_fc" in groups and gemms:
        keep += _output_layer_nodes(gemms, inits)
    return keep


def _output_layer_nodes(gemms: list, inits: dict) -> list[str]:
    """The fully connected layers that give the outputs: a weight with at most 4 rows or columns
    (the estimates' layer, and a sigma head's), else the graph's last one."""
    outputs = [n.name for n in gemms if n.input[1] in inits and min(inits[n.input[1]].dims) <= 4]
    return outputs or [gemms[-1].name]


def _correlation_nodes(proto: Any) -> list[str]:
    """corrnet's correlation: each ReduceMean fed by a Mul, that Mul, its Slice inputs, and the means' Concat."""
    producers = {out: node for node in proto.graph.node for out in node.output}
    keep = []
    for node in proto.graph.node:
        mul = producers.get(node.input[0]) if node.op_type == "ReduceMean" and node.input else None
        if mul is None or mul.op_type != "Mul":
            continue
        keep += [node.name, mul.name]
        keep += [producers[i].name for i in mul.input if i in producers and producers[i].op_type == "Slice"]
    # the Concat of the shifts' means (and the range image): quantised, it would put a Quantize /
    # Dequantize pair on each of its inputs
    means = {n.output[0] for n in proto.graph.node if n.name in keep and n.op_type == "ReduceMean"}
    keep += [n.name for n in proto.graph.node if n.op_type == "Concat" and len(means.intersection(n.input)) > 1]
    return keep + _correlation_feeds(keep, producers)


def _correlation_feeds(keep: list[str], producers: dict) -> list[str]:
    """The Gathers (features at t, at t-1) and the Pad that feed the correlation's Muls and Slices.

    Quantised, each would end in a Quantize / Dequantize pair that ONNX Runtime copies once per
    consumer: a dequantisation of the features at t per shift, and one per Slice, which cost a
    large share of the network's time (BENCHMARKS.md, "The bundled model"). In fp32 the
    features are dequantised once, before the Gathers.
    """
    nodes = {node.name: node for node in producers.values()}
    feeds: list[str] = []
    for name in keep:
        node = nodes.get(name)
        if node is None or node.op_type not in ("Mul", "Slice"):
            continue
        for tensor in node.input:
            feed = producers.get(tensor)
            if feed is None or feed.op_type not in ("Gather", "Pad"):
                continue
            feeds.append(feed.name)
            feeds += [producers[i].name for i in feed.input if i in producers and producers[i].op_type == "Gather"]
    return sorted(set(feeds) - set(keep))


def _lrn_tail_nodes(proto: Any) -> list[str]:
    """The square roots, their product and the division of each LRN (``x / (sqrt(u) * sqrt(sqrt(u)))``)."""
    producers = {out: node for node in proto.graph.node for out in node.output}
    sqrt = [n for n in proto.graph.node if n.op_type == "Sqrt"]
    products = [
        n
        for n in proto.graph.node
        if n.op_type == "Mul" and all(producers.get(i) is not None and producers[i].op_type == "Sqrt" for i in n.input)
    ]
    product_outputs = {n.output[0] for n in products}
    divisions = [n for n in proto.graph.node if n.op_type == "Div" and n.input[1] in product_outputs]
    return [n.name for n in sqrt + products + divisions]

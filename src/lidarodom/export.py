"""ONNX export of a trained network, and its int8 fast path for one CPU core.

``export_onnx`` writes the network as an ONNX graph whose outputs equal PyTorch's
within 1e-4 relative.  The graph carries the ImageSpec and the target
normalisation in its metadata, so an ``.onnx`` file alone rebuilds a streaming
predictor (:meth:`lidarodom.infer.Predictor.from_onnx`).

Two changes make the graph fast without changing its numbers (beyond fp32
rounding): local response normalisation is written as ``x / (sqrt(u) * sqrt(sqrt(u)))``
for the paper's beta 0.75 instead of ``pow(u, -0.75)`` (ONNX Runtime's scalar Pow
cost 1.4 ms of 6 ms), and its constants ``alpha / size`` and ``k`` are folded into
the banded 1x1 convolution that sums the channel window.

``quantize_int8`` makes the fast path: static QDQ quantisation (per-channel int8
weights, uint8 activations) with ONNX Runtime, calibrated on data images.  Two
parts stay fp32 by default: the last 512 x 2 layer (free) and the tail of each LRN
(two square roots, a product, a division: ONNX Runtime has no int8 kernels for
them, so in int8 each would sit between a Dequantize and a Quantize; in fp32 the
chain runs 0.15 ms faster).  Keeping the first convolution, the whole LRN or the
fully connected layers in fp32 as well (``keep_fp32``) costs 0.1-1.5 ms and, on a
simulated test drive, changed nothing that mattered (docs/realtime.md).
:func:`compare_outputs` reports what the quantisation costs.

Needs the ``onnx`` extra (``pip install 'lidarodom[onnx]'``).
"""

from __future__ import annotations

import copy
import io
import json
import logging
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lidarodom.image import ImageSpec, make_image, make_pair
from lidarodom.onnx_passes import fold_even_pads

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

log = logging.getLogger(__name__)

ONNX_INPUT = "pair"  # (B, 2, H, W) float32, channel 0 = t
ONNX_OUTPUT = "motion"  # (B, 2) standardised (speed, yaw rate)
OPSET = 17
FP32_GROUPS = ("first_conv", "lrn", "lrn_tail", "last_fc", "fc")
# measured (docs/realtime.md): the LRN's roots and division in fp32 are faster than int8 with
# Quantize/Dequantize pairs between them; first_conv / lrn / fc in fp32 cost time, bought nothing
DEFAULT_FP32_GROUPS = ("lrn_tail", "last_fc")
_META_KEY = "lidarodom"


def require_onnx() -> None:
    """Raise ImportError with the install hint when the ``onnx`` extra is missing."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"ONNX export and inference need the 'onnx' extra: pip install 'lidarodom[onnx]' "
                          f"({exc})") from None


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


class OnnxModelInfo(dict):
    """The metadata an exported graph carries: spec, target_mean, target_std, model, precision."""

    @property
    def spec(self) -> ImageSpec:
        return ImageSpec(**self["spec"])


def export_onnx(model: nn.Module, path: str | os.PathLike | None, *, spec: ImageSpec, target_mean, target_std,
                model_name: str = "", model_kwargs: dict | None = None) -> bytes:
    """Export ``model`` to ONNX (dynamic batch); write it to ``path`` if given; return the bytes."""
    require_onnx()
    import onnx

    net = export_ready(model)
    example = torch.zeros((1, 2, *spec.shape), dtype=torch.float32)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of torch.export, which needs
        # onnxscript; it is still the one that works without extra packages.
        warnings.simplefilter("ignore")
        torch.onnx.export(net, (example,), buffer, input_names=[ONNX_INPUT], output_names=[ONNX_OUTPUT],
                          dynamic_axes={ONNX_INPUT: {0: "batch"}, ONNX_OUTPUT: {0: "batch"}},
                          opset_version=OPSET, dynamo=False, do_constant_folding=True)
    proto = onnx.load_from_string(buffer.getvalue())
    fold_even_pads(proto, net)
    onnx.checker.check_model(proto)
    info = {"spec": spec.model_dump(mode="json"), "target_mean": [float(v) for v in target_mean],
            "target_std": [float(v) for v in target_std], "model": model_name,
            "model_kwargs": model_kwargs or {}, "precision": "fp32"}
    _set_info(proto, info)
    data = proto.SerializeToString()
    if path is not None:
        _write_atomic(Path(path), data)
    return data


def _set_info(proto: Any, info: dict) -> None:
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = _META_KEY, json.dumps(info)


def read_onnx_info(model: str | os.PathLike | bytes) -> OnnxModelInfo:
    """The lidarodom metadata of an exported graph (file path or bytes)."""
    require_onnx()
    import onnx

    if not isinstance(model, bytes) and not Path(model).is_file():
        raise FileNotFoundError(f"{model}: no such ONNX file")
    try:
        proto = onnx.load_from_string(model) if isinstance(model, bytes) else onnx.load(str(model))
    except Exception as exc:  # noqa: BLE001 - protobuf raises its own DecodeError
        raise ValueError(f"{'graph' if isinstance(model, bytes) else model}: not an ONNX graph ({exc})") from None
    for entry in proto.metadata_props:
        if entry.key == _META_KEY:
            return OnnxModelInfo(json.loads(entry.value))
    raise ValueError("this ONNX graph was not exported by lidarodom (no spec / normalisation metadata)")


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def quantize_int8(fp32_model: bytes, calibration_pairs: np.ndarray, path: str | os.PathLike | None = None, *,
                  keep_fp32: tuple[str, ...] = DEFAULT_FP32_GROUPS) -> bytes:
    """Static int8 QDQ quantisation (per-channel weights) of an exported graph.

    ``calibration_pairs`` (N, 2, H, W) float32: realistic network inputs (data images of
    real or simulated scans; a few dozen suffice) that set the activation ranges.
    ``keep_fp32``: the groups of nodes left in fp32, any of :data:`FP32_GROUPS`:
    ``first_conv`` (it reads the image, whose log-range steps int8 would coarsen),
    ``lrn`` (all the LRN arithmetic), ``lrn_tail`` (its square roots, product and division), ``last_fc``
    (512 x 2: free in fp32), ``fc`` (every fully connected layer).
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
            self._it = iter(pairs[i:i + 1] for i in range(len(pairs)))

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
            quantize_static(str(pre), str(out), _Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                            nodes_to_exclude=excluded)
        proto = onnx.load(str(out))
    info["precision"] = "int8"
    info["fp32_groups"] = list(keep_fp32)
    _set_info(proto, info)
    data = proto.SerializeToString()
    if path is not None:
        _write_atomic(Path(path), data)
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
    if "fc" in groups:
        keep += [n.name for n in gemms]
    elif "last_fc" in groups and gemms:
        keep.append(gemms[-1].name)
    return keep


def _lrn_tail_nodes(proto: Any) -> list[str]:
    """The square roots, their product and the division of each LRN (``x / (sqrt(u) * sqrt(sqrt(u)))``)."""
    producers = {out: node for node in proto.graph.node for out in node.output}
    sqrt = [n for n in proto.graph.node if n.op_type == "Sqrt"]
    products = [n for n in proto.graph.node if n.op_type == "Mul"
                and all(producers.get(i) is not None and producers[i].op_type == "Sqrt" for i in n.input)]
    product_outputs = {n.output[0] for n in products}
    divisions = [n for n in proto.graph.node if n.op_type == "Div" and n.input[1] in product_outputs]
    return [n.name for n in sqrt + products + divisions]


def onnx_session(model: str | os.PathLike | bytes, *, threads: int = 1):
    """An ONNX Runtime CPU session; ``threads`` intra-op threads (1 for predictable latency)."""
    require_onnx()
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = max(1, int(threads))
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.log_severity_level = 3  # warnings about unused initializers are noise here
    source = model if isinstance(model, bytes) else str(model)
    return ort.InferenceSession(source, options, providers=["CPUExecutionProvider"])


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
    rms = np.sqrt((diff ** 2).mean(axis=0))
    scale = np.asarray(label_scale, float)
    return {"rms": rms.tolist(), "rel_rms": (rms / scale).tolist(),
            "max_abs": np.abs(diff).max(axis=0).tolist(),
            "max_rel": float(np.abs(diff).max() / max(np.abs(ref).max(), 1e-12))}


def synthetic_scan(rng: np.random.Generator, *, shift_m: float = 0.0, yaw_rad: float = 0.0,
                   n_azimuth: int = 1800) -> np.ndarray:
    """A VLP-16-like scan (N, 3) of a street: ground, building walls left and right with recesses, parked cars.

    Only for calibration and tests when no recorded scans are at hand: the ranges and
    the image's structure are realistic, the scene is not.  ``shift_m``/``yaw_rad``
    move the sensor forward/turn it, so consecutive scans form a plausible pair.
    """
    elev = np.radians(np.arange(-15.0, 16.0, 2.0))
    az = np.radians(np.arange(n_azimuth) * 360.0 / n_azimuth + rng.uniform(0, 360.0 / n_azimuth))
    seed = int(rng.integers(1 << 30))
    r = _street_ranges(_directions(az + yaw_rad, elev), np.random.default_rng(seed), shift_m)  # world rays
    r *= 1.0 + rng.normal(0, 0.002, r.shape)
    return (_directions(az, elev) * r[:, None]).astype(np.float32)  # sensor frame


def _directions(az: np.ndarray, elev: np.ndarray) -> np.ndarray:
    a, e = np.meshgrid(az, elev, indexing="ij")
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)


def _street_ranges(d: np.ndarray, rng: np.random.Generator, shift_m: float) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        ground = np.where(d[:, 2] < -1e-3, -1.8 / d[:, 2], np.inf)
        r = ground
        for side in (1.0, -1.0):
            wall = rng.uniform(6.0, 12.0)
            along = np.where(side * d[:, 1] > 1e-3, wall / (side * d[:, 1]), np.inf)
            x_hit = along * d[:, 0] + shift_m
            recess = (np.floor(x_hit / rng.uniform(4.0, 9.0)) % 3 == 0) * rng.uniform(1.0, 3.0)
            r = np.minimum(r, along * (wall + recess) / wall)
            car_dist = wall * rng.uniform(0.3, 0.5)
            car = np.where(side * d[:, 1] > 1e-3, car_dist / (side * d[:, 1]), np.inf)
            hit_car = (np.abs(car * d[:, 2] + 1.0) < 0.75) & (np.sin((car * d[:, 0] + shift_m) * 0.6) > 0.2)
            r = np.minimum(r, np.where(hit_car, car, np.inf))
    return np.where(np.isfinite(r), np.minimum(r, 120.0), 0.0)


def synthetic_pairs(spec: ImageSpec, n: int, *, seed: int = 0) -> np.ndarray:
    """``n`` network inputs (n, 2, H, W) from pairs of :func:`synthetic_scan` 0.1 s apart at 0-15 m/s."""
    rng = np.random.default_rng(seed)
    out = np.empty((n, 2, *spec.shape), np.float32)
    for i in range(n):
        scene_seed = int(rng.integers(1 << 30))
        speed, yaw_rate = rng.uniform(0, 15.0), rng.normal(0, 0.2)
        prev = synthetic_scan(np.random.default_rng(scene_seed))
        cur = synthetic_scan(np.random.default_rng(scene_seed), shift_m=speed * 0.1, yaw_rad=yaw_rate * 0.1)
        out[i] = make_pair(make_image(cur, spec=spec), make_image(prev, spec=spec))
    return out


def store_calibration_pairs(store: str | os.PathLike, spec: ImageSpec, n: int = 64) -> np.ndarray:
    """``n`` pairs (n, 2, H, W) spread evenly over a dataset store (its spec must be ``spec``)."""
    from lidarodom.dataset import PairDataset

    dataset = PairDataset(store, spec=spec)
    if len(dataset) == 0:
        raise ValueError(f"{store}: no pairs to calibrate on")
    indices = np.unique(np.linspace(0, len(dataset) - 1, min(n, len(dataset))).astype(int))
    x, _ = dataset.get_batch(indices)
    return np.asarray(x, np.float32)

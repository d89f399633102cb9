"""ONNX export (equal to PyTorch within 1e-4 relative), the int8 fast path, and `lidarodom export`."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime", reason="the export tests need the 'onnx' extra")

from lidarodom.export import (
    ExportableLRN,
    compare_outputs,
    export_onnx,
    export_ready,
    onnx_session,
    quantize_int8,
    read_onnx_info,
    require_onnx,
    run_onnx,
    synthetic_pairs,
)
from lidarodom.image import PAPER_SPEC
from lidarodom.models import LocalResponseNorm, create_model

MEAN, STD = [8.0, 0.0], [4.0, 0.2]


@pytest.fixture(scope="module")
def pairs():
    return synthetic_pairs(PAPER_SPEC, 12, seed=3)


@pytest.fixture(scope="module")
def paper():
    torch.manual_seed(1)
    return create_model("paper").eval()


@pytest.mark.parametrize("beta", [0.75, 0.5])
def test_exportable_lrn_equals_the_training_lrn(beta):
    x = torch.rand(2, 32, 4, 9, generator=torch.Generator().manual_seed(0)) * 30
    ref = LocalResponseNorm(size=5, alpha=1e-2, beta=beta, k=2.0)(x)
    np.testing.assert_allclose(ExportableLRN(5, 1e-2, beta, 2.0, 32)(x), ref, rtol=2e-6)
    np.testing.assert_allclose(ref, torch.nn.LocalResponseNorm(5, 1e-2, beta, 2.0)(x), rtol=2e-6)


def test_export_ready_copy_keeps_outputs_and_leaves_the_model_alone(paper, pairs):
    ready = export_ready(paper)
    assert not any(isinstance(m, LocalResponseNorm) for m in ready.modules())
    assert any(isinstance(m, LocalResponseNorm) for m in paper.modules())
    x = torch.from_numpy(pairs)
    with torch.inference_mode():
        np.testing.assert_allclose(ready(x), paper(x), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("name", ["paper", "odonet"])
@pytest.mark.slow
def test_onnx_runtime_equals_pytorch_within_1e4_relative(name, pairs, tmp_path):
    torch.manual_seed(2)
    model = create_model(name).eval()
    graph = export_onnx(model, tmp_path / "m.onnx", spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, model_name=name)
    assert (tmp_path / "m.onnx").read_bytes() == graph
    with torch.inference_mode():
        ref = model(torch.from_numpy(pairs)).numpy()
    session = onnx_session(graph)
    for batch in (pairs[:1], pairs[:5], pairs):  # the batch axis is dynamic
        got = run_onnx(session, batch)
        scale = np.abs(ref[: len(batch)]).max()
        assert np.abs(got - ref[: len(batch)]).max() <= 1e-4 * scale


def test_the_graph_carries_spec_and_normalisation(paper, tmp_path):
    export_onnx(paper, tmp_path / "m.onnx", spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, model_name="paper")
    info = read_onnx_info(tmp_path / "m.onnx")
    assert info.spec == PAPER_SPEC and info["target_mean"] == MEAN and info["target_std"] == STD
    assert info["model"] == "paper" and info["precision"] == "fp32"


@pytest.mark.slow
def test_int8_graph_is_quantised_and_close_to_fp32(paper, pairs, tmp_path):
    graph = export_onnx(paper, None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    q = quantize_int8(graph, pairs[:8], tmp_path / "q.onnx")
    import onnx

    ops = {n.op_type for n in onnx.load(str(tmp_path / "q.onnx")).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    assert read_onnx_info(q)["precision"] == "int8"
    fp32 = run_onnx(onnx_session(graph), pairs) * STD + MEAN
    int8 = run_onnx(onnx_session(q), pairs) * STD + MEAN
    report = compare_outputs(fp32, int8, label_scale=np.array(STD))
    assert max(report["rel_rms"]) < 0.02


def test_quantize_rejects_empty_calibration(paper):
    graph = export_onnx(paper, None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    with pytest.raises(ValueError, match="calibration"):
        quantize_int8(graph, np.zeros((0, 2, 8, 300), np.float32))


def test_missing_onnx_extra_gives_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(ImportError, match=r"lidarodom\[onnx\]"):
        require_onnx()


@pytest.mark.slow
def test_export_command_writes_both_graphs(paper, tmp_path):
    from typer.testing import CliRunner

    from lidarodom.cli import app
    from lidarodom.models import checkpoint as ckpt_mod

    ckpt = ckpt_mod.Checkpoint(
        model_name="paper",
        model_kwargs={},
        spec=PAPER_SPEC.model_dump(mode="json"),
        target_mean=MEAN,
        target_std=STD,
        model_state=paper.state_dict(),
    )
    ckpt_mod.save_checkpoint(ckpt, tmp_path / "m.pt")
    result = CliRunner().invoke(
        app,
        [
            "export",
            str(tmp_path / "m.pt"),
            "--onnx",
            str(tmp_path / "m.onnx"),
            "--int8",
            str(tmp_path / "m.int8.onnx"),
            "--n-calibration",
            "8",
        ],
        terminal_width=200,
    )
    assert result.exit_code == 0, result.output
    assert "ONNX vs PyTorch" in result.output and "int8 vs fp32" in result.output
    assert read_onnx_info(tmp_path / "m.int8.onnx")["precision"] == "int8"
    missing = CliRunner().invoke(
        app, ["export", str(tmp_path / "none.pt"), "--onnx", str(tmp_path / "x.onnx")], terminal_width=400
    )
    assert missing.exit_code != 0 and "no such checkpoint" in " ".join(missing.output.split())


def test_export_command_keeps_a_sigma_head_and_reports_it(tmp_path):
    from typer.testing import CliRunner

    from lidarodom.cli import app
    from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "sigma": True}
    model = create_model("odonet", **kwargs).eval()
    save_checkpoint(
        Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), MEAN, STD, model.state_dict()),
        tmp_path / "m.pt",
    )
    args = ["export", str(tmp_path / "m.pt"), "--onnx", str(tmp_path / "m.onnx"), "--int8", str(tmp_path / "q.onnx")]
    result = CliRunner().invoke(app, [*args, "--n-calibration", "8"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert result.output.count("sigma within") == 2  # fp32 and int8 against PyTorch
    assert run_onnx(onnx_session(tmp_path / "q.onnx"), synthetic_pairs(PAPER_SPEC, 2)).shape == (2, 4)


def test_fp32_groups_select_the_intended_nodes(paper):
    import onnx

    from lidarodom.export import fp32_node_names

    proto = onnx.load_from_string(export_onnx(paper, None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD))
    ops = {n.name: n.op_type for n in proto.graph.node}
    tail = [ops[n] for n in fp32_node_names(proto, ("lrn_tail",))]
    assert sorted(tail) == sorted(["Sqrt"] * 8 + ["Mul"] * 4 + ["Div"] * 4)  # four LRNs
    lrn = [ops[n] for n in fp32_node_names(proto, ("lrn",))]
    assert lrn.count("Conv") == 4 and lrn.count("Sqrt") == 8  # the banded window sums and the tails
    assert [ops[n] for n in fp32_node_names(proto, ("first_conv", "last_fc"))] == ["Conv", "Gemm"]
    with pytest.raises(ValueError, match="unknown fp32 groups"):
        fp32_node_names(proto, ("everything",))


def test_last_fc_keeps_every_output_layer_in_fp32():
    import onnx

    from lidarodom.export import fp32_node_names

    torch.manual_seed(0)
    model = create_model("odonet", input_shape=[2, 8, 300], width=8, fc=16, sigma=True).eval()
    proto = onnx.load_from_string(export_onnx(model, None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD))
    inits = {t.name: tuple(t.dims) for t in proto.graph.initializer}
    kept = {n.name for n in proto.graph.node if n.name in fp32_node_names(proto, ("last_fc",))}
    gemms = [n for n in proto.graph.node if n.op_type in ("Gemm", "MatMul")]
    assert len(gemms) == 4  # FC, the estimates; the sigma head's two
    outputs = {n.name for n in gemms if min(inits[n.input[1]]) == 2}
    assert kept == outputs and len(outputs) == 2  # the estimates' layer and the sigma head's last


def _dequantize_nodes_at_run_time(int8: bytes, tmp_path) -> int:
    """DequantizeLinear nodes in the graph ONNX Runtime runs (after its QDQ rewrites)."""
    import onnx
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    options.optimized_model_filepath = str(tmp_path / "optimised.onnx")
    ort.InferenceSession(int8, options, providers=["CPUExecutionProvider"])
    return sum(n.op_type == "DequantizeLinear" for n in onnx.load(tmp_path / "optimised.onnx").graph.node)


@pytest.mark.slow
def test_corrnet_int8_dequantises_the_correlation_features_once(tmp_path, monkeypatch):
    """Not once per column shift: ONNX Runtime gives each consumer of a quantised tensor its own copy."""
    from lidarodom.export import quantise

    torch.manual_seed(0)
    shifts = 2 * 6 + 1
    model = create_model(
        "corrnet", input_shape=[2, 8, 300], enc_width=8, width=8, fc=16, max_shift=6, early_pool=True
    ).eval()
    graph = export_onnx(model, None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, model_name="corrnet")
    calibration = synthetic_pairs(PAPER_SPEC, 8, seed=0)
    assert _dequantize_nodes_at_run_time(quantize_int8(graph, calibration), tmp_path) < shifts
    monkeypatch.setattr(quantise, "_correlation_feeds", lambda keep, producers: [])  # as before: many copies
    assert _dequantize_nodes_at_run_time(quantize_int8(graph, calibration), tmp_path) > 2 * shifts

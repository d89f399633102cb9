"""CorrNet: shapes, size, exact mirror equivariance, ONNX (fp32 and int8) and a tiny run that learns."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from _synthetic_store import make_synthetic_store
from lidarodom.data.store import open_store
from lidarodom.image import PAPER_SPEC, get_spec
from lidarodom.inference.predictor import Predictor
from lidarodom.models import ModelError, create_model, model_summary
from lidarodom.models.checkpoint import load_checkpoint
from lidarodom.training.config import load_config
from lidarodom.training.loop import train

MEAN, STD = [8.0, 0.0], [4.0, 0.2]


def _model(**kwargs) -> torch.nn.Module:
    torch.manual_seed(4)
    model = create_model("corrnet", **kwargs)
    with torch.no_grad():  # non-trivial BatchNorm statistics, so that eval mode is not the identity
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
        model.head[-1].weight.mul_(300.0)  # outputs of order 0.1, as a trained model's, not 1e-4
    return model.eval()


@pytest.mark.parametrize("spec_name", ["paper", "vlp16_rows", "full360", "half_degree"])
def test_shape_for_every_spec(spec_name):
    shape = (2, *get_spec(spec_name).shape)
    model = create_model("corrnet", input_shape=shape, width=8, enc_width=4, max_shift=3).eval()
    assert model(torch.rand(3, *shape)).shape == (3, 2)


def test_parameter_count_and_bad_arguments():
    parameters = model_summary(create_model("corrnet"))["parameters"]
    assert 100_000 < parameters < 300_000, parameters  # ~0.16 M: 8x fewer than odonet width 16
    assert parameters < model_summary(create_model("odonet", width=16))["parameters"] / 5
    with pytest.raises(ValueError, match="even number of columns"):
        create_model("corrnet", input_shape=(2, 8, 301))
    with pytest.raises(ModelError, match="unexpected keyword"):
        create_model("corrnet", colour="red")


def _mirror_error(model: torch.nn.Module, x: torch.Tensor) -> float:
    with torch.inference_mode():
        out, mirrored = model(x), model(x.flip(-1))  # docs/conventions.md: mirror = flip both channels
    expected = out * torch.tensor([1.0, -1.0])
    return float((mirrored - expected).abs().max() / out.abs().max())


@pytest.mark.parametrize(
    "kwargs", [{}, {"flow": True}, {"pool": "mean"}, {"coarse": 6}, {"coarse": 10, "early_pool": True}]
)
def test_symmetric_model_is_mirror_equivariant(kwargs):
    x = torch.rand(5, 2, 8, 300)
    assert _mirror_error(_model(**kwargs), x) < 1e-5


def test_the_correlation_peaks_at_the_shift_between_the_scans():
    model = _model(max_shift=5)
    feature = torch.randn(1, 4, 3, 40).relu()
    moved = torch.roll(feature, shifts=2, dims=-1)  # content at t is 2 columns further than at t-1
    corr = model.correlation(moved, feature)[0, :, :, 10:30].mean(dim=(1, 2))
    assert int(corr.argmax()) - 5 == 2


def test_asymmetric_head_is_not_equivariant():
    assert _mirror_error(_model(symmetric=False), torch.rand(5, 2, 8, 300)) > 1e-3


@pytest.mark.slow
def test_onnx_export_round_trip_and_backends():
    pytest.importorskip("onnxruntime", reason="the export tests need the 'onnx' extra")
    from lidarodom.export import export_onnx, onnx_session, run_onnx, synthetic_pairs

    pairs = synthetic_pairs(PAPER_SPEC, 6, seed=2)
    for kwargs in ({}, {"flow": True}, {"coarse": 6, "early_pool": True}):
        model = _model(**kwargs)
        graph = export_onnx(model, None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, model_name="corrnet")
        with torch.inference_mode():
            ref = model(torch.from_numpy(pairs)).numpy()
        session = onnx_session(graph)
        for batch in (pairs[:1], pairs):  # dynamic batch axis
            got = run_onnx(session, batch)
            assert np.abs(got - ref[: len(batch)]).max() <= 1e-4 * np.abs(ref).max()
    model = _model()
    kwargs = {"spec": PAPER_SPEC, "target_mean": MEAN, "target_std": STD}
    reference = Predictor(model, **kwargs).predict_batch(pairs)
    onnx_pred = Predictor(model, backend="onnx", **kwargs).predict_batch(pairs)
    int8_pred = Predictor(model, backend="onnx-int8", calibration_pairs=pairs, **kwargs).predict_batch(pairs)
    np.testing.assert_allclose(onnx_pred, reference, rtol=1e-4, atol=1e-4 * np.abs(reference).max())
    assert int8_pred.shape == reference.shape and np.isfinite(int8_pred).all()
    # int8 approximates: speed within 5 % of its range here (trained accuracy: docs/training.md)
    assert np.abs(int8_pred - reference)[:, 0].max() <= 0.05 * np.abs(reference[:, 0]).max()


@pytest.mark.slow
def test_corrnet_recipe_learns_a_tiny_store(tmp_path):
    store = open_store(make_synthetic_store(tmp_path / "store", n_train=150, n_test=30))
    cfg = load_config("corrnet").with_overrides(
        **{
            "model.kwargs": {"enc_width": 8, "width": 8, "fc": 32, "max_shift": 6, "early_pool": True},
            "data.batch_size": 32,
            "optim.epochs": 4,
            "optim.lr": 3e-3,
            "run.threads": 1,
            "run.precision": "fp32",
            "run.device": "cpu",
            "run.seed": 0,
        }
    )
    result = train(store, tmp_path / "run", cfg)
    assert result.best["val_loss"] < 0.6, "well below the constant prediction's 1.0 (0.21 measured)"
    ckpt = load_checkpoint(tmp_path / "run" / "best.pt")
    assert ckpt.model_name == "corrnet" and ckpt.model_kwargs["max_shift"] == 6
    pred = Predictor.from_checkpoint(tmp_path / "run" / "best.pt").predict_batch(torch.rand(2, 2, 8, 300).numpy())
    assert pred.shape == (2, 2) and np.isfinite(pred).all()


def test_int8_keeps_the_correlation_in_fp32():
    pytest.importorskip("onnxruntime", reason="the export tests need the 'onnx' extra")
    import onnx

    from lidarodom.export import DEFAULT_FP32_GROUPS, export_onnx, fp32_node_names

    assert "correlation" in DEFAULT_FP32_GROUPS
    graph = export_onnx(_model(max_shift=4), None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    proto = onnx.load_from_string(graph)
    ops = {n.name: n.op_type for n in proto.graph.node}
    kept = [ops[n] for n in fp32_node_names(proto, ("correlation",))]
    assert sorted(set(kept)) == ["Concat", "Gather", "Mul", "Pad", "ReduceMean", "Slice"]
    assert kept.count("ReduceMean") == 9  # -4..4
    assert kept.count("Concat") == 1  # the means' (a quantised one would quantise each of its inputs)
    assert (kept.count("Gather"), kept.count("Pad")) == (2, 1)  # the features at t and t-1, the padding
    paper = onnx.load_from_string(
        export_onnx(create_model("paper").eval(), None, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    )
    assert fp32_node_names(paper, ("correlation",)) == []


def test_a_grown_coarse_correlation_starts_with_the_same_estimates_and_then_sees_far():
    from lidarodom.models.corrnet import grow_coarse

    kwargs = {"early_pool": True, "sigma": True}
    base = _model(**kwargs)
    grown, grown_kwargs = grow_coarse(base, kwargs, coarse=6, coarse_shift=12)
    assert grown_kwargs == {**kwargs, "coarse": 6, "coarse_shift": 12}
    x = torch.rand(4, 2, 8, 300)
    with torch.inference_mode():
        torch.testing.assert_close(grown.eval()(x), base(x), rtol=0, atol=0)
    joined = grown.trunk[grown.coarse_at][0].weight  # the convolution the 25 coarse channels join
    assert joined.shape[1] == base.trunk[base.coarse_at][0].weight.shape[1] + 25
    assert torch.count_nonzero(joined[:, -25:]) == 0
    with pytest.raises(ValueError, match="already has"):
        grow_coarse(grown, grown_kwargs)
    with pytest.raises(ValueError, match="coarse must"):
        create_model("corrnet", coarse=7)  # 7 does not divide a sector's 150 columns


def test_the_coarse_correlation_peaks_at_a_shift_beyond_the_fine_one():
    model = _model(coarse=6)
    feature = torch.randn(1, 4, 8, 150).relu()
    moved = torch.roll(feature, shifts=48, dims=-1)  # 48 columns: 4x the fine correlation's 12
    coarse = model._coarse_correlation(moved, feature)  # (1, 25, 4, 75): 8 coarse columns of shift
    assert int(coarse[0, :, :, 30:60].mean(dim=(1, 2)).argmax()) - 12 == 8

"""A sigma head through the Predictor: per-estimate sigmas in SI, scaled, mirror-averaged, kept by ONNX and int8."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lidarodom.export import export_onnx, quantize_int8, synthetic_pairs, synthetic_scan
from lidarodom.image import PAPER_SPEC, mirror_image
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.uncertainty import SIGMA_SCALE_KEYS
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

MEAN, STD = [8.0, 0.01], [4.0, 0.2]
KWARGS = {"width": 8, "fc": 16, "sigma": True, "input_shape": [2, 8, 300]}


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return create_model("odonet", **KWARGS).eval()


@pytest.fixture(scope="module")
def pairs():
    return synthetic_pairs(PAPER_SPEC, 16, seed=5)


def _raw(model, pairs):
    with torch.inference_mode():
        return model(torch.from_numpy(pairs)).numpy().astype(np.float64)


@pytest.mark.parametrize("name", ["paper", "odonet", "corrnet"])
def test_every_model_can_grow_a_sigma_head(name):
    torch.manual_seed(0)
    x = torch.rand(3, 2, 8, 300)
    assert create_model(name).eval()(x).shape == (3, 2)
    assert create_model(name, sigma=True).eval()(x).shape == (3, 4)


def test_corrnet_sigmas_are_mirror_invariant():
    torch.manual_seed(0)
    net = create_model("corrnet", sigma=True).eval()
    x = synthetic_pairs(PAPER_SPEC, 4, seed=1)
    with torch.inference_mode():
        a, b = net(torch.from_numpy(x)).numpy(), net(torch.from_numpy(np.ascontiguousarray(mirror_image(x)))).numpy()
    np.testing.assert_allclose(b, a * [1, -1, 1, 1], atol=1e-5)


def test_sigmas_are_the_heads_in_si_times_the_scale(model, pairs):
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, sigma_scale=(2.0, 0.5), honest_sigma=False)
    est, sigma = p.predict_batch(pairs, return_sigma=True)
    raw = _raw(model, pairs)
    np.testing.assert_allclose(est, np.maximum(raw[:, :2] * STD + MEAN, [0, -np.inf]), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(sigma, np.exp(raw[:, 2:]) * STD * [2.0, 0.5], rtol=1e-5)
    assert np.array_equal(p.predict_batch(pairs), est)  # the plain call: estimates only


def test_streaming_estimates_carry_their_sigma(model):
    p = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    scans = [synthetic_scan(np.random.default_rng(3), shift_m=0.8 * k) for k in range(3)]
    estimates = [e for e in p.predict_scans(scans, [0.0, 0.1, 0.2]) if e is not None]
    assert len(estimates) == 2 and all(e.speed_sigma > 0 and e.yaw_rate_sigma > 0 for e in estimates)


def test_mirror_averaging_averages_the_sigmas(model, pairs):
    plain = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, honest_sigma=False)
    mirrored = Predictor(model, spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, mirror=True, honest_sigma=False)
    _, s = plain.predict_batch(pairs, return_sigma=True)
    _, s_m = plain.predict_batch(np.ascontiguousarray(mirror_image(pairs)), return_sigma=True)
    _, got = mirrored.predict_batch(pairs, return_sigma=True)
    np.testing.assert_allclose(got, 0.5 * (s + s_m), rtol=1e-6)


def test_a_model_without_the_head_gives_no_sigma(pairs):
    torch.manual_seed(0)
    p = Predictor(create_model("odonet", width=8, fc=16).eval(), spec=PAPER_SPEC, target_mean=MEAN, target_std=STD)
    est, sigma = p.predict_batch(pairs, return_sigma=True)
    assert sigma is None and est.shape == (16, 2)


def test_the_checkpoint_scale_reaches_torch_onnx_and_int8(model, pairs, tmp_path):
    metrics = {"val_rms_speed_kmh": 3.0, "val_rms_yaw_degs": 2.0, SIGMA_SCALE_KEYS[0]: 1.5, SIGMA_SCALE_KEYS[1]: 3.0}
    ckpt = Checkpoint("odonet", KWARGS, PAPER_SPEC.model_dump(mode="json"), MEAN, STD, model.state_dict())
    ckpt.metrics = metrics
    path = save_checkpoint(ckpt, tmp_path / "m.pt")
    torch_pred = Predictor.from_checkpoint(path)
    torch_pred.honest_sigma = False  # the head's own sigmas: what the scale multiplies
    est, sigma = torch_pred.predict_batch(pairs, return_sigma=True)
    np.testing.assert_allclose(sigma, np.exp(_raw(model, pairs)[:, 2:]) * STD * [1.5, 3.0], rtol=1e-5)
    graph = export_onnx(model, tmp_path / "m.onnx", spec=PAPER_SPEC, target_mean=MEAN, target_std=STD, metrics=metrics)
    onnx_pred = Predictor.from_onnx(tmp_path / "m.onnx")
    onnx_pred.honest_sigma = False
    onnx_est, onnx_sigma = onnx_pred.predict_batch(pairs, return_sigma=True)
    np.testing.assert_allclose(onnx_est, est, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(onnx_sigma, sigma, rtol=1e-4)
    quantize_int8(graph, pairs, tmp_path / "q.onnx")
    int8_pred = Predictor.from_onnx(tmp_path / "q.onnx")
    int8_pred.honest_sigma = False
    _, int8_sigma = int8_pred.predict_batch(pairs, return_sigma=True)
    assert int8_sigma is not None
    assert np.abs(np.log(int8_sigma / sigma)).max() < 0.1  # int8 keeps the head: sigmas within 10 %

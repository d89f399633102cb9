"""Checkpoints: weights-only loading, atomic writes, and a checkpoint alone rebuilding the predictor."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from _synthetic_store import make_synthetic_store
from lidarodom.data.dataset import PairDataset, SpecMismatchError
from lidarodom.image import ImageSpec, get_spec
from lidarodom.inference.predictor import Predictor
from lidarodom.models import create_model
from lidarodom.models.checkpoint import (
    Checkpoint,
    CheckpointError,
    average_checkpoints,
    build_model,
    load_checkpoint,
    save_checkpoint,
)

KWARGS = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}


def _checkpoint(spec: ImageSpec = ImageSpec()) -> Checkpoint:
    torch.manual_seed(0)
    model = create_model("odonet", **KWARGS)
    return Checkpoint(
        "odonet",
        KWARGS,
        spec.model_dump(mode="json"),
        [5.0, 0.01],
        [2.0, 0.2],
        model.state_dict(),
        epoch=3,
        step=30,
        rng_state={"torch": torch.get_rng_state()},
        metrics={"val_rms_speed_kmh": 1.5},
    )


def test_round_trip_rebuilds_the_same_network(tmp_path):
    ckpt = _checkpoint()
    path = save_checkpoint(ckpt, tmp_path / "a.pt")
    assert not list(tmp_path.glob(".a.pt*")), "the temporary file is renamed away"
    loaded = load_checkpoint(path)
    assert loaded.model_name == "odonet" and loaded.epoch == 3 and loaded.metrics["val_rms_speed_kmh"] == 1.5
    assert loaded.image_spec == ImageSpec()
    x = torch.rand(4, 2, 8, 300)
    a = build_model(ckpt)(x)
    b = build_model(loaded)(x)
    assert torch.equal(a, b)


@pytest.mark.parametrize("sigma_features", ["detached", "shared"])
def test_both_kinds_of_sigma_head_load_back(tmp_path, sigma_features):
    # a sigma checkpoint from before the separate head carries no sigma_features: it is the shared one
    torch.manual_seed(0)
    model = create_model("odonet", **KWARGS, sigma=True, sigma_features=sigma_features)
    saved_kwargs = {**KWARGS, "sigma": True}  # as the trainer saved them: the default left out
    spec = ImageSpec().model_dump(mode="json")
    ckpt = Checkpoint("odonet", saved_kwargs, spec, [5.0, 0.0], [2.0, 0.2], model.state_dict())
    loaded = load_checkpoint(save_checkpoint(ckpt, tmp_path / "s.pt"))
    assert loaded.model_kwargs.get("sigma_features", "detached") == sigma_features
    x = torch.rand(3, 2, 8, 300)
    out = build_model(loaded)(x)
    assert out.shape == (3, 4) and torch.equal(out, model.eval()(x))


def test_load_uses_weights_only(tmp_path):
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    path = tmp_path / "evil.pt"
    torch.save({"format": "lidarodom-checkpoint", "version": 1, "x": Evil()}, path)
    with pytest.raises(CheckpointError, match="does not load") as err:
        load_checkpoint(path)
    assert "weights_only=False" not in str(err.value) and "unsafe" not in str(err.value)
    (tmp_path / "pickle.pt").write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "pickle.pt")
    with pytest.raises(CheckpointError, match="no such"):
        load_checkpoint(tmp_path / "missing.pt")


def test_other_versions_and_files_are_refused(tmp_path):
    torch.save({"format": "something-else"}, tmp_path / "x.pt")
    with pytest.raises(CheckpointError, match="not a lidarodom checkpoint"):
        load_checkpoint(tmp_path / "x.pt")
    torch.save({"format": "lidarodom-checkpoint", "version": 99}, tmp_path / "v.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(tmp_path / "v.pt")


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_weights_that_are_not_finite_are_refused_naming_the_tensor(tmp_path, value):
    """torch checks no checksum: a file damaged inside a weight tensor loads, its NaNs would be estimates."""
    ckpt = _checkpoint()
    name = next(k for k, v in ckpt.model_state.items() if v.is_floating_point())
    ckpt.model_state[name] = ckpt.model_state[name].clone().fill_(value)
    path = save_checkpoint(ckpt, tmp_path / "bad.pt")
    n = ckpt.model_state[name].numel()
    with pytest.raises(CheckpointError, match=rf"bad.pt: weight {name} is not finite \({n} of {n} values"):
        load_checkpoint(path)


def test_predictor_from_checkpoint_denormalises_and_mirrors(tmp_path):
    path = save_checkpoint(_checkpoint(), tmp_path / "a.pt")
    pred = Predictor.from_checkpoint(path)
    x = torch.rand(3, 2, 8, 300)
    with torch.no_grad():
        raw = build_model(load_checkpoint(path))(x).numpy()
    out = pred.predict_batch(x)
    assert np.allclose(out, raw * [2.0, 0.2] + [5.0, 0.01], atol=1e-5)
    mirrored = Predictor.from_checkpoint(path, mirror=True)
    a, b = mirrored.predict_batch(x), mirrored.predict_batch(x.flip(-1))
    assert np.allclose(a[:, 0], b[:, 0], atol=1e-5) and np.allclose(a[:, 1], -b[:, 1], atol=1e-5)
    with pytest.raises(ValueError, match="do not match"):
        pred.predict_batch(torch.rand(1, 2, 16, 300))


def test_spec_mismatch_is_an_error(tmp_path):
    store = make_synthetic_store(tmp_path / "store16", spec=get_spec("vlp16_rows"), n_train=20, n_test=10)
    path = save_checkpoint(_checkpoint(), tmp_path / "a.pt")
    with pytest.raises(SpecMismatchError, match="n_rows"):
        Predictor.from_checkpoint(path).predict_dataset(PairDataset(store))


def test_averaging_checkpoints_averages_the_weights_and_nothing_else(tmp_path):
    a, b = _checkpoint(), _checkpoint()
    b.model_state = {k: v + 2.0 if v.is_floating_point() else v for k, v in b.model_state.items()}
    a.split, b.split = {"train_keys": ["k1", "k2"]}, {"train_keys": ["k2", "k3"]}
    a.config = b.config = {"model": {"name": "odonet", "init": "parent.pt"}}
    paths = [save_checkpoint(a, tmp_path / "a.pt"), save_checkpoint(b, tmp_path / "b.pt")]
    soup = average_checkpoints(paths)
    for key, tensor in a.model_state.items():
        expected = tensor + 1.0 if tensor.is_floating_point() else tensor  # the mean of w and w + 2
        torch.testing.assert_close(soup.model_state[key], expected)
    assert soup.epoch == 0 and soup.optimizer_state is None  # a model, not a training to resume
    assert soup.metrics["averaged_from"] == [str(p) for p in paths]
    assert soup.split["train_keys"] == ["k1", "k2", "k3"]  # calibrate refuses what any of them trained on
    assert soup.config["model"] == {"name": "odonet", "init": None}  # no one run it started from
    loaded = load_checkpoint(save_checkpoint(soup, tmp_path / "soup.pt"))
    assert build_model(loaded)(torch.rand(2, 2, 8, 300)).shape[0] == 2


def test_averaging_refuses_checkpoints_of_other_models_or_scales(tmp_path):
    a = save_checkpoint(_checkpoint(), tmp_path / "a.pt")
    with pytest.raises(ValueError, match="at least two"):
        average_checkpoints([a])
    other_scale = _checkpoint()
    other_scale.target_std = [3.0, 0.2]
    b = save_checkpoint(other_scale, tmp_path / "b.pt")
    with pytest.raises(CheckpointError, match=r"b\.pt: its target_std"):
        average_checkpoints([a, b])

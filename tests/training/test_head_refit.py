"""Refitting a corrnet's head on frozen trunk features: only the head moves, it learns, it is recorded."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _synthetic_store import make_synthetic_store
from lidarodom.cli import app
from lidarodom.data.dataset import PairDataset
from lidarodom.image import ImageSpec
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, build_model, load_checkpoint, save_checkpoint
from lidarodom.training.head_refit import HeadRefitConfig, pooled_features, refit_head

PAPER_SPEC = ImageSpec()
KWARGS = {"width": 8, "enc_width": 4, "max_shift": 3, "fc": 16, "sigma": True}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return make_synthetic_store(tmp_path_factory.mktemp("refit") / "store", n_train=120, n_test=40)


def _checkpoint(path, name="corrnet", kwargs=KWARGS, mean=(8.0, 0.0), std=(3.0, 0.2), store=None):
    torch.manual_seed(0)
    model = create_model(name, **kwargs)
    if store is not None:  # batch statistics of real pairs: trunk features of a trained network's scale
        _set_batch_statistics(model, store)
    ckpt = Checkpoint(
        model_name=name,
        model_kwargs=kwargs,
        spec=PAPER_SPEC.model_dump(mode="json"),
        target_mean=list(mean),
        target_std=list(std),
        model_state=model.state_dict(),
        metrics={"val_rms_speed_kmh": 9.0, "val_sigma_scale_speed": 0.5},
        config={"optim": {"loss": "mse", "target_weights": [0.75, 1.25]}, "model": {"init": "x.pt"}},
        split={"train_keys": ["k-earlier"]},
    )
    return save_checkpoint(ckpt, path)


def _set_batch_statistics(model, store) -> None:
    norms = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    for norm in norms:
        norm.reset_running_stats()
        norm.momentum = None  # the plain average over the batches below
    x, _ = PairDataset(store, roles=["train"], mirror=False).get_batch(np.arange(100))
    model.train()
    with torch.no_grad():
        model(x)
    for norm in norms:
        norm.momentum = 0.1


def test_the_head_splits_out_of_the_forward_pass_exactly():
    torch.manual_seed(0)
    model = create_model("corrnet", **KWARGS).eval()
    x = torch.rand(3, 2, 8, 300)
    with torch.no_grad():
        np.testing.assert_array_equal(model.head_forward(*model.pooled_features(x)).numpy(), model(x).numpy())


def _point_rms(path, dataset) -> np.ndarray:
    ckpt = load_checkpoint(path)
    x, y = dataset.get_batch(np.arange(len(dataset)))
    with torch.no_grad():
        out = build_model(ckpt).eval()(x)[:, :2].numpy() * ckpt.target_std + ckpt.target_mean
    return np.sqrt(np.mean((out - np.asarray(y)) ** 2, axis=0))


@pytest.mark.slow
def test_only_the_head_moves_the_estimates_improve_and_the_refit_is_recorded(store, tmp_path):
    trained = PairDataset(store, roles=["train"], mirror=False)
    labels = np.asarray(trained.labels)
    source = _checkpoint(tmp_path / "model.pt", mean=labels.mean(0).tolist(), std=labels.std(0).tolist(), store=store)
    losses = []
    config = HeadRefitConfig(epochs=30, lr=3e-3, batch_size=16, roles=["train"])
    result = refit_head(source, [store], tmp_path / "refit.pt", config=config, on_epoch=lambda e, l: losses.append(l))
    assert len(losses) == 30 and result.last_epoch_loss < result.first_epoch_loss
    assert (_point_rms(tmp_path / "refit.pt", trained) < 0.8 * _point_rms(source, trained)).all()
    before, after = load_checkpoint(source), load_checkpoint(tmp_path / "refit.pt")
    for key, tensor in before.model_state.items():
        moved = not torch.equal(tensor, after.model_state[key])
        assert moved == key.startswith(("head.", "sigma_head.")) or not tensor.is_floating_point(), key
    assert after.metrics["head_refit"]["pairs"] == result.pairs == 119  # one training sequence of 120 scans
    assert "val_rms_speed_kmh" not in after.metrics and "val_sigma_scale_speed" not in after.metrics
    keys = {store_seq.key for store_seq in trained.store.sequences if store_seq.role == "train"}
    assert set(after.split["train_keys"]) == {"k-earlier"} | keys  # calibrate refuses them
    assert after.config["model"]["init"] is None and after.optimizer_state is None


def test_the_same_seed_gives_the_same_head_and_features_are_those_of_eval_mode(store, tmp_path):
    source = _checkpoint(tmp_path / "model.pt")
    config = HeadRefitConfig(epochs=2, roles=["train"])
    for name in ("a.pt", "b.pt"):
        refit_head(source, [store], tmp_path / name, config=config)
    a, b = load_checkpoint(tmp_path / "a.pt"), load_checkpoint(tmp_path / "b.pt")
    assert all(torch.equal(a.model_state[k], b.model_state[k]) for k in a.model_state)
    model = build_model(load_checkpoint(source))
    model.train()  # pooled_features switches to eval itself: batch statistics never enter
    dataset = PairDataset(store, roles=["test"], mirror=False)
    cached = pooled_features(model, dataset)
    x, _ = dataset.get_batch(np.arange(len(dataset)))
    with torch.no_grad():
        np.testing.assert_allclose(cached[:, 0].numpy(), model.eval().pooled_features(x)[0].numpy(), atol=1e-6)


def test_a_network_without_a_separable_head_and_an_empty_store_are_refused(store, tmp_path):
    odonet = _checkpoint(tmp_path / "odonet.pt", "odonet", {"width": 8, "fc": 16, "sigma": True})
    with pytest.raises(ValueError, match="odonet cannot be refitted head only"):
        refit_head(odonet, [store], tmp_path / "x.pt")
    with pytest.raises(ValueError, match="no pair to refit the head on"):
        refit_head(_checkpoint(tmp_path / "c.pt"), [store], tmp_path / "y.pt", config=HeadRefitConfig(roles=["val"]))
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "y.pt").exists()


def test_cli_refits_and_names_what_is_wrong(store, tmp_path):
    source = _checkpoint(tmp_path / "model.pt")
    out = tmp_path / "refit.pt"
    result = CliRunner().invoke(app, ["refit-head", str(source), str(store), "--out", str(out), "--epochs", "2"])
    assert result.exit_code == 0, result.output
    assert "head refitted on" in result.output and load_checkpoint(out).metrics["head_refit"]["epochs"] == 2
    again = CliRunner().invoke(app, ["refit-head", str(source), str(store), "--out", str(out)])
    assert again.exit_code != 0 and "exists" in again.output  # never over a file without --force
    odonet = _checkpoint(tmp_path / "odonet.pt", "odonet", {"width": 8, "fc": 16, "sigma": True})
    refused = CliRunner().invoke(app, ["refit-head", str(odonet), str(store), "--out", str(tmp_path / "o.pt")])
    assert refused.exit_code != 0 and "corrnet" in refused.output


def test_a_diverged_refit_and_a_head_without_sigmas_write_nothing(store, tmp_path):
    source = _checkpoint(tmp_path / "model.pt")
    with pytest.raises(ValueError, match="diverged"):
        refit_head(
            source, [store], tmp_path / "x.pt", config=HeadRefitConfig(epochs=5, lr=1e12, batch_size=8, roles=["train"])
        )
    plain = _checkpoint(tmp_path / "plain.pt", kwargs={**KWARGS, "sigma": False})
    with pytest.raises(ValueError, match="needs a corrnet with a sigma head"):
        refit_head(plain, [store], tmp_path / "y.pt")
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "y.pt").exists()


def test_the_refit_names_its_source_by_hash_and_adds_the_stores_sensors(store, tmp_path):
    import hashlib
    from dataclasses import replace

    source = save_checkpoint(
        replace(load_checkpoint(_checkpoint(tmp_path / "m.pt")), sensors=["vlp16"]), tmp_path / "v.pt"
    )
    refit_head(source, [store], tmp_path / "refit.pt", config=HeadRefitConfig(epochs=1))
    after = load_checkpoint(tmp_path / "refit.pt")
    assert after.metrics["head_refit"]["source_sha256"] == hashlib.sha256(source.read_bytes()).hexdigest()
    assert "vlp16" in after.sensors  # the trunk's sensors stay (the synthetic store names none)

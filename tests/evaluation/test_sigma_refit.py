"""`lidarodom calibrate`: the sigma factors refitted on held-out data; estimates untouched; training data refused."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _synthetic_store import make_synthetic_store
from lidarodom.cli import app
from lidarodom.data.dataset import PairDataset
from lidarodom.data.merge import merge_stores
from lidarodom.data.store import open_store
from lidarodom.evaluation.sigma_refit import RecalibrateError, recalibrate_sigma
from lidarodom.image import ImageSpec
from lidarodom.inference.predictor import Predictor
from lidarodom.inference.uncertainty import SIGMA_SCALE_KEYS, fit_sigma_scale
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from lidarodom.training.config import TrainConfig
from lidarodom.training.loop import train

KWARGS = {"width": 8, "fc": 16, "input_shape": [2, 8, 300]}
SMALL = {"width": 8, "fc": 32, "dropout": 0.1}


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return open_store(make_synthetic_store(tmp_path_factory.mktemp("cal") / "store", n_train=60, n_test=120))


@pytest.fixture(scope="module")
def trained(store, tmp_path_factory):
    """A small network with a sigma head trained on the store's training role (fp32, one thread)."""
    cfg = TrainConfig().with_overrides(
        **{
            "model.kwargs": {**SMALL, "sigma": True},
            "data.batch_size": 32,
            "optim.epochs": 3,
            "optim.lr": 3e-3,
            "run.precision": "fp32",
            "run.threads": 1,
            "data.rotation_columns": 0,  # the plain loop: augmentations need more than this tiny budget
            "data.stop_prob": 0.0,
            "data.scale_prob": 0.0,
        }
    )
    run = tmp_path_factory.mktemp("cal_run") / "run"
    train(store, run, cfg)
    return run / "best.pt"


def _checkpoint(tmp_path, *, sigma: bool = True):
    """An untrained network."""
    torch.manual_seed(0)
    model = create_model("odonet", **KWARGS, sigma=sigma)
    ckpt = Checkpoint(
        "odonet",
        {**KWARGS, "sigma": sigma},
        ImageSpec().model_dump(mode="json"),
        [7.0, 0.0],
        [3.0, 0.2],
        model.state_dict(),
        metrics={"val_rms_speed_kmh": 1.0},
    )
    return save_checkpoint(ckpt, tmp_path / "model.pt")


@pytest.mark.slow
def test_the_factors_are_refitted_on_the_data_and_the_estimates_stay(store, trained, tmp_path):
    result = recalibrate_sigma(trained, store.root, tmp_path / "cal.pt", roles=["test"])
    before = np.asarray([load_checkpoint(trained).metrics[k] for k in SIGMA_SCALE_KEYS])
    assert result.pairs == 119 and result.scale_before == tuple(before)
    dataset = PairDataset(store, roles=["test"])
    old = Predictor.from_checkpoint(trained)
    old.honest_sigma = False  # the head's own sigmas, times the factors: what calibrate fits
    est_old, sig_old = old.predict_dataset(dataset, return_sigma=True)
    # the factors fit_sigma_scale gives for these errors and the head's own sigmas (its known answers: test_uncertainty)
    expected = fit_sigma_scale(est_old - dataset.labels, sig_old / before)
    np.testing.assert_allclose(result.scale_after, expected, rtol=1e-12)
    saved = load_checkpoint(result.path)
    assert saved.metrics["sigma_recalibration"]["pairs"] == 119
    assert saved.metrics["sigma_recalibration"]["scale_before"] == before.tolist()
    assert tuple(saved.metrics[k] for k in SIGMA_SCALE_KEYS) == result.scale_after
    new = Predictor.from_checkpoint(saved)
    new.honest_sigma = False
    est_new, sig_new = new.predict_dataset(dataset, return_sigma=True)
    np.testing.assert_array_equal(est_new, est_old)
    np.testing.assert_allclose(sig_new, sig_old * expected / before, rtol=1e-9)


@pytest.mark.slow
def test_a_weight_average_gets_its_held_out_rms_as_its_validation_rms(store, trained, tmp_path):
    from lidarodom.models.checkpoint import average_checkpoints

    soup = save_checkpoint(average_checkpoints([trained, trained]), tmp_path / "soup.pt")
    assert Predictor.from_checkpoint(soup).model_sigma is None  # no validation figures of its own
    result = recalibrate_sigma(soup, store.root, tmp_path / "soup_cal.pt", roles=["test"])
    dataset = PairDataset(store, roles=["test"])
    err = Predictor.from_checkpoint(trained).predict_dataset(dataset) - dataset.labels
    rms_kmh = float(np.sqrt(np.mean(err[:, 0] ** 2))) * 3.6
    saved = load_checkpoint(result.path)
    assert saved.metrics["val_rms_speed_kmh"] == pytest.approx(rms_kmh, rel=1e-6)
    assert Predictor.from_checkpoint(saved).model_sigma is not None
    kept = load_checkpoint(recalibrate_sigma(trained, store.root, tmp_path / "cal.pt", roles=["test"]).path)
    assert kept.metrics["val_rms_speed_kmh"] == load_checkpoint(trained).metrics["val_rms_speed_kmh"]  # its own stay


def test_training_data_and_models_without_a_head_are_refused(store, trained, tmp_path):
    with pytest.raises(RecalibrateError, match="sequence .* is one the model trained on"):
        recalibrate_sigma(trained, store.root, tmp_path / "a.pt")
    with pytest.raises(RecalibrateError, match="no sigma head"):
        recalibrate_sigma(_checkpoint(tmp_path, sigma=False), store.root, tmp_path / "b.pt", roles=["test"])
    with pytest.raises(RecalibrateError, match="--method 'median'"):
        recalibrate_sigma(trained, store.root, tmp_path / "c.pt", roles=["test"], method="median")
    assert not any((tmp_path / n).exists() for n in ("a.pt", "b.pt", "c.pt"))


@pytest.mark.parametrize("n_test", [2, 40, 99])
def test_one_minimum_of_pairs_before_the_network_runs(store, trained, tmp_path, monkeypatch, n_test):
    """1 transition was refused "needs a few hundred pairs" while 39 were fitted: 100 are needed, whatever
    the data, and the count is checked before predicting (the work)."""
    held_out = make_synthetic_store(tmp_path / "few", n_train=2, n_test=n_test, seed=5)
    monkeypatch.setattr(Predictor, "predict_dataset", lambda *a, **k: pytest.fail("predicted"))
    n = n_test  # the test drive's n - 1 pairs and the one of the 2-frame training drive
    with pytest.raises(RecalibrateError, match=f"{n} transitions with ground truth; .*needs at least 100"):
        recalibrate_sigma(trained, held_out, tmp_path / "cal.pt")
    assert not (tmp_path / "cal.pt").exists()


def test_a_training_drive_is_known_by_its_key_not_its_name(store, trained, tmp_path):
    """In a merged store two drives can share a name: only the one the model trained on is refused."""
    other = make_synthetic_store(tmp_path / "other.store", n_train=60, n_test=60, seed=7)  # same names, new drives
    recalibrate_sigma(trained, other, tmp_path / "ok.pt")  # its 'train0' is not the model's
    merge_stores([other, store.root], tmp_path / "merged.store")
    with pytest.raises(RecalibrateError, match="sequence train0 is one the model trained on"):
        recalibrate_sigma(trained, tmp_path / "merged.store", tmp_path / "no.pt", roles=["train"])
    assert not (tmp_path / "no.pt").exists()


def test_the_cli_writes_the_checkpoint_and_fails_clearly(store, trained, tmp_path):
    path = trained
    runner = CliRunner()
    ok = runner.invoke(
        app, ["calibrate", str(path), str(store.root), "--out", str(tmp_path / "c.pt"), "--role", "test"]
    )
    assert ok.exit_code == 0, ok.output
    assert "within 1σ" in ok.output and (tmp_path / "c.pt").is_file()
    again = runner.invoke(app, ["calibrate", str(path), str(store.root), "--out", str(tmp_path / "c.pt")])
    assert again.exit_code == 1 and "exists" in again.output
    bad = runner.invoke(app, ["calibrate", str(path), str(store.root), "--out", str(tmp_path / "d.pt")])
    assert bad.exit_code == 1 and "trained on" in bad.output and not (tmp_path / "d.pt").exists()

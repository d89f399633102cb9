"""The model shipped in the package: it loads by the word 'default' everywhere, is small, and carries its spec."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lidarodom.image import PAPER_SPEC
from lidarodom.inference import Predictor
from lidarodom.models.bundled import (
    MAX_BUNDLED_BYTES,
    bundled_model_path,
    package_checkpoint,
    resolve_model_path,
)
from lidarodom.models.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint


def test_the_bundled_model_ships_small_with_its_spec_and_provenance():
    path = bundled_model_path()
    assert path.stat().st_size <= MAX_BUNDLED_BYTES
    ckpt = load_checkpoint("default")
    assert ckpt.image_spec == PAPER_SPEC
    assert ckpt.optimizer_state is None  # slim: nothing that only resuming needs
    assert ckpt.sensors, "the sensors it was trained on are recorded (and checked by evaluate)"
    assert ckpt.config.get("recipe"), "the recipe it was trained with"
    assert (path.parent / "README.md").is_file(), "the command that produced it"


def test_the_word_default_loads_everywhere():
    from lidarodom import Predictor as PublicPredictor

    predictor = PublicPredictor.from_checkpoint("default")
    assert predictor.spec == PAPER_SPEC and predictor.model_sigma is not None
    assert Predictor.load("default").spec == PAPER_SPEC  # the CLI's path (live, predict)
    rng = np.random.default_rng(0)
    pairs = rng.uniform(0.2, 0.9, (3, 2, *PAPER_SPEC.shape)).astype(np.float32)
    out = predictor.predict_batch(pairs)
    assert out.shape == (3, 2) and np.isfinite(out).all() and (out[:, 0] >= 0).all()


def test_the_bundled_model_gives_a_sigma_with_every_estimate():
    predictor = Predictor.from_checkpoint("default")
    assert tuple(predictor.sigma_scale) != (1.0, 1.0), "its sigma factors, fitted on validation"
    out, sigma = predictor.predict_batch(np.random.default_rng(0).random((3, 2, 8, 300), np.float32), return_sigma=True)
    assert sigma.shape == (3, 2) and np.isfinite(sigma).all() and (sigma > 0).all()


def test_the_bundled_sigmas_come_from_a_detached_head_calibrated_off_the_training_town():
    ckpt = load_checkpoint("default")
    assert any(k.startswith("sigma_head.") for k in ckpt.model_state), "estimates as without the head"
    record = ckpt.metrics["sigma_recalibration"]  # `lidarodom calibrate`: fitted on held-out simulated drives
    assert record["pairs"] > 1000 and record["method"] == "two_sigma"
    assert tuple(ckpt.metrics[k] for k in ("val_sigma_scale_speed", "val_sigma_scale_yaw")) == tuple(
        record["scale_after"]
    )


@pytest.mark.slow
def test_the_bundled_model_holds_issue_11s_targets_on_real_kitti_zero_shot(kitti_mini, tmp_path):
    """What a user of `lidarodom predict` relies on: on real scans it never saw, from another sensor,
    it stays within 3.0 km/h and 2.0 deg/s RMS and beats constant velocity (a check, never a choice:
    nothing was chosen on these scans)."""
    from lidarodom.evaluation import evaluate

    result = evaluate("default", kitti_mini, tmp_path / "report", baselines=["constant"], any_sensor=True)
    models = result.metrics["models"]
    assert result.metrics["n_transitions"] == 63
    for name in ("network", "filtered", "smoothed"):
        rms = models[name]["overall"]
        assert rms["speed_kmh"]["rms"] <= 3.0 and rms["yaw_rate_degs"]["rms"] <= 2.0, (name, rms)
        for key in ("speed_kmh", "yaw_rate_degs"):
            assert rms[key]["rms"] < models["constant"]["overall"][key]["rms"], (name, key)


@pytest.mark.slow
def test_the_bundled_model_holds_issue_11s_target_on_the_demo_test_drive(tmp_path):
    """The drive `lidarodom demo` tests on (seed 0): a new route through area A, where the `paper`
    training drive went, then area B, where no training drive of this town went.  Zero-shot it
    stays within 2.0 km/h and 1.2 deg/s RMS and ahead of constant velocity on the yaw rate.
    About a minute, most of it the simulation."""
    from lidarodom.evaluation import evaluate
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.to_store import stream_to_store

    store = tmp_path / "demo.store"
    stream_to_store(Simulation(make_preset("demo", seed=0)), store)
    result = evaluate("default", store, tmp_path / "report", baselines=["constant"])
    models = result.metrics["models"]
    assert result.metrics["n_transitions"] == 1599  # the test drive only
    rms = models["network"]["overall"]
    assert rms["speed_kmh"]["rms"] <= 2.0 and rms["yaw_rate_degs"]["rms"] <= 1.2, rms
    assert rms["yaw_rate_degs"]["rms"] < models["constant"]["overall"]["yaw_rate_degs"]["rms"]
    smoothed = models["smoothed"]["overall"]  # offline, the scans on both sides and the lag taken back
    for key in ("speed_kmh", "yaw_rate_degs"):
        assert smoothed[key]["rms"] < min(models["filtered"]["overall"][key]["rms"], rms[key]["rms"]), key


@pytest.mark.slow
def test_the_bundled_model_holds_issue_11s_target_on_the_paper_test_drive(tmp_path):
    """The `paper` preset's test drive (seed 0, the drive of BENCHMARKS.md; simulated alone, the same
    drive): zero-shot the network stays within 1.5 km/h and 1.0 deg/s RMS, and its offline-smoothed
    estimates too.  About two minutes, most of it the simulation."""
    from lidarodom.evaluation import evaluate
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.to_store import stream_to_store

    store = tmp_path / "paper_test.store"
    stream_to_store(Simulation(make_preset("paper", seed=0)), store, drives=["01"])
    models = evaluate("default", store, tmp_path / "report", baselines=[]).metrics["models"]
    assert models["network"]["overall"]["speed_kmh"]["n"] == 4755
    network = models["network"]["overall"]
    assert network["speed_kmh"]["rms"] <= 1.5 and network["yaw_rate_degs"]["rms"] <= 1.0, network
    smoothed = models["smoothed"]["overall"]
    assert smoothed["speed_kmh"]["rms"] <= 1.5 and smoothed["yaw_rate_degs"]["rms"] <= 1.0, smoothed


def test_any_other_value_is_a_path(tmp_path):
    assert resolve_model_path(tmp_path / "x.pt") == tmp_path / "x.pt"
    assert resolve_model_path("./default").name == "default"  # a file named default stays reachable
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def _packaged(tmp_path, model, **fields) -> Checkpoint:
    """A small odonet checkpoint with ``fields``, saved and packaged; the packaged copy, loaded."""
    full = Checkpoint(
        "odonet",
        {"width": 8, "fc": 16},
        PAPER_SPEC.model_dump(mode="json"),
        [1.0, 0.0],
        [1.0, 1.0],
        model.state_dict(),
        **fields,
    )
    save_checkpoint(full, tmp_path / "full.pt")
    return load_checkpoint(package_checkpoint(tmp_path / "full.pt", tmp_path / "slim.pt"))


def test_packaging_drops_the_training_state(tmp_path):
    from lidarodom.models import create_model

    model = create_model("odonet", width=8, fc=16)
    opt = torch.optim.Adam(model.parameters())
    slim = _packaged(tmp_path, model, optimizer_state=opt.state_dict(), rng_state={"torch": torch.get_rng_state()})
    assert slim.optimizer_state is None and slim.rng_state is None and slim.model_name == "odonet"
    assert all(torch.equal(slim.model_state[k], v) for k, v in model.state_dict().items())


def test_a_model_fine_tuned_from_default_names_the_file_it_started_from(tmp_path):
    import hashlib

    from lidarodom.models import create_model

    config = {"model": {"name": "odonet", "init": "default"}, "optim": {"epochs": 1}}
    slim = _packaged(tmp_path, create_model("odonet", width=8, fc=16), config=config)
    digest = hashlib.sha256(bundled_model_path().read_bytes()).hexdigest()
    assert slim.config["model"]["init"] == f"default@sha256:{digest}"
    assert slim.config["optim"] == {"epochs": 1}

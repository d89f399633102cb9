"""Training: the loss falls, the run folder, resume after a kill, the schedule, and 2-process DDP."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from _synthetic_store import make_synthetic_store
from lidarodom.data.dataset import SpecMismatchError
from lidarodom.data.store import open_store
from lidarodom.image import get_spec
from lidarodom.inference.predictor import Predictor
from lidarodom.models.checkpoint import load_checkpoint
from lidarodom.training.config import OptimConfig, TrainConfig, load_config
from lidarodom.training.loop import TrainError, train
from lidarodom.training.optim import lr_at
from lidarodom.training.split import epoch_batches
from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

SMALL = {"width": 8, "fc": 32, "dropout": 0.1}
# Every training test pins fp32: with precision "auto" its numerics, and whether it passes,
# would depend on whether the CPU has bf16.
FP32 = {"run.precision": "fp32", "run.threads": 1}


def _config(**over) -> TrainConfig:
    cfg = TrainConfig().with_overrides(
        **{
            "model.kwargs": SMALL,
            "data.batch_size": 32,
            "optim.epochs": 2,
            "optim.lr": 3e-3,
            **FP32,
            # the plain loop: the default recipe's augmentations need more than this tiny budget
            "data.rotation_columns": 0,
            "data.stop_prob": 0.0,
            "data.scale_prob": 0.0,
        }
    )
    return cfg.with_overrides(**over)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return open_store(make_synthetic_store(tmp_path_factory.mktemp("train") / "store", n_train=150, n_test=40))


def test_recipes_load_and_reject_typos(tmp_path):
    paper, default = load_config("paper"), load_config("default")
    assert paper.model.name == "paper" and paper.optim.lr == 1e-5 and paper.optim.epochs == 3000
    assert paper.optim.optimizer == "adam" and paper.model.kwargs["dropout"] == 0.1
    assert default.optim.schedule == "onecycle" and default.optim.standardise_targets
    (tmp_path / "bad.toml").write_text("[optim]\nlearning_rate = 1\n")
    with pytest.raises(ValueError, match="learning_rate"):
        load_config(tmp_path / "bad.toml")
    (tmp_path / "ok.json").write_text(json.dumps({"optim": {"epochs": 3}}))
    assert load_config(tmp_path / "ok.json").optim.epochs == 3


def test_one_cycle_schedule_shape():
    cfg = OptimConfig(lr=1e-3, schedule="onecycle", warmup_fraction=0.25, final_lr_fraction=1e-3)
    assert lr_at(0.0, cfg) == pytest.approx(1e-3 / 25)
    assert lr_at(0.25, cfg) == pytest.approx(1e-3)
    assert lr_at(1.0, cfg) == pytest.approx(1e-6)
    lrs = [lr_at(p, cfg) for p in np.linspace(0.25, 1, 20)]
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))
    assert lr_at(0.7, OptimConfig(lr=2e-5, schedule="constant")) == 2e-5


def test_epoch_batches_shard_disjointly():
    one = np.concatenate(epoch_batches(102, 10, seed=3, epoch=1))
    assert sorted(one) == list(range(102))
    assert len(np.concatenate(epoch_batches(101, 10, seed=3, epoch=1))) == 100, "a 1-sample batch is dropped"
    shards = [np.concatenate(epoch_batches(101, 10, seed=3, epoch=1, rank=r, world_size=2)) for r in (0, 1)]
    assert len(shards[0]) == len(shards[1]) == 50 and not set(shards[0]) & set(shards[1])
    assert not np.array_equal(one, np.concatenate(epoch_batches(102, 10, seed=3, epoch=2)))


@pytest.mark.slow
def test_training_reduces_the_loss_and_writes_the_run(store, tmp_path):
    events = []
    result = train(store, tmp_path / "run", _config(**{"optim.epochs": 3}), progress=events.append)
    rows = [json.loads(s) for s in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2, 3] and result.epochs == 3
    assert rows[-1]["train_loss"] < rows[0]["train_loss"]
    assert result.best["val_loss"] < 0.9, "below the constant prediction's 1.0"
    for key in ("val_rms_speed_kmh", "val_rms_yaw_degs", "lr", "samples_per_s", "elapsed_s", "train_loss"):
        assert np.isfinite(rows[-1][key])
    assert {e["event"] for e in events} >= {"start", "step", "epoch"}
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    assert TrainConfig(**saved).model.kwargs == SMALL
    ckpt = load_checkpoint(tmp_path / "run" / "best.pt")
    assert ckpt.model_name == "odonet" and ckpt.image_spec == store.spec and ckpt.epoch == result.best_epoch
    assert ckpt.target_std[0] > 0 and abs(ckpt.target_mean[1]) < 1e-6, "mirroring centres the yaw rate"
    pred = Predictor.from_checkpoint(tmp_path / "run" / "best.pt").predict_batch(torch.rand(2, 2, 8, 300))
    assert pred.shape == (2, 2) and np.isfinite(pred).all()
    with pytest.raises(TrainError, match="already holds a run"):
        train(store, tmp_path / "run", _config())


def test_target_weights_reach_the_loss_and_the_validation_score(store, tmp_path, monkeypatch):
    from lidarodom.training import loop

    seen, real_loss = [], loop.motion_loss

    def recording_loss(*args, **kwargs):
        seen.append(kwargs["target_weights"])
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(loop, "motion_loss", recording_loss)
    weights = (0.25, 1.75)
    train(store, tmp_path / "run", _config(**{"optim.epochs": 1, "optim.target_weights": list(weights)}))
    assert seen and set(seen) == {weights}
    row = json.loads((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()[-1])
    std = load_checkpoint(tmp_path / "run" / "last.pt").target_std
    standardised_ms = [
        (row["val_rms_speed_kmh"] / MPS_TO_KMH / std[0]) ** 2,
        (row["val_rms_yaw_degs"] / RADS_TO_DEGS / std[1]) ** 2,
    ]
    assert row["val_loss"] == pytest.approx(np.mean(np.multiply(weights, standardised_ms)), rel=1e-6)


@pytest.mark.slow
def test_a_sigma_head_trains_and_its_scale_is_fitted_on_validation(store, tmp_path):
    cfg = _config(**{"model.kwargs": {**SMALL, "sigma": True}, "optim.epochs": 3})
    result = train(store, tmp_path / "run", cfg)
    best = result.best
    assert best["val_loss"] < 0.9, "the estimates still learn"
    for name in ("speed", "yaw"):
        assert 0.05 < best[f"val_sigma_scale_{name}"] < 20
        # the validation coverage after the fitted scale (a few pairs here: coarse shares)
        assert 0.0 <= best[f"val_within_1sigma_{name}"] <= best[f"val_within_2sigma_{name}"] <= 1.0
    ckpt = load_checkpoint(tmp_path / "run" / "best.pt")
    predictor = Predictor.from_checkpoint(ckpt)
    assert tuple(predictor.sigma_scale) == (best["val_sigma_scale_speed"], best["val_sigma_scale_yaw"])
    _, sigma = predictor.predict_batch(torch.rand(3, 2, 8, 300), return_sigma=True)
    assert sigma.shape == (3, 2) and (sigma > 0).all()


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [("odonet", SMALL), ("corrnet", {"enc_width": 4, "max_shift": 3, "width": 8, "fc": 16, "early_pool": True})],
)
@pytest.mark.slow
def test_the_sigma_head_leaves_the_estimates_as_without_it(store, tmp_path, name, kwargs):
    # the issue-14 promise "no loss in RMS against the same model without the head": by construction,
    # the same seed gives the very same estimates (dropout, augmentation and gradient clipping on)
    pairs = torch.rand(6, 2, 8, 300, generator=torch.Generator().manual_seed(0))
    estimates, weights = {}, {}
    for sigma in (False, True):
        cfg = _config(**{"model.name": name, "model.kwargs": {**kwargs, "sigma": sigma}, "optim.grad_clip": 1.0})
        result = train(store, tmp_path / f"sigma_{sigma}", cfg)
        assert result.best["val_loss"] < 1.0
        ckpt = load_checkpoint(tmp_path / f"sigma_{sigma}" / "last.pt")
        weights[sigma] = {k: v for k, v in ckpt.model_state.items() if not k.startswith("sigma_head.")}
        estimates[sigma] = Predictor.from_checkpoint(ckpt).predict_batch(pairs)
    assert weights[True].keys() == weights[False].keys()
    assert all(torch.equal(weights[True][k], weights[False][k]) for k in weights[False])
    np.testing.assert_array_equal(estimates[True], estimates[False])


@pytest.mark.slow
def test_paper_model_trains_a_few_steps(tmp_path):
    small = make_synthetic_store(tmp_path / "small", n_train=50, n_test=10)
    cfg = load_config("paper").with_overrides(**{"optim.epochs": 1, "optim.lr": 1e-4, "data.batch_size": 32, **FP32})
    result = train(small, tmp_path / "paper", cfg)
    assert result.steps == 3 and np.isfinite(result.last["val_loss"])


@pytest.mark.slow
def test_resume_continues_exactly(store, tmp_path):
    full = train(store, tmp_path / "full", _config())
    first = train(store, tmp_path / "killed", _config(**{"run.stop_after_epochs": 1}))
    assert first.stopped == "stop_after_epochs" and first.epochs == 1
    resumed = train(store, tmp_path / "killed", _config(), resume=True)
    assert resumed.epochs == 2 and resumed.steps == full.steps
    rows = [json.loads(s) for s in (tmp_path / "killed" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    a = load_checkpoint(tmp_path / "full" / "last.pt").model_state
    b = load_checkpoint(tmp_path / "killed" / "last.pt").model_state
    assert all(torch.equal(a[k], b[k]) for k in a), "resumed run equals the uninterrupted one"


def test_resume_on_a_store_of_another_spec_fails(store, tmp_path):
    train(store, tmp_path / "run", _config(**{"optim.epochs": 1}))
    other = make_synthetic_store(tmp_path / "wide", spec=get_spec("vlp16_rows"), n_train=60, n_test=20)
    with pytest.raises(SpecMismatchError):
        train(other, tmp_path / "run", _config(**{"optim.epochs": 2}), resume=True)


@pytest.mark.slow
def test_time_budget_fits_the_schedule(store, tmp_path):
    cfg = _config(**{"optim.epochs": 50, "optim.time_budget_s": 3.0})
    result = train(store, tmp_path / "budget", cfg)
    assert result.stopped == "time budget" and result.epochs < 50
    # the schedule ran on the clock: however fast the machine, the run ended annealed (the last
    # epoch's lr is the final one, or within a checkpoint write of it), not mid-way as 50 epochs would
    assert result.last["lr"] < 0.05 * cfg.optim.lr


def test_auto_precision_follows_the_cpu(store, tmp_path, monkeypatch):
    """precision "auto": bf16 where the CPU has it (unless LIDARODOM_DISABLE_BF16 is set), else fp32.

    `make test` runs the suite a second time with LIDARODOM_DISABLE_BF16=1, so on a bf16 CPU
    this test trains through both paths; it asserts nothing that depends on which one ran.
    """
    from lidarodom.training.runtime import cpu_supports_bf16, resolve_runtime

    events = []
    cfg = _config(**{"optim.epochs": 1, "run.precision": "auto"})
    result = train(store, tmp_path / "auto", cfg, progress=events.append)
    start = next(e for e in events if e["event"] == "start")
    assert start["precision"] == ("bf16" if cpu_supports_bf16() else "fp32")
    assert np.isfinite(result.last["val_loss"])
    monkeypatch.setenv("LIDARODOM_DISABLE_BF16", "1")
    assert not cpu_supports_bf16()
    assert resolve_runtime(cfg.run).precision == "fp32" and resolve_runtime(cfg.run).channels_last
    monkeypatch.setenv("LIDARODOM_DISABLE_BF16", "0")
    assert resolve_runtime(cfg.run.model_copy(update={"precision": "bf16"})).precision == "bf16"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_ddp_two_processes_gloo(store, tmp_path):
    cfg = _config(**{"optim.epochs": 2, "run.threads": None})
    (tmp_path / "cfg.json").write_text(cfg.model_dump_json())
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nnodes",
        "1",
        "--nproc_per_node",
        "2",
        "--master_addr",
        "127.0.0.1",
        "--master_port",
        str(_free_port()),
        "-m",
        "lidarodom",
        "train",
        str(store.root),
        "--out",
        str(tmp_path / "ddp"),
        "--config",
        str(tmp_path / "cfg.json"),
        "--device",
        "cpu",
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(s) for s in (tmp_path / "ddp" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2], "rank 0 alone logs"
    ckpt = load_checkpoint(tmp_path / "ddp" / "last.pt")
    n_train = len(train.__globals__["make_datasets"](store, cfg.data)[0])
    per_rank_batches = len(epoch_batches(n_train, 32, seed=0, epoch=0, rank=0, world_size=2))
    assert ckpt.step == 2 * per_rank_batches, "each rank took its shard's steps, not the whole epoch's"
    assert not list(Path(tmp_path / "ddp").glob(".*.pt*"))


def test_rotation_augmentation_shifts_the_image_at_t_and_the_yaw_rate():
    from lidarodom.training.augment import add_rotation

    ramp = torch.arange(300, dtype=torch.float32).repeat(2, 8, 1)  # (2, 8, 300): value = column
    x = ramp[None].repeat(64, 1, 1, 1)
    y = torch.zeros(64, 2)
    add_rotation(
        x,
        y,
        np.full(64, 0.1),
        max_columns=3,
        prob=0.5,
        rng=np.random.default_rng(1),
        sectors=(150, 150),
        column_width_deg=1.0,
    )
    k = np.rint(y[:, 1].numpy() * 0.1 / np.radians(1.0)).astype(int)
    assert set(k) <= {-3, -2, -1, 0, 1, 2, 3} and (k == 0).any() and (k != 0).any()
    for b in range(64):
        assert torch.equal(x[b, 1], ramp[1]), "the image at t-1 is untouched"
        expected = np.concatenate(
            [np.clip(np.arange(150) + k[b], 0, 149), 150 + np.clip(np.arange(150) + k[b], 0, 149)]
        )
        assert np.array_equal(x[b, 0, 0].numpy(), expected), "x_t[c] <- x_t[c + k] inside each sector"


def test_standstill_and_reversal_augmentations():
    from lidarodom.training.augment import add_stops, reverse_time

    x = torch.rand(200, 2, 8, 300)
    y = torch.rand(200, 2) + 0.5
    x0, y0 = x.clone(), y.clone()
    reverse_time(x, y, prob=0.5, rng=np.random.default_rng(0))
    swapped = (y[:, 1] < 0).numpy()
    assert 50 < swapped.sum() < 150
    assert torch.equal(x[swapped][:, 0], x0[swapped][:, 1]) and torch.equal(x[swapped][:, 1], x0[swapped][:, 0])
    assert torch.equal(y[:, 0], y0[:, 0]) and torch.equal(x[~swapped], x0[~swapped])
    add_stops(x, y, prob=0.3, noise=0.0, rng=np.random.default_rng(1))
    stopped = (y == 0).all(dim=1).numpy()
    assert 20 < stopped.sum() < 100
    assert torch.equal(x[stopped][:, 0], x[stopped][:, 1])


def test_world_scale_equals_the_image_of_the_scaled_scan():
    from _shared import polar_points
    from lidarodom.image import PAPER_SPEC, make_image
    from lidarodom.training.augment import scale_world

    rng = np.random.default_rng(4)
    scans = [
        polar_points(rng.uniform(0, 360, 3000), rng.uniform(-12, 4, 3000), rng.uniform(2, 50, 3000)) for _ in range(2)
    ]
    x = torch.from_numpy(np.stack([make_image(s) for s in scans]))[None].repeat(8, 1, 1, 1)  # (8, 2, 8, 300)
    x[:, :, 0, :10] = 1.0  # pixels without a return must stay without one
    y = torch.tensor([[10.0, 0.2]]).repeat(8, 1)
    scale_world(x, y, prob=1.0, scale_range=(0.7, 1.4), rng=np.random.default_rng(0), spec=PAPER_SPEC)
    factors = (y[:, 0] / 10.0).numpy()
    assert np.all((factors >= 0.7) & (factors <= 1.4)) and np.ptp(factors) > 0.1
    assert torch.all(y[:, 1] == 0.2)  # the yaw rate does not change with the size of the world
    for b, s in enumerate(factors):
        for channel in range(2):
            expected = make_image(scans[channel] * s)
            np.testing.assert_allclose(x[b, channel, :, 10:].numpy(), expected[:, 10:], atol=2e-5)
            assert torch.all(x[b, channel, 0, :10] == 1.0)


def test_open_ground_is_what_the_image_builder_makes_of_flat_ground():
    from lidarodom.image import PAPER_SPEC
    from lidarodom.training.augment import open_ground_row_values

    ground = open_ground_row_values(PAPER_SPEC, sensor="vlp16")  # beams at -1, -3, ..., -15 deg; 1.8 m up
    expected_ranges = [100.0, 100.0, 100.0] + [1.8 / np.sin(np.radians(e)) for e in (3, 5, 7, 9, 11)]
    np.testing.assert_allclose(ground, PAPER_SPEC.normalise(np.minimum(expected_ranges, 100.0)), atol=1e-4)


def test_open_land_clears_the_same_block_of_both_scans_to_ground():
    from lidarodom.training.augment import add_open_land

    rng = np.random.default_rng(3)
    x = torch.from_numpy(rng.uniform(0.2, 0.9, (16, 2, 8, 300)).astype(np.float32))
    before = x.clone()
    ground = np.linspace(1.0, 0.4, 8).astype(np.float32)
    add_open_land(x, prob=1.0, share=(0.1, 0.5), rng=np.random.default_rng(0), ground=ground)
    for b in range(16):
        cleared = torch.all(x[b] == torch.from_numpy(ground)[None, :, None], dim=(0, 1)).numpy()  # (W,)
        cols = np.flatnonzero(cleared)
        assert 30 <= len(cols) <= 150 and np.all(np.diff(cols) == 1)  # one block of 10-50 % of the columns
        assert torch.equal(x[b][..., ~cleared], before[b][..., ~cleared])  # the rest untouched


def test_training_with_every_augmentation(store, tmp_path):
    cfg = _config(
        **{
            "optim.epochs": 1,
            "data.rotation_columns": 3,
            "data.stop_prob": 0.1,
            "data.reverse_prob": 0.2,
            "data.column_shift": 2,
            "data.scale_prob": 0.5,
            "data.open_land_prob": 0.3,
        }
    )
    assert np.isfinite(train(store, tmp_path / "aug", cfg).last["val_loss"])


def test_train_command(store, tmp_path):
    from typer.testing import CliRunner

    from lidarodom.cli import app

    cfg = tmp_path / "tiny.json"
    cfg.write_text(_config(**{"optim.epochs": 1}).model_dump_json())
    result = CliRunner().invoke(app, ["train", str(store.root), "--out", str(tmp_path / "cli"), "--config", str(cfg)])
    assert result.exit_code == 0, result.output
    assert "val RMS" in result.output and (tmp_path / "cli" / "best.pt").is_file()
    again = CliRunner().invoke(app, ["train", str(store.root), "--out", str(tmp_path / "cli"), "--config", str(cfg)])
    assert again.exit_code != 0 and "already holds a" in again.output

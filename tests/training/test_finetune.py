"""Fine-tuning (`train --init CKPT|default`): the network, its arguments and output scale come from the checkpoint."""

from __future__ import annotations

import json

import pytest

from _synthetic_store import make_synthetic_store
from lidarodom.data.dataset import SpecMismatchError
from lidarodom.data.store import open_store
from lidarodom.image import ImageSpec
from lidarodom.models.checkpoint import load_checkpoint
from lidarodom.training.config import TrainConfig
from lidarodom.training.loop import train

PLAIN = {
    "run.precision": "fp32",
    "run.threads": 1,
    "data.batch_size": 32,
    "data.rotation_columns": 0,
    "data.stop_prob": 0.0,
    "data.scale_prob": 0.0,
}


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("finetune")
    store = open_store(make_synthetic_store(root / "store", n_train=80, n_test=20))
    cfg = TrainConfig().with_overrides(**{**PLAIN, "model.kwargs": {"width": 8, "fc": 16}, "optim.epochs": 2})
    train(store, root / "first", cfg)
    return root, store


def test_init_starts_from_the_checkpoints_network_weights_and_scale(first_run):
    root, store = first_run
    init = load_checkpoint(root / "first" / "best.pt")
    # another model in the recipe: the init checkpoint's network wins
    cfg = TrainConfig().with_overrides(
        **{
            **PLAIN,
            "model.name": "paper",
            "model.init": str(root / "first" / "best.pt"),
            "optim.epochs": 1,
            "optim.lr": 1e-9,
        }
    )
    train(store, root / "tuned", cfg)
    tuned = load_checkpoint(root / "tuned" / "last.pt")
    assert tuned.model_name == "odonet" and tuned.model_kwargs["width"] == 8
    assert (tuned.target_mean, tuned.target_std) == (init.target_mean, init.target_std)
    drift = max(
        (tuned.model_state[k].float() - v.float()).abs().max().item()
        for k, v in init.model_state.items()
        if v.is_floating_point() and "running" not in k
    )
    assert drift < 1e-3, "an lr of 1e-9 leaves the initial weights where they were: they were loaded"
    saved = json.loads((root / "tuned" / "config.json").read_text())
    assert saved["model"]["init"].endswith("best.pt") and saved["model"]["name"] == "odonet"


def test_init_of_another_spec_is_refused_naming_both(first_run, tmp_path):
    root, _ = first_run
    other = open_store(
        make_synthetic_store(
            tmp_path / "s16",
            spec=ImageSpec(name="vlp16_rows", elevation_top_deg=16.0, n_rows=16),
            n_train=40,
            n_test=10,
        )
    )
    cfg = TrainConfig().with_overrides(**{**PLAIN, "model.init": str(root / "first" / "best.pt")})
    with pytest.raises(SpecMismatchError, match="paper.*vlp16_rows|vlp16_rows.*paper"):
        train(other, tmp_path / "run", cfg)
    assert not (tmp_path / "run" / "last.pt").exists()

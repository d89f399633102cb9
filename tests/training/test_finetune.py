"""Fine-tuning (`train --init CKPT|default`): the network, its arguments and output scale come from the checkpoint."""

from __future__ import annotations

import json

import pytest
import torch

from _synthetic_store import make_synthetic_store
from lidarodom.data.dataset import SpecMismatchError
from lidarodom.data.store import open_store
from lidarodom.image import ImageSpec
from lidarodom.models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from lidarodom.training.config import ModelConfig, TrainConfig, load_config
from lidarodom.training.loop import TrainError, train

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


@pytest.mark.slow
def test_init_starts_from_the_checkpoints_network_weights_and_scale(first_run):
    root, store = first_run
    init = load_checkpoint(root / "first" / "best.pt")
    # another model in the recipe: a placeholder, the init checkpoint's network wins
    recipe = TrainConfig().with_overrides(**{"model.name": "paper", "model.kwargs": {"dropout": 0.2}})
    cfg = recipe.with_overrides(
        **{
            **PLAIN,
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


@pytest.mark.parametrize(
    ("given", "words"),
    [
        ({"model.name": "paper"}, "--model paper .model.name. contradicts --init .*whose network is odonet"),
        ({"model.kwargs.width": 16}, r"model.kwargs.width=16 \(the checkpoint's: 8\) contradicts --init"),
    ],
)
def test_a_model_given_with_init_must_match_it(first_run, tmp_path, given, words):
    """`--init default --model odonet` used to train the corrnet: a contradiction is refused, nothing written."""
    root, store = first_run
    cfg = TrainConfig().with_overrides(**{**PLAIN, **given, "model.init": str(root / "first" / "best.pt")})
    with pytest.raises(TrainError, match=words):
        train(store, tmp_path / "run", cfg)
    assert not (tmp_path / "run").exists()
    same = {"model.name": "odonet", "model.kwargs.width": 8, "model.kwargs.fc": 16}
    assert TrainConfig().with_overrides(**{**same, "model.init": "x.pt"}).model.kwargs == {"width": 8, "fc": 16}


def test_init_alone_leaves_the_network_to_the_checkpoint():
    cfg = TrainConfig().with_overrides(**{"model.init": "default"})
    assert (cfg.model.name, cfg.model.kwargs) == (None, {})
    assert load_config("demo").model.kwargs == {}  # a recipe's init: its defaults are another network's
    with pytest.raises(ValueError, match="model.name: give a network"):
        ModelConfig(name=None)


def test_a_corrupted_init_checkpoint_is_refused_naming_it(first_run, tmp_path):
    root, store = first_run
    ckpt = load_checkpoint(root / "first" / "best.pt")
    name = next(k for k, v in ckpt.model_state.items() if v.is_floating_point())
    ckpt.model_state[name] = torch.full_like(ckpt.model_state[name], float("nan"))
    save_checkpoint(ckpt, tmp_path / "bad.pt")
    cfg = TrainConfig().with_overrides(**{**PLAIN, "model.init": str(tmp_path / "bad.pt")})
    with pytest.raises(CheckpointError, match=r"--init .model.init.: .*bad.pt: weight .* is not finite"):
        train(store, tmp_path / "run", cfg)
    assert not (tmp_path / "run").exists()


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

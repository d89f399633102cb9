"""`evaluate` scores held-out drives only: never those the checkpoint trained (or refitted its head) on."""

from __future__ import annotations

import json

import pytest
import torch

from _synthetic_store import make_synthetic_store
from lidarodom.data.store import open_store
from lidarodom.evaluation import evaluate
from lidarodom.evaluation.run import EvaluateError
from lidarodom.image import ImageSpec
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint
from lidarodom.training.config import DataConfig
from lidarodom.training.split import make_split


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return open_store(make_synthetic_store(tmp_path_factory.mktemp("held") / "store", n_train=30, n_test=12))


def _checkpoint(path, split: dict) -> str:
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 32}
    ckpt = Checkpoint(
        "odonet",
        kwargs,
        ImageSpec().model_dump(mode="json"),
        [8.0, 0.0],
        [3.0, 0.2],
        create_model("odonet", **kwargs).state_dict(),
        split=split,
    )
    return str(save_checkpoint(ckpt, path))


@pytest.mark.slow
def test_a_training_drive_is_refused_and_a_held_out_one_scored(store, tmp_path):
    ckpt = _checkpoint(tmp_path / "m.pt", make_split(store, DataConfig()))
    with pytest.raises(EvaluateError, match="sequence train0 is one the model trained on .*--role"):
        evaluate(ckpt, store.root, tmp_path / "a", baselines=[], roles=["train"])
    assert not (tmp_path / "a").exists()
    assert evaluate(ckpt, store.root, tmp_path / "b", baselines=[]).metrics["sequences"] == ["test"]


def test_a_head_refits_drives_are_refused_like_training_ones(store, tmp_path):
    split = {**make_split(store, DataConfig()), "train_keys": sorted(s.key for s in store.sequences)}
    with pytest.raises(EvaluateError, match="sequence test is one the model trained on"):
        evaluate(_checkpoint(tmp_path / "rh.pt", split), store.root, tmp_path / "r", baselines=[])


@pytest.mark.slow
def test_a_split_without_a_test_part_is_refused_on_its_store_only(store, tmp_path):
    root = make_synthetic_store(tmp_path / "plain", n_train=20, n_test=8, seed=3)
    meta = json.loads((root / "store.json").read_text())
    for entry in meta["sequences"]:  # without roles, as a recording's store is
        entry["role"] = ""
    (root / "store.json").write_text(json.dumps(meta))
    plain = open_store(root)
    ckpt = _checkpoint(tmp_path / "m.pt", make_split(plain, DataConfig(split="seq:train0/test")))
    with pytest.raises(EvaluateError, match="split --split seq:train0/test with no test part, and train0, test"):
        evaluate(ckpt, plain.root, tmp_path / "r", baselines=[])
    assert not (tmp_path / "r").exists()
    other = evaluate(ckpt, store.root, tmp_path / "other", baselines=[])  # another store: its test role
    assert other.metrics["sequences"] == ["test"]


@pytest.mark.slow
def test_a_time_split_run_is_scored_on_its_own_test_part(store, tmp_path):
    """Every sequence of a time split trained; its test part is held out all the same, roles or not."""
    ckpt = _checkpoint(tmp_path / "m.pt", make_split(store, DataConfig(split="time")))
    result = evaluate(ckpt, store.root, tmp_path / "r", baselines=[])
    assert result.metrics["evaluated_on"] == "the run's test split"
    assert result.metrics["sequences"] == ["test", "train0"] and result.metrics["n_transitions"] == 4 + 2
    with pytest.raises(EvaluateError, match="sequence test is one the model trained on"):
        evaluate(ckpt, store.root, tmp_path / "whole", baselines=[], roles=["test"])  # the whole drive: no

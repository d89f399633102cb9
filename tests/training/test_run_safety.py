"""A run that fails leaves nothing behind but a resumable run; a diverging loss stops; resume says when it is done."""

from __future__ import annotations

import json

import pytest

from _synthetic_store import make_synthetic_store
from lidarodom.data.store import open_store
from lidarodom.models.checkpoint import load_checkpoint
from lidarodom.training.config import TrainConfig
from lidarodom.training.loop import TrainError, train


def _config(**over) -> TrainConfig:
    plain = {
        "model.kwargs": {"width": 8, "fc": 32, "dropout": 0.1},
        "data.batch_size": 16,
        "optim.epochs": 1,
        "run.precision": "fp32",
        "run.threads": 1,
        "data.rotation_columns": 0,
        "data.stop_prob": 0.0,
        "data.scale_prob": 0.0,
    }
    return TrainConfig().with_overrides(**{**plain, **over})


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return open_store(make_synthetic_store(tmp_path_factory.mktemp("safety") / "store", n_train=40, n_test=12))


def _stop_at(kind: str, epoch: int):
    def progress(event: dict) -> None:
        if event["event"] == kind and event.get("epoch") == epoch:
            raise KeyboardInterrupt  # a user's Ctrl-C, in the middle of an epoch

    return progress


def test_a_diverging_loss_stops_naming_the_step_and_the_setting(store, tmp_path):
    with pytest.raises(TrainError, match=r"loss is not finite at epoch 1, step \d+: .*lower optim.lr \(now 1e\+30\)"):
        train(store, tmp_path / "run", _config(**{"optim.lr": 1e30}))
    assert not (tmp_path / "run").exists()  # nothing half-written: no best.pt was ever promised


def test_a_failed_new_run_removes_what_it_wrote_and_only_that(store, tmp_path):
    with pytest.raises(KeyboardInterrupt):
        train(store, tmp_path / "new", _config(), progress=_stop_at("step", 1))
    assert not (tmp_path / "new").exists()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    with pytest.raises(KeyboardInterrupt):
        train(store, tmp_path / "mine", _config(), progress=_stop_at("step", 1), force=True)
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["notes.txt"]


def test_a_run_with_a_checkpoint_stays_resumable(store, tmp_path):
    with pytest.raises(KeyboardInterrupt):
        train(store, tmp_path / "run", _config(**{"optim.epochs": 2}), progress=_stop_at("step", 2))
    assert load_checkpoint(tmp_path / "run" / "last.pt").epoch == 1  # epoch 1's, kept
    result = train(store, tmp_path / "run", _config(**{"optim.epochs": 2}), resume=True)
    assert result.epochs == 2 and result.stopped == "completed"


def test_resume_of_a_finished_run_is_refused_and_epochs_extend_it(store, tmp_path):
    first = train(store, tmp_path / "run", _config())
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir() if p.is_file()}
    for epochs in (None, 1):
        with pytest.raises(TrainError, match="already trained 1 of 1 epochs; .*--epochs N with N > 1"):
            train(store, tmp_path / "run", _config(), resume=True, epochs=epochs)
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir() if p.is_file()} == before
    more = train(store, tmp_path / "run", _config(), resume=True, epochs=3)
    assert more.epochs == 3 and more.steps == 3 * first.steps
    assert json.loads((tmp_path / "run" / "config.json").read_text())["optim"]["epochs"] == 3
    rows = [json.loads(s) for s in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2, 3]

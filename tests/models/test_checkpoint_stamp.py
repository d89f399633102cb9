"""A checkpoint says which lidarodom wrote it (version and git commit); older files without it still load."""

from __future__ import annotations

import subprocess
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

import lidarodom
from lidarodom.models import create_model
from lidarodom.models import stamp as stamp_module
from lidarodom.models.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    Checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from lidarodom.models.stamp import checkout_commit

SHA = "0123456789abcdef0123456789abcdef01234567"


def _tiny_checkpoint() -> Checkpoint:
    torch.manual_seed(0)
    model = create_model("odonet", width=2, fc=4)
    return Checkpoint(
        model_name="odonet",
        model_kwargs={"width": 2, "fc": 4},
        spec={"name": "paper"},
        target_mean=[7.0, 0.0],
        target_std=[3.0, 0.2],
        model_state=model.state_dict(),
    )


@pytest.fixture
def no_subprocess(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the stamp must read .git itself, never run git")

    for name in ("run", "Popen", "check_output", "call"):
        monkeypatch.setattr(subprocess, name, refuse)


def test_a_saved_checkpoint_carries_the_version_and_the_commit(tmp_path, no_subprocess):
    ckpt = _tiny_checkpoint()
    path = save_checkpoint(ckpt, tmp_path / "a.pt")
    loaded = load_checkpoint(path)
    assert loaded.written_by == {"lidarodom": lidarodom.__version__, "commit": checkout_commit()}
    assert ckpt.written_by == {}  # the caller's object is left as it was
    assert torch.load(path, weights_only=True)["written_by"] == loaded.written_by


def test_outside_a_checkout_the_commit_is_none_without_failing(tmp_path, monkeypatch, no_subprocess):
    monkeypatch.setattr(stamp_module, "_CHECKOUT", tmp_path / "site-packages")  # no .git anywhere there
    path = save_checkpoint(_tiny_checkpoint(), tmp_path / "b.pt")
    assert load_checkpoint(path).written_by["commit"] is None
    assert load_checkpoint(path).written_by["lidarodom"] == lidarodom.__version__


def test_a_checkpoint_from_before_the_stamp_loads(tmp_path):
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **asdict(_tiny_checkpoint())}
    del payload["written_by"]
    torch.save(payload, tmp_path / "old.pt")
    old = load_checkpoint(tmp_path / "old.pt")
    assert old.written_by == {} and old.model_name == "odonet"
    assert load_checkpoint("default").written_by == {}  # the bundled file predates the stamp


def _git(root: Path, head: str) -> Path:
    git = root / ".git"
    (git / "refs" / "heads").mkdir(parents=True)
    (git / "HEAD").write_text(head + "\n")
    return git


def test_the_commit_of_a_branch_a_packed_ref_and_a_detached_head(tmp_path, no_subprocess):
    git = _git(tmp_path / "loose", "ref: refs/heads/main")
    (git / "refs" / "heads" / "main").write_text(SHA + "\n")
    assert checkout_commit(tmp_path / "loose") == SHA
    git = _git(tmp_path / "packed", "ref: refs/heads/dev")
    (git / "packed-refs").write_text(f"# pack-refs with: peeled\n{SHA} refs/heads/dev\n")
    assert checkout_commit(tmp_path / "packed") == SHA
    _git(tmp_path / "detached", SHA)
    assert checkout_commit(tmp_path / "detached") == SHA


def test_a_worktree_reads_its_branch_in_the_main_repository(tmp_path, no_subprocess):
    main = _git(tmp_path / "main", "ref: refs/heads/main")
    (main / "refs" / "heads" / "feature").write_text(SHA + "\n")
    wt_git = main / "worktrees" / "wt"
    wt_git.mkdir(parents=True)
    (wt_git / "HEAD").write_text("ref: refs/heads/feature\n")
    (wt_git / "commondir").write_text("../..\n")
    (tmp_path / "wt").mkdir()
    (tmp_path / "wt" / ".git").write_text(f"gitdir: {wt_git}\n")
    assert checkout_commit(tmp_path / "wt") == SHA


@pytest.mark.parametrize("head", ["ref: refs/heads/missing", "not a sha", ""])
def test_an_unreadable_head_gives_none(tmp_path, head):
    _git(tmp_path, head)
    assert checkout_commit(tmp_path) is None
    assert checkout_commit(tmp_path / "no-checkout-here") is None

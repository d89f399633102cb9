"""Round two of the bad-input battery: training, evaluation, calibration and checkpoints."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from _battery import Case, app, build, checkpoint, kitti, runner, store
from _synthetic_store import make_synthetic_store
from lidarodom.data.store import open_store
from lidarodom.models.checkpoint import load_checkpoint, save_checkpoint
from lidarodom.training.config import DataConfig
from lidarodom.training.split import make_split

FAST = '[run]\nprecision = "fp32"\ndevice = "cpu"\nthreads = 1\n[data]\nbatch_size = 16\n[optim]\nepochs = 1\n'


def _fast(tmp: Path) -> str:
    (tmp / "fast.toml").write_text(FAST)
    return str(tmp / "fast.toml")


def nothing_left(name: str):
    def check(tmp, _out):
        assert not (tmp / name).exists(), sorted(p.name for p in (tmp / name).iterdir())

    return check


# ----------------------------------------------------------------------------- 6: a split without a test part
def evaluate_split_without_test(tmp, _):
    for name in ("01", "02", "05"):
        kitti(tmp, name, n=5)
    build(tmp / "k", tmp / "st")
    ckpt = load_checkpoint(checkpoint(tmp / "m.pt"))
    ckpt.split = make_split(open_store(tmp / "st"), DataConfig(split="seq:01,02/05"))  # as train records it
    save_checkpoint(ckpt, tmp / "m.pt")
    return ["evaluate", str(tmp / "m.pt"), str(tmp / "st"), "--out", str(tmp / "R"), "--baseline", ""]


# ----------------------------------------------------------------------------- 7: evaluate on refitted drives
def evaluate_refitted_drive(tmp, _):
    st = store(tmp)
    refit = runner.invoke(app, ["refit-head", "default", str(st), "--out", str(tmp / "rh.pt"), "--epochs", "1"])
    assert refit.exit_code == 0, refit.output
    return ["evaluate", str(tmp / "rh.pt"), str(st), "--out", str(tmp / "R"), "--baseline", ""]


def evaluate_training_role(tmp, _):
    """A run's own training drive, asked for by --role: refused as calibrate refuses it."""
    st = open_store(store(tmp))
    ckpt = load_checkpoint(checkpoint(tmp / "m.pt"))
    ckpt.split = make_split(st, DataConfig())
    save_checkpoint(ckpt, tmp / "m.pt")
    return ["evaluate", str(tmp / "m.pt"), str(st.root), "--out", str(tmp / "R"), "--role", "train"]


# ----------------------------------------------------------------------------- 9: a training that diverges
def train_with(*extra: str):
    def setup(tmp, _):
        return ["train", str(store(tmp)), "--out", str(tmp / "run"), "--config", _fast(tmp), *extra]

    return setup


def corrupted_init(tmp, _):
    """8 kB of a weight tensor's bytes overwritten inside the checkpoint's zip (torch checks no CRC)."""
    path = checkpoint(tmp / "bad.pt")
    data = bytearray(path.read_bytes())
    big = max(zipfile.ZipFile(path).infolist(), key=lambda i: i.file_size)
    start = big.header_offset + 30 + len(big.filename) + len(big.extra) + 1000
    data[start : start + 8192] = np.random.default_rng(0).bytes(8192)
    path.write_bytes(bytes(data))
    return train_with("--init", str(path))(tmp, _)


def unreadable_init(tmp, _):
    path = checkpoint(tmp / "bad.pt")
    path.write_bytes(path.read_bytes()[:5000])
    return train_with("--init", str(path))(tmp, _)


# ----------------------------------------------------------------------------- 13: role-less pairs in a merged store
def merged_roleless(tmp, _):
    build(kitti(tmp, "07", n=12), tmp / "plain")  # a store without roles
    argv = ["merge", str(store(tmp)), str(tmp / "plain"), "--out", str(tmp / "m"), "--mix-sensors"]
    merged = runner.invoke(app, argv)
    assert merged.exit_code == 0, merged.output
    return ["train", str(tmp / "m"), "--out", str(tmp / "run"), "--config", _fast(tmp)]


def roleless_trained(tmp, _out):
    split = json.loads((tmp / "run" / "split.json").read_text())
    assert "07" in split["parts"]["train"] and "07" in split["parts"]["val"], split
    assert "train0" in split["parts"]["train"] and "test" in split["parts"]["test"], split
    # evaluate scores the run's test part: role test and the role-less sequence's last pairs
    argv = ["evaluate", str(tmp / "run" / "best.pt"), str(tmp / "m"), "--out", str(tmp / "R"), "--baseline", ""]
    result = runner.invoke(app, argv)
    assert result.exit_code == 0, result.output
    assert json.loads((tmp / "R" / "metrics.json").read_text())["sequences"] == ["07", "test"]


# ----------------------------------------------------------------------------- 20: resume a finished run
def resume_finished(*extra: str):
    def setup(tmp, _):
        argv = train_with()(tmp, _)
        first = runner.invoke(app, argv)
        assert first.exit_code == 0, first.output
        (tmp / "before").write_bytes((tmp / "run" / "last.pt").read_bytes())
        return [*argv, "--resume", *extra]

    return setup


def run_unchanged(tmp, _out):
    assert (tmp / "run" / "last.pt").read_bytes() == (tmp / "before").read_bytes()
    assert len((tmp / "run" / "metrics.jsonl").read_text().splitlines()) == 1


def run_extended(tmp, _out):
    assert load_checkpoint(tmp / "run" / "last.pt").epoch == 2
    rows = [json.loads(s) for s in (tmp / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2]
    assert json.loads((tmp / "run" / "config.json").read_text())["optim"]["epochs"] == 2


# ----------------------------------------------------------------------------- 28: calibrate on too few pairs
def calibrate_on(n_train: int, n_test: int):
    def setup(tmp, _):
        st = make_synthetic_store(tmp / "st", n_train=n_train, n_test=n_test)
        return ["calibrate", "default", str(st), "--out", str(tmp / "cal.pt")]

    return setup


def no_calibrated(tmp, _out):
    assert not (tmp / "cal.pt").exists()


CASES: dict[str, Case] = {
    "r2_06 evaluate a split without a test part": Case(
        evaluate_split_without_test, 1, ("--split", "seq:01,02/05", "no test part"), check=nothing_left("R")
    ),
    "r2_07a evaluate on the drives a head was refitted on": Case(
        evaluate_refitted_drive, 1, ("sequence test", "trained on", "--role"), check=nothing_left("R")
    ),
    "r2_07b evaluate --role train of the run's own store": Case(
        evaluate_training_role, 1, ("sequence train0", "trained on"), check=nothing_left("R")
    ),
    "r2_09a train --set optim.lr=inf": Case(
        train_with("--set", "optim.lr=inf"), 1, ("optim.lr", "finite"), check=nothing_left("run")
    ),
    "r2_09b a training whose loss goes non-finite": Case(
        train_with("--set", "optim.lr=1e30"),
        1,
        ("at epoch 1, step", "lower optim.lr (now 1e+30)"),
        absent=("Traceback", "completed"),
        check=nothing_left("run"),
    ),
    "r2_09c train --init a checkpoint with corrupted weights": Case(
        corrupted_init, 1, ("--init", "bad.pt", "not finite", "corrupt"), check=nothing_left("run")
    ),
    "r2_09d train --init an unreadable checkpoint": Case(
        unreadable_init, 1, ("--init", "bad.pt", "not a"), check=nothing_left("run")
    ),
    "r2_13 train on a merged store with role-less sequences": Case(
        merged_roleless, 0, ("07", "by time"), check=roleless_trained
    ),
    "r2_20a train --resume a finished run": Case(
        resume_finished("--epochs", "1"),
        1,
        ("already trained 1 of 1 epochs", "--epochs N with N > 1"),
        check=run_unchanged,
    ),
    "r2_20b train --resume a finished run, no --epochs": Case(
        resume_finished(), 1, ("already trained 1 of 1 epochs",), check=run_unchanged
    ),
    "r2_20c train --resume --epochs 2 trains one more": Case(
        resume_finished("--epochs", "2"), 0, ("epoch 2",), check=run_extended
    ),
    "r2_21 train --init default --model odonet": Case(
        train_with("--init", "default", "--model", "odonet"),
        1,
        ("--model odonet", "--init default", "corrnet"),
        check=nothing_left("run"),
    ),
    "r2_28a calibrate on 34 transitions": Case(
        calibrate_on(24, 12), 1, ("34 transitions", "at least 100"), check=no_calibrated
    ),
    "r2_28b calibrate on 1 transition": Case(calibrate_on(2, 1), 1, ("1 transition", "at least 100")),
}

"""`lidarodom predict`: the CSV on stdout for a pipe, --quiet, the file mode, part of a recording, the truth."""

from __future__ import annotations

import csv
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from _synthetic import expected_pose_labels, write_kitti_sequence
from lidarodom.cli import app
from lidarodom.image import PAPER_SPEC
from lidarodom.inference.recording import CSV_COLUMNS, TRUTH_COLUMNS
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint

SPEED, YAW_RATE, DT = 10.0, 0.2, 0.1
LIDARODOM = Path(sys.executable).parent / "lidarodom"


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    torch.manual_seed(0)
    kwargs = {"width": 8, "fc": 16, "sigma": True, "input_shape": [2, 8, 300]}
    net = create_model("odonet", **kwargs).eval()
    ckpt = Checkpoint("odonet", kwargs, PAPER_SPEC.model_dump(mode="json"), [8.0, 0.0], [4.0, 0.2], net.state_dict())
    return save_checkpoint(ckpt, tmp_path_factory.mktemp("model") / "model.pt")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec")
    write_kitti_sequence(root, "00", n=10, dt=DT, speed=SPEED, yaw_rate=YAW_RATE)
    write_kitti_sequence(root, "01", n=6, dt=DT, speed=SPEED, yaw_rate=YAW_RATE)
    return root


def _predict(recording: Path, model: Path, *args: str):
    result = CliRunner().invoke(app, ["predict", str(recording), "--model", str(model), "--no-row-check", *args])
    assert result.exit_code == 0, result.output
    return result


def _rows(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_the_csv_goes_to_stdout_for_a_pipe_and_the_messages_to_stderr(recording, model, tmp_path):
    command = f"'{LIDARODOM}' predict '{recording}' --model '{model}' --no-row-check --out - | head -3"
    done = subprocess.run(
        ["bash", "-c", f"set -o pipefail; {command}"], capture_output=True, text=True, cwd=tmp_path, timeout=300
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 3 and tuple(lines[0].split(",")) == CSV_COLUMNS + TRUTH_COLUMNS
    assert [line.split(",")[:2] for line in lines[1:]] == [["00", "1"], ["00", "2"]]
    assert "14 estimates from 16 frames" in done.stderr and "stdout" in done.stderr  # the summary
    assert "sequence 01" in done.stderr  # the progress bar
    assert not (tmp_path / "-").exists() and not any(tmp_path.iterdir())  # never a file named "-"


def test_quiet_prints_nothing_and_the_csv_is_written_with_the_umask(recording, model, tmp_path):
    out = tmp_path / "e.csv"
    command = f"umask 022; '{LIDARODOM}' predict '{recording}' --model '{model}' --no-row-check --out '{out}' --quiet"
    done = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and done.stdout == ""
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o644 and len(_rows(out)) == 14


def test_n_scans_after_a_jump_gives_estimates_for_exactly_those_frames(recording, model, tmp_path):
    out = tmp_path / "part.csv"
    _predict(recording, model, "--sequence", "00", "--n-scans", "5", "--jump", "2", "--out", str(out))
    rows = _rows(out)
    assert [(r["sequence"], r["frame"]) for r in rows] == [("00", "3"), ("00", "4"), ("00", "5"), ("00", "6")]
    assert [float(r["t"]) for r in rows] == pytest.approx([0.3, 0.4, 0.5, 0.6])
    both = tmp_path / "both.csv"
    _predict(recording, model, "--n-scans", "3", "--jump", "1", "--out", str(both))  # each sequence cut alike
    assert [(r["sequence"], r["frame"]) for r in _rows(both)] == [("00", "2"), ("00", "3"), ("01", "2"), ("01", "3")]


def test_a_bad_selection_exits_naming_what_there_is(recording, model, tmp_path):
    base = ["predict", str(recording), "--model", str(model), "--no-row-check", "--out", str(tmp_path / "x.csv")]
    unknown = CliRunner().invoke(app, [*base, "--sequence", "07"])
    assert unknown.exit_code == 1 and "no sequence '07'; the sequences are 00, 01" in unknown.output
    past = CliRunner().invoke(app, [*base, "--sequence", "01", "--jump", "6"])
    assert past.exit_code == 1 and "sequence 01: jump 6 skips past the end: it has 6 scan(s)" in past.output
    zero = CliRunner().invoke(app, [*base, "--n-scans", "0"])
    assert zero.exit_code == 2 and "--n-scans" in zero.output
    assert not (tmp_path / "x.csv").exists()


def test_the_truth_columns_hold_the_poses_motion(recording, model, tmp_path):
    out = tmp_path / "truth.csv"
    _predict(recording, model, "--out", str(out))
    rows = _rows(out)
    speed, yaw_rate = expected_pose_labels(DT, SPEED, YAW_RATE)
    assert [float(r["speed_kmh_true"]) for r in rows] == pytest.approx([speed * 3.6] * 14, abs=1e-3)
    assert [float(r["yaw_rate_degs_true"]) for r in rows] == pytest.approx([np.degrees(yaw_rate)] * 14, abs=1e-3)


def test_a_recording_without_poses_is_predicted_without_truth_columns(recording, model, tmp_path):
    bare = tmp_path / "bare"
    shutil.copytree(recording, bare)
    shutil.rmtree(bare / "dataset" / "poses")  # scans, times and calib only: a KITTI test sequence
    out = tmp_path / "bare.csv"
    result = _predict(bare, model, "--out", str(out))
    with out.open() as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == CSV_COLUMNS and len(_rows(out)) == 14
    assert "error" not in result.output.lower() and "no ground truth" in result.output


def test_a_smoothed_plot_differs_from_the_plain_one(recording, model, tmp_path):
    plain, smooth = tmp_path / "plain.png", tmp_path / "smooth.png"
    _predict(recording, model, "--sequence", "00", "--out", str(tmp_path / "a.csv"), "--plot", str(plain))
    _predict(recording, model, "--sequence", "00", "--out", str(tmp_path / "b.csv"), "--plot", str(smooth), "--smooth")
    assert plain.read_bytes()[:8] == smooth.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plain.read_bytes() != smooth.read_bytes()


def test_a_reader_that_stops_early_is_no_error(model, tmp_path):
    from _synthetic_store import make_synthetic_store

    store = make_synthetic_store(tmp_path / "long", n_train=1200, n_test=4)  # a CSV of ~130 kB: past a pipe's buffer
    command = f"'{LIDARODOM}' predict '{store}' --model '{model}' --no-row-check --out - | head -2"
    done = subprocess.run(["bash", "-c", f"set -o pipefail; {command}"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert len(done.stdout.splitlines()) == 2 and "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr
    assert "1,202 estimates" in done.stderr


def test_an_existing_bag_folder_is_refused_before_any_work_unless_force(recording, model, tmp_path):
    (tmp_path / "est").mkdir()  # the rosbag2 folder that --mcap est.mcap would write
    out = tmp_path / "e.csv"
    args = ["predict", str(recording), "--model", str(tmp_path / "no_such.pt"), "--out", str(out)]
    result = CliRunner().invoke(app, [*args, "--mcap", str(tmp_path / "est.mcap")], terminal_width=400)
    assert result.exit_code == 1 and "its rosbag2 folder" in result.output and "pass --force" in result.output
    assert "no_such.pt" not in result.output and not out.exists()  # refused before the model was even loaded
    forced = CliRunner().invoke(app, [*args, "--mcap", str(tmp_path / "est.mcap"), "--force"], terminal_width=400)
    assert forced.exit_code == 1 and "--model" in forced.output  # past the check: the writer decides with --force
    assert list((tmp_path / "est").iterdir()) == []


def test_force_replaces_the_bag_an_earlier_run_wrote_and_the_summary_names_the_folder(recording, model, tmp_path):
    args = ["--sequence", "01", "--out", str(tmp_path / "e.csv"), "--mcap", str(tmp_path / "est.mcap")]
    args += ["--sigma-speed-kmh", "2", "--sigma-yaw-degs", "1"]  # the test model records no validation RMS
    first = _predict(recording, model, *args)
    assert f"bag {tmp_path / 'est'}" in " ".join(first.output.split())
    (tmp_path / "e.csv").unlink()  # only the bag in the way
    again = CliRunner().invoke(app, ["predict", str(recording), "--model", str(model), "--no-row-check", *args])
    assert again.exit_code == 1 and "pass --force to replace a bag lidarodom wrote" in again.output
    _predict(recording, model, *args, "--force")
    assert sorted(p.name for p in (tmp_path / "est").iterdir()) == ["est.mcap", "metadata.yaml"]

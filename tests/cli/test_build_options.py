"""`lidarodom build`: its reader options come from the sources registry; --sequence/--n-scans/--jump pick scans."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from _synthetic import write_kitti_sequence
from lidarodom.cli import app
from lidarodom.sources import FORMATS
from lidarodom.sources.open_many import takers
from lidarodom.sources.reader_options import ReaderOptions

runner = CliRunner()


def test_every_reader_flag_is_an_option_of_a_registered_format() -> None:
    assert takers("gt") == ["pcap", "pcd"] and takers("scan_topic") == ["rosbag"]
    for option in ReaderOptions.model_fields:
        assert any(option in options for _, _, options in FORMATS.values()), option
    text = " ".join(runner.invoke(app, ["build", "--help"], env={"COLUMNS": "220"}).output.split())
    assert "--gt-time-offset <float> pcap: seconds added" in text and "--yaw-topic <str> rosbag: Imu topic" in text


def _frames(store: Path) -> dict[str, int]:
    info = json.loads(runner.invoke(app, ["info", str(store), "--json"]).stdout)
    return {s["name"]: s["frames"] for s in info["sequences"]}


def test_build_keeps_the_selected_scans_only(tmp_path: Path) -> None:
    write_kitti_sequence(tmp_path / "k", "00", n=10)
    write_kitti_sequence(tmp_path / "k", "01", n=10)
    args = ["build", str(tmp_path / "k"), "--workers", "1", "--sequence", "01", "--jump", "2", "--n-scans", "5"]
    result = runner.invoke(app, [*args, "--out", str(tmp_path / "st")], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert list(_frames(tmp_path / "st").values()) == [5]


def test_a_reader_flag_no_source_takes_is_refused_naming_who_takes_it(tmp_path: Path) -> None:
    write_kitti_sequence(tmp_path / "k", "00", n=4)
    args = ["build", str(tmp_path / "k"), "--out", str(tmp_path / "st"), "--scan-topic", "/points"]
    result = runner.invoke(app, args, terminal_width=400)
    assert result.exit_code == 1 and not (tmp_path / "st").exists()
    assert "--scan-topic /points: does not apply to" in result.output and "for rosbag recordings" in result.output

"""The command line: version, help, and the image command end to end."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

import lidarodom
from _shared import polar_points
from lidarodom.cli import app
from lidarodom.sources.kitti import write_kitti_bin

runner = CliRunner()
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and lidarodom.__version__ in result.output


def test_help_lists_every_command_with_a_line():
    result = runner.invoke(app, ["--help"], terminal_width=200)
    assert result.exit_code == 0
    names = [c.name or c.callback.__name__ for c in app.registered_commands]
    assert "image" in names
    for name in names:
        assert name in result.output


def test_every_command_help_has_a_worked_example():
    for command in app.registered_commands:
        name = command.name or command.callback.__name__.replace("_", "-")
        result = runner.invoke(app, [name, "--help"], terminal_width=200)
        assert result.exit_code == 0, name
        assert "Example" in result.output and f"lidarodom {name}" in result.output, name


def _scan_file(tmp_path):
    rng = np.random.default_rng(0)
    pts = polar_points(rng.uniform(0, 360, 5000), rng.uniform(-12, 4, 5000), rng.uniform(2, 60, 5000))
    scan = np.hstack([pts, rng.uniform(0, 1, (5000, 1))]).astype(np.float32)
    path = tmp_path / "000000.bin"
    write_kitti_bin(path, scan)
    return path, scan


def test_image_command_writes_a_png_and_the_array(tmp_path):
    scan_path, scan = _scan_file(tmp_path)
    out, npy = tmp_path / "fig" / "image.png", tmp_path / "image.npy"
    result = runner.invoke(app, ["image", str(scan_path), "--out", str(out), "--npy", str(npy)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == PNG_SIGNATURE and out.stat().st_size > 10_000
    from lidarodom.image import make_image

    np.testing.assert_array_equal(np.load(npy), make_image(scan))
    assert not list(out.parent.glob(".*"))  # no temporary file left behind


def test_image_command_with_previous_scan_and_other_spec(tmp_path):
    scan_path, _ = _scan_file(tmp_path)
    out = tmp_path / "pair.png"
    result = runner.invoke(
        app, ["image", str(scan_path), "--previous", str(scan_path), "--spec", "vlp16_rows", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "16×300" in result.output and out.read_bytes()[:8] == PNG_SIGNATURE


def test_image_command_names_a_truncated_file_and_fails(tmp_path):
    bad = tmp_path / "broken.bin"
    bad.write_bytes(b"\x00" * 18)
    result = runner.invoke(app, ["image", str(bad), "--out", str(tmp_path / "x.png")])
    assert result.exit_code != 0
    assert "broken.bin" in result.output and "multiple of 16" in result.output
    assert not (tmp_path / "x.png").exists()


def test_image_command_rejects_missing_file_and_unknown_spec(tmp_path):
    result = runner.invoke(app, ["image", str(tmp_path / "nope.bin")])
    assert result.exit_code != 0 and "nope.bin" in result.output
    scan_path, _ = _scan_file(tmp_path)
    result = runner.invoke(app, ["image", str(scan_path), "--spec", "wide"])
    assert result.exit_code != 0 and "unknown image spec" in result.output


def _refusal(capsys, *outputs, force=False) -> str:
    import typer

    from lidarodom.cli.common import check_outputs

    with pytest.raises(typer.Exit) as exit_info:
        check_outputs(*outputs, force=force)
    assert exit_info.value.exit_code == 1
    return " ".join(capsys.readouterr().err.split())


def test_check_outputs_refuses_each_bad_path_before_anything_is_written(tmp_path, capsys):
    from lidarodom.cli.common import OutputFile, check_outputs

    csv, png = OutputFile("--out", tmp_path / "e.csv", (".csv",)), OutputFile("--plot", None, (".png",))
    check_outputs(csv, png, force=False)  # new files, an output not asked for: fine
    same = OutputFile("--mcap", tmp_path / "sub" / ".." / "e.csv", (".csv",))
    assert "--out and --mcap both name" in _refusal(capsys, csv, same)
    (tmp_path / "d").mkdir()
    text = _refusal(capsys, OutputFile("--out", tmp_path / "d", (".csv",), "e.csv"))
    assert "is a folder" in text and str(tmp_path / "d" / "e.csv") in text
    text = _refusal(capsys, OutputFile("--plot", tmp_path / "p.txt", (".png", ".svg")))
    assert "--plot" in text and ".png or .svg" in text
    check_outputs(OutputFile("--plot", tmp_path / "P.PNG", (".png",)), force=False)  # the suffix's case is free
    (tmp_path / "e.csv").write_text("mine")
    assert "exists; pass --force" in _refusal(capsys, csv)
    check_outputs(csv, force=True)
    as_json = OutputFile("--out", tmp_path / "e.csv", (".json",))
    assert "this output is written as .json" in _refusal(capsys, as_json, force=True)
    assert (tmp_path / "e.csv").read_text() == "mine"


def test_units_in_square_brackets_survive_rich_markup():
    """Rich reads "[s]" or "[km/h]" as a markup tag and drops it: help texts and table headers escape them."""
    from types import SimpleNamespace

    from rich.console import Console

    from lidarodom.cli.common import summary_table
    from lidarodom.training.progress_view import run_table

    result = runner.invoke(app, ["live", "--help"], env={"COLUMNS": "250"})
    text = " ".join(result.output.split())
    assert "sensor_time [s], speed_kmh" in text and "dt [s]" in text and "azimuth [deg]" in text
    row = {"epoch": 3, "val_rms_speed_kmh": 1.5, "val_rms_yaw_degs": 0.9}
    console = Console(width=200, record=True)
    console.print(summary_table(**run_table(SimpleNamespace(run_dir="run", stopped="completed", best=row, last=row))))
    rendered = console.export_text()
    assert "val RMS speed [km/h]" in rendered and "val RMS yaw rate [deg/s]" in rendered


def test_check_outputs_refuses_an_existing_bag_folder_of_an_mcap_output(tmp_path, capsys):
    from lidarodom.cli.common import MCAP_SUFFIXES, OutputFile, check_outputs

    mcap = OutputFile("--mcap", tmp_path / "est.mcap", MCAP_SUFFIXES)
    check_outputs(mcap, force=False)  # no folder yet: fine
    (tmp_path / "est").mkdir()
    assert f"its rosbag2 folder {tmp_path / 'est'} exists; pass --force" in _refusal(capsys, mcap)
    check_outputs(mcap, force=True)  # the writer then replaces only a bag lidarodom wrote

"""``lidarodom simulate`` end to end on the tiny preset."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from lidarodom.cli import app


def test_simulate_tiny_with_preview(tmp_path):
    out = tmp_path / "sim"
    result = CliRunner().invoke(app, ["simulate", "--preset", "tiny", "--out", str(out), "--seed", "2", "--preview"])
    assert result.exit_code == 0, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 2 and len(manifest["sequences"]) == 2
    assert (out / "preview.png").stat().st_size > 10_000
    assert "km" in result.output and "deg/s" in result.output


def test_bad_arguments_fail_clearly(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["simulate", "--preset", "huge", "--out", str(tmp_path / "x")])
    assert result.exit_code != 0 and "unknown preset" in result.output
    result = runner.invoke(
        app, ["simulate", "--preset", "tiny", "--sensor", "hdl64", "--pcap", "--out", str(tmp_path / "y")]
    )
    assert result.exit_code != 0 and "VLP-16" in result.output
    assert not (tmp_path / "y" / "manifest.json").exists()

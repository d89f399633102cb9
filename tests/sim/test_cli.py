"""``lidarodom simulate`` end to end on the tiny preset."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from lidarodom.cli import app


@pytest.mark.slow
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


@pytest.mark.slow
def test_simulate_wide_with_and_without_a_sensor(tmp_path, monkeypatch):
    import lidarodom.sim as sim_package

    real = sim_package.make_preset

    def short(name, **kwargs):  # three of the wide preset's road drives, 5 frames each (no town: seconds)
        cfg = real(name, **kwargs)
        keep = ("04", "05", "10")
        cfg.drives = [d.model_copy(update={"n_frames": 5}) for d in cfg.drives if d.sequence in keep]
        return cfg

    monkeypatch.setattr(sim_package, "make_preset", short)
    runner = CliRunner()
    help_text = runner.invoke(app, ["simulate", "--help"]).output
    assert "--preset wide --store wide.store" in help_text
    for sensor in (None, "os1-64"):
        out = tmp_path / f"wide-{sensor}"
        args = ["simulate", "--preset", "wide", "--out", str(out)] + (["--sensor", sensor] if sensor else [])
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        manifest = json.loads((out / "manifest.json").read_text())
        seqs = manifest["sequences"]
        assert [s["role"] for s in seqs] == ["train", "train", "test"]
        assert [s["scene"] for s in seqs] == ["fields", "carpark", "avenue"]
        assert all(1.4 <= s["mount"]["height_m"] <= 2.2 for s in seqs)
        if sensor is None:
            assert manifest["sensor"] == "mixed" and seqs[-1]["sensor"] == "os1-128"
        else:
            assert manifest["sensor"] == sensor and {s["sensor"] for s in seqs} == {sensor}
        assert {s["frame_areas"] for s in seqs} == {"FFFFF", "PPPPP", "TTTTT"}


def test_a_stream_that_fails_leaves_no_side_files_behind(tiny_sim, tmp_path, monkeypatch):
    import pytest

    import lidarodom.data.build as build
    from lidarodom.sim.to_store import stream_to_store

    def fails(*_args, **_kwargs):
        raise ValueError("render failed")

    monkeypatch.setattr(build, "build_store", fails)  # after the side files are written
    with pytest.raises(ValueError, match="render failed"):
        stream_to_store(tiny_sim, tmp_path / "st")
    assert not (tmp_path / "st").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="render failed"):
        stream_to_store(tiny_sim, tmp_path / "empty")
    assert list((tmp_path / "empty").iterdir()) == []  # the folder was the user's: kept, and left empty

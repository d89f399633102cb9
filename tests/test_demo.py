"""The demo pipeline end to end on the simulator's ``tiny`` preset (skipped without the simulator)."""

from __future__ import annotations

import json

import pytest

from lidarodom.data.store import open_store
from lidarodom.training.config import load_config

pytest.importorskip("lidarodom.sim", reason="the simulator (lidarodom.sim) is not installed")


def test_demo_pipeline_on_the_tiny_preset(tmp_path):
    from lidarodom.demo import _simulate, run_demo

    cfg = load_config("demo").with_overrides(
        **{
            "model.kwargs": {"width": 8, "fc": 32},
            "optim.epochs": 2,
            "data.batch_size": 32,
            "run.threads": 1,
            "run.precision": "fp32",  # numerics that do not depend on the CPU's bf16
        }
    )
    events = []
    result = run_demo(tmp_path / "demo", preset="tiny", config=cfg, progress=events.append)  # sized by work
    assert json.loads((tmp_path / "demo" / "run" / "config.json").read_text())["optim"]["time_budget_s"] is None
    assert {e["stage"] for e in events} >= {"simulate", "train", "evaluate"}
    for name in ("speed_plot", "yaw_rate_plot", "report", "metrics"):
        assert result.files[name].is_file() and result.files[name].stat().st_size > 0
    metrics = json.loads(result.files["metrics"].read_text())
    assert metrics["paper_test_rms"] == {"speed_kmh": 3.61, "yaw_rate_degs": 2.8}
    assert metrics["test"]["speed_kmh"]["n"] == 39, "the tiny test drive's 39 pairs"
    assert set(result.by_area) <= {"A", "B"} and result.test["speed_kmh"]["rms"] >= 0
    assert "paper" in result.files["report"].read_text()
    evaluation = result.files["evaluation"]  # the one evaluation code path, its whole report folder
    for name in ("predictions.csv", "predictions_constant.csv", "metrics.json", "report.html", "scatter.png"):
        assert (evaluation / name).is_file(), name
    evaluated = json.loads((evaluation / "metrics.json").read_text())
    assert set(evaluated["models"]) == {"network", "filtered", "smoothed", "constant", "zero"}, (
        "no KISS-ICP in the demo"
    )
    network = evaluated["models"]["network"]
    assert result.filtered == evaluated["models"]["filtered"]["overall"]
    assert result.smoothed == evaluated["models"]["smoothed"]["overall"]
    assert metrics["test"] == network["overall"] and result.test["speed_kmh"]["rms"] == evaluated["speed_rms_kmh"]
    assert result.by_area == {a: m for a, m in network["per_area"].items() if a != "unknown"}
    assert len((evaluation / "predictions.csv").read_text().splitlines()) == 1 + 39
    store = tmp_path / "demo" / "store"
    before = (store / "store.json").stat().st_mtime_ns
    _simulate(store, "tiny", 0, None)  # a re-run reuses a complete simulation of the same preset and seed
    assert (store / "store.json").stat().st_mtime_ns == before
    _simulate(store, "tiny", 1, None)  # another seed: simulated afresh, never appended to the old drives
    assert json.loads((store / "demo.json").read_text())["seed"] == 1 and len(open_store(store).sequences) == 2

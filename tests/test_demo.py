"""The demo pipeline end to end on the simulator's ``tiny`` preset (skipped without the simulator)."""

from __future__ import annotations

import json

import pytest

from lidarodom.data.store import open_store
from lidarodom.demo import DEMO_FOLDER_MARKER, check_demo_folder
from lidarodom.training.config import load_config

pytest.importorskip("embreex", reason="the simulator's ray casting needs the 'sim' extra (embreex)")


@pytest.mark.slow
def test_demo_pipeline_on_the_tiny_preset(tmp_path):
    from lidarodom.demo import _simulate, run_demo

    # the demo-scratch recipe, small: the demo recipe fine-tunes the bundled network, whose size is fixed
    cfg = load_config("demo-scratch").with_overrides(
        **{
            "model.kwargs": {"width": 8, "fc": 32, "sigma": True},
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
    assert metrics["test"] == network["overall"] and result.test["speed_kmh"]["rms"] == evaluated["speed_kmh_rms"]
    assert result.by_area == {a: m for a, m in network["per_area"].items() if a != "unknown"}
    assert len((evaluation / "predictions.csv").read_text().splitlines()) == 1 + 39
    store = tmp_path / "demo" / "store"
    before = (store / "store.json").stat().st_mtime_ns
    _simulate(store, "tiny", 0, None)  # a re-run reuses a complete simulation of the same preset and seed
    assert (store / "store.json").stat().st_mtime_ns == before
    _simulate(store, "tiny", 1, None)  # another seed: simulated afresh, never appended to the old drives
    assert json.loads((store / "demo.json").read_text())["seed"] == 1 and len(open_store(store).sequences) == 2
    assert (tmp_path / "demo" / DEMO_FOLDER_MARKER).is_file()
    check_demo_folder(tmp_path / "demo")  # the demo's own folder is reused without --force


def test_demo_folder_check_refuses_a_users_folder_and_reuses_its_own(tmp_path):
    check_demo_folder(tmp_path / "new")  # absent
    (tmp_path / "empty").mkdir()
    check_demo_folder(tmp_path / "empty")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "metrics.json").write_text("{}")
    with pytest.raises(ValueError, match=r"--out .*mine: not empty and not a lidarodom demo folder .*--force"):
        check_demo_folder(mine)
    check_demo_folder(mine, force=True)
    (mine / DEMO_FOLDER_MARKER).write_text("not the demo's mark")
    with pytest.raises(ValueError, match="metrics.json"):
        check_demo_folder(mine)
    (mine / DEMO_FOLDER_MARKER).write_text(json.dumps({"format": "lidarodom-demo", "version": 1}))
    check_demo_folder(mine)
    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        check_demo_folder(tmp_path / "f", force=True)


def test_run_demo_refuses_a_users_folder_before_writing(tmp_path):
    from lidarodom.demo import run_demo

    (tmp_path / "mine" / "run").mkdir(parents=True)
    (tmp_path / "mine" / "run" / "best.pt").write_text("my model")
    with pytest.raises(ValueError, match="--force"):
        run_demo(tmp_path / "mine", preset="tiny")
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["run"]
    assert (tmp_path / "mine" / "run" / "best.pt").read_text() == "my model"

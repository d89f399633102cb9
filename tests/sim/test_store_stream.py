"""Streaming a simulation into the store gives the store that `lidarodom build` makes of its KITTI folder."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lidarodom.cli import app
from lidarodom.data.build import build_store
from lidarodom.data.store import open_store
from lidarodom.image import get_spec
from lidarodom.sim.to_store import open_sim, stream_to_store
from lidarodom.sources import open_source
from lidarodom.sources.base import SourceError

SPEC = get_spec("paper")


@pytest.fixture(scope="module")
def both_stores(tmp_path_factory, tiny_sim, tiny_out):
    root = tmp_path_factory.mktemp("stores")
    kitti_dir, _ = tiny_out
    build_store(open_source(kitti_dir, "kitti"), root / "built", spec=SPEC, workers=1)
    folder, reports = stream_to_store(tiny_sim, root / "streamed", spec=SPEC)
    return open_store(root / "built"), open_store(root / "streamed"), folder, reports


@pytest.mark.slow
def test_streamed_store_equals_the_store_built_from_the_kitti_layout(both_stores):
    built, streamed, _, reports = both_stores
    assert [r.status for r in reports] == ["built", "built"]
    assert [s.name for s in streamed.sequences] == [s.name for s in built.sequences] == ["00", "01"]
    for a, b in zip(built.sequences, streamed.sequences):
        assert (a.role, a.n_frames, a.entry["label_source"]) == (b.role, b.n_frames, b.entry["label_source"])
        assert a.entry["time_reference"] == b.entry["time_reference"]
        np.testing.assert_array_equal(np.asarray(a.images), np.asarray(b.images))
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.frames, b.frames)
        np.testing.assert_array_equal(a.areas, b.areas)
        np.testing.assert_allclose(a.labels, b.labels, rtol=0, atol=1e-9, equal_nan=True)
        assert np.isfinite(b.labels[1:]).all() and np.isnan(b.labels[0]).all()
        assert b.entry["format"] == "sim" and a.entry["format"] == "kitti"
    assert [s.role for s in streamed.sequences] == ["train", "test"]
    assert set(streamed.sequence("00").areas) == {"A"} and set(streamed.sequence("01").areas) == {"B"}
    info_a, info_b = built.info(), streamed.info()
    assert info_a["pairs"] == info_b["pairs"] and info_a["label_ranges"] == info_b["label_ranges"]


@pytest.mark.slow
def test_one_drive_alone_is_the_same_drive_and_an_unknown_one_is_named(both_stores, tiny_sim, tmp_path):
    from lidarodom.sim import Simulation

    _, streamed, _, _ = both_stores
    fresh = Simulation(tiny_sim.config)  # nothing rendered before: the drive alone, from its seed
    stream_to_store(fresh, tmp_path / "test_only", spec=SPEC, drives=["01"])
    alone = open_store(tmp_path / "test_only")
    assert [(s.name, s.role) for s in alone.sequences] == [("01", "test")]
    whole = streamed.sequences[1]
    np.testing.assert_array_equal(np.asarray(alone.sequences[0].images), np.asarray(whole.images))
    np.testing.assert_array_equal(alone.sequences[0].times, whole.times)
    with pytest.raises(ValueError, match="drives 07: not in this simulation"):
        stream_to_store(tiny_sim, tmp_path / "none", spec=SPEC, drives=["01", "07"])
    assert not (tmp_path / "none").exists()  # refused before anything is written
    for bad in ("01", []):
        with pytest.raises(ValueError, match="drives"):
            stream_to_store(tiny_sim, tmp_path / "bad", spec=SPEC, drives=bad)
    assert not (tmp_path / "bad").exists()


def test_streamed_store_keeps_the_side_files_but_no_scans(both_stores):
    _, streamed, folder, _ = both_stores
    assert not list(streamed.root.rglob("*.bin"))
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["scans"].startswith("none") and len(manifest["sequences"]) == 2
    for name in ("00", "01"):
        seq_dir = folder / "dataset" / "sequences" / name
        assert {p.name for p in seq_dir.iterdir()} == {"times.txt", "calib.txt", "imu.csv"}
        assert streamed.sequence(name).entry["path"] == str(seq_dir)


def test_streaming_again_is_idempotent(both_stores, tiny_sim):
    _, streamed, folder, _ = both_stores
    again_folder, reports = stream_to_store(tiny_sim, streamed.root, spec=SPEC)
    assert again_folder == folder and [r.status for r in reports] == ["already in store"] * 2
    assert len(open_store(streamed.root).sequences) == 2


def test_raw_scans_come_back_by_re_simulating(both_stores, tiny_out):
    """What KISS-ICP needs: the scans of a streamed sequence, identical to the written .bin files."""
    _, streamed, _, _ = both_stores
    kitti_dir, _ = tiny_out
    (replayed,) = open_sim(streamed.sequence("01").entry["path"])
    assert replayed.name == "01" and len(replayed) == 40
    for k in (0, 17, 39):
        written = np.fromfile(kitti_dir / "dataset" / "sequences" / "01" / "velodyne" / f"{k:06d}.bin", "<f4")
        np.testing.assert_array_equal(replayed.read_points(k), written.reshape(-1, 4))


def test_a_changed_simulator_is_refused_when_re_simulating(both_stores, tmp_path):
    _, _, folder, _ = both_stores
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["sequences"][0]["fingerprint"] = "0" * 16
    fake = tmp_path / "sim"
    (fake / "dataset").mkdir(parents=True)
    (fake / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SourceError, match="does not reproduce"):
        open_sim(fake)


@pytest.mark.slow
def test_cli_streams_into_a_store(tmp_path):
    store = tmp_path / "tiny.store"
    result = CliRunner().invoke(app, ["simulate", "--preset", "tiny", "--seed", "2", "--store", str(store)])
    assert result.exit_code == 0, result.output
    assert "km" in result.output and "deg/s" in result.output and "frames/s" in result.output
    opened = open_store(store)
    assert [s.n_frames for s in opened.sequences] == [60, 40] and not list(store.rglob("*.bin"))


def test_cli_refuses_contradictory_outputs(tmp_path):
    runner = CliRunner()
    both = runner.invoke(
        app, ["simulate", "--preset", "tiny", "--out", str(tmp_path / "o"), "--store", str(tmp_path / "s")]
    )
    assert both.exit_code != 0 and "exactly one" in both.output
    pcap = runner.invoke(app, ["simulate", "--preset", "tiny", "--store", str(tmp_path / "s"), "--pcap"])
    assert pcap.exit_code != 0 and "--out" in pcap.output
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_kiss_icp_gets_the_raw_scans_of_a_streamed_store(both_stores, tiny_out):
    """The evaluate baselines re-read scans with open_source(path, format="sim"): they are re-simulated."""
    from lidarodom.evaluation.baselines import scans_of

    _, streamed, _, _ = both_stores
    scans, times, frames = scans_of(streamed, "00")
    kitti_dir, _ = tiny_out
    np.testing.assert_array_equal(times, streamed.sequence("00").times)
    written = np.fromfile(kitti_dir / "dataset" / "sequences" / "00" / "velodyne" / f"{frames[-1]:06d}.bin", "<f4")
    np.testing.assert_array_equal(list(scans)[-1], written.reshape(-1, 4))  # streamed, one scan at a time

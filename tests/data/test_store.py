"""The dataset store: round trip, append, idempotence, atomicity, versions, dtypes, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from _synthetic import synthetic_scan, write_kitti_sequence
from lidarodom.cli import app
from lidarodom.data import build_pool
from lidarodom.data.build import build_store
from lidarodom.data.store import StoreError, open_store
from lidarodom.data.store_writer import StoreWriter
from lidarodom.image import ImageSpec, get_spec, make_image
from lidarodom.sources import open_source


@pytest.fixture()
def two_sequences(tmp_path):
    write_kitti_sequence(tmp_path / "src", "00", n=6)
    write_kitti_sequence(tmp_path / "src", "01", n=5, yaw_rate=-0.1)
    return tmp_path / "src"


def test_round_trip_images_times_frames_labels_provenance(two_sequences, tmp_path):
    build_store(open_source(two_sequences), tmp_path / "s", workers=1)
    store = open_store(tmp_path / "s")
    assert store.spec == ImageSpec() and store.image_dtype == "float16"
    s = store.sequence("01")
    assert s.images.dtype == np.float16 and s.images.shape == (5, 8, 300)
    assert isinstance(s.images, np.memmap)
    expected = make_image(synthetic_scan(1000 + 3), spec=store.spec)
    # float16 keeps 11 significant bits: error <= 2**-12 on values in [0, 1]
    assert np.abs(s.images[3].astype(np.float32) - expected).max() <= 2.0**-12
    np.testing.assert_allclose(s.times, np.arange(5) * 0.1, atol=1e-6)
    assert list(s.frames) == [0, 1, 2, 3, 4] and np.isnan(s.labels[0]).all()
    assert s.labels[1, 1] == pytest.approx(-0.1, rel=1e-6)
    assert s.meta["format"] == "kitti" and s.meta["path"].endswith("sequences/01")
    assert s.meta["summary"]["pairs"] == 4


def test_building_twice_does_not_duplicate_and_appending_adds(two_sequences, tmp_path):
    seqs = open_source(two_sequences)
    build_store(seqs[:1], tmp_path / "s", workers=1)
    reports = build_store(seqs, tmp_path / "s", workers=1)
    assert [r.status for r in reports] == ["already in store", "built"]
    build_store(open_source(two_sequences), tmp_path / "s", workers=1)
    store = open_store(tmp_path / "s")
    assert [s.name for s in store.sequences] == ["00", "01"] and store.n_frames == 11


def test_a_killed_build_never_leaves_a_complete_looking_sequence(two_sequences, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = build_pool.make_image

    def dies_on_second_sequence(points, *, spec):
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt  # as if killed in the middle of sequence 01
        return real(points, spec=spec)

    monkeypatch.setattr(build_pool, "make_image", dies_on_second_sequence)
    with pytest.raises(KeyboardInterrupt):
        build_store(open_source(two_sequences), tmp_path / "s", workers=1)
    store = open_store(tmp_path / "s")
    assert [s.name for s in store.sequences] == ["00"]  # 01 is not listed, its temp folder is gone
    assert not list((tmp_path / "s").glob(".tmp-*"))
    monkeypatch.undo()
    reports = build_store(open_source(two_sequences), tmp_path / "s", workers=1)
    assert [r.status for r in reports] == ["already in store", "built"]


def test_the_same_recording_with_other_options_is_refused(tmp_path):
    write_kitti_sequence(tmp_path / "src", "00", n=4, imu=True)
    build_store(open_source(tmp_path / "src"), tmp_path / "s", workers=1)
    with pytest.raises(StoreError, match="already stored with other options"):
        build_store(open_source(tmp_path / "src", labels="poses"), tmp_path / "s", workers=1)
    assert len(open_store(tmp_path / "s").sequences) == 1


def test_a_store_without_index_is_not_a_store(tmp_path):
    (tmp_path / "s").mkdir()
    with pytest.raises(StoreError, match="no store.json.*unfinished build"):
        open_store(tmp_path / "s")


def test_other_version_and_other_spec_are_errors(two_sequences, tmp_path):
    build_store(open_source(two_sequences), tmp_path / "s", workers=1)
    with pytest.raises(StoreError, match="built with ImageSpec 'paper'"):
        build_store(open_source(two_sequences), tmp_path / "s", spec=get_spec("full360"), workers=1)
    index = json.loads((tmp_path / "s" / "store.json").read_text())
    index["version"] = 99
    (tmp_path / "s" / "store.json").write_text(json.dumps(index))
    with pytest.raises(StoreError, match="store version 99"):
        open_store(tmp_path / "s")


def test_one_writer_at_a_time(tmp_path):
    with StoreWriter(tmp_path / "s", spec=ImageSpec()), pytest.raises(StoreError, match="another build"):
        StoreWriter(tmp_path / "s", spec=ImageSpec())


@pytest.mark.parametrize("dtype, tol", [("float32", 0.0), ("uint8", 0.5 / 255 + 1e-7)])
def test_image_dtypes(two_sequences, tmp_path, dtype, tol):
    build_store(open_source(two_sequences), tmp_path / "s", workers=1, image_dtype=dtype)
    s = open_store(tmp_path / "s").sequence("00")
    from lidarodom.data.store import decode_images

    expected = make_image(synthetic_scan(2), spec=ImageSpec())
    assert np.abs(decode_images(s.images[2:3])[0] - expected).max() <= tol


@pytest.mark.parametrize("executor", ["process", "thread"])
@pytest.mark.slow
def test_parallel_build_equals_serial(two_sequences, tmp_path, executor):
    build_store(open_source(two_sequences), tmp_path / "a", workers=1)
    build_store(open_source(two_sequences), tmp_path / "b", workers=2, executor=executor)
    a, b = open_store(tmp_path / "a"), open_store(tmp_path / "b")
    assert len(a.sequences) == len(b.sequences) == 2
    for sa, sb in zip(a.sequences, b.sequences):
        np.testing.assert_array_equal(sa.images, sb.images)
        np.testing.assert_array_equal(sa.labels, sb.labels)


def test_info_totals(two_sequences, tmp_path):
    build_store(open_source(two_sequences), tmp_path / "s", workers=1)
    info = open_store(tmp_path / "s").info()
    assert info["frames"] == 11 and info["pairs"] == 9 and len(info["sequences"]) == 2
    assert info["distance_m"] == pytest.approx(0.9 * 10.0, rel=1e-3)
    assert info["label_ranges"]["yaw_rate_rads"] == pytest.approx([-0.1, 0.2], rel=1e-6)
    assert info["spec"]["name"] == "paper"


def test_cli_build_and_info(two_sequences, tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["build", str(two_sequences), "--out", str(tmp_path / "s"), "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "build summary" in res.output
    res = runner.invoke(app, ["info", str(tmp_path / "s"), "--json"])
    assert res.exit_code == 0 and json.loads(res.output)["pairs"] == 9
    res = runner.invoke(app, ["info", str(tmp_path / "s")])
    assert res.exit_code == 0 and "total" in res.output
    res = runner.invoke(app, ["info", str(tmp_path / "nothing")])
    assert res.exit_code != 0 and "not a lidarodom store" in " ".join(res.output.split())
    res = runner.invoke(app, ["build", str(tmp_path / "nowhere"), "--out", str(tmp_path / "t")])
    assert res.exit_code != 0 and "no such file" in " ".join(res.output.split())


KILLED_BUILD = """
import sys, time
from lidarodom.data.build import build_store
from lidarodom.sources import open_source
from lidarodom.sources.kitti import KittiOdometrySequence

class Slow(KittiOdometrySequence):
    def read_points(self, i):
        if self.name == "01" and i == 3:
            time.sleep(60)  # killed here, in the middle of sequence 01
        return super().read_points(i)

seqs = open_source(sys.argv[1])
for s in seqs:
    s.__class__ = Slow
build_store(seqs, sys.argv[2], workers=1)
"""


@pytest.mark.slow
def test_a_build_killed_by_sigkill_leaves_only_complete_sequences(two_sequences, tmp_path):
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-c", KILLED_BUILD, str(two_sequences), str(tmp_path / "s")])
    try:
        deadline = time.monotonic() + 30
        while not list((tmp_path / "s").glob(".tmp-seq-01-*")) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
    finally:
        proc.kill()
        proc.wait()
    assert list((tmp_path / "s").glob(".tmp-seq-01-*")), "the build never reached sequence 01"
    assert [s.name for s in open_store(tmp_path / "s").sequences] == ["00"]
    reports = build_store(open_source(two_sequences), tmp_path / "s", workers=1)
    assert [r.status for r in reports] == ["already in store", "built"]
    assert not list((tmp_path / "s").glob(".tmp-*"))

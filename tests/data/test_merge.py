"""`lidarodom merge`: several stores copied into one; repeated names kept apart by key; nothing half-copied."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from _synthetic_store import make_synthetic_store
from lidarodom.cli import app
from lidarodom.data.merge import merge_stores
from lidarodom.data.store import StoreError, open_store
from lidarodom.data.store_writer import StoreWriter
from lidarodom.image import ImageSpec
from lidarodom.training.config import DataConfig
from lidarodom.training.split import make_split, split_datasets


@pytest.fixture
def two_stores(tmp_path):
    """Two stores whose sequences share names (train0, test) but not keys."""
    a = make_synthetic_store(tmp_path / "a.store", n_train=40, n_test=20, seed=0)
    b = make_synthetic_store(tmp_path / "b.store", n_train=30, n_test=20, seed=5)
    return a, b


def test_every_sequence_is_copied_as_stored_and_a_repeat_copies_nothing(two_stores, tmp_path):
    a, b = two_stores
    out = tmp_path / "ab.store"
    rows = merge_stores([a, b], out)
    assert [r.status for r in rows] == ["copied"] * 4
    merged = open_store(out)
    assert [s.name for s in merged.sequences] == ["train0", "test", "train0", "test"]
    for source in (open_store(a), open_store(b)):
        for seq in source.sequences:
            copy = merged.sequence(seq.key)
            assert copy.role == seq.role
            for name in ("images", "times", "frames", "labels", "areas"):
                np.testing.assert_array_equal(getattr(copy, name), getattr(seq, name))
    again = merge_stores([a, b], out)
    assert [r.status for r in again] == ["already in store"] * 4
    assert len(open_store(out).sequences) == 4


def test_repeated_names_split_and_train_apart(two_stores, tmp_path):
    a, b = two_stores
    merge_stores([a, b], tmp_path / "ab.store")
    merged = open_store(tmp_path / "ab.store")
    train_keys = {s.key for s in merged.sequences if s.role == "train"}
    roles = make_split(merged, DataConfig())
    assert set(roles["train_keys"]) == train_keys
    train, _, test = split_datasets(merged, DataConfig(mirror=False), roles)
    assert test.n_pairs == sum(s.n_frames - 1 for s in merged.sequences if s.role == "test")
    # by time: each sequence gets its own cut, even where two share a name
    by_time = make_split(merged, DataConfig(split="time"))
    assert set(by_time["parts"]["train"]) == {f"{s.name}@{s.key}" for s in merged.sequences}
    assert set(by_time["train_keys"]) == {s.key for s in merged.sequences}
    first, second = (by_time["parts"]["train"][merged.label(s)] for s in merged.sequences[::2])
    assert first != second  # 40 and 30 frames: each cut is its own sequence's
    train, val, test = split_datasets(merged, DataConfig(split="time", mirror=False), by_time)
    n_pairs = sum(s.n_frames - 1 for s in merged.sequences)
    assert train.n_pairs + val.n_pairs + test.n_pairs == n_pairs


def test_another_spec_or_sensor_or_itself_is_refused(two_stores, tmp_path):
    a, _ = two_stores
    other = make_synthetic_store(tmp_path / "wide.store", spec=ImageSpec(n_rows=4), n_train=20, n_test=10)
    with pytest.raises(StoreError, match="ImageSpec") as err:
        merge_stores([a, other], tmp_path / "x.store")
    assert str(other) in str(err.value)
    with pytest.raises(StoreError, match="into itself"):
        merge_stores([a], a)
    tagged = tmp_path / "hdl.store"
    with StoreWriter(tagged, spec=ImageSpec()) as w:
        seq = w.sequence("h1", {"name": "00", "path": "x", "format": "synthetic", "sensor": "hdl64e"})
        seq.append(np.zeros((3, 8, 300)), [0.0, 0.1, 0.2], [0, 1, 2])
        seq.commit(np.array([[np.nan] * 2, [1.0, 0.0], [1.0, 0.0]]), label_source="synthetic")
    with StoreWriter(tmp_path / "vlp.store", spec=ImageSpec()) as w:
        seq = w.sequence("v1", {"name": "00", "path": "y", "format": "synthetic", "sensor": "vlp16"})
        seq.append(np.zeros((3, 8, 300)), [0.0, 0.1, 0.2], [0, 1, 2])
        seq.commit(np.array([[np.nan] * 2, [1.0, 0.0], [1.0, 0.0]]), label_source="synthetic")
    with pytest.raises(StoreError, match="mix sensors"):
        merge_stores([tagged, tmp_path / "vlp.store"], tmp_path / "mixed.store")
    merge_stores([tagged, tmp_path / "vlp.store"], tmp_path / "m2", mix_sensors=True)
    assert open_store(tmp_path / "m2").sensors == ["hdl64e", "vlp16"]


def test_a_copy_that_fails_midway_leaves_nothing_listed_or_behind(two_stores, tmp_path, monkeypatch):
    a, b = two_stores
    out = tmp_path / "ab.store"
    merge_stores([a], out)
    real_copytree = shutil.copytree

    def copy_then_fail(src, dst, **kw):
        real_copytree(src, dst, **kw)
        raise OSError("disk full")

    monkeypatch.setattr(shutil, "copytree", copy_then_fail)
    with pytest.raises(OSError, match="disk full"):
        merge_stores([b], out)
    assert len(open_store(out).sequences) == 2
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(("seq-", ".tmp"))) == sorted(
        s.entry["dir"] for s in open_store(out).sequences
    )


def test_the_cli_merges_and_fails_clearly(two_stores, tmp_path):
    a, b = two_stores
    runner = CliRunner()
    result = runner.invoke(app, ["merge", str(a), str(b), "--out", str(tmp_path / "ab.store")])
    assert result.exit_code == 0, result.output
    assert "4 sequence(s) copied" in result.output
    result = runner.invoke(app, ["merge", str(tmp_path / "nothing"), "--out", str(tmp_path / "c.store")])
    assert result.exit_code != 0
    assert "nothing" in result.output


def test_reports_name_a_repeated_sequence_by_name_and_key(two_stores, tmp_path):
    from lidarodom.data.dataset import PairDataset

    a, b = two_stores
    merge_stores([a, b], tmp_path / "ab.store")
    merged = open_store(tmp_path / "ab.store")
    labels = [merged.label(s) for s in merged.sequences]
    assert labels == [f"{s.name}@{s.key}" for s in merged.sequences] and len(set(labels)) == 4
    assert merged.sequence(labels[2]).key == merged.sequences[2].key
    assert open_store(a).label(open_store(a).sequences[0]) == "train0"  # unique names stay as they are
    info = PairDataset(merged, roles=["test"]).pair_info()
    assert set(info["sequence"]) == {labels[1], labels[3]}


def test_a_split_by_sequence_picks_a_repeated_name_by_its_label(two_stores, tmp_path):
    a, b = two_stores
    merge_stores([a, b], tmp_path / "ab.store")
    merged = open_store(tmp_path / "ab.store")
    first, _, second, test_b = merged.sequences
    with pytest.raises(StoreError, match="2 sequences named 'train0'"):
        make_split(merged, DataConfig(split="seq:train0/test"))
    split = make_split(merged, DataConfig(split=f"seq:{merged.label(first)}/{merged.label(second)}"))
    assert split["train_keys"] == [first.key]
    train, val, _ = split_datasets(merged, DataConfig(split=split["spec"], mirror=False), split)
    assert (train.n_pairs, val.n_pairs) == (first.n_frames - 1, second.n_frames - 1)


def test_only_the_named_sequences_are_copied_and_an_unknown_name_writes_nothing(two_stores, tmp_path):
    a, b = two_stores
    out = tmp_path / "tests_only.store"
    rows = merge_stores([a, b], out, sequences={"test"})
    assert [(r.name, r.status) for r in rows] == [("test", "copied")] * 2
    assert [s.name for s in open_store(out).sequences] == ["test", "test"]
    with pytest.raises(StoreError, match="sequence\\(s\\) nope"):
        merge_stores([a, b], tmp_path / "none.store", sequences={"test", "nope"})
    assert not (tmp_path / "none.store").exists()
    result = CliRunner().invoke(
        app, ["merge", str(a), str(b), "--out", str(tmp_path / "cli.store"), "--sequences", "train0"]
    )
    assert result.exit_code == 0, result.output
    assert "2 sequence(s) copied" in result.output
    assert [s.name for s in open_store(tmp_path / "cli.store").sequences] == ["train0", "train0"]


def test_a_merge_failing_at_its_second_copy_undoes_the_first(two_stores, tmp_path, monkeypatch):
    a, b = two_stores
    out = tmp_path / "ab.store"
    merge_stores([a], out)
    before = (out / "store.json").read_text(), sorted(p.name for p in out.iterdir())
    real_copytree, calls = shutil.copytree, []

    def second_fails(src, dst, **kw):
        calls.append(src)
        if len(calls) == 2:
            raise OSError("disk full")
        return real_copytree(src, dst, **kw)

    monkeypatch.setattr(shutil, "copytree", second_fails)
    with pytest.raises(OSError, match="disk full"):
        merge_stores([b], out)
    assert ((out / "store.json").read_text(), sorted(p.name for p in out.iterdir())) == before
    calls.clear()
    with pytest.raises(OSError, match="disk full"):
        merge_stores([a, b], tmp_path / "new.store")
    assert not (tmp_path / "new.store").exists()


def test_every_refusal_comes_before_the_output_exists(two_stores, tmp_path):
    a, _ = two_stores
    other = make_synthetic_store(tmp_path / "rows.store", spec=ImageSpec(n_rows=4), n_train=20, n_test=10)
    with pytest.raises(StoreError, match="n_rows 4 vs 8"):
        merge_stores([a, other], tmp_path / "x.store")
    with pytest.raises(StoreError, match="names no sequence"):
        merge_stores([a], tmp_path / "x.store", sequences=set())
    images = next(a.glob("seq-*/images.npy"))
    images.write_bytes(images.read_bytes()[:-10])
    with pytest.raises(StoreError, match="cut off"):
        merge_stores([a], tmp_path / "x.store")
    assert not (tmp_path / "x.store").exists()

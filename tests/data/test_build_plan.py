"""A build is a plan (which sequences, frames, disk; nothing written) and its execution."""

from __future__ import annotations

import pytest

from _synthetic import write_kitti_sequence
from lidarodom.data.build import build_store, execute_build, plan_build
from lidarodom.data.store import open_store
from lidarodom.image import SPECS
from lidarodom.sources import SourceError, open_source


def _two_sequences(root):
    write_kitti_sequence(root, "00", n=5)
    write_kitti_sequence(root, "01", n=3)
    return open_source(root)


def test_a_plan_names_the_work_and_writes_nothing(tmp_path):
    sequences = _two_sequences(tmp_path / "k")
    plan = plan_build(sequences, tmp_path / "store")
    assert not (tmp_path / "store").exists()
    assert plan.todo == [0, 1] and plan.replace == set() and [r.status for r in plan.reports] == ["built"] * 2
    assert plan.frames == 8
    assert plan.image_bytes == 8 * 8 * 300 * 2  # eight float16 images of the paper's 8 x 300
    assert plan_build(sequences, tmp_path / "s32", image_dtype="float32").image_bytes == 8 * 8 * 300 * 4
    reports = execute_build(plan, workers=1)
    assert [(r.stored, r.pairs) for r in reports] == [(5, 4), (3, 2)]


def test_after_a_build_the_plan_keeps_what_is_stored(tmp_path):
    sequences = _two_sequences(tmp_path / "k")
    build_store(sequences[:1], tmp_path / "store", workers=1)
    plan = plan_build(sequences, tmp_path / "store")
    assert [r.status for r in plan.reports] == ["already in store", "built"]
    assert plan.todo == [1] and plan.frames == 3
    forced = plan_build(sequences, tmp_path / "store", force=True)
    assert forced.todo == [0, 1] and forced.replace == {0}
    assert [r.status for r in build_store(sequences, tmp_path / "store", workers=1)] == ["already in store", "built"]


def test_every_refusal_comes_from_the_plan(tmp_path):
    sequences = _two_sequences(tmp_path / "k")
    with pytest.raises(SourceError, match="is given twice"):
        plan_build([sequences[0], sequences[0]], tmp_path / "store")
    build_store(sequences[:1], tmp_path / "store", workers=1)
    with pytest.raises(ValueError, match="ImageSpec"):
        plan_build(sequences, tmp_path / "store", spec=SPECS["vlp16_rows"])
    assert [s.name for s in open_store(tmp_path / "store").sequences] == ["00"]  # nothing was added

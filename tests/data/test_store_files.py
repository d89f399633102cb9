"""A store removes only what it made, decides refusals before writing, and names a broken file."""

from __future__ import annotations

import numpy as np
import pytest

from _synthetic import write_kitti_sequence
from lidarodom.data.build import build_store
from lidarodom.data.store import StoreError, open_store, spec_difference
from lidarodom.data.store_target import check_target, make_temp_folder
from lidarodom.data.store_writer import StoreWriter
from lidarodom.image import ImageSpec, get_spec
from lidarodom.sources import SourceError, open_source


@pytest.fixture()
def built(tmp_path):
    write_kitti_sequence(tmp_path / "src", "00", n=4)
    build_store(open_source(tmp_path / "src"), tmp_path / "s", workers=1)
    return tmp_path / "s"


def test_only_its_own_temporaries_are_swept(built):
    ours = make_temp_folder(built, "seq-00-abc")  # as a killed writer leaves it
    mine = built / ".tmp-seq-mine"
    mine.mkdir()
    (mine / "thesis.txt").write_text("mine")
    with StoreWriter(built, spec=ImageSpec()):
        pass
    assert not ours.exists() and (mine / "thesis.txt").read_text() == "mine"
    assert not list(built.glob("seq-*/.lidarodom-*")), "a published sequence keeps no temporary marker"


def test_a_user_tmp_folder_makes_a_folder_foreign(tmp_path):
    (tmp_path / "d" / ".tmp-seq-mine").mkdir(parents=True)
    with pytest.raises(StoreError, match=r"not a lidarodom store \(it holds .tmp-seq-mine\)"):
        StoreWriter(tmp_path / "d", spec=ImageSpec())
    (tmp_path / "e").mkdir()
    make_temp_folder(tmp_path / "e", "seq-x")
    StoreWriter(tmp_path / "e", spec=ImageSpec()).close()  # a killed build's folder is still its own
    assert list((tmp_path / "e").iterdir()) == []  # swept, and its .lock removed again


def test_refusals_write_nothing(tmp_path):
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / ".lock").write_text("another tool's lock\n")
    with pytest.raises(StoreError, match="never overwrites it, even with --force"):
        StoreWriter(tmp_path / "f", spec=ImageSpec(), force=True)
    assert [p.name for p in (tmp_path / "f").iterdir()] == [".lock"]
    assert (tmp_path / "f" / ".lock").read_text() == "another tool's lock\n"
    with pytest.raises(StoreError, match="would mix sensors hdl64e, vlp16"):
        check_target(tmp_path / "new", spec=ImageSpec(), image_dtype="float16", sensors=["vlp16", "hdl64e"])
    with pytest.raises(StoreError, match="--image-dtype int8: unknown"):
        check_target(tmp_path / "new", spec=ImageSpec(), image_dtype="int8")
    assert not (tmp_path / "new").exists()


def test_another_spec_is_named_by_its_fields(built):
    with pytest.raises(StoreError) as err:
        check_target(built, spec=get_spec("half_degree"), image_dtype="float16")
    assert "column_width_deg 1.0 vs 0.5" in str(err.value) and "{" not in str(err.value)
    assert spec_difference(ImageSpec(), ImageSpec(name="other")) == "the same numbers under another name"


@pytest.mark.parametrize(
    "name, array, words",
    [
        ("images", np.zeros((4, 4, 300), np.float16), "shape (4, 4, 300), expected (4, 8, 300)"),
        ("images", np.zeros((4, 8, 300), np.float32), "float32 values, expected float16"),
        ("labels", np.zeros((4, 3)), "shape (4, 3), expected (4, 2)"),
        ("times", np.zeros(3), "shape (3,), expected (4,)"),
        ("frames", np.zeros(4), "float64 values, expected integers"),
        ("areas", np.zeros(4), "float64 values, expected text"),
        ("times", None, "missing"),
    ],
)
def test_a_broken_file_is_refused_at_open_and_rebuilt_by_build(built, tmp_path, name, array, words):
    path = next(built.glob(f"seq-*/{name}.npy"))
    if array is None:
        path.unlink()
    else:
        np.save(path, array)
    with pytest.raises(StoreError) as err:
        open_store(built)
    assert str(path) in str(err.value) and words in str(err.value)
    reports = build_store(open_source(tmp_path / "src"), built, workers=1)
    assert reports[0].status == "rebuilt" and "stored copy is broken" in reports[0].warnings[-1]
    open_store(built).check()
    assert len(list(built.glob("seq-*"))) == 1


def test_a_recording_given_twice_is_refused_before_writing(tmp_path):
    write_kitti_sequence(tmp_path / "src", "05", n=4)
    with pytest.raises(SourceError, match="sequence 05 is given twice"):
        build_store(open_source(tmp_path / "src") * 2, tmp_path / "s", workers=1)
    assert not (tmp_path / "s").exists()

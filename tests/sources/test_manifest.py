"""The simulator's manifest.json: one validation, used by the KITTI reader and the streamed store's."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from _synthetic import write_kitti_sequence
from lidarodom.sources import SourceError
from lidarodom.sources.kitti import open_kitti
from lidarodom.sources.manifest import check_manifest, manifest_areas, manifest_entry


@pytest.mark.parametrize(
    "manifest, words",
    [
        ({"sequences": [1, 2]}, "sequences[0] is a number, expected an object"),
        ({"sequences": [{"sequence": None, "role": "train"}]}, "sequences[0]: 'sequence' is null"),
        ({"sequences": [{"role": "train"}]}, "sequences[0]: 'sequence' missing"),
        ({"sequences": [{"sequence": True}]}, "'sequence' is true"),
        ({"sequences": [{"sequence": "00", "role": 3}]}, "sequence 00: 'role' is a number"),
        ({"sequences": [{"sequence": "00"}, {"sequence": 0}]}, "sequence 0 is listed twice"),
        ({"sequences": {"00": 5}}, "sequences['00'] is a number"),
        ({"sequences": [{"sequence": "00", "frame_areas": [1, 2]}]}, "'frame_areas' must be a string or a list"),
        ({"sequences": "00"}, "'sequences' is a string"),
        ({"sensor": 64}, "'sensor' is a number"),
        ([], "the file holds a list, expected an object"),
    ],
)
def test_a_malformed_manifest_is_refused_naming_the_field(manifest, words):
    with pytest.raises(SourceError) as err:
        check_manifest(manifest, where="m.json")
    assert str(err.value).startswith("m.json: ") and words in str(err.value)


def test_every_well_formed_shape_is_read():
    listed = check_manifest({"sequences": [{"sequence": "05", "role": "test", "frame_areas": "AAB"}]})
    assert manifest_entry(listed, "5")["role"] == "test" and manifest_entry(listed, "06") is None
    by_name = check_manifest({"sequences": {"07": {"area_segments": [{"area": "A", "first": 0, "last": 1}]}}})
    assert list(manifest_areas(manifest_entry(by_name, "07"))) == ["A", "A"]
    assert manifest_entry(check_manifest({}), "00") is None  # no sequences: no roles, no areas


def test_both_readers_refuse_it(tmp_path):
    from lidarodom.sim.to_store import SimSequence

    write_kitti_sequence(tmp_path / "k", "00", n=4)
    (tmp_path / "k" / "manifest.json").write_text(json.dumps({"sequences": [{"sequence": None}]}))
    with pytest.raises(SourceError, match=r"k/manifest.json: sequences\[0\]: 'sequence' is null"):
        open_kitti(tmp_path / "k")
    seq_dir = tmp_path / "side" / "dataset" / "sequences" / "00"
    seq_dir.mkdir(parents=True)
    (seq_dir / "times.txt").write_text("0.0\n0.1\n")
    drive = SimpleNamespace(config=SimpleNamespace(sequence="00"), sensor=SimpleNamespace(name="vlp16"))
    sim = SimpleNamespace(drives=[drive])  # a stand-in: no town needed
    with pytest.raises(SourceError, match=r"side/manifest.json: sequences\[0\] is a number"):
        SimSequence(sim, 0, seq_dir, {"sequences": [1]})
    with pytest.raises(SourceError, match="no 'frame_areas'"):
        SimSequence(sim, 0, seq_dir, {"sequences": [{"sequence": "00", "role": "train"}]})

"""The simulator's manifest.json: one validation, used by the KITTI reader and the streamed store's."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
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


def _stand_in_sim_dir(root, n: int):
    seq_dir = root / "dataset" / "sequences" / "00"
    seq_dir.mkdir(parents=True)
    (seq_dir / "times.txt").write_text("".join(f"{0.1 * k:.1f}\n" for k in range(n)))
    drive = SimpleNamespace(config=SimpleNamespace(sequence="00"), sensor=SimpleNamespace(name="vlp16"))
    return SimpleNamespace(drives=[drive]), seq_dir


def test_both_readers_find_the_manifest_and_read_an_entry_alike(tmp_path):
    from lidarodom.sim.to_store import SimSequence, open_sim
    from lidarodom.sources.manifest import find_manifest, sequence_tags

    manifest = {"sensor": "vlp16", "sequences": {"0": {"role": "train", "frame_areas": "AABB"}}}
    seq_dir = write_kitti_sequence(tmp_path / "k", "00", n=4)
    (tmp_path / "k" / "manifest.json").write_text(json.dumps(manifest))
    assert find_manifest(seq_dir) == find_manifest(tmp_path / "k") == tmp_path / "k" / "manifest.json"
    assert find_manifest(tmp_path) is None
    sim, side_dir = _stand_in_sim_dir(tmp_path / "side", 4)
    (kitti,) = open_kitti(tmp_path / "k")
    side = SimSequence(sim, 0, side_dir, manifest, truth=False)  # "00" is entry "0" in both
    for seq in (kitti, side):
        assert seq.role == "train" and list(seq.areas) == list("AABB") and seq.sensor == "vlp16"
    tags = sequence_tags(manifest, "00", frames=np.array([1, 3]))  # a partial download: its frames' areas
    assert list(tags.areas) == ["A", "B"] and tags.role == "train"
    with pytest.raises(SourceError, match="side: no manifest.json here or above"):
        open_sim(tmp_path / "side")


def test_areas_short_of_the_frames_are_refused_by_both_readers_with_one_message(tmp_path):
    from lidarodom.sim.to_store import SimSequence

    manifest = {"sequences": [{"sequence": "00", "role": "train", "frame_areas": "AAA"}]}
    write_kitti_sequence(tmp_path / "k", "00", n=4)
    (tmp_path / "k" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SourceError, match="sequence 00: 3 area tags for frames up to 3"):
        open_kitti(tmp_path / "k")
    sim, side_dir = _stand_in_sim_dir(tmp_path / "side", 4)
    with pytest.raises(SourceError, match="sequence 00: 3 area tags for frames up to 3"):
        SimSequence(sim, 0, side_dir, manifest, truth=False)
    with pytest.raises(SourceError, match="lists no sequence '00'"):  # a streamed store needs its entry
        SimSequence(sim, 0, side_dir, {"sequences": []}, truth=False)

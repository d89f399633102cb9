"""Round two of the bad-input battery: data (the store, build, merge, info, simulate --store)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from _battery import Case, app, build, kitti, runner, store
from _synthetic import write_kitti_sequence

NO_DICT = ("Traceback", "np.float64", "{'", "'name':")


# ----------------------------------------------------------------------------- helpers
def _user_tmp(folder: Path) -> Path:
    """A user's own folder that happens to be named like a build's temporary."""
    mine = folder / ".tmp-seq-mine"
    mine.mkdir(parents=True)
    (mine / "thesis.txt").write_text("mine")
    return mine


def _user_tmp_kept(tmp, _out):
    assert (tmp / "mine" / ".tmp-seq-mine" / "thesis.txt").read_text() == "mine"


def _nothing(name: str):
    def check(tmp, _out):
        assert not (tmp / name).exists(), sorted(p.name for p in (tmp / name).iterdir())

    return check


def _images(st: Path) -> Path:
    return next(st.glob("seq-*/images.npy"))


def _cut_images(st: Path) -> None:
    images = _images(st)
    images.write_bytes(images.read_bytes()[:-100])


def _wrong_shape_images(st: Path) -> None:
    np.save(_images(st), np.zeros((4, 4, 300), np.float16))  # the spec's images are (8, 300)


def _index(st: Path) -> dict:
    return json.loads((st / "store.json").read_text())


# ----------------------------------------------------------------------------- 2-3 only its own temporaries
def build_over_user_tmp(tmp, _):
    _user_tmp(tmp / "mine")
    return ["build", str(kitti(tmp, n=4)), "--out", str(tmp / "mine")]


def force_over_user_tmp(tmp, _):
    _user_tmp(tmp / "mine")
    return ["build", str(kitti(tmp, n=4)), "--out", str(tmp / "mine"), "--force"]


def force_built_beside(tmp, out):
    _user_tmp_kept(tmp, out)
    assert _index(tmp / "mine")["sequences"][0]["n_frames"] == 4


def force_over_user_lock(tmp, _):
    _user_tmp(tmp / "mine")
    (tmp / "mine" / ".lock").write_text("my lock\n")
    return ["build", str(kitti(tmp, n=4)), "--out", str(tmp / "mine"), "--force"]


def user_lock_kept(tmp, out):
    _user_tmp_kept(tmp, out)
    assert (tmp / "mine" / ".lock").read_text() == "my lock\n"
    assert not (tmp / "mine" / "store.json").exists()


# ----------------------------------------------------------------------------- 10, 16, 17 merge
def merge_cut_off(tmp, _):
    st = store(tmp)
    _cut_images(st)
    return ["merge", str(st), "--out", str(tmp / "M")]


def _kitti_store(tmp: Path, name: str, *extra: str) -> Path:
    write_kitti_sequence(tmp / f"k{name}", name, n=4)
    build(tmp / f"k{name}", tmp / f"st{name}", *extra)
    return tmp / f"st{name}"


def merge_mixed_sensors(tmp, _):
    first = _kitti_store(tmp, "00")
    second = _kitti_store(tmp, "01", "--sensor", "vlp16")
    return ["merge", str(first), str(second), "--out", str(tmp / "M")]


def merge_mixed_specs(tmp, _):
    first = _kitti_store(tmp, "00")
    second = _kitti_store(tmp, "01", "--spec", "half_degree")
    return ["merge", str(first), str(second), "--out", str(tmp / "M")]


def merge_into_existing_refused(tmp, _):
    first = _kitti_store(tmp, "00")
    second = _kitti_store(tmp, "01", "--sensor", "vlp16")
    target = _kitti_store(tmp, "02")
    (tmp / "before.json").write_text((target / "store.json").read_text())
    return ["merge", str(first), str(second), "--out", str(target)]


def target_unchanged(tmp, _out):
    target = tmp / "st02"
    assert (target / "store.json").read_text() == (tmp / "before.json").read_text()
    assert len(list(target.glob("seq-*"))) == 1 and not list(target.glob(".tmp-*"))


def merge_empty_sequences(value: str):
    def setup(tmp, _):
        return ["merge", str(store(tmp)), "--out", str(tmp / "M"), "--sequences", value]

    return setup


# ----------------------------------------------------------------------------- 12 malformed manifests
def manifest_build(content: dict):
    def setup(tmp, _):
        kitti(tmp, n=4)
        (tmp / "k" / "manifest.json").write_text(json.dumps({"generator": "lidarodom.sim", **content}))
        return ["build", str(tmp / "k"), "--out", str(tmp / "st")]

    return setup


def sim_manifest(content: dict):
    """The side files of a streamed simulation (format sim) whose manifest is malformed."""

    def setup(tmp, _):
        side = tmp / "side"
        (side / "dataset" / "sequences" / "00").mkdir(parents=True)
        manifest = {"generator": "lidarodom.sim", "config": {"preset": "tiny"}, **content}
        (side / "manifest.json").write_text(json.dumps(manifest))
        return ["build", str(side), "--format", "sim", "--out", str(tmp / "st")]

    return setup


# ----------------------------------------------------------------------------- 18-19 build's arguments
def same_recording_twice(tmp, _):
    k = kitti(tmp, "05", n=4)
    return ["build", str(k), str(k), "--out", str(tmp / "st")]


def kitti_with(*flags: str):
    def setup(tmp, _):
        (tmp / "gt.csv").write_text("t,speed,yaw_rate\n0,1,0\n")
        values = {"--gt": str(tmp / "gt.csv"), "--gt-time-offset": "1.5", "--scan-topic": "/points", "--model": "VLP16"}
        args = [a for f in flags for a in (f, values[f])]
        return ["build", str(kitti(tmp, n=4)), *args, "--out", str(tmp / "st")]

    return setup


# ----------------------------------------------------------------------------- 22 simulate --store advice
def simulate_into(make):
    def setup(tmp, _):
        make(tmp)
        return ["simulate", "--preset", "tiny", "--store", str(tmp / "st")]

    return setup


def _spec_store(tmp: Path) -> None:
    build(kitti(tmp, n=4), tmp / "st", "--spec", "half_degree", "--sensor", "vlp16")


def _foreign(tmp: Path) -> None:
    (tmp / "st").mkdir()
    (tmp / "st" / "notes.txt").write_text("x")


def _hdl_store(tmp: Path) -> None:
    build(kitti(tmp, n=4), tmp / "st")


def simulate_store_force(tmp, _):
    return ["simulate", "--preset", "tiny", "--store", str(tmp / "st"), "--force"]


def store_unchanged_by_simulate(tmp, _out):
    st = tmp / "st"
    assert not (st / "simulations").exists() and len(_index(st)["sequences"]) == 1


# ----------------------------------------------------------------------------- 23-24 versions, broken arrays
def store_version(value):
    def setup(tmp, _):
        (tmp / "st").mkdir()
        index = {"format": "lidarodom-store", "version": value, "spec": {}, "image_dtype": "float16", "sequences": []}
        (tmp / "st" / "store.json").write_text(json.dumps(index))
        return ["info", str(tmp / "st")]

    return setup


def build_into_other_version(tmp, _):
    _hdl_store(tmp)
    index = _index(tmp / "st")
    (tmp / "st" / "store.json").write_text(json.dumps({**index, "version": 2}))
    return ["build", str(tmp / "k"), "--out", str(tmp / "st")]


def version_kept(tmp, _out):
    assert _index(tmp / "st")["version"] == 2


def rebuild_cut_off(tmp, _):
    _hdl_store(tmp)
    _cut_images(tmp / "st")
    return ["build", str(tmp / "k"), "--out", str(tmp / "st")]


def rebuilt_readable(tmp, _out):
    result = runner.invoke(app, ["info", str(tmp / "st")])
    assert result.exit_code == 0, result.output
    assert len(list((tmp / "st").glob("seq-*"))) == 1


def wrong_shape(command: str):
    def setup(tmp, _):
        _hdl_store(tmp)
        _wrong_shape_images(tmp / "st")
        st = str(tmp / "st")
        return {
            "info": ["info", st],
            "train": ["train", st, "--out", str(tmp / "run"), "--epochs", "1"],
            "merge": ["merge", st, "--out", str(tmp / "M")],
        }[command]

    return setup


SHAPE_WORDS = ("images.npy", "(4, 4, 300)", "(4, 8, 300)")

CASES: dict[str, Case] = {
    # 2-3: a store removes only the temporaries it made, never a user's .lock
    "r2_02 build into a folder holding a user's .tmp-seq-*": Case(
        build_over_user_tmp, 1, ("not a lidarodom store", ".tmp-seq-mine", "--force"), check=_user_tmp_kept
    ),
    "r2_03a build --force beside a user's .tmp-seq-*": Case(
        force_over_user_tmp, 0, ("built",), check=force_built_beside
    ),
    "r2_03b build --force over a user's .lock": Case(
        force_over_user_lock, 1, (".lock", "not a lidarodom", "even with --force"), check=user_lock_kept
    ),
    # 10: a cut-off source is not "copied"
    "r2_10 merge of a store with a cut-off images.npy": Case(
        merge_cut_off, 1, ("images.npy", "cut off"), absent=("copied",), check=_nothing("M")
    ),
    # 12: malformed manifest entries refuse, in both readers
    "r2_12a manifest sequences of numbers": Case(
        manifest_build({"sequences": [1, 2]}), 1, ("manifest.json", "sequences[0]", "object")
    ),
    "r2_12b manifest sequence null": Case(
        manifest_build({"sequences": [{"sequence": None, "role": "train"}]}), 1, ("manifest.json", "'sequence'")
    ),
    "r2_12c sim manifest sequences of numbers": Case(
        sim_manifest({"sequences": [1, 2]}), 1, ("manifest.json", "sequences[0]", "object"), check=_nothing("st")
    ),
    "r2_12d sim manifest sequence null": Case(
        sim_manifest({"sequences": [{"sequence": None, "role": "train"}]}),
        1,
        ("manifest.json", "'sequence'"),
        check=_nothing("st"),
    ),
    # 16-17: merge decides every refusal before the output exists
    "r2_16a merge refused for sensors leaves no store": Case(
        merge_mixed_sensors, 1, ("hdl64e", "vlp16", "--mix-sensors"), check=_nothing("M")
    ),
    "r2_16b merge refused for specs leaves no store": Case(
        merge_mixed_specs, 1, ("ImageSpec", "half_degree", "column_width_deg"), absent=NO_DICT, check=_nothing("M")
    ),
    "r2_16c merge refused leaves the target as it was": Case(
        merge_into_existing_refused, 1, ("--mix-sensors",), check=target_unchanged
    ),
    "r2_17a merge --sequences ''": Case(merge_empty_sequences(""), 1, ("--sequences", "names no sequence")),
    "r2_17b merge --sequences ,": Case(
        merge_empty_sequences(" , "), 1, ("--sequences", "names no sequence"), check=_nothing("M")
    ),
    # 18-19: build's arguments checked before anything is written
    "r2_18 build the same recording twice": Case(
        same_recording_twice, 1, ("05", "twice"), absent=("already in the store",), check=_nothing("st")
    ),
    "r2_19a build KITTI with --gt": Case(kitti_with("--gt"), 1, ("--gt", "kitti"), check=_nothing("st")),
    "r2_19b build KITTI with --gt-time-offset": Case(
        kitti_with("--gt-time-offset"), 1, ("--gt-time-offset", "kitti"), check=_nothing("st")
    ),
    "r2_19c build KITTI with --scan-topic": Case(
        kitti_with("--scan-topic"), 1, ("--scan-topic", "kitti"), check=_nothing("st")
    ),
    "r2_19d build KITTI with --model": Case(kitti_with("--model"), 1, ("--model", "kitti"), check=_nothing("st")),
    # 22: simulate --store advises its own flags, no dict dumps
    "r2_22a simulate --store into a store of another spec": Case(
        simulate_into(_spec_store),
        1,
        ("--store", "half_degree", "column_width_deg"),
        absent=(*NO_DICT, "--out", "--force"),
        check=store_unchanged_by_simulate,
    ),
    "r2_22b simulate --store into a foreign folder": Case(
        simulate_into(_foreign), 1, ("--store", "not a lidarodom store"), absent=("--out", "--force")
    ),
    "r2_22c simulate --store into a store of another sensor": Case(
        simulate_into(_hdl_store),
        1,
        ("--store", "hdl64e", "vlp16"),
        absent=("--mix-sensors", "--out", "--force"),
        check=store_unchanged_by_simulate,
    ),
    "r2_22d simulate --store --force": Case(simulate_store_force, 1, ("--force", "--out"), check=_nothing("st")),
    # 23: versions and advice that works; a cut-off sequence is rebuilt
    "r2_23a store version the string '1'": Case(
        store_version("1"), 1, ("version '1'", "a JSON string", "new folder"), absent=("version 1,",)
    ),
    "r2_23b build into a store of another version": Case(
        build_into_other_version, 1, ("version 2", "new folder"), absent=("rebuild the store with",), check=version_kept
    ),
    "r2_23c build after a cut-off images.npy rebuilds it": Case(
        rebuild_cut_off, 0, ("rebuilt", "images.npy", "cut off"), check=rebuilt_readable
    ),
    # 24: images of the wrong shape refused at open, naming the file and both shapes
    "r2_24a info on images.npy of the wrong shape": Case(wrong_shape("info"), 1, SHAPE_WORDS),
    "r2_24b train on images.npy of the wrong shape": Case(
        wrong_shape("train"), 1, SHAPE_WORDS, absent=("broadcast",), check=_nothing("run")
    ),
    "r2_24c merge of images.npy of the wrong shape": Case(wrong_shape("merge"), 1, SHAPE_WORDS, check=_nothing("M")),
}

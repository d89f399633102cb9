"""Round two of the bad-input battery: outputs (the one output-path check, demo, export, image, predict, live)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from _battery import Case, checkpoint, kitti
from lidarodom.sources.kitti import write_kitti_bin


def _scan(tmp: Path) -> Path:
    scan = tmp / "s.bin"
    write_kitti_bin(scan, np.tile(np.float32([[10, 0, 0, 1], [0, 10, 0, 1]]), (50, 1)))
    return scan


def _absent(*names: str):
    def check(tmp, _out):
        left = [name for name in names if (tmp / name).exists()]
        assert not left, f"left behind: {left}"

    return check


# ----------------------------------------------------------------------------- 1: demo --out a user's folder
def demo_into_user_files(tmp, _):
    mine = tmp / "mine"
    (mine / "store").mkdir(parents=True)
    (mine / "run").mkdir()
    (mine / "report.md").write_text("my report")
    (mine / "store" / "notes.txt").write_text("my notes")
    (mine / "run" / "best.pt").write_text("my model")
    return ["demo", "--out", str(mine), "--preset", "tiny"]


def demo_kept_user_files(tmp, _out):
    mine = tmp / "mine"
    assert (mine / "report.md").read_text() == "my report"
    assert (mine / "store" / "notes.txt").read_text() == "my notes"
    assert (mine / "run" / "best.pt").read_text() == "my model"
    assert sorted(p.name for p in mine.iterdir()) == ["report.md", "run", "store"]


def demo_onto_a_file(tmp, _):
    (tmp / "f").write_text("mine")
    return ["demo", "--out", str(tmp / "f"), "--preset", "tiny"]


# ----------------------------------------------------------------------------- 11: two outputs on one path
def export_twice_one_path(tmp, _):
    return ["export", str(checkpoint(tmp / "m.pt")), "--onnx", str(tmp / "x.onnx"), "--int8", str(tmp / "x.onnx")]


def image_twice_one_path(tmp, _):
    return ["image", str(_scan(tmp)), "--out", str(tmp / "x.png"), "--npy", str(tmp / "x.png")]


def _predict(tmp, *outputs: str) -> list[str]:
    """predict of a small checkpoint over a 3-scan KITTI sequence, with these output options."""
    model = checkpoint(tmp / "m.pt")
    return ["predict", str(kitti(tmp, n=3)), "--model", str(model), *outputs]


def predict_twice_one_path(tmp, _):
    return _predict(tmp, "--out", str(tmp / "x.csv"), "--mcap", str(tmp / "x.csv"))


def live_twice_one_path(tmp, _):
    model = checkpoint(tmp / "m.pt")
    x = str(tmp / "x.json")
    return ["live", str(model), "--port", "0", "--duration", "0.1", "--out", x, "--summary", x]


def wrong_suffix(command: str, flag: str, name: str):
    def setup(tmp, _):
        model = str(checkpoint(tmp / "m.pt"))
        argv = {
            "image": ["image", str(_scan(tmp)), "--out", str(tmp / "i.png")],  # never the default in the cwd
            "export": ["export", model, "--onnx", str(tmp / "m.onnx")],
            "predict": ["predict", str(tmp / "k"), "--model", model, "--out", str(tmp / "e.csv")],
            "live": ["live", model, "--port", "0", "--duration", "0.1"],  # a bounded run, were it not refused
            "calibrate": ["calibrate", model, str(tmp / "k")],
            "refit-head": ["refit-head", model, str(tmp / "k")],
        }[command]
        return [*argv, flag, str(tmp / name)]

    return setup


# ----------------------------------------------------------------------------- 14: export's calibration options
def export_with(*extra: str, recording: bool = False):
    def setup(tmp, _):
        if recording:
            kitti(tmp, n=4)
        model = str(checkpoint(tmp / "m.pt"))
        args = [a.replace("TMP", str(tmp)) for a in extra]
        return ["export", model, "--onnx", str(tmp / "m.onnx"), *args]

    return setup


# ----------------------------------------------------------------------------- 15: predict --plot p.txt
def predict_plot_txt(tmp, _):
    return _predict(tmp, "--out", str(tmp / "e.csv"), "--plot", str(tmp / "p.txt"))


# ----------------------------------------------------------------------------- 25: a corrupt live ONNX cache
def live_corrupt_cache(tmp, _):
    from lidarodom.inference.graph_cache import cached_graph_path

    model = checkpoint(tmp / "m.pt")
    cache = cached_graph_path(model, "onnx-int8")
    cache.write_bytes(b"\x08\x07garbage, not a graph" * 10)
    (tmp / "cache-name").write_text(cache.name)
    return ["live", str(model), "--port", "0", "--duration", "0.1", "--status-every", "0"]


def cache_named(tmp, out):
    assert (tmp / "cache-name").read_text() in out


# ----------------------------------------------------------------------------- 26: live's options
def live_with(*extra: str):
    def setup(tmp, _):
        bounded = [] if "--duration" in extra else ["--duration", "0.1"]  # were it not refused
        return ["live", str(checkpoint(tmp / "m.pt")), "--port", "0", *bounded, *extra]

    return setup


LIVE_SENSORS = ("vlp16", "puck-hires", "hdl32e", "vlp32c")
ORT_WORDS = ("ONNXRuntimeError", "INVALID_PROTOBUF", "Protobuf parsing")
TRACE = ("Traceback", "np.float64")

CASES: dict[str, Case] = {
    "r2_01a demo --out a folder of the user's files": Case(
        demo_into_user_files, 1, ("--out", "not a lidarodom demo", "--force"), check=demo_kept_user_files
    ),
    "r2_01b demo --out a file": Case(demo_onto_a_file, 1, ("--out", "is a file")),
    "r2_11a export --onnx X --int8 X": Case(
        export_twice_one_path, 1, ("--onnx", "--int8", "x.onnx", "own file"), check=_absent("x.onnx")
    ),
    "r2_11b image --out X.png --npy X.png": Case(
        image_twice_one_path, 1, ("--out", "--npy", "x.png", "own file"), check=_absent("x.png")
    ),
    "r2_11c predict --out X.csv --mcap X.csv": Case(
        predict_twice_one_path, 1, ("--out", "--mcap", "x.csv", "own file"), check=_absent("x.csv")
    ),
    "r2_11d live --out X --summary X": Case(
        live_twice_one_path, 1, ("--out", "--summary", "x.json", "own file"), check=_absent("x.json")
    ),
    "r2_11e image --npy with a .png suffix": Case(
        wrong_suffix("image", "--npy", "x.png"), 1, ("--npy", ".npy"), check=_absent("x.png", "i.png")
    ),
    "r2_11f image --out with a .npy suffix": Case(wrong_suffix("image", "--out", "x.npy"), 1, ("--out", ".png")),
    "r2_11g export --onnx with a .pt suffix": Case(
        wrong_suffix("export", "--int8", "q.pt"), 1, ("--int8", ".onnx"), check=_absent("q.pt", "m.onnx")
    ),
    "r2_11h predict --mcap with a .csv suffix": Case(
        wrong_suffix("predict", "--mcap", "e2.csv"), 1, ("--mcap", ".mcap"), check=_absent("e.csv", "e2.csv")
    ),
    "r2_11i live --summary with a .csv suffix": Case(
        wrong_suffix("live", "--summary", "s.csv"), 1, ("--summary", ".json")
    ),
    "r2_11j live --mcap with a .json suffix": Case(wrong_suffix("live", "--mcap", "r.json"), 1, ("--mcap", ".mcap")),
    "r2_11k calibrate --out with a .onnx suffix": Case(
        wrong_suffix("calibrate", "--out", "c.onnx"), 1, ("--out", ".pt")
    ),
    "r2_11l refit-head --out with a .onnx suffix": Case(
        wrong_suffix("refit-head", "--out", "r.onnx"), 1, ("--out", ".pt")
    ),
    "r2_14a export --n-calibration 0": Case(
        export_with("--n-calibration", "0"), 2, ("--n-calibration",), check=_absent("m.onnx")
    ),
    "r2_14b export --n-calibration 0 --int8": Case(
        export_with("--n-calibration", "0", "--int8", "TMP/q.onnx"),
        2,
        ("--n-calibration",),
        check=_absent("m.onnx", "q.onnx"),
    ),
    "r2_14c export --n-calibration -5": Case(
        export_with("--n-calibration", "-5"), 2, ("--n-calibration",), check=_absent("m.onnx")
    ),
    "r2_14d export --calibration a recording": Case(
        export_with("--calibration", "TMP/k", "--int8", "TMP/q.onnx", recording=True),
        1,
        ("--calibration", "not a lidarodom store", "lidarodom build"),
        check=_absent("m.onnx", "q.onnx"),
    ),
    "r2_14e export --calibration a missing store": Case(
        export_with("--calibration", "TMP/none.store"), 1, ("--calibration", "none.store"), check=_absent("m.onnx")
    ),
    "r2_15 predict --plot p.txt": Case(
        predict_plot_txt, 1, ("--plot", "p.txt", ".png"), check=_absent("e.csv", "p.txt")
    ),
    "r2_25 a corrupt live ONNX cache": Case(
        live_corrupt_cache, 1, ("cache", "--no-cache", "delete it"), absent=TRACE + ORT_WORDS, check=cache_named
    ),
    "r2_26a live --sensor hdl64e": Case(
        live_with("--sensor", "hdl64e"), 2, ("--sensor", "hdl64e", *LIVE_SENSORS, "calibration", "lidarodom predict")
    ),
    "r2_26b live --sensor os1-64": Case(live_with("--sensor", "os1-64"), 2, ("--sensor", "os1-64", "Ouster", "vlp16")),
    "r2_26c live --sensor of no known name": Case(
        live_with("--sensor", "vlp99"), 2, ("--sensor", "vlp99", *LIVE_SENSORS)
    ),
    "r2_26d live --duration -1": Case(live_with("--duration", "-1"), 2, ("--duration",)),
    "r2_26e live --duration 0": Case(live_with("--duration", "0"), 2, ("--duration",)),
    "r2_26f live --status-every -1": Case(live_with("--status-every", "-1"), 2, ("--status-every",)),
    "r2_26g live --cut-angle nan": Case(live_with("--cut-angle", "nan"), 2, ("--cut-angle",)),
    "r2_26h live --backend of no known name": Case(
        live_with("--backend", "tensorrt"), 2, ("--backend", "tensorrt", "onnx-int8")
    ),
    "r2_26i live --realtime-priority 200": Case(live_with("--realtime-priority", "200"), 2, ("--realtime-priority",)),
}

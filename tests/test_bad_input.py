"""The bad-input battery: every bad input gives a clean non-zero exit naming the file, field or flag.

One row per case: a setup that builds the inputs in ``tmp_path`` and returns the command line,
the expected exit code, the words the output must contain, words it must not contain, and an
optional check of what is left on disk afterwards (nothing lost, nothing silent).
"""

from __future__ import annotations

import json
import socket
from pathlib import Path

import numpy as np
import pytest
import torch

import _battery_data
import _battery_inference
import _battery_misc
import _battery_outputs
import _battery_training
from _battery import Case, app, build, capture, checkpoint, kitti, runner, store
from _synthetic import write_kitti_sequence
from lidarodom.sources.kitti import write_kitti_bin


# ----------------------------------------------------------------------------- data loss 1-3
def resume_without_last(tmp, _):
    run = tmp / "run"
    run.mkdir()
    (run / "best.pt").write_bytes(b"my best model")
    (run / "metrics.jsonl").write_text('{"epoch": 1}\n')
    return ["train", str(store(tmp)), "--out", str(run), "--resume", "--epochs", "1"]


def resume_kept_files(tmp, _out):
    assert (tmp / "run" / "best.pt").read_bytes() == b"my best model"
    assert (tmp / "run" / "metrics.jsonl").read_text() == '{"epoch": 1}\n'
    assert not (tmp / "run" / "config.json").exists()


def simulate_onto_kitti(tmp, _):
    kitti(tmp, "01", n=4)
    return ["simulate", "--preset", "tiny", "--out", str(tmp / "k")]


def simulate_kept_files(tmp, _out):
    assert len((tmp / "k" / "dataset" / "poses" / "01.txt").read_text().splitlines()) == 4
    assert not (tmp / "k" / "manifest.json").exists()


def build_into_foreign(tmp, _):
    (tmp / "mine" / ".tmp-keep").mkdir(parents=True)
    (tmp / "mine" / ".lock").write_text("my lock\n")
    (tmp / "mine" / "notes.txt").write_text("x")
    return ["build", str(kitti(tmp, n=4)), "--out", str(tmp / "mine")]


def build_foreign_kept(tmp, _out):
    assert (tmp / "mine" / ".tmp-keep").is_dir() and (tmp / "mine" / ".lock").read_text() == "my lock\n"
    assert not (tmp / "mine" / "store.json").exists()


# ----------------------------------------------------------------------------- wrong results 4-14
def times_in_ms(tmp, _):
    seq = kitti(tmp, n=5) / "dataset" / "sequences" / "00"
    (seq / "times.txt").write_text("".join(f"{k * 103.6:.3f}\n" for k in range(5)))
    return ["build", str(tmp / "k"), "--out", str(tmp / "st")]


def evaluate_second_recording(tmp, _):
    ckpt = checkpoint(tmp / "m.pt")
    write_kitti_sequence(tmp / "a", "00", n=5)
    write_kitti_sequence(tmp / "b", "07", n=4)
    first = runner.invoke(app, ["evaluate", str(ckpt), str(tmp / "a"), "--out", str(tmp / "R"), "--baseline", ""])
    assert first.exit_code == 0, first.output
    return ["evaluate", str(ckpt), str(tmp / "b"), "--out", str(tmp / "R"), "--baseline", ""]


def evaluate_counted_only_second(tmp, _out):
    metrics = json.loads((tmp / "R" / "metrics.json").read_text())
    assert metrics["sequences"] == ["07"] and metrics["n_transitions"] == 3


def vlp16_model_on_hdl64e(tmp, _):
    return [
        "evaluate",
        str(checkpoint(tmp / "m.pt", sensors=["vlp16"])),
        str(kitti(tmp, n=4)),
        "--out",
        str(tmp / "R"),
    ]


def mixed_sensor_store(tmp, _):
    build(kitti(tmp, n=4), tmp / "st")  # hdl64e (KITTI)
    write_kitti_sequence(tmp / "v", "01", n=4)
    manifest = {"generator": "lidarodom.sim", "sensor": "vlp16", "sequences": [{"sequence": "01", "role": "train"}]}
    (tmp / "v" / "manifest.json").write_text(json.dumps(manifest))
    return ["build", str(tmp / "v"), "--out", str(tmp / "st")]


def rebuilt_after_fix(tmp, _):
    src = kitti(tmp, n=5)
    good = src / "dataset" / "sequences" / "00" / "velodyne" / "000002.bin"
    data = good.read_bytes()
    good.write_bytes(data[:-3])  # truncated: skipped on the first build
    build(src, tmp / "st")
    good.write_bytes(data)  # fixed
    return ["build", str(src), "--out", str(tmp / "st")]


def rebuilt_has_all(tmp, _out):
    assert json.loads((tmp / "st" / "store.json").read_text())["sequences"][0]["n_frames"] == 5


def force_rebuilds(tmp, _):
    build(kitti(tmp, n=4), tmp / "st")
    return ["build", str(tmp / "k"), "--out", str(tmp / "st"), "--force"]


def pcap_gt_not_overlapping(tmp, _):
    pcap = capture(tmp / "drive.pcap")
    (tmp / "gt.csv").write_text("t,speed,yaw_rate\n" + "".join(f"{k * 0.01:.2f},5,0\n" for k in range(500)))
    return ["build", str(pcap), "--model", "VLP16", "--gt", str(tmp / "gt.csv"), "--out", str(tmp / "st")]


def poses_short(tmp, _):
    return ["build", str(kitti(tmp, n=8, n_poses=5)), "--out", str(tmp / "st")]


def two_period_gap(tmp, _):
    seq = kitti(tmp, n=3) / "dataset" / "sequences" / "00"
    (seq / "times.txt").write_text("0.0\n0.1\n0.3\n")
    build(tmp / "k", tmp / "st")
    return ["info", str(tmp / "st"), "--json"]


def gap_is_no_pair(_tmp, out):
    assert '"pairs": 1' in out


def info_truncated_images(tmp, _):
    build(kitti(tmp, n=4), tmp / "st")
    images = next((tmp / "st").glob("seq-*/images.npy"))
    images.write_bytes(images.read_bytes()[:-100])
    return ["info", str(tmp / "st")]


def live_port_taken(tmp, cleanups):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    cleanups.append(sock.close)
    port = sock.getsockname()[1]
    tmp.joinpath("port").write_text(str(port))
    model = checkpoint(tmp / "m.pt")
    return ["live", str(model), "--backend", "torch", "--host", "127.0.0.1", "--port", str(port), "--duration", "0.1"]


def port_named(tmp, out):
    assert tmp.joinpath("port").read_text() in out


def empty_scan(tmp, _):
    (tmp / "zero.bin").write_bytes(b"")
    return ["image", str(tmp / "zero.bin"), "--out", str(tmp / "x.png")]


def garbage_scan(tmp, _):
    (tmp / "junk.bin").write_bytes(np.random.default_rng(0).bytes(16 * 4000))
    return ["image", str(tmp / "junk.bin"), "--out", str(tmp / "x.png")]


def no_png(tmp, _out):
    assert not (tmp / "x.png").exists()


def replay_truncated(tmp, _):
    pcap = capture(tmp / "cut.pcap")
    pcap.write_bytes(pcap.read_bytes()[:-500])
    return ["replay", str(pcap), "--rate", "0"]


# ----------------------------------------------------------------------------- tracebacks 15-20
def port(command: str, value: str):
    def setup(tmp, _):
        if command == "live":
            return ["live", str(checkpoint(tmp / "m.pt")), "--port", value]
        return ["replay", str(tmp / "x.pcap"), "--port", value]

    return setup


def train_out_file(tmp, _):
    (tmp / "f").write_text("mine")
    return ["train", str(store(tmp)), "--out", str(tmp / "f")]


def evaluate_out_file(tmp, _):
    (tmp / "f").write_text("mine")
    return ["evaluate", str(checkpoint(tmp / "m.pt")), str(store(tmp)), "--out", str(tmp / "f")]


def file_kept(tmp, _out):
    assert (tmp / "f").read_text() == "mine"


def export_onnx_dir(tmp, _):
    (tmp / "d").mkdir()
    return ["export", str(checkpoint(tmp / "m.pt")), "--onnx", str(tmp / "d")]


def dir_left_empty(tmp, _out):
    assert list((tmp / "d").iterdir()) == []


def image_out_dir(tmp, _):
    (tmp / "d").mkdir()
    scan = tmp / "s.bin"
    write_kitti_bin(scan, np.tile(np.float32([[10, 0, 0, 1], [0, 10, 0, 1]]), (50, 1)))
    return ["image", str(scan), "--out", str(tmp / "d")]


def _mine(tmp: Path) -> Path:
    (tmp / "f").write_text("mine")
    return tmp / "f"


def image_over_a_file(tmp, _):
    scan = tmp / "s.bin"
    write_kitti_bin(scan, np.tile(np.float32([[10, 0, 0, 1], [0, 10, 0, 1]]), (50, 1)))
    return ["image", str(scan), "--out", str(_mine(tmp))]


def export_over_a_file(tmp, _):
    return ["export", str(checkpoint(tmp / "m.pt")), "--onnx", str(_mine(tmp))]


def predict_over_a_file(tmp, _):
    return ["predict", str(kitti(tmp)), "--model", str(checkpoint(tmp / "m.pt")), "--out", str(_mine(tmp))]


def live_over_a_file(tmp, _):
    return ["live", str(checkpoint(tmp / "m.pt")), "--port", "0", "--out", str(_mine(tmp))]


def store_json(content: str):
    def setup(tmp, _):
        (tmp / "st").mkdir()
        (tmp / "st" / "store.json").write_text(content)
        return ["info", str(tmp / "st")]

    return setup


def bad_manifest(content: str):
    def setup(tmp, _):
        kitti(tmp, n=4)
        (tmp / "k" / "manifest.json").write_text(content)
        return ["build", str(tmp / "k"), "--out", str(tmp / "st")]

    return setup


# ----------------------------------------------------------------------------- messages 21-31
def random_pcap(tmp, _):
    (tmp / "random.pcap").write_bytes(np.random.default_rng(1).bytes(5000))
    return ["build", str(tmp / "random.pcap"), "--gt", str(tmp / "gt.csv"), "--out", str(tmp / "st")]


def pcap_without(flag: str):
    def setup(tmp, _):
        pcap = capture(tmp / "drive.pcap")
        (tmp / "gt.csv").write_text("t,speed,yaw_rate\n0,1,0\n")
        args = {"--model": ["--gt", str(tmp / "gt.csv"), "--model", "VLP99"], "--gt": ["--model", "VLP16"]}[flag]
        return ["build", str(pcap), *args, "--out", str(tmp / "st")]

    return setup


def object_checkpoint(tmp, _):
    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))

    torch.save({"format": "lidarodom-checkpoint", "version": 1, "x": Evil()}, tmp / "evil.pt")
    return ["evaluate", str(tmp / "evil.pt"), str(kitti(tmp, n=4)), "--out", str(tmp / "R")]


def times_file(content: str):
    def setup(tmp, _):
        seq = kitti(tmp, n=4) / "dataset" / "sequences" / "00"
        (seq / "times.txt").write_text(content)
        return ["build", str(tmp / "k"), "--out", str(tmp / "st")]

    return setup


def pcd_bad_header(tmp, _):
    pytest.importorskip("pypcd4")
    from lidarodom.sources.pcd import write_pcd

    folder = tmp / "pcd"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for k in range(3):
        write_pcd(folder / f"{k:03d}.pcd", rng.uniform(-20, 20, (500, 3)).astype(np.float32))
    (folder / "001.pcd").write_bytes(
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE Q Q Q\nCOUNT 1 1 1\n"
        b"WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n"
    )
    (folder / "times.txt").write_text("0.0\n0.1\n0.2\n")
    (folder / "gt.csv").write_text("t,speed,yaw_rate\n" + "".join(f"{k * 0.01:.2f},5,0\n" for k in range(40)))
    return ["build", str(folder), "--out", str(tmp / "st")]


def nothing_left(name: str):
    def check(tmp, _out):
        assert not (tmp / name).exists(), sorted(p.name for p in (tmp / name).iterdir())

    return check


def implausible_labels(tmp, _):
    return ["build", str(kitti(tmp, n=4, speed=500.0)), "--out", str(tmp / "st")]  # fails while writing


def failed_evaluation(tmp, _):
    return ["evaluate", str(checkpoint(tmp / "m.pt")), str(tmp / "nothing-here"), "--out", str(tmp / "R")]


def resumed_progress(tmp, _):
    cfg = tmp / "fast.toml"
    cfg.write_text('[run]\nprecision = "fp32"\ndevice = "cpu"\n[data]\nbatch_size = 16\n[optim]\nepochs = 2\n')
    st = store(tmp)
    base = ["train", str(st), "--out", str(tmp / "run"), "--config", str(cfg)]
    first = runner.invoke(app, [*base, "--stop-after-epochs", "1"], terminal_width=200)
    assert first.exit_code == 0, first.output
    return [*base, "--resume"]


CASES = {
    # data loss
    "01 resume without last.pt": Case(resume_without_last, 1, ("--resume", "no last.pt"), check=resume_kept_files),
    "02 simulate onto a KITTI dataset": Case(
        simulate_onto_kitti, 1, ("not a lidarodom simulation", "--force"), check=simulate_kept_files
    ),
    "03 build into a foreign folder": Case(
        build_into_foreign, 1, ("not a lidarodom store", "--force"), check=build_foreign_kept
    ),
    # wrong results
    "04 times in milliseconds": Case(times_in_ms, 1, ("times.txt", "milliseconds", "seconds")),
    "05 evaluate reuses OUT/store": Case(
        evaluate_second_recording, 0, ("3 transitions",), check=evaluate_counted_only_second
    ),
    "06a VLP-16 model on HDL-64E data": Case(vlp16_model_on_hdl64e, 1, ("vlp16", "hdl64e", "--any-sensor")),
    "06b store mixing sensors": Case(mixed_sensor_store, 1, ("mix sensors", "hdl64e", "vlp16", "--mix-sensors")),
    "07a fixed files are rebuilt": Case(rebuilt_after_fix, 0, ("rebuilt", "changed"), check=rebuilt_has_all),
    "07b build --force rebuilds": Case(force_rebuilds, 0, ("rebuilt",)),
    "08 pcap ground truth not overlapping": Case(
        pcap_gt_not_overlapping, 1, ("drive.pcap", "covered by the ground truth", "--gt-time-offset")
    ),
    "09 poses shorter than the scans": Case(poses_short, 0, ("00.txt", "5 poses", "no pose")),
    "10 a 2-period gap is no pair": Case(two_period_gap, 0, ('"pairs"',), check=gap_is_no_pair),
    "11 info on truncated images.npy": Case(info_truncated_images, 1, ("images.npy", "cut off")),
    "12 second live on the same port": Case(live_port_taken, 1, ("already in use", "--port"), check=port_named),
    "13a image of a 0-byte scan": Case(empty_scan, 1, ("zero.bin", "no points"), check=no_png),
    "13b image of a garbage scan": Case(garbage_scan, 1, ("junk.bin", "does not look like a LiDAR scan"), check=no_png),
    "14 replay of a truncated pcap": Case(replay_truncated, 1, ("cut.pcap", "cut off")),
    # raw tracebacks
    "15a live --port 70000": Case(port("live", "70000"), 2, ("--port",)),
    "15b replay --port 70000": Case(port("replay", "70000"), 2, ("--port",)),
    "15c replay --port -1": Case(port("replay", "-1"), 2, ("--port",)),
    "16a train --out a file": Case(train_out_file, 1, ("--out", "is a file"), check=file_kept),
    "16b evaluate --out a file": Case(evaluate_out_file, 1, ("--out", "is a file"), check=file_kept),
    "17 export --onnx a folder": Case(export_onnx_dir, 1, ("--onnx", "is a folder"), check=dir_left_empty),
    "18 image --out a folder": Case(image_out_dir, 1, ("--out", "is a folder")),
    "18b image --out over a user's file": Case(image_over_a_file, 1, ("--out", "exists", "--force"), check=file_kept),
    "18c export --onnx over a user's file": Case(export_over_a_file, 1, ("--onnx", "exists"), check=file_kept),
    "18d predict --out over a user's file": Case(predict_over_a_file, 1, ("--out", "exists"), check=file_kept),
    "18e live --out over a user's file": Case(live_over_a_file, 1, ("--out", "exists"), check=file_kept),
    "19a store.json without spec": Case(store_json('{"format": "lidarodom-store", "version": 1}'), 1, ("no 'spec'",)),
    "19b store.json is a list": Case(store_json("[]"), 1, ("store.json", "JSON list")),
    "20a manifest sequences not a list": Case(bad_manifest('{"sequences": 5}'), 1, ("manifest.json", "'sequences'")),
    "20b manifest area segments malformed": Case(
        bad_manifest('{"sequences": [{"sequence": "00", "area_segments": [{"x": 1}]}]}'),
        1,
        ("manifest.json", "area_segments"),
    ),
    "20c manifest is a list": Case(bad_manifest("[]"), 1, ("manifest.json", "expected an object")),
    # misleading messages
    "21 a random file named .pcap": Case(random_pcap, 1, ("random.pcap", "not a pcap"), absent=("sensor model",)),
    "22a pcap with an unknown --model": Case(
        pcap_without("--model"), 1, ("--model", "VLP99", "VLP16"), absent=("model=",)
    ),
    "22b pcap without --gt": Case(pcap_without("--gt"), 1, ("--gt",), absent=("gt=",)),
    "23 checkpoint with objects": Case(
        object_checkpoint, 1, ("evil.pt", "does not load"), absent=("weights_only=False", "unsafe", "Traceback")
    ),
    "24 garbage in times.txt": Case(times_file("0.0\n0.1\na\n0.3\n"), 1, ("times.txt", "line 3", "'a'")),
    "25 two-column times.txt": Case(
        times_file("0 0.0\n1 0.1\n2 0.2\n3 0.3\n"), 1, ("times.txt", "2 columns"), absent=("duplicate",)
    ),
    "27 non-monotonic times, plain numbers": Case(
        times_file("0.0\n0.2\n0.1\n0.3\n"), 1, ("non-monotonic", "0.1 s"), absent=("np.float64",)
    ),
    "28 PCD header error, no pydantic dump": Case(
        pcd_bad_header, 0, ("001.pcd", "unreadable PCD file"), absent=("validation error", "errors.pydantic.dev")
    ),
    "29 empty times.txt": Case(times_file(""), 1, ("times.txt", "empty"), absent=("UserWarning", "loadtxt")),
    "30a failed build leaves no folder": Case(
        implausible_labels, 1, ("speed", "Wrong units"), check=nothing_left("st")
    ),
    "30b failed evaluation leaves no folder": Case(failed_evaluation, 1, ("nothing-here",), check=nothing_left("R")),
    "31 progress reaches 100% after --resume": Case(resumed_progress, 0, ("100%",)),
}
# Round two: one module per area, each case named "2.NN ..." after its number in the battery.
for _module in (_battery_data, _battery_outputs, _battery_training, _battery_inference, _battery_misc):
    assert not set(_module.CASES) & set(CASES), "a round-two case reuses a name"
    CASES.update(_module.CASES)


# Cases of over ~0.7 s each on the 2-core development machine: `make test` runs them, `make test-fast` does not.
SLOW_CASES = {"05", "31", "r2_04", "r2_13", "r2_20a", "r2_20b", "r2_20c", "r2_27f"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n.split()[0] in SLOW_CASES else n for n in CASES]
)
def test_bad_input(name, tmp_path):
    case = CASES[name]
    cleanups: list = []
    try:
        argv = case.setup(tmp_path, cleanups)
        result = runner.invoke(app, argv, terminal_width=200)
    finally:
        for fn in cleanups:
            fn()
    out = " ".join(result.output.split())  # rich may wrap long lines
    assert result.exit_code == case.code, f"{name}: exit {result.exit_code}\n{result.output}\n{result.exception!r}"
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    for word in case.words:
        assert word in out, f"{name}: {word!r} missing from\n{result.output}"
    for word in case.absent:
        assert word not in out, f"{name}: {word!r} in\n{result.output}"
    if case.check:
        case.check(tmp_path, out)

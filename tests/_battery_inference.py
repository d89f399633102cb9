"""Round two of the bad-input battery: inference (predict's estimates, the model's outputs, live's MCAP)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from _battery import Case, checkpoint, kitti
from lidarodom.models.checkpoint import load_checkpoint, save_checkpoint


# ----------------------------------------------------------------------------- 5 an unusable scan
def _predict_with_scan(content):
    """predict on a KITTI sequence whose frame 2 is replaced by ``content(n_points)`` (bytes)."""

    def setup(tmp, _):
        velodyne = kitti(tmp, n=6) / "dataset" / "sequences" / "00" / "velodyne"
        scan = velodyne / "000002.bin"
        scan.write_bytes(content(scan.stat().st_size // 16))
        return ["predict", str(tmp / "k"), "--model", str(checkpoint(tmp / "m.pt")), "--out", str(tmp / "est.csv")]

    return setup


def _frames_around_hole(tmp, _out):
    """Frame 2 is skipped; neither pair that touches it (1-2, 2-3) has a row."""
    rows = (tmp / "est.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[1]) for r in rows] == [1, 4, 5], rows


def _all_nan(n: int) -> bytes:
    return np.full((n, 4), np.nan, np.float32).tobytes()


# ----------------------------------------------------------------------------- 8 a model that outputs NaN or inf
def _broken_checkpoint(tmp: Path, how: str) -> Path:
    ckpt = load_checkpoint(checkpoint(tmp / "m.pt"))
    state = ckpt.model_state
    if how == "inf bias":  # what a diverged training (optim.lr=inf) leaves
        state["head.5.bias"] = torch.full_like(state["head.5.bias"], -float("inf"))
    elif how == "overflow":  # finite weights whose products overflow float32: inf out of every input
        state["head.2.bias"] = torch.full_like(state["head.2.bias"], 1e38)
        state["head.5.weight"] = torch.full_like(state["head.5.weight"], -1e38)
    else:  # 8 kB of a weight tensor overwritten with other bytes (a damaged file)
        weight = state["head.2.weight"].flatten().clone()
        garbage = np.frombuffer(np.random.default_rng(8).bytes(8192), np.float32).copy()
        weight[1000 : 1000 + garbage.size] = torch.from_numpy(garbage)
        state["head.2.weight"] = weight.reshape(state["head.2.weight"].shape)
    return save_checkpoint(ckpt, tmp / "bad.pt")


def _predict_broken(how: str):
    def setup(tmp, _):
        model = _broken_checkpoint(tmp, how)
        return ["predict", str(kitti(tmp, n=4)), "--model", str(model), "--out", str(tmp / "est.csv")]

    return setup


def _live_broken(tmp, _):
    model = _broken_checkpoint(tmp, "overflow")
    return ["live", str(model), "--backend", "torch", "--port", "0", "--duration", "0.1", "--out", str(tmp / "e.jsonl")]


def _evaluate_broken(tmp, _):
    model = _broken_checkpoint(tmp, "overflow")
    return ["evaluate", str(model), str(kitti(tmp, n=4)), "--out", str(tmp / "R"), "--baseline", ""]


def _nothing_written(*names: str):
    def check(tmp, _out):
        for name in names:
            assert not (tmp / name).exists(), name

    return check


# ----------------------------------------------------------------------------- 4 kill -9 of live --mcap
KILLED_AFTER = 6  # estimates printed before the kill


def _onnx_model(tmp: Path) -> Path:
    from lidarodom.export import export_onnx
    from lidarodom.image import ImageSpec
    from lidarodom.models import create_model

    torch.manual_seed(0)
    path = tmp / "m.onnx"
    export_onnx(create_model("odonet", width=8, fc=32), path, spec=ImageSpec(), target_mean=[8.0, 0.0],
                target_std=[3.0, 0.2], model_name="odonet")  # fmt: skip
    return path


def _start_live(model: Path, port: int, mcap: Path) -> tuple[subprocess.Popen, threading.Timer]:
    """`live --mcap` as a process, once it listens; and the watchdog that kills it if the test stalls."""
    argv = [sys.executable, "-m", "lidarodom", "live", str(model), "--host", "127.0.0.1", "--port", str(port)]
    argv += ["--mcap", str(mcap), "--sigma-speed-kmh", "2", "--sigma-yaw-degs", "1", "--status-every", "0"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(120, proc.kill)  # a killed process ends every readline below
    watchdog.start()
    line = ""
    while proc.poll() is None and "listening on" not in line:
        line = proc.stderr.readline()
    if "listening on" not in line:
        watchdog.cancel()
        pytest.fail(f"live did not start: {line}{proc.stderr.read()}")
    return proc, watchdog


def _killed_recording(tmp, _):
    """A `live --mcap` run killed with SIGKILL after KILLED_AFTER estimates; then the same command again."""
    pytest.importorskip("velodyne_decoder", reason="needs the 'pcap' extra")
    pytest.importorskip("mcap_ros2", reason="needs the 'ros' extra")
    from lidarodom.live import replay_datagrams
    from live.live_helpers import free_port
    from live.vlp16_packets import drive_packets

    model, port, mcap = _onnx_model(tmp), free_port(), tmp / "live.mcap"
    proc, watchdog = _start_live(model, port, mcap)
    stop = threading.Event()
    packets = drive_packets(KILLED_AFTER + 3.2)
    send = {"port": port, "rate": 2.0, "should_stop": stop.is_set}
    sender = threading.Thread(target=replay_datagrams, args=(packets,), kwargs=send)
    try:
        sender.start()
        lines = [json.loads(proc.stdout.readline() or "null") for _ in range(KILLED_AFTER)]  # null: it died
        assert all(lines), lines
        os.kill(proc.pid, signal.SIGKILL)  # as the OOM killer or `kill -9` does: no handler runs
    finally:
        stop.set()
        sender.join()
        watchdog.cancel()
        proc.kill()
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    return ["live", str(model), "--port", "0", "--duration", "0.1", "--mcap", str(mcap), "--sigma-speed-kmh", "2",
            "--sigma-yaw-degs", "1"]  # fmt: skip


def _readable_twists(path: Path) -> int:
    """Twist messages the mcap readers get out of ``path`` before it ends (no summary, maybe a cut record)."""
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    n = 0
    with open(path, "rb") as fh:
        reader = NonSeekingReader(fh, decoder_factories=[DecoderFactory()])
        try:
            for _schema, channel, _message, ros_msg in reader.iter_decoded_messages(log_time_order=False):
                if channel.topic == "/lidarodom/twist" and np.isfinite(ros_msg.twist.twist.linear.x):
                    n += 1
        except Exception:  # the end of a file without its footer: what came before is what counts
            pass
    return n


def _half_kept(tmp, out):
    partial = tmp / "live.partial"  # --mcap live.mcap records into live.partial/live.mcap until it closes
    assert not (tmp / "live").exists() and not (tmp / "live.mcap").exists()  # never a complete-looking bag
    assert _readable_twists(partial / "live.mcap") >= KILLED_AFTER / 2
    from lidarodom.inference.ros_bag import recover_bag

    recovered = recover_bag(partial)
    assert recovered.path == tmp / "live" / "live.mcap" and (tmp / "live" / "metadata.yaml").is_file()
    assert recovered.messages >= KILLED_AFTER  # twist + odometry per estimate


CASES: dict[str, Case] = {
    "r2_04 live --mcap killed with kill -9": Case(
        _killed_recording, 1, ("live.partial", "did not finish", "recover_bag", "--force"), check=_half_kept
    ),
    "r2_05a predict on a 0-byte scan": Case(
        _predict_with_scan(lambda n: b""), 0, ("00, frame 2", "no point", "skipped"), check=_frames_around_hole
    ),
    "r2_05b predict on an all-NaN scan": Case(
        _predict_with_scan(_all_nan), 0, ("00, frame 2", "no point", "skipped"), check=_frames_around_hole
    ),
    "r2_08a predict with an inf weight": Case(
        _predict_broken("inf bias"), 1, ("bad.pt", "not finite", "checkpoint"), check=_nothing_written("est.csv")
    ),
    "r2_08b predict with 8 kB overwritten in a weight": Case(
        _predict_broken("garbage"), 1, ("bad.pt", "not finite"), check=_nothing_written("est.csv")
    ),
    "r2_08c predict with finite weights that overflow": Case(
        _predict_broken("overflow"), 1, ("bad.pt", "estimate is not finite"), check=_nothing_written("est.csv")
    ),
    "r2_08d live with weights that overflow": Case(
        _live_broken, 1, ("bad.pt", "estimate is not finite"), check=_nothing_written("e.jsonl")
    ),
    "r2_08e evaluate with weights that overflow": Case(
        _evaluate_broken, 1, ("bad.pt", "estimate is not finite"), check=_nothing_written("R")
    ),
}

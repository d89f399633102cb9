"""Helpers shared by the live tests."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

TARGET_MEAN, TARGET_STD = [8.0, 0.0], [4.0, 0.2]


def make_predictor(backend: str = "torch"):
    import torch

    from lidarodom.image import PAPER_SPEC
    from lidarodom.inference.predictor import Predictor
    from lidarodom.models import create_model

    torch.manual_seed(0)
    return Predictor(
        create_model("paper"), spec=PAPER_SPEC, target_mean=TARGET_MEAN, target_std=TARGET_STD, backend=backend
    )


def feed_all(pipeline, datagrams):
    """Estimates of a pipeline fed ``datagrams`` in order (arrival = the send time)."""
    out = [pipeline.feed(payload, stamp) for stamp, payload in datagrams]
    return [o for o in out if o is not None]


def motion(estimates) -> np.ndarray:
    return np.array([[e.sensor_time, e.estimate.speed, e.estimate.yaw_rate] for e in estimates])


# -- `lidarodom live` / `lidarodom replay` as processes ---------------------------------------
def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_live(model, port: int, out_dir, *extra: str):
    """A `lidarodom live` process listening on 127.0.0.1:``port`` (returns once it says so), writing to ``out_dir``."""
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lidarodom",
            "live",
            str(model),
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--out",
            str(out_dir / "est.jsonl"),
            "--summary",
            str(out_dir / "summary.json"),
            *extra,
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + 120
    line = ""
    while time.monotonic() < deadline:  # model loading takes a few seconds on a busy machine
        line = proc.stderr.readline()
        if "listening on" in line or not line:
            break
    if proc.poll() is not None or "listening on" not in line:
        proc.kill()
        rest = proc.communicate(timeout=10)[1]
        pytest.fail(f"live did not start: {line}{rest}")
    return proc


def stop_process(proc, sig: int) -> tuple[int, float]:
    """Signal the process; its exit code and the seconds it took to exit."""
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=10)
    finally:
        proc.stderr.close()
    return rc, time.monotonic() - t0


def replay_into_live(
    model, pcap, out_dir, *live_args: str, rate: float = 2.0, in_process: bool = False, expect_lines: int | None = None
) -> tuple[list[dict], dict]:
    """Start `live`, replay ``pcap`` into it at ``rate`` times real time, stop it: (JSON lines, summary).

    The replay runs as `lidarodom replay`, or with ``in_process`` through
    :func:`lidarodom.live.replay_datagrams` (no second interpreter to start: ~2 s less).
    With ``expect_lines`` it stops `live` as soon as that many lines are out (else 0.5 s after the replay).
    """
    port = free_port()
    live = start_live(model, port, out_dir, "--status-every", "0.5", *live_args)
    if in_process:
        from lidarodom.live import load_datagrams, replay_datagrams

        replay_datagrams(load_datagrams(pcap), port=port, rate=rate)
    else:
        replay = subprocess.run(
            [sys.executable, "-m", "lidarodom", "replay", str(pcap), "--port", str(port), "--rate", str(rate)],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert replay.returncode == 0, replay.stderr
    _wait_for_lines(out_dir / "est.jsonl", expect_lines)
    assert stop_process(live, signal.SIGINT)[0] == 0
    lines = [json.loads(line) for line in (out_dir / "est.jsonl").read_text().splitlines()]
    return lines, json.loads((out_dir / "summary.json").read_text())


def _wait_for_lines(path, expected: int | None, timeout_s: float = 5.0) -> None:
    """Until ``path`` holds ``expected`` complete lines (at most ``timeout_s``); 0.5 s when None."""
    if expected is None:
        time.sleep(0.5)
        return
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.is_file() and path.read_text().count("\n") >= expected:
            return
        time.sleep(0.05)

"""Benchmark: seconds from starting `lidarodom live MODEL` to its ready ("listening on") line.

    python benchmarks/bench_startup.py [--repeats 3]

For a random-weight checkpoint of the paper network and of the default recipe's odonet:
"cold" is the first start (no cached graph: export + int8 quantisation, then the graph
is written beside the checkpoint), "warm" a start that finds the cached graph,
"--no-cache" the start as it was before the cache (export + quantisation every time).
Reference in the same run: starting from the exported int8 ``.onnx`` file itself.
Each start is a fresh process; the median of ``--repeats`` interleaved rounds is shown.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from lidarodom.image import PAPER_SPEC
from lidarodom.models import create_model
from lidarodom.models.checkpoint import Checkpoint, save_checkpoint
from lidarodom.training.config import load_config


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def startup_s(model: Path, *extra: str) -> float:
    """Seconds from the process start to the ready line; the process is then stopped with SIGINT."""
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "lidarodom", "live", str(model), "--host", "127.0.0.1", "--port", str(_free_port())]
    proc = subprocess.Popen(
        [*cmd, "--out", os.devnull, *extra], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True
    )
    while True:
        line = proc.stderr.readline()
        if "listening on" in line or not line:
            break
    elapsed = time.monotonic() - t0
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    proc.stderr.close()
    if "listening on" not in line:
        raise RuntimeError(f"live did not start on {model}")
    return elapsed


def _checkpoint(path: Path, name: str) -> Path:
    torch.manual_seed(0)
    kwargs = {**(load_config("default").model.kwargs if name == "odonet" else {}), "input_shape": [2, 8, 300]}
    net = create_model(name, **kwargs)
    spec = PAPER_SPEC.model_dump(mode="json")
    ckpt = Checkpoint(name, kwargs, spec, [8.0, 0.0], [4.0, 0.2], net.state_dict())
    return save_checkpoint(ckpt, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rows: dict[tuple[str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in ("paper", "odonet"):
            ckpt = _checkpoint(Path(tmp) / name / "best.pt", name)
            onnx = Path(tmp) / name / "model.int8.onnx"
            for _ in range(args.repeats):
                for stale in ckpt.parent.glob("best.pt.*.onnx"):
                    stale.unlink()
                rows.setdefault((name, "cold (exports, writes the cache)"), []).append(startup_s(ckpt))
                if not onnx.is_file():  # the same graph, started from its own file
                    shutil.copyfile(next(ckpt.parent.glob("best.pt.onnx-int8-*.onnx")), onnx)
                rows.setdefault((name, "warm (the cached graph)"), []).append(startup_s(ckpt))
                rows.setdefault((name, "--no-cache (as before: exports every start)"), []).append(
                    startup_s(ckpt, "--no-cache")
                )
                rows.setdefault((name, "reference: the same int8 graph as an .onnx file"), []).append(startup_s(onnx))
    print(
        f"\n`lidarodom live` start-up, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"median of {args.repeats}\n"
    )
    print("| checkpoint | start | seconds to the ready line |")
    print("|---|---|---:|")
    for (name, what), times in rows.items():
        print(f"| {name} | {what} | {statistics.median(times):.2f} |")


if __name__ == "__main__":
    main()

"""int8 latency of trained models against the int8 `odonet` reference (the aim: within 2x), one core.

    python benchmarks/bench_model_latency.py                      # the bundled model
    python benchmarks/bench_model_latency.py default RUN/best.pt model.int8.onnx --store STORE --rounds 10

Each model (a checkpoint, ``default`` for the bundled one, or an exported ``.int8.onnx``) is
quantised to int8 with calibration pairs from ``--store``, as ``lidarodom export --int8
--store`` does (without it, synthetic pairs: the time does not depend on them).  It is timed
beside an int8 `odonet` with the default recipe's arguments (random weights, no sigma head),
data image + network per scan, blocks interleaved in rounds (bench_latency.py's
``measure_latency``), one thread pinned to one core.  Prints the p50 of this thread's CPU
time (what neighbours take is excluded) and of the wall time, and the ratio to the
reference measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_latency import make_scans, measure_latency, pin_to_one_core

REFERENCE = "odonet int8 (default recipe's arguments)"


def _reference(calibration: np.ndarray):
    import torch

    from lidarodom.image import PAPER_SPEC
    from lidarodom.inference.predictor import Predictor
    from lidarodom.models import create_model
    from lidarodom.training.config import load_config

    torch.manual_seed(0)
    kwargs = load_config("default").model.kwargs
    model = create_model("odonet", **{k: v for k, v in kwargs.items() if k != "sigma"}).eval()
    return Predictor(
        model,
        spec=PAPER_SPEC,
        target_mean=[5.0, 0.0],
        target_std=[3.0, 0.2],
        backend="onnx-int8",
        calibration_pairs=calibration,
        threads=1,
    )


def _calibration(store: Path | None, spec) -> np.ndarray:
    from lidarodom.export import store_calibration_pairs, synthetic_pairs

    return store_calibration_pairs(store, spec) if store else synthetic_pairs(spec, 64)


def _model(path: str, store: Path | None):
    from lidarodom.inference.predictor import Predictor
    from lidarodom.models.checkpoint import load_checkpoint

    if path.endswith(".onnx"):
        return Predictor.from_onnx(path, threads=1)
    ckpt = load_checkpoint(path)
    calibration = _calibration(store, ckpt.image_spec)
    return Predictor.from_checkpoint(ckpt, backend="onnx-int8", calibration_pairs=calibration, threads=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="*", default=["default"], help="checkpoints, 'default', or .int8.onnx files")
    ap.add_argument("--store", type=Path, help="a store for the int8 calibration pairs (default: synthetic pairs)")
    ap.add_argument("--scans", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--core", type=int, help="CPU to pin to (default: the last allowed one)")
    args = ap.parse_args()

    from lidarodom.image import PAPER_SPEC

    allowed = os.sched_getaffinity(0)
    core = pin_to_one_core(args.core)
    try:
        scans, what = make_scans(args.scans)
        blocks = {REFERENCE: (_reference(_calibration(args.store, PAPER_SPEC)), None)}
        for path in args.models:
            blocks[path] = (_model(path, args.store), None)
        lat = measure_latency(blocks, scans, rounds=args.rounds)
    finally:
        os.sched_setaffinity(0, allowed)
    ref = float(np.median(lat[REFERENCE].cpu))
    print(f"{len(scans)} scans ({what}), {args.rounds} rounds, core {core}, one thread\n")
    print("| model | int8 CPU p50 ms | vs odonet int8 | wall p50 ms | preempted |")
    print("|---|---:|---:|---:|---:|")
    for name, t in lat.items():
        cpu = float(np.median(t.cpu))
        print(
            f"| {name} | {1e3 * cpu:.2f} | {cpu / ref:.2f}x | {1e3 * float(np.median(t.wall)):.2f} | "
            f"{float(np.mean(t.preempted)):.0%} |"
        )


if __name__ == "__main__":
    main()

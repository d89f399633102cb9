"""Benchmark: ``lidarodom adapt`` under three protocols, zero-shot, adapted and KISS-ICP side by side.

    python benchmarks/bench_adapt.py                        # all three protocols
    python benchmarks/bench_adapt.py --only sim --frames 100 # a smoke run

- **sim**: the bundled model (a VLP-16 model) adapted on the unlabelled scans of drives it never
  saw, tested on the same kind of drive from another seed with its truth:
  - another sensor: the ``wide`` preset's drive 11 (an Ouster OS1-128 on a tilted mount, the
    town's area B), seed 701 adapted on, seed 702 tested;
  - open roads: the ``scenes`` preset's fields and rural drives, seed 113 adapted on, 112 tested
    (where KISS-ICP cannot see the forward motion: ``adapt`` refuses, and says why).
- **real**: ``kitti_odom_mini`` split by sequence: adapted on the scans of 01, 02, 04, 05
  and 07 (the project's training and validation part), tested on 09 and 10 (its test part).
- **transductive**: adapted on a recording's own scans and tested on its truth: the OS1-128
  test drive, and kitti_odom_mini's 09 and 10.

Every model is scored by ``lidarodom evaluate`` (KISS-ICP on the full scans of the same
pairs); the cost is the adaptation's wall time and its pairs.  The adaptation never opens
a pose file (tests/adapt/test_adapt.py holds it).  Prints markdown; ``--out`` keeps
everything and ``results.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

KMH, DEGS = 3.6, float(np.degrees(1.0))
KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "kitti_odom_mini"
WIDE_ADAPT_SEED, WIDE_TEST_SEED = 701, 702  # never trained on (the bundled model saw no wide drive)
SCENE_DRIVES = ("01", "02")  # fields and rural road: where the bundled model is weakest (BENCHMARKS.md)
SCENES_ADAPT_SEED, SCENES_TEST_SEED = 113, 112  # 112: the seed BENCHMARKS.md's zero-shot figures use


def _link_sequences(src: Path, dest: Path, sequences: list[str], *, poses: bool) -> Path:
    """A KITTI folder at ``dest`` holding only ``sequences`` of ``src`` (symlinks), with or without poses."""
    root = src / "dataset" if (src / "dataset").is_dir() else src
    out = dest / "dataset" / "sequences"
    out.mkdir(parents=True, exist_ok=True)
    for s in sequences:
        if not (out / s).exists():
            (out / s).symlink_to((root / "sequences" / s).resolve(), target_is_directory=True)
    manifest = src / "manifest.json"  # the simulator's: the sensor and roles (KITTI's own folders have none)
    if manifest.is_file() and not (dest / "manifest.json").exists():
        (dest / "manifest.json").symlink_to(manifest.resolve())
    if poses and (root / "poses").is_dir() and not (dest / "dataset" / "poses").exists():
        (dest / "dataset" / "poses").symlink_to((root / "poses").resolve(), target_is_directory=True)
    return dest


def simulate_wide(out: Path, seed: int, frames: int) -> Path:
    """The ``wide`` preset's test drive 11 of ``seed`` (an Ouster OS1-128 through the town's area B, a
    tilted mount: a sensor no training drive has), cut to ``frames`` scans, in KITTI layout."""
    from lidarodom.sim import Simulation, make_preset, write_kitti_dataset

    data = out / f"wide11_seed{seed}_{frames}"
    if (data / "manifest.json").is_file():
        return data
    cfg = make_preset("wide", seed=seed)
    drives = [d.model_copy(update={"n_frames": min(d.n_frames, frames)}) for d in cfg.drives if d.sequence == "11"]
    write_kitti_dataset(Simulation(cfg.model_copy(update={"drives": drives})), data, force=True)
    return data


def simulate_scenes(out: Path, seed: int, frames: int) -> Path:
    """The ``scenes`` preset's open roads (01: fields, 02: rural) of ``seed``, cut to ``frames``, in KITTI layout."""
    from lidarodom.sim import Simulation, make_preset, write_kitti_dataset

    data = out / f"scenes_seed{seed}_{frames}"
    if (data / "manifest.json").is_file():
        return data
    cfg = make_preset("scenes", seed=seed)
    drives = [
        d.model_copy(update={"n_frames": min(d.n_frames, frames), "role": "test"})
        for d in cfg.drives
        if d.sequence in SCENE_DRIVES
    ]
    write_kitti_dataset(Simulation(cfg.model_copy(update={"drives": drives})), data, force=True)
    return data


def score(model: str, data: Path, out: Path, *, kiss: bool) -> dict:
    """RMS (km/h, deg/s), bias and sigma coverage of ``model`` on ``data``'s pairs, and KISS-ICP's RMS."""
    from lidarodom.data.dataset import PairDataset
    from lidarodom.evaluation.run import evaluate
    from lidarodom.inference.predictor import Predictor

    report = out / f"report_{len(list(out.glob('report_*')))}"
    result = evaluate(
        model,
        data,
        report,
        baselines=["kiss-icp"] if kiss else ["constant"],
        filtered=False,
        force=True,
        any_sensor=True,
    )
    dataset = PairDataset(report / "store")
    pred, sigma = Predictor.from_checkpoint(model).predict_dataset(dataset, return_sigma=True)
    truth = dataset.labels.astype(np.float64)
    scale = np.array([KMH, DEGS])
    err = pred - truth
    row = {
        "pairs": len(truth),
        "rms": (np.sqrt(np.mean(err**2, axis=0)) * scale).round(3).tolist(),
        "bias": (np.mean(err, axis=0) * scale).round(3).tolist(),
        "within_1sigma": np.mean(np.abs(err) <= sigma, axis=0).round(3).tolist(),
        "within_2sigma": np.mean(np.abs(err) <= 2 * sigma, axis=0).round(3).tolist(),
    }
    if kiss:
        k = result.predictions["kiss-icp"] - truth
        row["kiss_rms"] = (np.sqrt(np.nanmean(k**2, axis=0)) * scale).round(3).tolist()
    return row


def run_protocol(name: str, adapt_on: list[Path], test_on: Path, out: Path) -> dict:
    from lidarodom.adapt import AdaptConfig, AdaptError, adapt

    work = out / name
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        result = adapt(adapt_on, work / "run", config=AdaptConfig(), force=True)
    except AdaptError as exc:  # a refusal is a result: the teacher could label nothing there
        return {"protocol": name, "refused": str(exc), "adapt_seconds": round(time.perf_counter() - start, 1)}
    seconds = time.perf_counter() - start
    zero = score("default", test_on, work, kiss=True)
    adapted = score(str(result.checkpoint), test_on, work, kiss=False)
    scans = sum(r.scans for r in result.recordings)
    return {
        "protocol": name,
        "zero_shot": zero,
        "adapted": adapted,
        "adapt_seconds": round(seconds, 1),
        "adapt_scans": scans,
        "pairs": result.pairs,
        "chosen_candidate": result.chosen_candidate,
        "sigma_scale": result.sigma_scale,
        "teacher_ms_per_scan": float(np.mean([r.teacher_ms_per_scan for r in result.recordings])),
    }


def _cells(r: dict) -> str:
    if "refused" in r:
        return f"| {r['protocol']} | refused: {r['refused']} ({r['adapt_seconds']:.0f} s) |||||||| "
    z, a = r["zero_shot"], r["adapted"]

    def pair(v, fmt=".2f"):
        return f"{v[0]:{fmt}} / {v[1]:{fmt}}"

    return (
        f"| {r['protocol']} | {z['pairs']} | {pair(z['rms'])} | {pair(a['rms'])} | {pair(z['kiss_rms'])} | "
        f"{pair(z['within_1sigma'], '.0%')} → {pair(a['within_1sigma'], '.0%')} | "
        f"{pair(z['within_2sigma'], '.0%')} → {pair(a['within_2sigma'], '.0%')} | {pair(a['bias'], '+.2f')} | "
        f"{r['adapt_scans']} scans, {r['pairs']['train']} pairs, {r['adapt_seconds']:.0f} s |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", choices=["scenes", "sim", "real", "transductive"], action="append")
    parser.add_argument("--scene-frames", type=int, default=400, help="scans of each scenes drive")
    parser.add_argument("--frames", type=int, default=400, help="scans of each OS1-128 drive")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_adapt_"))
    only = set(args.only or ["scenes", "sim", "real", "transductive"])
    results = [run_protocol(name, adapt_on, test, out) for name, adapt_on, test in _protocols(out, only, args)]
    print(
        f"\n{datetime.date.today()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {sys.version.split()[0]}; out {out}\n"
    )
    print(
        "| protocol | test pairs | zero-shot RMS km/h / deg/s | adapted | KISS-ICP | within 1σ (zero-shot → "
        "adapted) | within 2σ | adapted bias | cost |\n|---|---:|---|---|---|---|---|---|---|"
    )
    for r in results:
        print(_cells(r))
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")


def _protocols(out: Path, only: set[str], args) -> list[tuple[str, list[Path], Path]]:
    """(name, folders to adapt on, folder to test on) of each protocol asked for."""
    protocols = []
    if "scenes" in only:
        adapt_on = simulate_scenes(out, SCENES_ADAPT_SEED, args.scene_frames)
        test = simulate_scenes(out, SCENES_TEST_SEED, args.scene_frames)
        protocols.append(("sim, open roads (scenes fields + rural), another seed", [adapt_on], test))
    if only & {"sim", "transductive"}:
        wide_test = simulate_wide(out, WIDE_TEST_SEED, args.frames)
    if "sim" in only:
        adapt_on = simulate_wide(out, WIDE_ADAPT_SEED, args.frames)
        protocols.append(("sim, another sensor (OS1-128, town B), another seed", [adapt_on], wide_test))
    kitti_test = _link_sequences(KITTI, out / "kitti_test", ["09", "10"], poses=True) if KITTI.is_dir() else None
    if "real" in only and kitti_test:
        adapt_on = _link_sequences(KITTI, out / "kitti_train", ["01", "02", "04", "05", "07"], poses=False)
        protocols.append(("real, kitti_odom_mini 01-07 -> 09, 10", [adapt_on], kitti_test))
    if "transductive" in only:
        protocols.append(("transductive, the OS1-128 test drive", [wide_test], wide_test))
        if kitti_test:
            protocols.append(("transductive, kitti_odom_mini 09, 10", [kitti_test], kitti_test))
    return protocols


if __name__ == "__main__":
    main()

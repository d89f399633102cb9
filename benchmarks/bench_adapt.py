"""Benchmark: ``lidarodom adapt`` under three protocols, zero-shot, adapted and KISS-ICP side by side.

    python benchmarks/bench_adapt.py                        # all three protocols
    python benchmarks/bench_adapt.py --only sim --frames 200 # a smoke run

- **sim**: the bundled model (a VLP-16 model) adapted on the scans of an HDL-64E town drive
  (another sensor; seed 2031, never trained on), tested on another drive of that town
  (area B, another route) with its truth.
- **real**: ``kitti_odom_mini`` split by sequence: adapted on the scans of 01, 02, 04, 05
  and 07 (the project's training and validation part), tested on 09 and 10 (its test part).
- **transductive**: adapted on a recording's own scans and tested on its truth: the sim
  protocol's test drive, and kitti_odom_mini's 09 and 10.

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
SIM_SEED = 2031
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


def simulate(out: Path, frames: int) -> Path:
    """Two HDL-64E drives of one town: 00 to adapt on (area A), 01 to test on (area B)."""
    from lidarodom.sim import DriveConfig, SimConfig, Simulation, write_kitti_dataset
    from lidarodom.sim.vehicle import DriveStyle

    data = out / f"hdl64e_seed{SIM_SEED}_{frames}"
    if (data / "manifest.json").is_file():
        return data
    curvy = DriveStyle(turn_weight=4.0, stop_probability=0.15, street_speed_kmh=(30.0, 55.0))
    drives = [
        DriveConfig(sequence="00", role="train", n_frames=frames, areas="A", skip_s=5.0, style=curvy),
        DriveConfig(sequence="01", role="test", n_frames=300, areas="B", skip_s=15.0, style=DriveStyle(turn_weight=2)),
    ]
    write_kitti_dataset(Simulation(SimConfig(seed=SIM_SEED, sensor="hdl64e", drives=drives)), data, force=True)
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


def run_protocol(name: str, adapt_on: list[Path], test_on: Path, out: Path, epochs: int) -> dict:
    from lidarodom.adapt import AdaptConfig, adapt

    work = out / name
    work.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result = adapt(adapt_on, work / "run", config=AdaptConfig(epochs=epochs), force=True)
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
        "chosen_epoch": result.chosen_epoch,
        "sigma_scale": result.sigma_scale,
        "teacher_ms_per_scan": float(np.mean([r.teacher_ms_per_scan for r in result.recordings])),
    }


def _cells(r: dict) -> str:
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
    parser.add_argument("--frames", type=int, default=600, help="scans of the simulated drive adapted on")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_adapt_"))
    only = set(args.only or ["scenes", "sim", "real", "transductive"])
    results = []
    if only & {"scenes", "transductive"}:
        scenes_test = simulate_scenes(out, SCENES_TEST_SEED, args.scene_frames)
    if "scenes" in only:
        adapt_on = _link_sequences(
            simulate_scenes(out, SCENES_ADAPT_SEED, args.scene_frames),
            out / "scenes_adapt_on",
            list(SCENE_DRIVES),
            poses=False,
        )
        results.append(
            run_protocol("sim (scenes fields + rural, another seed)", [adapt_on], scenes_test, out, args.epochs)
        )
    sim = simulate(out, args.frames) if only & {"sim", "transductive"} else None  # another sensor
    if "sim" in only:
        adapt_on = _link_sequences(sim, out / "sim_adapt_on", ["00"], poses=False)
        results.append(
            run_protocol("sim (HDL-64E town, another route)", [adapt_on], _test_folder(sim, out), out, args.epochs)
        )
    has_kitti = KITTI.is_dir()
    if "real" in only and has_kitti:
        adapt_on = _link_sequences(KITTI, out / "kitti_train", ["01", "02", "04", "05", "07"], poses=False)
        test = _link_sequences(KITTI, out / "kitti_test", ["09", "10"], poses=True)
        results.append(run_protocol("real (kitti_odom_mini 09, 10)", [adapt_on], test, out, args.epochs))
    if "transductive" in only:
        results.append(
            run_protocol("transductive, scenes fields + rural", [scenes_test], scenes_test, out, args.epochs)
        )
        test = _test_folder(sim, out)
        results.append(run_protocol("transductive, sim test drive", [test], test, out, args.epochs))
        if has_kitti:
            test = _link_sequences(KITTI, out / "kitti_test", ["09", "10"], poses=True)
            results.append(run_protocol("transductive, kitti 09, 10", [test], test, out, args.epochs))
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


def _test_folder(sim: Path, out: Path) -> Path:
    return _link_sequences(sim, out / "sim_test", ["01"], poses=True)


if __name__ == "__main__":
    main()

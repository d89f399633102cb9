"""Benchmark: registration of the raw scans (inference/register.py) against the network alone, zero-shot.

    python benchmarks/bench_register.py --out /tmp/bench_register          # every set below
    python benchmarks/bench_register.py --only kitti-test --frames 100     # one set

Each set is scored twice by ``lidarodom evaluate`` on the same pairs, in the same run: the
shipped default (the network, then coarse to fine and registration on the raw scans) and the
network alone (``refine=False``), with KISS-ICP beside them.  Sets no setting was chosen on:

- ``kitti-test``: kitti_odom_mini's test part (07, 09, 10), real HDL-64E scans;
- ``kitti-train``: its training part (01, 02, 04, 05), on which the gates were checked;
- ``scenes``: the ``scenes`` preset's fields and rural road (seed 112), open roads a town lacks;
- ``hdl64e-town``: the ``demo`` preset's town with an HDL-64E (seed 2032), the KITTI sensor;
- ``os1-128``: the ``wide`` preset's test drive 11 (seed 702), an Ouster OS1-128 on a tilted mount.

Per set: RMS speed km/h / yaw rate deg/s, the share of errors within 1 and 2 sigma, the share of
estimates flagged valid, the share of pairs whose registration was accepted, and ``evaluate``'s
ms per pair for the estimate (the network with refinement and registration, or alone; wall
time on this machine, beside whatever else runs).  Prints markdown; ``--out`` keeps the drives
and reports and writes ``results.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_adapt import KITTI, _link_sequences, simulate_scenes, simulate_wide

KITTI_TEST, KITTI_TRAIN = ["07", "09", "10"], ["01", "02", "04", "05"]


def simulate_hdl64e_town(out: Path, seed: int, frames: int) -> Path:
    """The ``demo`` preset's two drives of ``seed`` with an HDL-64E, each cut to ``frames`` scans, role test."""
    from lidarodom.sim import Simulation, make_preset, write_kitti_dataset

    data = out / f"hdl64e_town_seed{seed}_{frames}"
    if (data / "manifest.json").is_file():
        return data
    cfg = make_preset("demo", seed=seed, sensor="hdl64e")
    drives = [d.model_copy(update={"n_frames": min(d.n_frames, frames), "role": "test"}) for d in cfg.drives]
    write_kitti_dataset(Simulation(cfg.model_copy(update={"drives": drives})), data, force=True)
    return data


def data_sets(out: Path, frames: int, only: set[str]) -> dict[str, Path]:
    makers = {
        "kitti-test": lambda: _link_sequences(KITTI, out / "kitti_test", KITTI_TEST, poses=True),
        "kitti-train": lambda: _link_sequences(KITTI, out / "kitti_train", KITTI_TRAIN, poses=True),
        "scenes": lambda: simulate_scenes(out, 112, frames),
        "hdl64e-town": lambda: simulate_hdl64e_town(out, 2032, frames),
        "os1-128": lambda: simulate_wide(out, 702, frames),
    }
    chosen = {name: make for name, make in makers.items() if not only or name in only}
    if not KITTI.is_dir():
        chosen = {name: make for name, make in chosen.items() if not name.startswith("kitti")}
    return {name: make() for name, make in chosen.items()}


def _figures(metrics: dict, name: str = "network") -> dict:
    overall = metrics["models"][name]["overall"]
    row = {"rms": [overall["speed_kmh"]["rms"], overall["yaw_rate_degs"]["rms"]]}
    calibration = metrics.get("calibration", {}).get("overall") if name == "network" else None
    if calibration:
        row["within_1sigma"] = [calibration[k]["within_1sigma"] for k in ("speed_kmh", "yaw_rate_degs")]
        row["within_2sigma"] = [calibration[k]["within_2sigma"] for k in ("speed_kmh", "yaw_rate_degs")]
    if name == "network":
        row["valid"] = metrics["quality"]["valid_share"]
        row["ms_per_pair"] = metrics["models"]["network"]["ms_per_frame"]
    return row


def score(model: str, data: Path, out: Path) -> dict:
    """The set scored with registration (and KISS-ICP beside it) and without, same pairs."""
    from lidarodom.evaluation.run import evaluate

    common = {"filtered": False, "force": True, "any_sensor": True}
    on = evaluate(model, data, out / f"{data.name}_registered", baselines=["kiss-icp"], refine=True, **common)
    off = evaluate(model, data, out / f"{data.name}_network", baselines=[], refine=False, **common)
    registration = on.metrics["registration"]
    return {
        "pairs": on.metrics["n_transitions"],
        "registered": _figures(on.metrics),
        "network": _figures(off.metrics),
        "kiss-icp": _figures(on.metrics, "kiss-icp"),
        "accepted": registration["accepted"] / max(registration["registered"], 1),
        "refused": registration["refused"],
    }


def _pair(values, fmt=".2f") -> str:
    return " / ".join(format(v, fmt) for v in values) if values else "—"


def print_table(results: dict[str, dict]) -> None:
    print(
        "| set | pairs | network alone | registered | KISS-ICP | within 1σ (alone → registered) | within 2σ "
        "| valid | accepted | ms/pair (alone → registered) |\n|---|---:|---|---|---|---|---|---|---:|---|"
    )
    for name, r in results.items():
        a, b = r["network"], r["registered"]
        print(
            f"| {name} | {r['pairs']} | {_pair(a['rms'])} | **{_pair(b['rms'])}** | {_pair(r['kiss-icp']['rms'])} "
            f"| {_pair(a.get('within_1sigma'))} → {_pair(b.get('within_1sigma'))} "
            f"| {_pair(a.get('within_2sigma'))} → {_pair(b.get('within_2sigma'))} "
            f"| {a['valid']:.2f} → {b['valid']:.2f} | {r['accepted']:.2f} "
            f"| {a['ms_per_pair']:.1f} → {b['ms_per_pair']:.1f} |"
        )
    refused = {name: r["refused"] for name, r in results.items() if r["refused"]}
    print(f"\nrefused registrations, by reason: {json.dumps(refused)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="default")
    ap.add_argument("--out", type=Path, default=None, help="keep drives, reports and results.json here")
    ap.add_argument("--frames", type=int, default=400, help="scans per simulated drive")
    ap.add_argument("--only", nargs="*", default=[], help="sets to run (default: all)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_register_"))
    out.mkdir(parents=True, exist_ok=True)
    results = {name: score(args.model, data, out) for name, data in data_sets(out, args.frames, set(args.only)).items()}
    print(
        f"bench_register: {datetime.date.today()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, model {args.model}, fp32\n"
    )
    print_table(results)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

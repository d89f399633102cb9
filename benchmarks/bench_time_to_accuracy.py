"""Benchmark: time to accuracy, the default recipe against the paper's recipe, on the same store.

    python benchmarks/bench_time_to_accuracy.py [--store STORE] [--budget-s 300] [--out DIR]

Without ``--store`` it simulates the ``demo`` preset and builds its store first
(about 2 minutes).  Each recipe then trains for ``--budget-s`` seconds of wall
time on the same training / validation split (the paper's recipe: its network,
Adam at a constant 1e-5; ours: recipes/default.toml, whose one-cycle schedule
is fitted to the same budget).  The target is the best validation RMS the
paper's recipe reached in its budget (speed and yaw rate, each); the ratio is
the paper recipe's time to that target over ours.  As the paper's recipe may
have reached its best before the end, the ratio is reported against both its
first time at that best and its full budget.  Both runs share the machine's
load alike only if it is steady: read the ratio, not the seconds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from lidarodom.training.config import load_config
from lidarodom.training.loop import train


def _demo_store(workdir: Path) -> Path:
    sim, store = workdir / "sim", workdir / "store"
    for cmd in (["simulate", "--preset", "demo", "--out", str(sim)], ["build", str(sim), "--out", str(store)]):
        subprocess.run([sys.executable, "-m", "lidarodom", *cmd], check=True, stdout=subprocess.DEVNULL)
    return store


def _curve(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]


def _first_time_at(curve: list[dict], speed_kmh: float, yaw_degs: float) -> float | None:
    """Elapsed seconds of the first validation at or below both targets."""
    for row in curve:
        if row["val_rms_speed_kmh"] <= speed_kmh and row["val_rms_yaw_degs"] <= yaw_degs:
            return float(row["elapsed_s"])
    return None


def _run(store: Path, out: Path, recipe: str, budget_s: float) -> list[dict]:
    cfg = load_config(recipe).with_overrides(**{"optim.time_budget_s": budget_s})
    train(store, out / recipe, cfg)
    return _curve(out / recipe)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path)
    ap.add_argument("--budget-s", type=float, default=300.0)
    ap.add_argument("--out", type=Path, help="keep the runs here (default: a temporary folder)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        store = args.store or _demo_store(out)
        paper = _run(store, out, "paper", args.budget_s)
        ours = _run(store, out, "default", args.budget_s)
    best = min(paper, key=lambda r: r["val_rms_speed_kmh"] ** 2 + r["val_rms_yaw_degs"] ** 2)
    target = (best["val_rms_speed_kmh"], best["val_rms_yaw_degs"])
    t_paper = _first_time_at(paper, *target)
    t_ours = _first_time_at(ours, *target)
    print(f"store: {store}; budget {args.budget_s:.0f} s per recipe\n")
    print("| recipe | epochs | best validation RMS (km/h, deg/s) | time to the target [s] |")
    print("|---|---:|---|---:|")
    for name, curve, t in (("paper (Adam 1e-5)", paper, t_paper), ("default (ours)", ours, t_ours)):
        top = min(curve, key=lambda r: r["val_rms_speed_kmh"] ** 2 + r["val_rms_yaw_degs"] ** 2)
        shown = f"{t:.0f}" if t is not None else f"not reached in {args.budget_s:.0f}"
        print(f"| {name} | {len(curve)} | {top['val_rms_speed_kmh']:.2f}, {top['val_rms_yaw_degs']:.2f} | {shown} |")
    print(f"\ntarget = the paper recipe's best: {target[0]:.2f} km/h and {target[1]:.2f} deg/s")
    if t_ours:
        print(
            f"ratio: {t_paper / t_ours:.1f}x (paper's first time at its best / ours), "
            f"{paper[-1]['elapsed_s'] / t_ours:.1f}x (paper's whole budget / ours)"
        )


if __name__ == "__main__":
    main()

"""Benchmark: what a sigma head costs in accuracy, and how well its sigmas are calibrated on data it never saw.

    python benchmarks/bench_uncertainty.py --store DEMO.store                 # corrnet (the bundled recipe), 3 epochs
    python benchmarks/bench_uncertainty.py --store DEMO.store --recipe demo-scratch --epochs 50 --eval-mirror

Each recipe trains twice on the store's training role, the same samples (``--epochs``),
seed, precision (fp32 unless ``--precision auto``) and thread count: with its sigma head
(``model.kwargs.sigma = true``) and without.  With the detached head (models/layers.py) the two
give the same estimates; the bench prints the largest difference between them.  Both ``best.pt``
(chosen on the validation split) are evaluated on the store's test role and zero-shot on ``kitti_odom_mini``
(``--kitti``, skipped when absent; built with the model's ImageSpec).  Printed, in
markdown: the RMS of each, the change the head brings (the issue's bound: no more than
5 % worse), and the head's calibration: the share of errors within 1 and 2 sigma (ideal
0.68 and 0.95), the Gaussian NLL, the correlation of sigma with |error|, the mean sigma.
KITTI is a test set: never tune on it.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT.parent / "shared" / "data" / "real" / "kitti_odom_mini"


def _config(recipe: str, sigma: bool, args):
    from lidarodom.training.config import load_config

    cfg = load_config(recipe)
    return cfg.with_overrides(
        **{
            "model.kwargs": {**cfg.model.kwargs, "sigma": sigma},
            "optim.epochs": args.epochs,
            "run.seed": args.seed,
            "run.precision": args.precision,
            "run.threads": args.threads,
        }
    )


def _evaluate(ckpt: Path, data: Path, out: Path, roles, mirror: bool) -> dict:
    from lidarodom.evaluation import evaluate

    result = evaluate(ckpt, data, out, baselines=[], roles=roles, mirror=mirror, force=True, any_sensor=True)
    m = result.metrics
    row = {"rms": [m["speed_kmh_rms"], m["yaw_rate_degs_rms"]], "n": m["n_transitions"]}
    if "calibration" in m:
        row["calibration"] = {k: m["calibration"]["overall"][k] for k in ("speed_kmh", "yaw_rate_degs")}
    return row


def _run(recipe: str, sigma: bool, store, sets: dict, out: Path, args) -> dict:
    from lidarodom.training.loop import train

    name = f"{recipe}-{'sigma' if sigma else 'plain'}"
    run = out / "runs" / name
    if not (run / "best.pt").is_file():
        train(store, run, _config(recipe, sigma, args))
    rows = [json.loads(s) for s in (run / "metrics.jsonl").read_text().splitlines() if s.strip()]
    result = {"epochs": len(rows), "samples_per_s": rows[-1]["samples_per_s"]}
    for label, (data, roles) in sets.items():
        result[label] = _evaluate(run / "best.pt", data, out / "eval" / name / label, roles, args.eval_mirror)
    return result


def _estimate_gap(out: Path, recipe: str, store) -> float:
    """The largest difference [km/h or deg/s] between the two runs' estimates on the store's test role."""
    import numpy as np

    from lidarodom.data.dataset import PairDataset
    from lidarodom.inference.predictor import Predictor
    from lidarodom.units import MPS_TO_KMH, RADS_TO_DEGS

    dataset = PairDataset(store, roles=["test"])
    est = [
        Predictor.from_checkpoint(out / "runs" / f"{recipe}-{k}" / "best.pt").predict_dataset(dataset)
        for k in ("sigma", "plain")
    ]
    return float((np.abs(est[0] - est[1]) * [MPS_TO_KMH, RADS_TO_DEGS]).max())


def _print(results: dict, sets: dict) -> None:
    print(
        "| recipe | data | RMS with sigma head | without | change speed / yaw | within 1σ | within 2σ | NLL "
        "| corr(σ, \\|err\\|) | mean σ |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for recipe, pair in results.items():
        for label in sets:
            with_head, plain = pair["sigma"][label], pair["plain"][label]
            (v, w), (v0, w0) = with_head["rms"], plain["rms"]
            cal = with_head.get("calibration", {})

            def both(key: str, spec: str, cal=cal) -> str:
                return " / ".join(format(cal[k][key], spec) for k in ("speed_kmh", "yaw_rate_degs")) if cal else "–"

            print(
                f"| `{recipe}` | {label} ({with_head['n']}) | {v:.2f} / {w:.2f} | {v0:.2f} / {w0:.2f} | "
                f"{100 * (v / v0 - 1):+.1f} % / {100 * (w / w0 - 1):+.1f} % | {both('within_1sigma', '.3f')} | "
                f"{both('within_2sigma', '.3f')} | {both('nll', '.2f')} | {both('sigma_error_corr', '+.2f')} | "
                f"{both('mean_sigma', '.2f')} |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path, required=True, help="a store with train and test roles (e.g. the demo's)")
    ap.add_argument("--kitti", type=Path, default=KITTI, help="kitti_odom_mini (skipped when absent)")
    ap.add_argument("--recipe", default="corrnet", help="comma-separated recipes (their sigma head on and off)")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--precision", default="fp32", choices=["fp32", "auto"], help="auto: bf16 where the CPU has it")
    ap.add_argument("--eval-mirror", action="store_true", help="evaluate with test-time mirror averaging")
    ap.add_argument("--out", type=Path, help="keep runs, reports and results.json here (default: a temporary folder)")
    args = ap.parse_args()

    import torch

    from lidarodom.data.store import open_store

    torch.set_num_threads(args.threads)
    print(
        f"date: {datetime.date.today().isoformat()}; machine: {platform.machine()}, {os.cpu_count()} cores; "
        f"torch {torch.__version__}, {args.precision}, {args.threads} thread(s); "
        f"{args.epochs} epochs, seed {args.seed}\n"
    )
    store = open_store(args.store)
    sets = {"test drive": (args.store, ["test"])}
    if args.kitti.is_dir():
        sets["KITTI mini"] = (args.kitti, None)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        results = {}
        for recipe in [r.strip() for r in args.recipe.split(",") if r.strip()]:
            results[recipe] = {key: _run(recipe, key == "sigma", store, sets, out, args) for key in ("sigma", "plain")}
            results[recipe]["estimate_gap"] = _estimate_gap(out, recipe, store)
        _print(results, sets)
        for recipe, pair in results.items():  # a detached sigma head: 0 (the same estimates, bit for bit)
            print(
                f"\n`{recipe}`: the largest difference between the two runs' test-drive estimates: "
                f"{pair['estimate_gap']:.3g}"
            )
        (out / "results.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

"""Benchmark: does the learned estimator carry over to data it never saw? Models at the same number of samples.

    python benchmarks/bench_generalisation.py                    # odonet vs corrnet, 20,000 samples each
    python benchmarks/bench_generalisation.py --quick            # smoke run: one epoch each, no KISS-ICP on the drive
    python benchmarks/bench_generalisation.py --store STORE --models odonet,corrnet,corrnet-flow --samples 40000

Every model trains on the ``demo`` store's training drive (area A) for the same number
of samples (whole epochs: the nearest to ``--samples``), fp32, one seed, with its own
recipe; ``best.pt`` is chosen on the validation split (the last 15 % of the training
drive) and evaluated with test-time mirror averaging on the held-out test drive (area A,
then the never-seen area B) and zero-shot on the real KITTI scans of ``--kitti`` (63
HDL-64E pairs, built with the model's own ImageSpec; skipped with a message when the
folder is absent).  Beside them, in the same run: KISS-ICP on the paper's field of view
and constant velocity (the previous transition's ground truth).  samples/s is each
model's training throughput in this run, as a ratio to odonet's: on a shared machine only
the ratio means something.  Without ``--store`` the ``demo`` preset is simulated and
built first (about 2 minutes, 2.4 GB of scans, which KISS-ICP reads back).  Never tune on
KITTI: it is a test set.  Prints markdown; ``--out`` keeps the runs and ``results.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT.parent / "shared" / "data" / "real" / "kitti_odom_mini"
if not KITTI.is_dir():
    KITTI = Path("/work/shared/data/real/kitti_odom_mini")

# name -> (recipe, dotted overrides of that recipe); the levers measured in docs/training.md
BASE = {  # the feasibility note's design (docs/training.md), every argument spelt out
    **{"enc_width": 16, "max_shift": 12, "width": 32, "fc": 128, "dropout": 0.1, "range_channel": True},
    **{"flow": False, "symmetric": True, "pool": "meanmax", "early_pool": False},
}
FAST = {**BASE, "enc_width": 8, "early_pool": True}
NO_AUGMENTATION = {"data.rotation_columns": 0, "data.stop_prob": 0.0, "data.scale_prob": 0.0}  # mirror only
VARIANTS: dict[str, tuple[str, dict]] = {
    "odonet": ("default", {}),
    "corrnet": ("corrnet", {}),  # the recipe as it is
    "corrnet-base": ("corrnet", {"model.kwargs": BASE}),  # the feasibility note's design
    "corrnet-flow": ("corrnet", {"model.kwargs": {**BASE, "flow": True}}),
    "corrnet-early-pool": ("corrnet", {"model.kwargs": {**BASE, "early_pool": True}}),
    "corrnet-mirror-only": ("corrnet", {"model.kwargs": BASE, **NO_AUGMENTATION}),
    "corrnet-fast": ("corrnet", {"model.kwargs": FAST}),
    "corrnet-fast-flow": ("corrnet", {"model.kwargs": {**FAST, "flow": True}}),
    "corrnet-fast-mirror-only": ("corrnet", {"model.kwargs": FAST, **NO_AUGMENTATION}),
    "corrnet-fast-asym": ("corrnet", {"model.kwargs": {**FAST, "symmetric": False}}),
    "corrnet-fast-mean": ("corrnet", {"model.kwargs": {**FAST, "pool": "mean"}}),
    "corrnet-fast-wide": ("corrnet", {"model.kwargs": {**FAST, "width": 48}}),
    "odonet-mirror-only": ("default", NO_AUGMENTATION),
}
BASELINES = {"kiss-icp-fov": "KISS-ICP, paper field of view", "constant": "constant velocity"}


def _demo_store(workdir: Path) -> Path:
    sim, store = workdir / "sim", workdir / "store"
    for cmd in (["simulate", "--preset", "demo", "--out", str(sim)], ["build", str(sim), "--out", str(store)]):
        subprocess.run([sys.executable, "-m", "lidarodom", *cmd], check=True, stdout=subprocess.DEVNULL)
    return store


def _config(variant: str, samples: int, seed: int, threads: int, store):
    from lidarodom.training.config import load_config
    from lidarodom.training.split import make_datasets

    recipe, overrides = VARIANTS[variant]
    cfg = load_config(recipe)
    overrides = dict(overrides)
    if "model.kwargs" in overrides:  # on top of the recipe's; the variants above spell theirs out in full
        overrides["model.kwargs"] = {**cfg.model.kwargs, **overrides["model.kwargs"]}
    cfg = cfg.with_overrides(**overrides)
    n_train = len(make_datasets(store, cfg.data)[0])
    epochs = max(1, round(samples / n_train))
    cfg = cfg.with_overrides(
        **{
            "optim.epochs": epochs,
            "optim.time_budget_s": None,
            "run.seed": seed,
            "run.precision": "fp32",
            "run.channels_last": "off",
            "run.threads": threads,
            "run.eval_mirror": True,
        }
    )
    return cfg.model_copy(update={"optim": cfg.optim.model_copy(update={"time_budget_s": None})}), epochs * n_train


def _summary(metrics: dict, name: str) -> dict:
    m = metrics["models"][name]

    def pair(stats: dict) -> list[float]:
        return [stats["speed_kmh"]["rms"], stats["yaw_rate_degs"]["rms"]]

    return {
        "overall": pair(m["overall"]),
        "per_area": {k: pair(v) for k, v in m["per_area"].items()},
        "per_sequence": {k: pair(v) for k, v in m["per_sequence"].items()},
    }


def _evaluate(ckpt: Path, data: Path, out: Path, baselines: list[str], roles: list[str] | None) -> dict:
    """{method: summary} for the network and each baseline that could run."""
    from lidarodom.evaluation import evaluate

    done = out / "metrics.json"
    if done.is_file() and done.stat().st_mtime > ckpt.stat().st_mtime:  # an evaluation of this very checkpoint
        metrics = json.loads(done.read_text())
        if set(baselines) <= set(metrics["models"]):
            return {name: _summary(metrics, name) for name in ["network", *baselines]}
    try:
        result = evaluate(ckpt, data, out, baselines=baselines, roles=roles, mirror=True)
    except ValueError as exc:  # KISS-ICP without raw scans (a store made by `simulate --store`)
        print(f"note: baselines {baselines} skipped on {data} ({exc})", file=sys.stderr)
        baselines = [b for b in baselines if b == "constant"]
        result = evaluate(ckpt, data, out, baselines=baselines, roles=roles, mirror=True)
    return {name: _summary(result.metrics, name) for name in result.metrics["models"]}


def _fmt(pair) -> str:
    return f"{pair[0]:.2f} / {pair[1]:.2f}" if pair else "–"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", type=Path, help="a store of the demo preset (default: simulate and build one)")
    ap.add_argument("--kitti", type=Path, default=KITTI, help="kitti_odom_mini (skipped when absent)")
    ap.add_argument("--models", default="odonet,corrnet", help=f"comma-separated, of: {', '.join(VARIANTS)}")
    ap.add_argument("--samples", type=int, default=20_000, help="training samples per model (whole epochs)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads for training")
    ap.add_argument("--no-kiss", action="store_true", help="skip KISS-ICP (it re-reads every test scan)")
    ap.add_argument("--no-latency", action="store_true", help="skip the int8 latency and accuracy per model")
    ap.add_argument("--quick", action="store_true", help="smoke run: one epoch per model, no KISS-ICP on the drive")
    ap.add_argument("--out", type=Path, help="keep the runs and results.json here (default: a temporary folder)")
    args = ap.parse_args()
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    unknown = set(models) - set(VARIANTS)
    if unknown:
        ap.error(f"unknown models {sorted(unknown)}; known: {', '.join(VARIANTS)}")
    samples = 1 if args.quick else args.samples  # rounded up to one whole epoch

    import torch

    from lidarodom.data.store import open_store
    from lidarodom.training.loop import train

    torch.set_num_threads(args.threads)
    print(
        f"date: {datetime.date.today().isoformat()}; machine: {platform.machine()}, {os.cpu_count()} cores, "
        f"{platform.processor() or 'cpu'}; torch {torch.__version__}, fp32, {args.threads} training thread(s)\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        store_dir = args.store or _demo_store(out)
        store = open_store(store_dir)
        have_kitti = args.kitti.is_dir()
        if not have_kitti:
            print(f"kitti_odom_mini not found at {args.kitti}: the KITTI columns are skipped\n")
        results: dict[str, dict] = {}
        baselines: dict[str, dict] = {}
        for i, name in enumerate(models):
            cfg, n_samples = _config(name, samples, args.seed, args.threads, store)
            run = out / "runs" / name
            if (run / "best.pt").is_file() and (run / "metrics.jsonl").is_file():
                print(f"reusing {run} (delete it to train afresh)", file=sys.stderr)
            else:
                train(store, run, cfg)
            rows = [json.loads(s) for s in (run / "metrics.jsonl").read_text().splitlines() if s.strip()]
            rate = sum(r["samples_per_s"] * r["epoch_time_s"] for r in rows) / sum(r["epoch_time_s"] for r in rows)
            first = i == 0
            sim_baselines = ["constant"] + ([] if args.no_kiss or args.quick else ["kiss-icp-fov"])
            sim = _evaluate(
                run / "best.pt", store_dir, out / "eval" / name / "sim", sim_baselines if first else [], ["test"]
            )
            entry = {
                "recipe": VARIANTS[name][0],
                "overrides": VARIANTS[name][1],
                "samples": n_samples,
                "epochs": len(rows),
                "best_epoch": next((r["epoch"] for r in reversed(rows) if r["best"]), None),
                "samples_per_s": rate,
                "sim": sim.pop("network"),
            }
            if first:
                baselines["sim"] = sim
            if have_kitti:
                kb = ["constant"] + ([] if args.no_kiss else ["kiss-icp-fov"])
                kitti = _evaluate(run / "best.pt", args.kitti, out / "eval" / name / "kitti", kb if first else [], None)
                entry["kitti"] = kitti.pop("network")
                if first:
                    baselines["kitti"] = kitti
            results[name] = entry
            print(f"{name}: done ({n_samples} samples, {rate:.0f} samples/s)", file=sys.stderr, flush=True)
        _throughput(results, out)
        if not args.no_latency:
            _latency(results, out, store_dir)
        _print(results, baselines, samples, args, have_kitti)
        (out / "results.json").write_text(json.dumps({"models": results, "baselines": baselines}, indent=1))


def _throughput(results: dict, out: Path, rounds: int = 4) -> None:
    """Training samples/s of each model on the same batch, models interleaved step by step (fp32, one thread).

    The runs themselves train one after the other, each under whatever load the machine had
    then; interleaving the steps puts every model under the same load.
    """
    import time

    import torch

    from lidarodom.models import create_model
    from lidarodom.models.checkpoint import load_checkpoint

    models = {}
    for name in results:
        ckpt = load_checkpoint(out / "runs" / name / "best.pt")
        model = create_model(ckpt.model_name, **ckpt.model_kwargs).train()
        models[name] = (model, torch.optim.AdamW(model.parameters(), lr=1e-4))
        shape = ckpt.model_kwargs["input_shape"]
    x, rates = torch.rand(128, *shape), {name: [] for name in models}
    for r in range(rounds + 1):
        for name, (model, opt) in models.items():
            start = time.perf_counter()
            loss = model(x).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            if r:  # round 0 warms up
                rates[name].append(len(x) / (time.perf_counter() - start))
    for name, values in rates.items():
        results[name]["interleaved_samples_per_s"] = max(values)


def _latency(results: dict, out: Path, store_dir: Path) -> None:
    """Per model: int8 ONNX latency (data image + network, p50 on one core, blocks interleaved), int8 vs fp32 RMS."""
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_latency import accuracy, make_scans, measure_latency, pin_to_one_core
    from lidarodom.export import store_calibration_pairs
    from lidarodom.inference.predictor import Predictor
    from lidarodom.models.checkpoint import build_model, load_checkpoint

    allowed = os.sched_getaffinity(0)
    pin_to_one_core(None)
    try:
        scans, _ = make_scans(20)
        blocks, models = {}, {}
        for name in results:
            ckpt = load_checkpoint(out / "runs" / name / "best.pt")
            model, spec = build_model(ckpt), ckpt.image_spec
            common = {"spec": spec, "target_mean": ckpt.target_mean, "target_std": ckpt.target_std, "threads": 1}
            calibration = store_calibration_pairs(store_dir, spec)
            blocks[name] = (Predictor(model, backend="onnx-int8", calibration_pairs=calibration, **common), None)
            models[name] = (model, spec, ckpt.target_mean, ckpt.target_std)
        lat = measure_latency(blocks, scans, rounds=10)
        for name, t in lat.items():
            results[name]["int8_p50_ms"] = 1e3 * float(np.median(t.wall))
            results[name]["int8_cpu_p50_ms"] = 1e3 * float(np.median(t.cpu))  # this thread's: neighbours excluded
            results[name]["int8_preempted"] = float(np.mean(t.preempted))
            acc = accuracy(*models[name], store_dir, "test", 64)
            results[name]["int8_rms"] = [acc["rms_int8"][0] * 3.6, float(np.degrees(acc["rms_int8"][1]))]
            results[name]["fp32_rms"] = [acc["rms_fp32"][0] * 3.6, float(np.degrees(acc["rms_fp32"][1]))]
    finally:
        os.sched_setaffinity(0, allowed)


def _print(results: dict, baselines: dict, samples: int, args, have_kitti: bool) -> None:
    ref_name = "odonet" if "odonet" in results else next(iter(results))
    ref, ref_step = results[ref_name]["samples_per_s"], results[ref_name]["interleaved_samples_per_s"]
    print(f"Each model: the whole epochs nearest to {samples:,} samples (at least one), seed {args.seed}, fp32;")
    print("RMS speed km/h / yaw rate deg/s, test-time mirror averaging. Test drive = the demo's held-out drive")
    print("(A, then the unseen B).\n")
    print("samples/s: over the whole run (each run under the load of its own time), and the best of 4 training steps")
    print("with every model's steps interleaved (the same load for all: the fairer ratio).\n")
    head = f"| method | samples | samples/s run (vs {ref_name}) | interleaved (vs {ref_name}) | test drive | area A "
    print(head + "| area B (unseen) | KITTI mini |")
    print("|---|---:|---:|---:|---|---|---|---|")
    for name, r in results.items():
        area = r["sim"]["per_area"]
        kitti = _fmt(r["kitti"]["overall"]) if "kitti" in r else "–"
        print(
            f"| `{name}` | {r['samples']:,} | {r['samples_per_s']:.0f} ({r['samples_per_s'] / ref:.2f}×) | "
            f"{r['interleaved_samples_per_s']:.0f} ({r['interleaved_samples_per_s'] / ref_step:.2f}×) | "
            f"{_fmt(r['sim']['overall'])} | {_fmt(area.get('A'))} | {_fmt(area.get('B'))} | {kitti} |"
        )
    for key, label in BASELINES.items():
        sim = baselines.get("sim", {}).get(key)
        kitti = baselines.get("kitti", {}).get(key)
        if sim is None and kitti is None:
            continue
        area = sim["per_area"] if sim else {}
        print(
            f"| {label} | – | – | – | {_fmt(sim['overall']) if sim else '–'} | {_fmt(area.get('A'))} | "
            f"{_fmt(area.get('B'))} | {_fmt(kitti['overall']) if kitti else '–'} |"
        )
    if any("int8_p50_ms" in r for r in results.values()):
        ref_cpu = results.get("odonet", next(iter(results.values()))).get("int8_cpu_p50_ms")
        print("\nint8 ONNX Runtime, one core, one scan at a time (data image + network, no mirror averaging): p50 wall")
        print("and p50 CPU time of the thread (wall minus CPU is the neighbours' load), the share of scans preempted;")
        print("and the test drive's RMS through the Predictor without mirror averaging, int8 and fp32:\n")
        print(f"| model | int8 p50 wall ms | int8 p50 CPU ms (vs {ref_name}) | preempted | test drive int8 | fp32 |")
        print("|---|---:|---:|---:|---|---|")
        for name, r in results.items():
            if "int8_p50_ms" in r:
                ratio = f" ({r['int8_cpu_p50_ms'] / ref_cpu:.2f}×)" if ref_cpu else ""
                print(
                    f"| `{name}` | {r['int8_p50_ms']:.2f} | {r['int8_cpu_p50_ms']:.2f}{ratio} | "
                    f"{100 * r['int8_preempted']:.0f} % | {_fmt(r['int8_rms'])} | {_fmt(r['fp32_rms'])} |"
                )
    if not have_kitti:
        return
    print("\nkitti_odom_mini zero-shot, per sequence (9 transitions each), RMS speed km/h / yaw rate deg/s:\n")
    methods = [(f"`{n}`", r["kitti"]) for n, r in results.items()]
    methods += [(BASELINES[k], baselines["kitti"][k]) for k in BASELINES if k in baselines.get("kitti", {})]
    print("| sequence | " + " | ".join(m for m, _ in methods) + " |")
    print("|---|" + "---|" * len(methods))
    for seq in sorted(methods[0][1]["per_sequence"]):
        print(f"| {seq} | " + " | ".join(_fmt(s["per_sequence"].get(seq)) for _, s in methods) + " |")
    print("| all | " + " | ".join(_fmt(s["overall"]) for _, s in methods) + " |")


if __name__ == "__main__":
    main()

"""Benchmark: the speed envelope. Drives at 0-150 km/h and 5, 10 and 20 Hz that no model trained on.

    python benchmarks/bench_envelope.py                                  # the bundled model, seed 1000
    python benchmarks/bench_envelope.py --models default runs/x/best.pt  # several models, one drive set
    python benchmarks/bench_envelope.py --frames 60 --no-kiss            # a smoke run

The drives are the ``envelope`` preset's 27 drives (highway from standing and at cruise,
rural roads, fields, an avenue, a suburb, both town areas; each at 5, 10 or 20 Hz, every kind
at every rate; a level mount and no sensor faults, so that speed and rate are what varies) of a
seed no model trained on (the bundled model never saw the preset; the envelope trainings tried
in BENCHMARKS.md used seed 0), each cut to ``--frames`` scans and written in the KITTI layout,
so that KISS-ICP reads the raw scans.  Every model is scored by ``lidarodom evaluate`` on every pair; then, per 20 km/h
bin of true speed and per scan rate: RMS and bias, the share of errors within 1 and 2 sigma
(the honest sigma, and the sigma head's own), the share of estimates flagged valid, and the
cost per scan (the data image + the network, torch fp32, the batch path; KISS-ICP's per scan).
Prints markdown; ``--out`` keeps the drives, the reports and ``results.json``.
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


def simulate_drives(out: Path, seed: int, frames: int) -> Path:
    """The envelope preset's drives of ``seed``, each cut to ``frames`` scans, role test, in KITTI layout."""
    from lidarodom.sim import Simulation, make_preset, write_kitti_dataset

    data = out / f"envelope_seed{seed}_{frames}"
    if (data / "manifest.json").is_file():
        return data
    cfg = make_preset("envelope", seed=seed)
    # a level mount and no sensor faults: the speed envelope alone (the training drives have both)
    update = {"role": "test", "mount": None, "lidar": None}
    drives = [d.model_copy(update={**update, "n_frames": min(d.n_frames, frames)}) for d in cfg.drives]
    write_kitti_dataset(Simulation(cfg.model_copy(update={"drives": drives})), data, force=True)
    return data


def _within(err: np.ndarray, sigma: np.ndarray | None, k: float) -> list[float]:
    if sigma is None:
        return [float("nan")] * 2
    return np.mean(np.abs(err) <= k * sigma, axis=0).round(3).tolist()


def _rows(pred, truth, sigma, own, quality, masks: dict[str, np.ndarray]) -> dict:
    rows = {}
    for name, m in masks.items():
        if not m.any():
            continue
        err = pred[m] - truth[m]
        rms = np.sqrt(np.mean(err**2, axis=0)) * [KMH, DEGS]
        rows[name] = {
            "n": int(m.sum()),
            "rms": rms.round(2).tolist(),
            "bias": (np.mean(err, axis=0) * [KMH, DEGS]).round(2).tolist(),
            "within_1sigma": _within(err, None if sigma is None else sigma[m], 1.0),
            "within_2sigma": _within(err, None if sigma is None else sigma[m], 2.0),
            "own_within_1sigma": _within(err, None if own is None else own[m], 1.0),
            "valid": round(float(np.mean(quality[m] >= 0.5)), 3),
        }
    return rows


def score_model(model: str, data: Path, out: Path, *, kiss: bool, refine: bool = True) -> dict:
    """Evaluate ``model`` on ``data``; per-bin and per-rate rows for it (and KISS-ICP), and its cost per scan."""
    from lidarodom.data.dataset import PairDataset
    from lidarodom.data.store import open_store
    from lidarodom.evaluation.refined import refine_dataset, register_dataset
    from lidarodom.evaluation.run import evaluate
    from lidarodom.inference.predictor import Predictor

    report = out / f"report_{len(list(out.glob('report_*')))}"
    baselines = ["kiss-icp"] if kiss else ["constant"]
    result = evaluate(model, data, report, baselines=baselines, filtered=False, force=True, refine=refine)
    store = open_store(report / "store")
    dataset = PairDataset(store)
    predictor = Predictor.from_checkpoint(model).use_refinement(refine)
    plain = predictor.predict_dataset(dataset, return_sigma=True, return_quality=True)
    refined, _ = refine_dataset(predictor, store, dataset, plain)
    (pred, sigma, quality), _ = register_dataset(predictor, store, dataset, refined)
    predictor.honest_sigma = False
    (refined_pred, own, _), _ = refine_dataset(
        predictor, store, dataset, predictor.predict_dataset(dataset, return_sigma=True, return_quality=True)
    )
    if own is not None and sigma is not None:  # a registered estimate's sigma is its registration's, honest or not
        registered = np.any(pred != refined_pred, axis=1)
        own[registered] = sigma[registered]
    truth = dataset.labels.astype(np.float64)
    speed, period = truth[:, 0] * KMH, dataset.nominal_periods
    masks = {"all": np.ones(len(truth), bool)}
    masks |= {f"{lo}-{lo + 20} km/h": (speed >= lo) & (speed < lo + 20) for lo in range(0, 160, 20)}
    masks |= {f"{hz} Hz": np.isclose(period, 1.0 / hz, rtol=0.02) for hz in (5, 10, 20)}
    row = {
        "model": model if refine else f"{model} (plain: not refined, not registered)",
        "network": _rows(pred, truth, sigma, own, quality, masks),
    }
    row["evaluate_ms_per_pair"] = result.metrics["models"]["network"]["ms_per_frame"]  # the refinement included
    row["refinement"] = result.metrics["refinement"]
    row["registration"] = result.metrics["registration"]
    start = time.perf_counter()
    x = dataset.get_batch(np.arange(min(len(dataset), 512)))[0].numpy()
    predictor.predict_batch(x, period_s=period[: len(x)])
    row["network_ms_per_pair"] = 1e3 * (time.perf_counter() - start) / len(x)
    if kiss:
        k = result.predictions["kiss-icp"]
        row["kiss-icp"] = _rows(k, truth, None, None, np.ones(len(k)), masks)
        row["kiss_ms_per_frame"] = result.metrics["models"]["kiss-icp"]["ms_per_frame"]
    return row


_HEADER = (
    "| true speed / rate | pairs | RMS km/h / deg/s | bias | within 1σ (honest) | within 2σ "
    "| within 1σ (head's own) | valid | KISS-ICP RMS |\n|---|---:|---|---|---|---|---|---:|---|"
)


def _pair_text(values: list[float], fmt: str = ".2f") -> str:
    return f"{values[0]:{fmt}} / {values[1]:{fmt}}"


def print_tables(results: list[dict]) -> None:
    for r in results:
        kiss_cost = f", KISS-ICP {r['kiss_ms_per_frame']:.1f} ms/scan" if "kiss_ms_per_frame" in r else ""
        cost = f"network {r['network_ms_per_pair']:.2f} ms/pair (torch fp32, batch, not refined)"
        cost += f", as evaluated {r['evaluate_ms_per_pair']:.2f} ms/pair"
        print(f"\n### {r['model']}: {cost}{kiss_cost}\n")
        ref = r["refinement"]
        if ref.get("enabled"):
            done = f"{ref['accepted']} accepted, {ref['refused']} refused"
            print(f"refined {ref['refined']} pairs ({ref['steps']} steps): {done}\n")
        reg = r.get("registration", {})
        if reg.get("enabled"):
            print(f"registered {reg['registered']} pairs: {reg['accepted']} accepted, refused {reg['refused']}\n")
        print(_HEADER)
        for name, n in r["network"].items():
            k = r.get("kiss-icp", {}).get(name)
            cells = [name, str(n["n"]), _pair_text(n["rms"]), _pair_text(n["bias"], "+.2f")]
            cells += [
                _pair_text(n["within_1sigma"]),
                _pair_text(n["within_2sigma"]),
                _pair_text(n["own_within_1sigma"]),
            ]
            cells += [f"{n['valid']:.2f}", _pair_text(k["rms"]) if k else "–"]
            print("| " + " | ".join(cells) + " |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["default"])
    ap.add_argument("--seed", type=int, default=1000, help="envelope preset seed (never trained on)")
    ap.add_argument("--frames", type=int, default=150, help="scans per drive (27 drives)")
    ap.add_argument("--no-kiss", action="store_true", help="skip KISS-ICP")
    ap.add_argument("--no-plain", action="store_true", help="skip the first model's plain (unrefined) reference")
    ap.add_argument("--out", type=Path, help="keep the drives, reports and results.json here")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_envelope_"))
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"date: {datetime.date.today().isoformat()}; machine: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; envelope preset seed {args.seed}, {args.frames} scans per drive"
    )
    start = time.perf_counter()
    data = simulate_drives(out, args.seed, args.frames)
    print(f"drives: {data} ({time.perf_counter() - start:.0f} s)")
    results = [score_model(m, data, out, kiss=not args.no_kiss and i == 0) for i, m in enumerate(args.models)]
    if not args.no_plain:  # the same model without refinement, in the same run
        results.append(score_model(args.models[0], data, out, kiss=False, refine=False))
    (out / "results.json").write_text(json.dumps(results, indent=1))
    print_tables(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())

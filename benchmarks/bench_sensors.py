"""A model on one town scanned by each simulated sensor: how far it carries to beam layouts it never saw.

    python benchmarks/bench_sensors.py                              # the bundled model, demo seed 1
    python benchmarks/bench_sensors.py --model RUN/best.pt --sensors vlp16,hdl64e --seed 1
    python benchmarks/bench_sensors.py --stores vlp16.store hdl64e.store   # stores made already

Without ``--stores`` it simulates the ``demo`` preset with ``--seed`` (1: the town the
bundled model was chosen on, never a test drive) once per sensor, straight into a store
(``lidarodom simulate --preset demo --seed 1 --sensor S --store ...``; about a minute
each on 2 cores for most sensors).  The model predicts every pair (fp32, batched, no mirror
averaging, no row check: a sensor that misses a row is measured, not refused) and the
script prints per sensor the RMS, the share of errors within 1σ and 2σ of the model's own
sigmas, and which rows of the image no return reached.  Accuracy only; no timing.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

SENSORS = ("vlp16", "puck-hires", "vlp32c", "hdl32e", "hdl64e", "os1-64", "os1-128")


def _simulated(sensors: list[str], seed: int, work: Path) -> list[Path]:
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.to_store import stream_to_store

    stores = []
    for sensor in sensors:
        out = work / f"{sensor}.store"
        stream_to_store(Simulation(make_preset("demo", seed=seed, sensor=sensor)), out)
        stores.append(out)
    return stores


def _row(predictor, store: Path) -> str:
    from lidarodom.data.dataset import PairDataset
    from lidarodom.evaluation.metrics import motion_calibration
    from lidarodom.inference.recording import ElevationBandError, check_stored_rows
    from lidarodom.units import SI_TO_REPORT

    dataset = PairDataset(store, mirror=False)
    empty = []
    for k in dataset.sequence_indices:
        try:
            check_stored_rows(dataset.store, dataset.store.sequences[k])
        except ElevationBandError as exc:
            empty.append(str(exc).split("no point in ")[1].split(" over")[0])
    pred, sigma = predictor.predict_dataset(dataset, return_sigma=True)
    truth = dataset.labels.astype(np.float64)
    rms = np.sqrt(np.nanmean((pred - truth) ** 2, axis=0)) * SI_TO_REPORT
    cells = [f"{rms[0]:.2f} / {rms[1]:.2f}", "–", "–"]
    if sigma is not None:
        c = motion_calibration(pred, sigma, truth)
        cells[1:] = [f"{c['speed'][f'within_{n}sigma']:.2f} / {c['yaw_rate'][f'within_{n}sigma']:.2f}" for n in (1, 2)]
    sensor = ", ".join(dataset.store.sensors)
    return f"| {sensor} | {len(dataset):,} | {' | '.join(cells)} | {'; '.join(sorted(set(empty))) or 'none'} |"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="default")
    parser.add_argument("--sensors", default=",".join(SENSORS), help="comma-separated (without --stores)")
    parser.add_argument("--seed", type=int, default=1, help="the demo preset's seed (without --stores)")
    parser.add_argument("--stores", nargs="*", help="stores made already, one sensor each")
    args = parser.parse_args()
    import torch

    from lidarodom.inference.predictor import Predictor

    torch.set_num_threads(min(2, os.cpu_count() or 1))
    predictor = Predictor.load(args.model)
    print(f"date {datetime.date.today()}; {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"model {args.model}\n")
    print("| sensor | pairs | RMS km/h / deg/s | within 1σ speed / yaw | within 2σ | rows without a return |")
    print("|---|---:|---|---|---|---|")
    with tempfile.TemporaryDirectory() as work:
        stores = [Path(s) for s in args.stores] if args.stores else None
        stores = stores or _simulated(args.sensors.split(","), args.seed, Path(work))
        for store in stores:
            print(_row(predictor, store), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Weight averaging ("model soup"): does the mean of several fine-tuned models beat each of them?

    python benchmarks/bench_soup.py --models run9/best.pt run10/best.pt --store unseen_town.store
    python benchmarks/bench_soup.py --models run10/best.pt run11/best.pt --out soup.pt

The checkpoints must be of one model and target normalisation (runs fine-tuned from one
another are: ``lidarodom.models.checkpoint.average_checkpoints``).  Each, and their
uniform average, predicts every pair of ``--store``; the table gives the RMS and the
selection score (speed RMS / 3.61 + yaw-rate RMS / 2.8, lower wins).  The store must be one
no model was trained or tested on: without ``--store``, the ``demo`` preset with seed 1 is
simulated (about a minute), the town the bundled model is chosen on, never a test drive.
``--out`` keeps the average as a checkpoint (to calibrate and package, should it win).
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

from bench_filter import _rms_of, _store  # the same held-out store and RMS


def _score(predictor, dataset, labels: np.ndarray) -> tuple[np.ndarray, float]:
    from lidarodom.evaluation.metrics import PAPER_TEST_RMS

    rms = _rms_of(predictor.predict_dataset(dataset), labels)
    return rms, rms[0] / PAPER_TEST_RMS["speed_kmh"] + rms[1] / PAPER_TEST_RMS["yaw_rate_degs"]


def main() -> int:
    import torch

    from lidarodom.data.dataset import PairDataset
    from lidarodom.inference.predictor import Predictor
    from lidarodom.models.checkpoint import average_checkpoints, save_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=[], help="two or more checkpoints of one model")
    parser.add_argument("--store", default=None, help="held-out store (default: simulate demo seed 1)")
    parser.add_argument("--out", default=None, help="write the averaged checkpoint here")
    args = parser.parse_args()
    if len(args.models) < 2:  # run_all.py calls every benchmark bare: there is no soup without models
        print("skipped: give --models with two or more checkpoints of one model (see --help)")
        return 0
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as work:
        soup_path = Path(args.out) if args.out else Path(work) / "soup.pt"
        save_checkpoint(average_checkpoints(args.models), soup_path)
        dataset = PairDataset(_store(args.store, Path(work)), mirror=False)
        labels = dataset.labels.astype(np.float64)
        print(f"date {datetime.date.today()}; {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
        print(f"store {args.store or 'demo preset, seed 1'}: {len(dataset):,} pairs; fp32, one thread\n")
        print("| model | RMS km/h / deg/s | score |\n|---|---|---:|")
        for name, path in [*((m, m) for m in args.models), (f"their average ({len(args.models)} models)", soup_path)]:
            rms, score = _score(Predictor.from_checkpoint(path), dataset, labels)
            print(f"| {name} | {rms[0]:.3f} / {rms[1]:.3f} | {score:.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

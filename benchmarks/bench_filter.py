"""The causal filter (inference/motion_filter.py): what it buys, how its defaults were chosen, what it costs.

    python benchmarks/bench_filter.py                                  # the bundled model, an unseen town
    python benchmarks/bench_filter.py --model RUN/best.pt --store unseen_town.store

The model (``default``: the bundled one; it needs a sigma head) predicts every pair of
``--store``, then the filter runs over each drive for a grid of process noises, one
signal at a time (the two do not interact).  The store must be one no model was trained,
selected or tested on: without ``--store``, the ``demo`` preset with seed 1 is simulated
(about a minute), the town the bundled model was chosen on, never a test drive.  Prints
the RMS of the network and of the filter for each process noise, the best one (what
``FilterConfig``'s defaults should be), and the filter's time per update against the
network's per pair, measured in the same run.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GRID = {  # power spectral density of the white noise on the rate: SI, (m/s^2)^2/s and (rad/s^2)^2/s
    "speed": (0.3, 1.0, 2.3, 5.0, 10.0),
    "yaw_rate": (0.3, 1.0, 3.0, 10.0, 30.0),
}


def _store(path: str | None, work: Path) -> Path:
    if path:
        return Path(path)
    from lidarodom.sim import Simulation, make_preset
    from lidarodom.sim.to_store import stream_to_store

    out = work / "unseen_town.store"
    stream_to_store(Simulation(make_preset("demo", seed=1)), out)
    return out


def _predict(model: str, store: Path):
    import torch

    from lidarodom.data.dataset import PairDataset
    from lidarodom.inference.predictor import Predictor

    torch.set_num_threads(1)
    dataset = PairDataset(store, mirror=False)
    predictor = Predictor.load(model)
    start = time.perf_counter()
    pred, sigma = predictor.predict_dataset(dataset, return_sigma=True)
    ms_network = 1e3 * (time.perf_counter() - start) / len(dataset)
    if sigma is None:
        raise SystemExit(f"--model {model}: no sigma head; the filter weighs each estimate by its sigma")
    info = dataset.pair_info()
    return pred, sigma, dataset.labels.astype(np.float64), info["sequence"], info["t_to"], ms_network


def _rms_of(filtered: np.ndarray, labels: np.ndarray) -> np.ndarray:
    from lidarodom.units import SI_TO_REPORT

    return np.sqrt(np.nanmean((filtered - labels) ** 2, axis=0)) * SI_TO_REPORT


def _update_us(n: int = 5000) -> float:
    from lidarodom.inference.motion_filter import MotionFilter

    motion_filter, z, s = MotionFilter(), np.array([8.0, 0.1]), np.array([0.4, 0.02])
    start = time.perf_counter()
    for i in range(n):
        motion_filter.update(0.1 * i, z, s)
    return 1e6 * (time.perf_counter() - start) / n


def held_out_run(description: str):
    """Parse ``--model`` and ``--store``, predict every pair of the held-out store, print the header.

    Returns (pred, sigma, labels, sequences, t, ms per pair of the network); shared with
    bench_yaw_error.py.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--model", default="default")
    parser.add_argument("--store", default=None, help="held-out store (default: simulate demo seed 1)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as work:
        out = _predict(args.model, _store(args.store, Path(work)))
    print(f"date {datetime.date.today()}; {platform.processor() or platform.machine()}, {os.cpu_count()} cores")
    print(f"model {args.model}; store {args.store or 'demo preset, seed 1'}: {len(out[0]):,} pairs\n")
    return out


def main() -> int:
    from lidarodom.inference.motion_filter import FilterConfig, filter_drives

    pred, sigma, labels, sequences, t, ms_network = held_out_run(__doc__.splitlines()[0])
    network = _rms_of(pred, labels)
    defaults = FilterConfig()
    print("| signal | process noise (SI) | network RMS | filtered RMS |\n|---|---|---|---|")
    best = {}
    for k, (signal, unit) in enumerate((("speed", "km/h"), ("yaw_rate", "deg/s"))):
        for psd in GRID[signal]:
            config = defaults.model_copy(update={f"{signal}_psd": psd})
            rms = _rms_of(filter_drives(sequences, t, pred, sigma, config=config), labels)[k]
            best[signal] = min(best.get(signal, (np.inf, None)), (rms, psd))
            mark = " (default)" if psd == getattr(defaults, f"{signal}_psd") else ""
            print(f"| {signal} | {psd:g}{mark} | {network[k]:.3f} {unit} | {rms:.3f} {unit} |")
    print(f"\nbest: speed_psd {best['speed'][1]:g}, yaw_rate_psd {best['yaw_rate'][1]:g}")
    update_us = _update_us()
    print(
        f"filter update {update_us:.1f} us against the network's {ms_network * 1e3:.0f} us per pair (batched, "
        f"one thread): ratio {update_us / (ms_network * 1e3):.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

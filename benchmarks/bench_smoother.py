"""The offline smoother (inference/motion_smoother.py): what it buys over the filter, how its defaults were chosen.

    python benchmarks/bench_smoother.py                                  # the bundled model, an unseen town
    python benchmarks/bench_smoother.py --model RUN/best.pt --store unseen_town.store
    python benchmarks/bench_smoother.py --reports REPORT [REPORT ...]     # test drives: report only

As bench_filter.py: the model (``default``: the bundled one; it needs a sigma head)
predicts every pair of ``--store``, a store no model was trained, selected or tested on
(without ``--store``, the ``demo`` preset with seed 1 is simulated: the town the bundled
model was chosen on).  Then, one signal at a time, the smoother runs for a grid of
process noises and leads (the fraction of a scan period each value is read after its
stamp).  Prints the RMS of the network, the causal filter and each smoother setting,
the best setting (what ``SmootherConfig``'s defaults should be), the defaults with a fixed
lag of 1-3 scans (what a smoother that waits that many scans has), and the smoother's time
per row and the live fixed-lag smoother's per update against the network's per pair,
measured in the same run.

``--reports``: folders that ``lidarodom evaluate`` wrote for a model with a sigma head (its
test drives); the smoother's defaults, with and without a fixed lag, over their
``predictions.csv`` (sigmas as written there, to 4 decimals), beside the network and the
causal filter.  Nothing is chosen there: that is what the default mode is for.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import numpy as np

from bench_filter import _rms_of, held_out_run

PSD = {  # power spectral density of the white noise on the rate: SI, (m/s^2)^2/s and (rad/s^2)^2/s
    "speed": (0.6, 1.2, 2.3, 5.0),
    "yaw_rate": (0.2, 0.4, 0.75, 1.5, 3.0),
}
LEADS = (0.0, 0.2, 0.3, 0.4, 0.5)  # of a scan period
FIXED_LAGS = (1, 2, 3)  # scans


def _fixed_lag_update_us(n: int = 5000) -> float:
    """The live path's cost: one FixedLagSmoother(1) update per scan (the filter's step and one smoothing step)."""
    from lidarodom.inference.motion_smoother import FixedLagSmoother

    smoother, z, s = FixedLagSmoother(1), np.array([8.0, 0.1]), np.array([0.4, 0.02])
    start = time.perf_counter()
    for i in range(n):
        smoother.update(0.1 * i, z, s)
    return 1e6 * (time.perf_counter() - start) / n


def _report_rows(folder: Path) -> tuple[np.ndarray, ...]:
    """sequence, t, estimates, sigmas, truth (SI) of an evaluate folder's predictions.csv."""
    from lidarodom.units import SI_TO_REPORT

    with (folder / "predictions.csv").open() as fh:
        rows = list(csv.DictReader(fh))

    def pair(a: str, b: str) -> np.ndarray:
        return np.array([(float(r[a]), float(r[b])) for r in rows]) / SI_TO_REPORT

    return (
        np.array([r["sequence"] for r in rows]),
        np.array([float(r["t"]) for r in rows]),
        pair("speed_kmh_pred", "yaw_rate_degs_pred"),
        pair("speed_kmh_sigma", "yaw_rate_degs_sigma"),
        pair("speed_kmh_true", "yaw_rate_degs_true"),
    )


def test_drives(folders: list[str]) -> int:
    from lidarodom.inference.motion_filter import filter_drives
    from lidarodom.inference.motion_smoother import SmootherConfig, smooth_drives

    lags = (None, *FIXED_LAGS)
    print("| report | network | causal filter | " + " | ".join(f"smoothed, lag {k or 'all'}" for k in lags) + " |")
    print("|---|---|---|" + "---|" * len(lags))
    for folder in folders:
        seq, t, pred, sigma, truth = _report_rows(Path(folder))
        cells = [_rms_of(pred, truth), _rms_of(filter_drives(seq, t, pred, sigma), truth)]
        for lag in lags:
            cells.append(_rms_of(smooth_drives(seq, t, pred, sigma, config=SmootherConfig(max_lag_scans=lag)), truth))
        print(f"| {folder} ({len(t):,} pairs) | " + " | ".join(f"{c[0]:.2f} / {c[1]:.2f}" for c in cells) + " |")
    return 0


def main() -> int:
    if "--reports" in sys.argv:
        return test_drives(sys.argv[sys.argv.index("--reports") + 1 :])
    from lidarodom.inference.motion_filter import filter_drives
    from lidarodom.inference.motion_smoother import SmootherConfig, smooth_drives

    pred, sigma, labels, sequences, t, ms_network = held_out_run(__doc__.splitlines()[0])
    network, causal = _rms_of(pred, labels), _rms_of(filter_drives(sequences, t, pred, sigma), labels)
    defaults = SmootherConfig()
    print(f"network {network[0]:.3f} km/h, {network[1]:.3f} deg/s; causal filter {causal[0]:.3f}, {causal[1]:.3f}\n")
    print("| signal | process noise (SI) | " + " | ".join(f"lead {lead:g}" for lead in LEADS) + " |")
    print("|---|---|" + "---|" * len(LEADS))
    best = {}
    for k, signal in enumerate(("speed", "yaw_rate")):
        for psd in PSD[signal]:
            cells = []
            for lead in LEADS:
                config = defaults.model_copy(update={f"{signal}_psd": psd, "lead_periods": lead})
                rms = _rms_of(smooth_drives(sequences, t, pred, sigma, config=config), labels)[k]
                best[signal] = min(best.get(signal, (np.inf, None, None)), (rms, psd, lead))
                cells.append(f"{rms:.3f}")
            mark = " (default)" if psd == getattr(defaults, f"{signal}_psd") else ""
            print(f"| {signal} | {psd:g}{mark} | " + " | ".join(cells) + " |")
    print(f"\n(default lead {defaults.lead_periods:g}); best per signal (RMS, psd, lead): {best}")
    start = time.perf_counter()
    smoothed = _rms_of(smooth_drives(sequences, t, pred, sigma), labels)
    row_us = 1e6 * (time.perf_counter() - start) / len(t)
    print(f"defaults: {smoothed[0]:.3f} km/h, {smoothed[1]:.3f} deg/s")
    for lag in FIXED_LAGS:
        config = defaults.model_copy(update={"max_lag_scans": lag})
        rms = _rms_of(smooth_drives(sequences, t, pred, sigma, config=config), labels)
        print(f"defaults, at most {lag} later scan(s): {rms[0]:.3f} km/h, {rms[1]:.3f} deg/s")
    lag_us = _fixed_lag_update_us()
    print(
        f"live, FixedLagSmoother(1).update: {lag_us:.1f} us against the network's {ms_network * 1e3:.0f} us per pair: "
        f"ratio {lag_us / (ms_network * 1e3):.3f}"
    )
    print(
        f"smoother {row_us:.1f} us per row against the network's {ms_network * 1e3:.0f} us per pair (batched, "
        f"one thread): ratio {row_us / (ms_network * 1e3):.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

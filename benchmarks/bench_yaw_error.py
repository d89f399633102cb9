"""Where a model's yaw-rate error is, and what predicting the last half sweep would buy.

    python benchmarks/bench_yaw_error.py                                # the bundled model, an unseen town
    python benchmarks/bench_yaw_error.py --model RUN/best.pt --store unseen_town.store

The model (``default``: the bundled one; it needs a sigma head for the filter rows)
predicts every pair of ``--store``.  The store must be one no model was trained or tested
on: without ``--store``, the ``demo`` preset with seed 1 is simulated (about a minute),
the town the bundled model was chosen on, never a test drive.  Prints, in the order
BENCHMARKS.md ("Where the yaw-rate error is") reports them:

- the RMS and the selection score (speed RMS / 3.61 + yaw-rate RMS / 2.8, lower wins);
- the yaw rate's error by band of |yaw rate|: pairs, RMS, share of the squared error;
- how it correlates with the label's change from pair to pair, and how much of it is slow
  (a centred 1.1 s mean of the error) rather than scan-to-scan noise;
- the lag behind the truth (``metrics.estimate_lag``, as ``lidarodom evaluate`` reports it);
- extrapolating each estimate forward by L scans along the difference of the last two;
- the causal filter's value, and its value led by its own rate state by L seconds.
"""

from __future__ import annotations

import sys

import numpy as np

from bench_filter import held_out_run  # the same held-out store, prediction and header

BANDS_DEGS = ((0, 2), (2, 5), (5, 10), (10, 20), (20, 40), (40, np.inf))
EXTRAPOLATION_SCANS = (0.0, 0.2, 0.3, 0.5)
FILTER_LEADS_S = (0.0, 0.01, 0.02, 0.04)


def _drive_rows(drives: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
    from lidarodom.evaluation.metrics import drive_rows

    return drive_rows(drives, t, min_rows=1)  # every row: the filter and extrapolation fill them all


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.nanmean(x**2, axis=0))


def _bands(err_degs: np.ndarray, label_degs: np.ndarray) -> None:
    total = np.sum(err_degs**2)
    print("| abs(yaw rate) deg/s | pairs | yaw-rate RMS deg/s | share of the squared error |\n|---|---:|---:|---:|")
    for lo, hi in BANDS_DEGS:
        band = (np.abs(label_degs) >= lo) & (np.abs(label_degs) < hi)
        if band.any():
            share = np.sum(err_degs[band] ** 2) / total
            print(f"| {lo}-{hi:g} | {band.sum():,} | {_rms(err_degs[band]):.2f} | {share:.2f} |")


def _slow_and_change(err: np.ndarray, labels: np.ndarray, drives: np.ndarray, t: np.ndarray) -> None:
    """The error's correlation with the label's change, and its slow part (a centred 11-scan mean)."""
    change, slow, error = [], [], []
    for rows in _drive_rows(drives, t):
        change.append(np.gradient(labels[rows]) if len(rows) > 1 else np.zeros(len(rows)))
        slow.append(np.convolve(err[rows], np.ones(11) / 11, mode="same"))
        error.append(err[rows])
    change, slow, error = np.concatenate(change), np.concatenate(slow), np.concatenate(error)
    deg = np.degrees(1.0)
    print(f"corr(error, label change per pair) {np.corrcoef(change, error)[0, 1]:+.2f}")
    print(
        f"yaw-rate RMS {_rms(error) * deg:.3f}: slow part (1.1 s mean) {_rms(slow) * deg:.3f}, "
        f"scan-to-scan rest {_rms(error - slow) * deg:.3f} deg/s"
    )


def _extrapolated(pred: np.ndarray, drives: np.ndarray, t: np.ndarray, scans: float) -> np.ndarray:
    out = pred.copy()
    for rows in _drive_rows(drives, t):
        p = pred[rows]
        out[rows[1:]] = p[1:] + scans * (p[1:] - p[:-1])
    return out


def _filter_led(pred, sigma, drives, t, leads) -> dict[float, np.ndarray]:
    from lidarodom.inference.motion_filter import MotionFilter

    out = {lead: np.empty_like(pred) for lead in leads}
    for rows in _drive_rows(drives, t):
        motion_filter = MotionFilter()
        for i in rows:
            value, _ = motion_filter.update(float(t[i]), pred[i], sigma[i])
            for lead, led in out.items():
                led[i] = value + lead * motion_filter.rates
    return out


def main() -> int:
    from lidarodom.evaluation.metrics import PAPER_TEST_RMS, estimate_lag
    from lidarodom.units import SI_TO_REPORT

    pred, sigma, labels, drives, t, _ = held_out_run(__doc__.splitlines()[0])
    pred = pred.astype(np.float64)
    rms = _rms(pred - labels) * SI_TO_REPORT
    score = rms[0] / PAPER_TEST_RMS["speed_kmh"] + rms[1] / PAPER_TEST_RMS["yaw_rate_degs"]  # the selection score
    print(f"RMS {rms[0]:.3f} km/h, {rms[1]:.3f} deg/s; score {score:.4f}\n")
    _bands(np.degrees(pred[:, 1] - labels[:, 1]), np.degrees(labels[:, 1]))
    print()
    _slow_and_change(pred[:, 1] - labels[:, 1], labels[:, 1], drives, t)
    lag = estimate_lag(drives, t, pred, labels)
    for key, unit in zip(("speed", "yaw_rate"), SI_TO_REPORT):
        row = lag[key]
        print(
            f"{key} lag {row['lag_s'] * 1e3:+.0f} ms: RMS {row['rms'] * unit:.3f} -> {row['rms_at_lag'] * unit:.3f} "
            f"at its lag ({row['n']:,} rows)"
        )
    print("\n| extrapolated by (scans) | speed RMS km/h | yaw-rate RMS deg/s |\n|---:|---:|---:|")
    for scans in EXTRAPOLATION_SCANS:
        e = _rms(_extrapolated(pred, drives, t, scans) - labels) * SI_TO_REPORT
        print(f"| {scans:g} | {e[0]:.3f} | {e[1]:.3f} |")
    print("\n| filter, led by (s) | speed RMS km/h | yaw-rate RMS deg/s |\n|---:|---:|---:|")
    for lead, led in _filter_led(pred, sigma, drives, t, FILTER_LEADS_S).items():
        e = _rms(led - labels) * SI_TO_REPORT
        print(f"| {lead:g} | {e[0]:.3f} | {e[1]:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: the two label sources of ``lidarodom adapt``, each against the truth, pair by pair.

    python benchmarks/bench_labels.py --data /tmp/ba_all      # the drives bench_adapt.py simulated

- **teacher**: KISS-ICP forward and backward, the pairs ``adapt`` keeps (every drop rule applied);
- **geometric**: the minimiser of the point-to-plane loss (``adapt/geometric.py``), started from
  the bundled model's estimate (what training on the loss would pull each pair toward), the pairs
  with enough matches.

One-scan pairs of the scenes preset's fields and rural drives (seed 113) and the HDL-64E town
drive of ``bench_adapt.py``, and kitti_odom_mini's training part (01, 02, 04, 05; never 07, 09,
10).  The rule, written before this ran (docs/adapt.md): the geometric loss ships only if it is
closer to the truth in RMS speed and yaw rate on the simulated drives and on KITTI's training
part, with at least as many usable pairs.  Prints markdown.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

KMH, DEGS = 3.6, float(np.degrees(1.0))
KITTI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "kitti_odom_mini"


def _truth(root: Path, name: str, frames: np.ndarray) -> np.ndarray:
    from lidarodom.sources import open_source

    seq = next(s for s in open_source(root) if s.name == name)
    index = np.searchsorted(seq.frame_numbers, frames)
    lab = seq.labels(index)
    return np.stack([lab.speed, lab.yaw_rate], axis=1)  # (N-1, 2) of consecutive kept scans


def _geometric(root: Path, data, estimate: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(N-1, 2) refined motion, (N-1,) usable, ms per pair: pair_geometry from the model's estimate."""
    from lidarodom.adapt.geometric import pair_geometry
    from lidarodom.sources import open_source

    seq = next(s for s in open_source(root, truth=False) if s.name == data.sequence)
    index = np.searchsorted(seq.frame_numbers, data.frames)
    out, usable, start = np.full((len(index) - 1, 2), np.nan), np.zeros(len(index) - 1, bool), time.perf_counter()
    previous = seq.read_points(index[0])
    for k in range(1, len(index)):
        current = seq.read_points(index[k])
        dt = float(data.times[k] - data.times[k - 1])
        geometry, v, w = pair_geometry(previous, current, speed=estimate[k - 1, 0], yaw_rate=estimate[k - 1, 1], dt=dt)
        out[k - 1], usable[k - 1] = (v, w), geometry.usable
        previous = current
    return out, usable, 1e3 * (time.perf_counter() - start) / max(len(index) - 1, 1)


def _rms(err: np.ndarray) -> list[float]:
    return (np.sqrt(np.nanmean(err**2, axis=0)) * [KMH, DEGS]).round(2).tolist() if len(err) else [np.nan] * 2


def compare(root: Path, sequences: list[str], work: Path) -> list[dict]:
    from lidarodom.adapt.config import AdaptConfig
    from lidarodom.adapt.pairs import drop_locked_teacher, make_pairs
    from lidarodom.adapt.recordings import read_recordings
    from lidarodom.inference.predictor import Predictor
    from lidarodom.models.bundled import resolve_model_path
    from lidarodom.models.checkpoint import load_checkpoint

    ckpt = load_checkpoint(resolve_model_path("default"))
    predictor = Predictor.from_checkpoint(ckpt)
    cfg = AdaptConfig()
    rows = []
    for data in read_recordings([root], spec=ckpt.image_spec, cache=work / "cache"):
        if data.sequence not in sequences:
            continue
        truth = _truth(root, data.sequence, data.frames)
        pairs = make_pairs([data], steps=[1], max_displacement_m=cfg.max_displacement_m, holdout_fraction=0.01)
        pairs = drop_locked_teacher(pairs, predictor.predict_batch(pairs.x, period_s=pairs.dt)[:, 0])
        later = np.searchsorted(data.times, pairs.t)  # the kept pairs' later scans
        teacher_err = pairs.y - truth[later - 1]
        x = np.stack([np.stack([data.images[k], data.images[k - 1]]) for k in range(1, len(data.times))])
        estimate = predictor.predict_batch(x, period_s=np.diff(data.times))
        refined, usable, ms = _geometric(root, data, estimate)
        rows.append(
            {
                "drive": f"{root.name}:{data.sequence}",
                "pairs": len(truth),
                "teacher": {"kept": len(pairs), "rms": _rms(teacher_err), "ms": data.teacher_ms_per_scan * 2},
                "geometric": {"kept": int(usable.sum()), "rms": _rms((refined - truth)[usable]), "ms": ms},
                "network": {"rms": _rms(estimate - truth)},
            }
        )
    return rows


def _only(src: Path, dest: Path, sequences: list[str]) -> Path:
    """A KITTI folder of ``sequences`` of ``src`` only (symlinks, poses included): no other scan is read."""
    (dest / "dataset" / "sequences").mkdir(parents=True, exist_ok=True)
    for s in sequences:
        (dest / "dataset" / "sequences" / s).symlink_to((src / "dataset" / "sequences" / s).resolve())
    (dest / "dataset" / "poses").symlink_to((src / "dataset" / "poses").resolve())
    return dest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="bench_adapt.py's --out (its simulated drives)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_labels_"))
    rows = []
    kitti = _only(KITTI, work / "kitti_train", ["01", "02", "04", "05"]) if KITTI.is_dir() else None
    for folder, sequences in (
        (args.data / "scenes_seed113_400", ["01", "02"]),
        (args.data / "hdl64e_seed2031_600", ["00"]),
        (kitti, ["01", "02", "04", "05"]),
    ):
        if folder is not None and folder.is_dir():
            rows += compare(folder, sequences, work)
    print(
        "| drive | pairs | teacher kept | teacher RMS km/h / deg/s | geometric kept | geometric RMS | "
        "zero-shot network RMS | teacher ms/pair | geometric ms/pair |\n|---|---:|---:|---|---:|---|---|---:|---:|"
    )
    for r in rows:
        t, g = r["teacher"], r["geometric"]
        print(
            f"| {r['drive']} | {r['pairs']} | {t['kept']} | {t['rms'][0]:.2f} / {t['rms'][1]:.2f} | {g['kept']} | "
            f"{g['rms'][0]:.2f} / {g['rms'][1]:.2f} | {r['network']['rms'][0]:.2f} / {r['network']['rms'][1]:.2f} | "
            f"{t['ms']:.0f} | {g['ms']:.0f} |"
        )


if __name__ == "__main__":
    main()

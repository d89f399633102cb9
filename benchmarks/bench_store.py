"""Store benchmarks: build throughput from KITTI HDL-64E scans, read throughput of the dataset.

Run: ``python benchmarks/bench_store.py [--frames 2000] [--read-frames 20000]``; prints markdown
tables.  Build uses the real scans of ``../shared/data/real/kitti_odom_mini`` (symlinked
into longer synthetic sequences so that the pool's start-up is amortised); each
figure has a reference measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
KITTI_MINI = (REPO / ".." / "shared" / "data" / "real" / "kitti_odom_mini").resolve()


def _kitti_scans() -> list[Path]:
    scans = sorted(KITTI_MINI.glob("dataset/sequences/*/velodyne/*.bin"))
    if not scans:
        sys.exit(f"no KITTI scans under {KITTI_MINI}")
    return scans


def _symlinked_dataset(root: Path, scans: list[Path], n_frames: int, per_seq: int) -> Path:
    """KITTI layout whose velodyne/*.bin link to the real scans, with straight-line poses."""
    for s in range(-(-n_frames // per_seq)):
        seq = root / "dataset" / "sequences" / f"{s:02d}"
        (seq / "velodyne").mkdir(parents=True)
        n = min(per_seq, n_frames - s * per_seq)
        for k in range(n):
            (seq / "velodyne" / f"{k:06d}.bin").symlink_to(scans[(s * per_seq + k) % len(scans)])
        np.savetxt(seq / "times.txt", np.arange(n) * 0.1)
        (seq / "calib.txt").write_text("Tr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n")
        poses = np.zeros((n, 12))
        poses[:, [0, 5, 10]] = 1.0
        poses[:, 11] = np.arange(n) * 1.0  # 10 m/s along cam0 z = LiDAR x
        (root / "dataset" / "poses").mkdir(parents=True, exist_ok=True)
        np.savetxt(root / "dataset" / "poses" / f"{s:02d}.txt", poses)
    return root


def bench_build(n_frames: int, workdir: Path) -> list[tuple[str, float, str]]:
    from lidarodom.data.build import build_store
    from lidarodom.image import make_image
    from lidarodom.sources import open_source
    from lidarodom.sources.kitti import read_kitti_bin

    scans = _kitti_scans()
    data = _symlinked_dataset(workdir / "kitti", scans, n_frames, per_seq=140)
    bins = sorted(data.glob("dataset/sequences/*/velodyne/*.bin"))
    for b in scans:  # warm the page cache: the target is the warm-cache throughput
        read_kitti_bin(b)
    t = time.perf_counter()
    for b in bins:
        read_kitti_bin(b)
    read_fps = len(bins) / (time.perf_counter() - t)
    make_image(read_kitti_bin(bins[0]))  # compile
    t = time.perf_counter()
    for b in bins[:100]:
        make_image(read_kitti_bin(b))
    image_fps = 100 / (time.perf_counter() - t)
    rows = [
        ("read .bin only (reference, 1 core)", read_fps, "frames/s"),
        ("read .bin + make_image (reference, 1 core)", image_fps, "frames/s"),
    ]
    for workers, executor in ((1, "inline"), (2, "process"), (2, "thread")):
        out = workdir / f"store_{executor}"
        t = time.perf_counter()
        build_store(open_source(data), out, workers=workers, executor="thread" if workers == 1 else executor)
        rows.append(
            (
                f"`build_store`, {workers} {executor} worker(s), {len(bins)} frames, start-up included",
                len(bins) / (time.perf_counter() - t),
                "frames/s",
            )
        )
    return rows


def _random_store(root: Path, n_frames: int, dtype: str) -> None:
    from lidarodom.data.store_writer import StoreWriter
    from lidarodom.image import ImageSpec

    rng = np.random.default_rng(0)
    per_seq = 5000
    with StoreWriter(root, spec=ImageSpec(), image_dtype=dtype) as w:
        for s in range(-(-n_frames // per_seq)):
            n = min(per_seq, n_frames - s * per_seq)
            out = w.sequence(f"k{s}", {"name": f"r{s}", "path": f"/bench/{s}", "format": "bench", "role": "train"})
            out.append(rng.random((n, 8, 300), dtype=np.float32), np.arange(n) * 0.1, np.arange(n))
            out.commit(np.c_[rng.uniform(0, 15, n), rng.uniform(-0.5, 0.5, n)], label_source="bench")


def _rate(fn, batch: int, seconds: float = 1.5) -> float:
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += batch
    return n / (time.perf_counter() - t0)


def bench_read(n_frames: int, workdir: Path, batch: int = 256) -> list[tuple[str, float, str]]:
    import h5py
    import torch

    from lidarodom.data.dataset import PairDataset

    torch.set_num_threads(1)
    _random_store(workdir / "read", n_frames, "float16")
    ds = PairDataset(workdir / "read", mirror=True)
    rng = np.random.default_rng(1)
    batches = [np.sort(rng.integers(0, len(ds), batch)) for _ in range(64)]
    it = iter(range(10**9))

    def store_batch():
        ds.get_batch(batches[next(it) % 64])

    mem = np.random.default_rng(0).random((n_frames, 8, 300), dtype=np.float32).astype(np.float16)

    def numpy_batch():
        f = batches[next(it) % 64] % (n_frames - 1) + 1
        x = np.empty((batch, 2, 8, 300), np.float32)
        x[:, 0], x[:, 1] = mem[f], mem[f - 1]

    h5 = workdir / "images.h5"
    with h5py.File(h5, "w") as fh:
        fh.create_dataset("images", data=mem, chunks=(64, 8, 300))
    fh = h5py.File(h5, "r")
    images = fh["images"]

    def hdf5_batch():
        f = np.unique(batches[next(it) % 64] % (n_frames - 1) + 1)
        images[f].astype(np.float32), images[f - 1].astype(np.float32)

    rows = [
        ("numpy fancy indexing of an in-memory float16 array (reference)", _rate(numpy_batch, batch), "samples/s"),
        (
            f"`PairDataset.get_batch`, memory-mapped store, batch {batch}, mirror on",
            _rate(store_batch, batch),
            "samples/s",
        ),
        ("`PairDataset[i]`, one sample at a time", _rate(lambda: ds[int(next(it) % len(ds))], 1), "samples/s"),
        ("HDF5 (h5py, chunks of 64 frames), same batches (format candidate)", _rate(hdf5_batch, batch), "samples/s"),
    ]
    fh.close()
    return rows


def quantisation() -> list[tuple[str, str, str]]:
    v = np.linspace(0, 1, 1_000_001, dtype=np.float32)
    rows = []
    for dtype in ("float16", "uint8"):
        q = v.astype(np.float16).astype(np.float32) if dtype == "float16" else np.rint(v * 255) / 255
        err = float(np.abs(q - v).max())
        rel_range = np.expm1(err * np.log(100.0))  # v = ln(r / r_min) / ln(r_max / r_min), paper spec
        rows.append((dtype, f"{err:.2e}", f"{rel_range * 100:.3f} %"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=2000, help="frames for the build benchmark")
    ap.add_argument("--read-frames", type=int, default=20000, help="frames in the read benchmark's store")
    args = ap.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="bench_store_"))
    load = os.getloadavg()[0]
    print(f"{os.cpu_count()} CPUs, load average {load:.1f} at the start (other work on the machine slows every row)\n")
    try:
        print("| build (KITTI HDL-64E scans, warm page cache) | value | unit |\n|---|---:|---|")
        for name, value, unit in bench_build(args.frames, workdir):
            print(f"| {name} | {value:,.0f} | {unit} |")
        print(f"\n| read ({args.read_frames:,} frames, one core) | value | unit |\n|---|---:|---|")
        for name, value, unit in bench_read(args.read_frames, workdir):
            print(f"| {name} | {value:,.0f} | {unit} |")
        print("\n| stored dtype | max error on [0, 1] | max relative range error (paper spec) |\n|---|---:|---:|")
        for row in quantisation():
            print("| " + " | ".join(row) + " |")
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()

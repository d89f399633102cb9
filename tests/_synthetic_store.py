"""A tiny learnable store for the training tests (no simulator needed).

Each sector of the image shows a smooth random 'world' profile that slides by
``a * speed + b * yaw_rate`` columns per frame on the left and by
``-a * speed + b * yaw_rate`` on the right, so a pair's label is recoverable from
the two shifts, and the mirror of a pair is a valid pair with (speed, -yaw rate).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lidarodom.data.store_writer import StoreWriter
from lidarodom.image import ImageSpec

A_COLS_PER_M, B_COLS_PER_RAD = 0.1, 2.0  # shift per frame = dt * (a v +- b w) in columns


def _smooth(rng: np.random.Generator, n: int, scale: float, width: int) -> np.ndarray:
    kernel = np.hanning(width)
    kernel /= kernel.sum()
    return np.convolve(rng.normal(0, scale, n + width), kernel, mode="same")[width // 2 : width // 2 + n]


def synthetic_drive(n_frames: int, spec: ImageSpec, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(images (n, H, W) in [0, 1], times (n,), labels (n, 2) with row 0 NaN)."""
    rng = np.random.default_rng(seed)
    dt = 0.1
    times = np.arange(n_frames) * dt
    speed = np.clip(7.0 + np.cumsum(_smooth(rng, n_frames, 1.5, 15)), 0.0, 14.0)
    yaw = np.clip(_smooth(rng, n_frames, 1.5, 25) * 3, -0.5, 0.5)
    labels = np.column_stack([speed, yaw]).astype(np.float64)
    labels[0] = np.nan
    rows, images, start = spec.n_rows, np.zeros((n_frames, spec.n_rows, spec.n_cols), np.float32), 0
    for side, n in zip((1.0, -1.0), spec.sector_columns):
        shift = dt * (
            side * A_COLS_PER_M * 10 * np.nan_to_num(labels[:, 0]) + B_COLS_PER_RAD * 10 * np.nan_to_num(labels[:, 1])
        )
        pos = np.cumsum(shift)
        length = int(np.abs(pos).max()) + n + 64
        world = [0.5 + 0.5 * np.tanh(_smooth(rng, length, 3.0, 9)) for _ in range(rows)]
        cols = np.arange(n)[None, :] + pos[:, None] + 32 + (np.abs(pos).max() if side < 0 else 0)
        for r in range(rows):
            images[:, r, start : start + n] = np.interp(cols, np.arange(length), world[r])
        start += n
    return np.clip(images, 0, 1), times, labels


def make_synthetic_store(
    root: Path,
    *,
    spec: ImageSpec = ImageSpec(),
    n_train: int = 160,
    n_test: int = 60,
    seed: int = 0,
    n_train_sequences: int = 1,
) -> Path:
    """A store with ``n_train_sequences`` 'train' sequences and one 'test' sequence (areas A then B)."""
    with StoreWriter(root, spec=spec) as writer:
        plan = [(f"train{k}", "train", n_train) for k in range(n_train_sequences)] + [("test", "test", n_test)]
        for k, (name, role, n) in enumerate(plan):
            images, times, labels = synthetic_drive(n, spec, seed + k)
            areas = np.where(np.arange(n) < n // 2, "A", "B") if role == "test" else np.full(n, "A")
            seq = writer.sequence(
                f"k{seed}{k:04d}", {"name": name, "role": role, "path": str(root / name), "format": "synthetic"}
            )
            seq.append(images, times, np.arange(n), areas)
            seq.commit(labels, label_source="synthetic")
    return root

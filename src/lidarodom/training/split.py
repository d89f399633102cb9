"""Which pairs train and which validate, the target statistics, and the epoch's batches."""

from __future__ import annotations

import numpy as np

from lidarodom.data.dataset import PairDataset
from lidarodom.data.store import Store
from lidarodom.training.config import DataConfig

__all__ = ["DataSplitError", "epoch_batches", "make_datasets", "pair_periods", "target_normalisation"]


class DataSplitError(ValueError):
    """The configured split names sequences the store does not hold."""


def make_datasets(store: Store, cfg: DataConfig) -> tuple[PairDataset, PairDataset]:
    """(training pairs, validation pairs) of the sequences with a training role."""
    if cfg.val_split == "time":
        cut = 1.0 - cfg.val_fraction
        train = PairDataset(store, roles=cfg.train_roles, time_fraction=(0.0, cut), mirror=cfg.mirror)
        val = PairDataset(store, roles=cfg.train_roles, time_fraction=(cut, 1.0))
        return train, val
    names = [s.name for s in store.sequences if cfg.train_roles is None or s.role in cfg.train_roles]
    missing = set(cfg.val_sequences) - {s.name for s in store.sequences}
    if missing:
        raise DataSplitError(f"validation sequences {sorted(missing)} are not in the store")
    train_names = [n for n in names if n not in cfg.val_sequences]
    return (
        PairDataset(store, sequences=train_names, mirror=cfg.mirror),
        PairDataset(store, sequences=cfg.val_sequences),
    )


def target_normalisation(train: PairDataset, standardise: bool) -> tuple[list[float], list[float]]:
    """Mean and std of the training labels (SI), or (0, 1) when targets are not standardised."""
    if not standardise:
        return [0.0, 0.0], [1.0, 1.0]
    labels = train.labels.astype(np.float64)
    std = np.maximum(labels.std(axis=0), 1e-3)  # a constant target must not divide by zero
    return labels.mean(axis=0).tolist(), std.tolist()


def epoch_batches(
    n: int, batch_size: int, *, seed: int, epoch: int, rank: int = 0, world_size: int = 1
) -> list[np.ndarray]:
    """This rank's batches of one epoch: a seeded permutation, sharded like DistributedSampler.

    Every rank gets ``n // world_size`` samples, so all ranks take the same number of
    steps; a last batch of fewer than 2 samples is dropped (BatchNorm needs 2).
    """
    order = np.random.default_rng([seed, epoch]).permutation(n)
    per_rank = n // world_size
    mine = order[rank::world_size][:per_rank]
    batches = [np.sort(mine[a : a + batch_size]) for a in range(0, per_rank, batch_size)]
    return [b for b in batches if len(b) >= 2]


def pair_periods(dataset: PairDataset) -> np.ndarray:
    """Time step t - (t-1) [s] of every sample (mirrored samples included)."""
    info = dataset.pair_info()
    dt = (info["t_to"] - info["t_from"]).astype(np.float64)
    return np.concatenate([dt, dt]) if dataset.mirror else dt

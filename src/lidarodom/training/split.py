"""Which pairs train and which validate, the target statistics, and the epoch's batches."""

from __future__ import annotations

import numpy as np

from lidarodom.data.dataset import PairDataset
from lidarodom.data.store import Store, valid_pairs
from lidarodom.training.config import DataConfig, parse_split

__all__ = [
    "DataSplitError",
    "epoch_batches",
    "make_datasets",
    "make_split",
    "pair_periods",
    "split_datasets",
    "target_normalisation",
]

PARTS = ("train", "val", "test")


class DataSplitError(ValueError):
    """The configured split names sequences the store does not hold."""


def make_split(store: Store, cfg: DataConfig) -> dict:
    """The train/validation/test split of ``store`` as a JSON-able record (saved in the run and checkpoint).

    ``kind`` is ``roles`` (the store's roles, as for simulated drives), ``time`` or ``seq``;
    ``parts`` maps train/val/test to {sequence label: [first, last]} frame numbers of the
    frame at t (inclusive), absent for ``roles``; ``keys`` maps each label to the store key
    (a label is the name, or NAME@KEY where names repeat: ``Store.label``), and
    ``train_keys`` lists the keys of the sequences that train (names can repeat in a merged store).
    """
    kind, names = parse_split(cfg.split)
    if kind == "auto":
        kind = "roles" if any(s.role for s in store.sequences) else "time"
    record: dict = {"kind": kind, "spec": cfg.split, "keys": {store.label(s): s.key for s in store.sequences}}
    if kind == "roles":
        record["train_roles"] = cfg.train_roles
        record["val_split"] = cfg.val_split
        record["train_keys"] = sorted(
            s.key for s in store.sequences if cfg.train_roles is None or s.role in cfg.train_roles
        )
        record["description"] = (
            f"by role: roles {cfg.train_roles} train, validation = "
            + (f"the last {cfg.val_fraction:.0%} of each" if cfg.val_split == "time" else f"{cfg.val_sequences}")
            + "; test = role 'test'"
        )
        return record
    parts: dict[str, dict[str, list[int]]] = {p: {} for p in PARTS}
    if kind == "seq":
        known = {s.name for s in store.sequences} | {store.label(s) for s in store.sequences}
        missing = sorted({n for group in names for n in group} - known)
        if missing:
            raise DataSplitError(
                f"--split: sequence(s) {', '.join(missing)} not in {store.root}; "
                f"it has {sorted(store.label(s) for s in store.sequences)}"
            )
        for part, group in zip(PARTS, names):
            for name in group:
                s = store.sequence(name)  # a repeated name is ambiguous: NAME@KEY picks one
                parts[part][store.label(s)] = [int(s.frames.min()), int(s.frames.max())] if s.n_frames else [0, -1]
        record["description"] = "by sequence: " + "; ".join(f"{p} {', '.join(g) or '-'}" for p, g in zip(PARTS, names))
    else:
        for s in store.sequences:
            frames = s.frames[valid_pairs(s.times, s.labels)]
            cuts = _time_cuts(len(frames), cfg.val_fraction, cfg.test_fraction)
            for part, (a, b) in zip(PARTS, cuts):
                if b > a:
                    parts[part][store.label(s)] = [int(frames[a]), int(frames[b - 1])]
        train_share = 1 - cfg.val_fraction - cfg.test_fraction
        record["description"] = (
            f"by time, per sequence: the first {train_share:.0%} of each sequence's transitions train, "
            f"the next {cfg.val_fraction:.0%} validate, the last {cfg.test_fraction:.0%} test"
        )
    record["parts"] = parts
    record["train_keys"] = sorted(s.key for s in store.sequences if store.label(s) in parts["train"])
    return record


def _time_cuts(n: int, val: float, test: float) -> list[tuple[int, int]]:
    """[start, stop) of train, val, test among n time-ordered pairs; val and test get one pair when n >= 3."""
    n_test = int(round(test * n))
    n_val = int(round(val * n))
    if n >= 3:
        n_test = max(n_test, 1) if test > 0 else 0
        n_val = max(n_val, 1)
    n_train = max(n - n_val - n_test, 0)
    return [(0, n_train), (n_train, n_train + n_val), (n_train + n_val, n)]


def split_datasets(store: Store, cfg: DataConfig, record: dict) -> tuple[PairDataset, PairDataset, PairDataset]:
    """(train, val, test) datasets of a split record (:func:`make_split`); train mirrored per ``cfg``."""
    if record["kind"] == "roles":
        train, val = _role_datasets(store, cfg)
        test = PairDataset(store, roles=["test"])
    else:
        ranges = {p: {n: tuple(r) for n, r in record["parts"][p].items()} for p in PARTS}
        train = PairDataset(store, frame_ranges=ranges["train"], mirror=cfg.mirror)
        val = PairDataset(store, frame_ranges=ranges["val"])
        test = PairDataset(store, frame_ranges=ranges["test"])
    record["pairs"] = {"train": train.n_pairs, "val": val.n_pairs, "test": test.n_pairs}
    return train, val, test


def make_datasets(store: Store, cfg: DataConfig) -> tuple[PairDataset, PairDataset]:
    """(training pairs, validation pairs) of the configured split (see :func:`make_split`)."""
    train, val, _ = split_datasets(store, cfg, make_split(store, cfg))
    return train, val


def _role_datasets(store: Store, cfg: DataConfig) -> tuple[PairDataset, PairDataset]:
    """(training pairs, validation pairs) of the sequences with a training role (the simulator's drives)."""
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

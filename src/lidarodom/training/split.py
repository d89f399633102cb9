"""Which pairs train and which validate, the target statistics, and the epoch's batches."""

from __future__ import annotations

import logging

import numpy as np

from lidarodom.data.dataset import PairDataset
from lidarodom.data.store import Store, valid_pairs
from lidarodom.errors import LidarodomError
from lidarodom.training.config import DataConfig, TrainConfig, parse_split
from lidarodom.training.run_folder import TrainError

__all__ = [
    "DataSplitError",
    "checked_datasets",
    "epoch_batches",
    "make_datasets",
    "make_split",
    "pair_periods",
    "split_datasets",
    "target_normalisation",
]

PARTS = ("train", "val", "test")
log = logging.getLogger(__name__)


class DataSplitError(LidarodomError, ValueError):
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
        return _with_roleless(record, store, cfg)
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


def checked_datasets(store: Store, cfg: TrainConfig, split: dict, world_size: int = 1):
    """(train, val, test) datasets of ``split``; a TrainError when too few to train on, with a hint."""
    train_ds, val_ds, test_ds = split_datasets(store, cfg.data, split)
    if len(train_ds) < 2 * world_size or len(val_ds) == 0:
        hint = (
            f"roles {cfg.data.train_roles} train; pass --split time (per sequence) or --split seq:TRAIN/VAL/TEST"
            if split["kind"] == "roles"
            else "the store needs more transitions with ground truth (see `lidarodom info`), or another --split"
        )
        raise TrainError(
            f"{store.root}: split {split['description']} gives {len(train_ds)} training and {len(val_ds)} "
            f"validation samples; need at least {2 * world_size} and 1 ({hint})"
        )
    return train_ds, val_ds, test_ds


def _with_roleless(record: dict, store: Store, cfg: DataConfig) -> dict:
    """A role split of a store that also holds sequences without a role (a merge of a simulation and a
    recording): those are split by time like a role-less store's, so their pairs train too.

    The whole split is then recorded as ``parts`` (frame ranges), the role sequences' parts being
    exactly the pairs the plain role split takes.  Sequences of another role (neither trained on
    nor tested) are left out, counted and named in the description and a warning.
    """
    roles = cfg.train_roles
    if roles is None:
        return record  # every sequence trains
    other = [s for s in store.sequences if _part_of(cfg, s) is None]
    if other:
        unused = ", ".join(f"{store.label(s)} (role {s.role!r})" for s in other)
        log.warning("%s: %d sequence(s) not used (roles not in data.train_roles): %s", store.root, len(other), unused)
        record["description"] += f"; {len(other)} sequence(s) not used: {unused}"
    loose = [s for s in store.sequences if _part_of(cfg, s) == "time"]
    if not loose:
        return record
    parts: dict[str, dict[str, list[int]]] = {p: {} for p in PARTS}
    for s in store.sequences:
        for part, (lo, hi) in _part_ranges(store, cfg, s).items():
            parts[part][store.label(s)] = [lo, hi]
    record["parts"] = parts
    record["train_keys"] = sorted({*record["train_keys"], *(s.key for s in loose)})
    train_share = 1 - cfg.val_fraction - cfg.test_fraction
    record["description"] += (
        f"; the {len(loose)} sequence(s) without a role ({', '.join(store.label(s) for s in loose)}) by time: "
        f"the first {train_share:.0%} train, the next {cfg.val_fraction:.0%} validate, the last "
        f"{cfg.test_fraction:.0%} test"
    )
    return record


def _part_of(cfg: DataConfig, s) -> str | None:
    """Where a sequence goes in a role split: val, train (a training role), test, time (no role) or None."""
    if cfg.val_split == "sequence" and s.name in cfg.val_sequences:
        return "val"
    if s.role in cfg.train_roles:
        return "train"
    if s.role == "test":
        return "test"
    return "time" if not s.role else None


def _part_ranges(store: Store, cfg: DataConfig, s) -> dict[str, tuple[int, int]]:
    """{part: (first, last) frame number of the frame at t} of one sequence of a role split with role-less ones."""
    part = _part_of(cfg, s)
    whole = (int(s.frames.min()), int(s.frames.max())) if s.n_frames else (0, -1)
    if part == "time":
        frames = s.frames[valid_pairs(s.times, s.labels)]
        cuts = _time_cuts(len(frames), cfg.val_fraction, cfg.test_fraction)
        return {p: (int(frames[a]), int(frames[b - 1])) for p, (a, b) in zip(PARTS, cuts) if b > a}
    if part != "train" or cfg.val_split == "sequence":
        return {part: whole} if part else {}
    cut = 1.0 - cfg.val_fraction  # the pairs PairDataset's time_fraction takes in the plain role split
    out = {}
    for name, fraction in (("train", (0.0, cut)), ("val", (cut, 1.0))):
        frame_to = PairDataset(store, sequences=[s.key], time_fraction=fraction).pair_info()["frame_to"]
        if len(frame_to):
            out[name] = (int(frame_to.min()), int(frame_to.max()))
    return out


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
    if record["kind"] == "roles" and "parts" not in record:  # a role split with role-less sequences has parts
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
    """Mean and std of the training labels at the reference period (SI at 10 Hz: what the network
    reads, ``PairDataset.reference_labels``), or (0, 1) when targets are not standardised."""
    if not standardise:
        return [0.0, 0.0], [1.0, 1.0]
    labels = train.reference_labels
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

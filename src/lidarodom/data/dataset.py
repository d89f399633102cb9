"""PyTorch view of a store: samples are the pairs (t-1, t) of consecutive scans of one sequence.

A sample is ``(x, y)``: ``x`` float32 (2, H, W) with channel 0 the image at t and
channel 1 the image at t-1 (``lidarodom.image.make_pair``'s order), ``y`` float32 (2,)
= (speed m/s, yaw rate rad/s) over (t-1, t].  Pairs never cross sequences and skip
gaps (a step over ``max_gap_factor`` x the nominal period) and transitions without
ground truth.  With ``mirror=True`` there are 2n samples: index i >= n is the mirror
of sample i - n (columns flipped in both channels, label (v, -w)).

Images stay memory-mapped; :meth:`PairDataset.get_batch` gathers a batch with one
fancy index per sequence, which is what makes loading fast (docs/store.md).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator

import numpy as np
import torch

from lidarodom.data.store import Store, StoreError, decode_images, open_store, valid_pairs
from lidarodom.errors import LidarodomError
from lidarodom.image import ImageSpec, mirror_image
from lidarodom.labels import mirror_labels, nominal_period, to_reference_period

__all__ = ["PairDataset", "SpecMismatchError", "check_spec", "split_by_time"]


class SpecMismatchError(LidarodomError, ValueError):
    """A model and a store disagree on the ImageSpec: its images would be misread."""


def check_spec(expected: ImageSpec, store: Store | ImageSpec, *, what: str = "model") -> None:
    """Raise :class:`SpecMismatchError` naming the differing fields unless the specs are equal."""
    actual = store.spec if isinstance(store, Store) else store
    if expected == actual:
        return
    a, b = expected.model_dump(), actual.model_dump()
    diff = ", ".join(f"{k}: {what} {a[k]!r} vs store {b.get(k)!r}" for k in a if a[k] != b.get(k))
    where = f" ({store.root})" if isinstance(store, Store) else ""
    raise SpecMismatchError(
        f"the {what}'s ImageSpec {expected.name!r} differs from the store's "
        f"{actual.name!r}{where}: {diff}. Rebuild the store with the {what}'s spec."
    )


class PairDataset(torch.utils.data.Dataset):
    """Training pairs of a store, optionally restricted and mirrored.

    Parameters select pairs by ``sequences`` (names or keys), ``roles`` (e.g. ``["train"]``),
    ``areas`` (tag of the frame at t), ``time_range`` ((t0, t1) seconds on each sequence's
    clock) or ``time_fraction`` ((a, b) of each sequence's duration, 0..1); both frames of
    a pair must lie inside, so adjacent ranges never share a scan; ``frame_ranges``
    ({sequence: (first, last)} source frame numbers of the frame at t, inclusive) keeps
    only those sequences and pairs (the recorded train/val/test split).
    """

    def __init__(
        self,
        store: Store | str | os.PathLike,
        *,
        sequences: Iterable[str] | None = None,
        roles: Iterable[str] | None = None,
        areas: Iterable[str] | None = None,
        time_range: tuple[float, float] | None = None,
        time_fraction: tuple[float, float] | None = None,
        mirror: bool = False,
        max_gap_factor: float = 1.5,
        spec: ImageSpec | None = None,
        frame_ranges: dict[str, tuple[int, int]] | None = None,
    ) -> None:
        self.store = store if isinstance(store, Store) else open_store(store)
        if spec is not None:
            check_spec(spec, self.store)
        self.spec, self.mirror = self.store.spec, bool(mirror)
        if self.mirror and not self.spec.is_mirror_symmetric:
            raise ValueError(
                f"{self.store.root}: ImageSpec {self.spec.name!r} is not mirror-symmetric "
                f"(sectors {self.spec.sectors_deg}); a column flip is not the mirror, use mirror=False"
            )
        if frame_ranges is not None:
            sequences = list(frame_ranges) if sequences is None else sequences
        chosen = self._choose_sequences(sequences, roles)
        seq_idx, frame_idx = [], []
        for k, s in chosen:
            f = valid_pairs(s.times, s.labels, max_gap_factor=max_gap_factor)
            f = f[_time_mask(s.times, f, time_range, time_fraction)]
            if frame_ranges is not None:
                ident = self.store.label(s)  # the name, or NAME@KEY where names repeat
                lo, hi = frame_ranges.get(ident, frame_ranges.get(s.key, frame_ranges.get(s.name, (0, -1))))
                f = f[(s.frames[f] >= lo) & (s.frames[f] <= hi)]
            if areas is not None:
                f = f[np.isin(s.areas[f], list(areas))]
            seq_idx.append(np.full(len(f), k, np.int64))
            frame_idx.append(f)
        self._seq = np.concatenate(seq_idx) if seq_idx else np.zeros(0, np.int64)
        self._frame = np.concatenate(frame_idx) if frame_idx else np.zeros(0, np.int64)
        self._images = {k: s.images for k, s in chosen}
        self._labels = np.zeros((len(self._seq), 2), np.float32)
        self._periods = np.zeros(len(self._seq), np.float64)
        for k, s in chosen:
            m = self._seq == k
            self._labels[m] = s.labels[self._frame[m]]
            self._periods[m] = nominal_period(s.times)
        self.n_pairs = len(self._seq)

    def _choose_sequences(self, sequences, roles) -> list:
        chosen = list(enumerate(self.store.sequences))
        if sequences is not None:
            wanted = {str(n) for n in sequences}
            known = {n for s in self.store.sequences for n in (s.name, s.key, self.store.label(s))}
            if wanted - known:
                raise StoreError(f"{self.store.root}: no sequence {sorted(wanted - known)}; have {sorted(known)}")
            chosen = [(k, s) for k, s in chosen if wanted & {s.name, s.key, self.store.label(s)}]
        if roles is not None:
            roles = set(roles)
            chosen = [(k, s) for k, s in chosen if s.role in roles]
        return chosen

    def __len__(self) -> int:
        return self.n_pairs * (2 if self.mirror else 1)

    def __getstate__(self) -> dict:
        # DataLoader workers started by spawn get the index arrays, not a copy of the images:
        # each reopens the memory maps.
        return {**self.__dict__, "_images": sorted(self._images)}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._images = {k: self.store.sequences[k].images for k in state["_images"]}

    @property
    def sequence_indices(self) -> list[int]:
        """Indices into ``store.sequences`` of the sequences this dataset draws its pairs from."""
        return sorted(self._images)

    @property
    def labels(self) -> np.ndarray:
        """All labels (len, 2) float32, in sample order (mirrored half included): for target statistics."""
        if not self.mirror:
            return self._labels.copy()
        return np.concatenate([self._labels, self._labels * np.float32([1, -1])])

    @property
    def nominal_periods(self) -> np.ndarray:
        """The scan period [s] of every sample's sequence (``labels.nominal_period``), in sample order."""
        return np.concatenate([self._periods, self._periods]) if self.mirror else self._periods.copy()

    @property
    def reference_labels(self) -> np.ndarray:
        """:attr:`labels` (float64) at the reference period (``labels.to_reference_period``): what a network reads."""
        labels = self.labels.astype(np.float64)
        return to_reference_period(labels, self.nominal_periods) if len(labels) else labels

    def pair_info(self) -> dict[str, np.ndarray]:
        """Per un-mirrored pair: sequence label (``Store.label``), frame numbers and times of t-1 and t, area at t."""
        seqs = self.store.sequences
        labels = [self.store.label(s) for s in seqs]  # unique even in a merged store
        out = {"sequence": np.array([labels[k] for k in self._seq], dtype=str)}
        for key in ("frame_from", "frame_to", "t_from", "t_to", "area"):
            out[key] = []
        for k, f in zip(self._seq, self._frame):
            s = seqs[k]
            out["frame_from"].append(s.frames[f - 1])
            out["frame_to"].append(s.frames[f])
            out["t_from"].append(s.times[f - 1])
            out["t_to"].append(s.times[f])
            out["area"].append(s.areas[f])
        return {k: np.asarray(v) for k, v in out.items()}

    def get_batch(self, indices) -> tuple[torch.Tensor, torch.Tensor]:
        """Samples ``indices`` as x float32 (B, 2, H, W) and y float32 (B, 2), one gather per sequence."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"sample index out of range [0, {len(self)}): {idx.min()}..{idx.max()}")
        base = idx % self.n_pairs if self.n_pairs else idx
        seq, frame = self._seq[base], self._frame[base]
        x = np.empty((len(idx), 2, *self.spec.shape), np.float32)
        if len(self._images) == 1 and len(idx):  # one sequence: decode straight into x
            images = next(iter(self._images.values()))
            decode_images(images[frame], out=x[:, 0])
            decode_images(images[frame - 1], out=x[:, 1])
        else:
            for k in np.unique(seq):
                m = np.flatnonzero(seq == k)
                images = self._images[k]
                x[m, 0] = decode_images(images[frame[m]])
                x[m, 1] = decode_images(images[frame[m] - 1])
        y = self._labels[base]
        mirrored = idx >= self.n_pairs
        if mirrored.any():
            x[mirrored] = mirror_image(x[mirrored])
            y[mirrored] = mirror_labels(y[mirrored])
        return torch.from_numpy(x), torch.from_numpy(y)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"sample {i} out of range for {len(self)} samples")
        x, y = self.get_batch([i % len(self)])
        return x[0], y[0]

    def __getitems__(self, indices: list[int]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        # torch's DataLoader calls this with a whole batch of indices when it exists.
        x, y = self.get_batch(indices)
        return list(zip(x, y))

    def iter_batches(
        self, batch_size: int, *, shuffle: bool = True, seed: int = 0, drop_last: bool = False
    ) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        """One epoch of batches, reshuffled deterministically by ``seed``."""
        order = np.random.default_rng(seed).permutation(len(self)) if shuffle else np.arange(len(self))
        stop = len(order) - (len(order) % batch_size if drop_last else 0)
        for a in range(0, stop, batch_size):
            yield self.get_batch(np.sort(order[a : a + batch_size]) if shuffle else order[a : a + batch_size])


def _time_mask(times: np.ndarray, f: np.ndarray, time_range, time_fraction) -> np.ndarray:
    keep = np.ones(len(f), dtype=bool)
    if time_range is not None:
        t0, t1 = time_range
        keep &= (times[f - 1] >= t0) & (times[f] <= t1)
    if time_fraction is not None and len(times) > 1:
        a, b = time_fraction
        span = times[-1] - times[0]
        lo, hi = times[0] + a * span, times[0] + b * span
        keep &= (times[f - 1] >= lo) & ((times[f] < hi) | (b >= 1.0))
    return keep


def split_by_time(store: Store | str | os.PathLike, fraction: float = 0.8, **kwargs) -> tuple[PairDataset, PairDataset]:
    """(first ``fraction`` of every sequence's duration, the rest); no scan is in both."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction must lie in (0, 1), got {fraction}")
    store = store if isinstance(store, Store) else open_store(store)
    return (
        PairDataset(store, time_fraction=(0.0, fraction), **kwargs),
        PairDataset(store, time_fraction=(fraction, 1.0), **{**kwargs, "mirror": False}),
    )

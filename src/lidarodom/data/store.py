"""The training dataset store: data images, times and labels of many sequences (docs/store.md).

A store is a folder::

    STORE/store.json            format name + version, ImageSpec, image dtype, sequence list
    STORE/seq-NAME-KEY/          one folder per stored sequence
        images.npy              (n, H, W) float16 (default) | float32 | uint8, values in [0, 1]
        times.npy               (n,) float64 [s]
        frames.npy              (n,) int64 frame number in the source
        labels.npy              (n, 2) float64 (speed m/s, yaw rate rad/s) of (t[i-1], t[i]]; row 0 NaN
        areas.npy               (n,) unicode area tag per frame ('' = unknown)
        meta.json               provenance, role, label source, skip counts

Only sequences listed in ``store.json`` exist; it is replaced atomically after each
sequence folder is complete and renamed into place, so a killed build never leaves a
sequence that looks complete.  Arrays are memory-mapped on reading.  This module reads;
:mod:`lidarodom.data.store_writer` writes.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lidarodom.data.store_files import ARRAYS, IMAGE_DTYPES, npy_problem
from lidarodom.errors import LidarodomError
from lidarodom.image import ImageSpec
from lidarodom.io_utils import json_type, npy_reason, one_line

__all__ = [
    "REBUILD_HINT",
    "STORE_FORMAT",
    "STORE_VERSION",
    "IMAGE_DTYPES",
    "StoreError",
    "Store",
    "StoredSequence",
    "open_store",
    "valid_pairs",
    "sequence_key",
    "spec_difference",
]

log = logging.getLogger(__name__)

STORE_FORMAT = "lidarodom-store"
STORE_VERSION = 1


class StoreError(LidarodomError, ValueError):
    """A store is missing, incomplete, of another version or inconsistent with a request."""


# What to do about a store lidarodom cannot read: build cannot append to it, so a new folder.
NEW_STORE_HINT = "build it again from its sources into a new folder (`lidarodom build SOURCE... --out NEW.store`)"
# What to do about one broken sequence: build appends to the store and rebuilds what is broken.
REBUILD_HINT = "run the `lidarodom build` (or `simulate --store`) that stored it again: it rebuilds a broken sequence"


def spec_difference(a: ImageSpec, b: ImageSpec) -> str:
    """The fields in which two image specs differ, as ``field A vs B`` (plain numbers, no dicts)."""
    da, db = a.model_dump(), b.model_dump()
    diff = [f"{k} {da[k]} vs {db[k]}" for k in da if k != "name" and da[k] != db[k]]
    return ", ".join(diff) or "the same numbers under another name"


def encode_images(images: np.ndarray, dtype: str) -> np.ndarray:
    """Float images in [0, 1] -> the store's dtype (uint8: round(255 v))."""
    if dtype == "uint8":
        return np.rint(np.clip(images, 0.0, 1.0) * 255.0).astype(np.uint8)
    return np.asarray(images, dtype=dtype)


def decode_images(stored: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Stored images -> float32 in [0, 1]."""
    if stored.dtype == np.uint8:
        res = np.multiply(stored, np.float32(1 / 255.0), out=out, dtype=np.float32)
        return res
    if out is None:
        return stored.astype(np.float32)
    out[...] = stored
    return out


def valid_pairs(times: np.ndarray, labels: np.ndarray, *, max_gap_factor: float = 1.5) -> np.ndarray:
    """Indices i >= 1 of frames whose transition (i-1, i] is a training pair.

    A pair needs a finite label and ``t[i] - t[i-1] <= max_gap_factor`` x the
    sequence's nominal period, so a dropped scan is a gap, not a pair.  The nominal
    period is :func:`nominal_period`, robust to gaps even in a short sequence.
    """
    if len(times) < 2:
        return np.zeros(0, dtype=np.int64)
    dt = np.diff(times)
    nominal = nominal_period(dt)
    ok = (dt <= max_gap_factor * nominal) & np.isfinite(labels[1:]).all(axis=1)
    return np.flatnonzero(ok) + 1


def nominal_period(dt: np.ndarray) -> float:
    """The scan period of time steps ``dt``: the median of the steps near the lower quartile.

    The plain median is fooled by gaps when they are many (a short sequence: [0.1, 0.2]
    has median 0.15, so the 2-period gap passed as a pair); steps above 1.5 x the lower
    quartile are left out first.
    """
    dt = np.asarray(dt, dtype=np.float64)
    if dt.size == 0:
        return float("nan")
    q = float(np.quantile(dt, 0.25))
    return float(np.median(dt[dt <= 1.5 * q]))


def sequence_key(tags: dict, options: dict, spec: ImageSpec) -> str:
    """Idempotency key: same source, options and spec -> same key (the sequence is not rebuilt)."""
    blob = json.dumps(
        {
            "path": str(Path(tags["path"]).resolve()),
            "format": tags["format"],
            "name": tags["name"],
            "options": options,
            "spec": spec.model_dump(mode="json"),
        },
        sort_keys=True,
    )
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


@dataclass
class StoredSequence:
    """One stored sequence, arrays memory-mapped on first use."""

    root: Path
    entry: dict
    image_shape: tuple[int, ...] = ()  # (H, W) of the store's spec; () = not checked
    image_dtype: str = ""
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.entry["name"]

    @property
    def key(self) -> str:
        return self.entry["key"]

    @property
    def role(self) -> str:
        return self.entry.get("role", "")

    @property
    def n_frames(self) -> int:
        return int(self.entry["n_frames"])

    @property
    def sensor(self) -> str:
        """The sensor that recorded it (``lidarodom.sensors`` name), '' when the source does not say."""
        return str(self.entry.get("sensor", "") or "")

    def check(self) -> None:
        """Open every array (images memory-mapped): StoreError naming the file when one is missing or cut off."""
        problem = self.problem()
        if problem:
            raise StoreError(f"{problem}; {REBUILD_HINT}")
        for name in ARRAYS:
            self._array(name)

    def problem(self) -> str | None:
        """What is wrong with its files, from the ``.npy`` headers and sizes alone (cheap): a file missing,
        cut off, of another shape or dtype than store.json and the spec say; None when all are sound."""
        for name, (tail, kinds) in ARRAYS.items():
            if name == "images":
                if not self.image_shape:
                    continue
                tail, kinds = self.image_shape, self.image_dtype
            problem = npy_problem(self.folder / f"{name}.npy", (self.n_frames, *tail), kinds)
            if problem:
                return problem
        return None

    @property
    def folder(self) -> Path:
        return self.root / self.entry["dir"]

    def _array(self, name: str) -> np.ndarray:
        if name not in self._cache:
            path = self.folder / f"{name}.npy"
            try:
                arr = np.load(path, mmap_mode="r" if name == "images" else None, allow_pickle=False)
            except (OSError, ValueError) as exc:
                raise StoreError(f"{path}: unreadable ({npy_reason(exc)}); {REBUILD_HINT}") from None
            if len(arr) != self.n_frames:
                raise StoreError(f"{path}: {len(arr)} rows, store.json says {self.n_frames} frames")
            self._cache[name] = arr
        return self._cache[name]

    images = property(lambda self: self._array("images"), doc="(n, H, W) stored dtype, memory-mapped")
    times = property(lambda self: self._array("times"), doc="(n,) float64 s")
    frames = property(lambda self: self._array("frames"), doc="(n,) int64 source frame numbers")
    labels = property(lambda self: self._array("labels"), doc="(n, 2) float64 (m/s, rad/s) of (t[i-1], t[i]]")
    areas = property(lambda self: self._array("areas"), doc="(n,) str area tag per frame")

    @property
    def meta(self) -> dict:
        if "meta" not in self._cache:
            self._cache["meta"] = json.loads((self.folder / "meta.json").read_text())
        return self._cache["meta"]

    def __getstate__(self) -> dict:  # memmaps are reopened in each DataLoader worker
        return {**self.__dict__, "_cache": {}}


class Store:
    """A complete store opened for reading (see :func:`open_store`)."""

    def __init__(self, root: str | os.PathLike, *, check_files: bool = True) -> None:
        """``check_files``: refuse a store any of whose sequence files is missing, cut off or of another
        shape (from the headers, cheap); False only for a writer, which rebuilds such sequences."""
        self.root = Path(root)
        index = self.root / "store.json"
        if not index.is_file():
            hint = " (an unfinished build?)" if self.root.is_dir() else ""
            raise StoreError(f"{self.root}: not a lidarodom store, no store.json{hint}")
        try:
            self.index = json.loads(index.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise StoreError(f"{index}: corrupt, not JSON ({exc}); {NEW_STORE_HINT}") from None
        if not isinstance(self.index, dict):
            raise StoreError(f"{index}: corrupt (a JSON {json_type(self.index)}, expected an object); {NEW_STORE_HINT}")
        if self.index.get("format") != STORE_FORMAT:
            raise StoreError(f"{index}: format {self.index.get('format')!r}, expected {STORE_FORMAT!r}")
        _check_version(index, self.index.get("version"))
        self.spec, self.image_dtype, self.sequences = _read_index(index, self.index, self.root)
        if check_files:
            for seq in self.sequences:
                problem = seq.problem()
                if problem:
                    raise StoreError(f"{problem}; {REBUILD_HINT}")
        names = [s.name for s in self.sequences]
        # how reports name a sequence: its name, or NAME@KEY where names repeat (a merged store)
        self._labels = {s.key: f"{s.name}@{s.key}" if names.count(s.name) > 1 else s.name for s in self.sequences}

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r}, {len(self.sequences)} sequences, {self.n_frames} frames)"

    @property
    def n_frames(self) -> int:
        return sum(s.n_frames for s in self.sequences)

    def sequence(self, name: str) -> StoredSequence:
        """The sequence of this name, key or :meth:`label`."""
        found = [s for s in self.sequences if name in (s.name, s.key, self.label(s))]
        if len(found) != 1:
            raise StoreError(
                f"{self.root}: {len(found)} sequences named {name!r}; have {[self.label(s) for s in self.sequences]}"
            )
        return found[0]

    def label(self, seq: StoredSequence) -> str:
        """How reports and split records name a sequence: its name, or ``NAME@KEY`` where names repeat."""
        return self._labels[seq.key]

    @property
    def sensors(self) -> list[str]:
        """The known sensors of its sequences (sorted; empty when no source said)."""
        return sorted({s.sensor for s in self.sequences if s.sensor})

    def check(self) -> None:
        """Open every array of every sequence; StoreError naming the first file missing or cut off."""
        for s in self.sequences:
            s.check()

    def info(self, *, max_gap_factor: float = 1.5) -> dict:
        """Frames, pairs, sequences, duration, distance, label ranges, spec (SI units); checks every file."""
        self.check()
        per_seq, all_labels = [], []
        for s in self.sequences:
            pairs = valid_pairs(s.times, s.labels, max_gap_factor=max_gap_factor)
            lab = s.labels[pairs]
            dt = s.times[pairs] - s.times[pairs - 1]
            per_seq.append(
                {
                    "name": s.name,
                    "role": s.role,
                    "sensor": s.sensor,
                    "frames": s.n_frames,
                    "pairs": int(len(pairs)),
                    "duration_s": float(s.times[-1] - s.times[0]) if s.n_frames else 0.0,
                    "distance_m": float(np.sum(lab[:, 0] * dt)),
                    "label_source": s.entry.get("label_source"),
                    "areas": _counts(s.areas),
                    "source": s.entry.get("path"),
                    "format": s.entry.get("format"),
                }
            )
            all_labels.append(lab)
        lab = np.concatenate(all_labels) if all_labels else np.zeros((0, 2))
        ranges = {}
        if len(lab):
            ranges = {
                "speed_mps": [float(lab[:, 0].min()), float(lab[:, 0].max())],
                "yaw_rate_rads": [float(lab[:, 1].min()), float(lab[:, 1].max())],
            }
        return {
            "path": str(self.root),
            "format": STORE_FORMAT,
            "version": STORE_VERSION,
            "image_dtype": self.image_dtype,
            "spec": self.index["spec"],
            "frames": self.n_frames,
            "pairs": sum(p["pairs"] for p in per_seq),
            "sequences": per_seq,
            "duration_s": sum(p["duration_s"] for p in per_seq),
            "distance_m": sum(p["distance_m"] for p in per_seq),
            "label_ranges": ranges,
            "size_bytes": sum(f.stat().st_size for f in self.root.rglob("*") if f.is_file()),
        }


def _check_version(index: Path, version) -> None:
    if isinstance(version, int) and not isinstance(version, bool) and version == STORE_VERSION:
        return
    shown = "missing" if version is None else f"{version!r}"
    kind = "" if isinstance(version, int) or version is None else f" (a JSON {json_type(version)}, not a number)"
    raise StoreError(
        f"{index}: store version {shown}{kind}; this lidarodom reads version {STORE_VERSION} (the number) "
        f"only, and cannot append to another; {NEW_STORE_HINT}"
    )


def _read_index(index: Path, tree: dict, root: Path) -> tuple[ImageSpec, str, list[StoredSequence]]:
    """The spec, image dtype and sequences of store.json, or a StoreError naming the field."""
    from pydantic import ValidationError

    fix = f"; {NEW_STORE_HINT}"
    for key, kind in (("spec", dict), ("image_dtype", str), ("sequences", list)):
        if key not in tree:
            raise StoreError(f"{index}: no {key!r} field{fix}")
        if not isinstance(tree[key], kind):
            wanted = {dict: "an object", str: "a string", list: "a list"}[kind]
            raise StoreError(f"{index}: {key!r} is a JSON {json_type(tree[key])}, expected {wanted}{fix}")
    try:
        spec = ImageSpec(**tree["spec"])
    except (ValidationError, TypeError) as exc:
        raise StoreError(f"{index}: 'spec' is not an image spec ({one_line(exc)}){fix}") from None
    if tree["image_dtype"] not in IMAGE_DTYPES:
        raise StoreError(f"{index}: 'image_dtype' {tree['image_dtype']!r} is not one of {', '.join(IMAGE_DTYPES)}")
    sequences = []
    for k, e in enumerate(tree["sequences"]):
        need = ("dir", "key", "name", "n_frames")
        if not isinstance(e, dict) or any(f not in e for f in need):
            raise StoreError(f"{index}: sequences[{k}] lacks one of the fields {', '.join(need)}{fix}")
        if not isinstance(e["n_frames"], int) or isinstance(e["n_frames"], bool) or e["n_frames"] < 0:
            raise StoreError(f"{index}: sequences[{k}] ({e['name']}): n_frames {e['n_frames']!r} is not a count")
        if not isinstance(e["dir"], str) or Path(e["dir"]).name != e["dir"] or e["dir"] in ("", ".", ".."):
            raise StoreError(f"{index}: sequences[{k}] ({e['name']}): 'dir' must name a folder inside the store")
        sequences.append(StoredSequence(root, e, spec.shape, tree["image_dtype"]))
    return spec, tree["image_dtype"], sequences


def _counts(values: np.ndarray) -> dict[str, int]:
    tags, counts = np.unique(np.asarray(values), return_counts=True)
    return {str(t): int(c) for t, c in zip(tags, counts) if str(t)}


def open_store(path: str | os.PathLike) -> Store:
    """Open a complete store for reading; raises :class:`StoreError` with the reason otherwise
    (a sequence file missing, cut off or of another shape than store.json and the spec say included)."""
    return Store(path)

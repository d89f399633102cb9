"""Writing the dataset store (docs/store.md): one writer at a time, nothing half-written published.

A :class:`StoreWriter` holds the store's lock; each :class:`SequenceWriter` appends one
sequence's frames into a temporary folder, and ``commit`` renames it into place and then
replaces ``store.json`` atomically, so a killed build leaves only what a later writer
recognises and clears: ``.tmp-seq-*`` folders holding its marker file (a user's folder of
that name is never touched).  :func:`~lidarodom.data.store_target.check_target` decides every
refusal before anything is written.  :mod:`lidarodom.data.store` reads.
"""

from __future__ import annotations

import contextlib
import copy
import fcntl
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from lidarodom.data.store import STORE_FORMAT, STORE_VERSION, Store, StoreError, encode_images
from lidarodom.data.store_target import (
    DEFAULT_FLAGS,
    LOCK_MARKER,
    TEMP_MARKER,
    StoreFlags,
    check_sensor_mix,
    check_target,
    make_temp_folder,
    own_temp,
)
from lidarodom.image import ImageSpec
from lidarodom.io_utils import atomic_write_text

__all__ = ["LOCK_MARKER", "SequenceWriter", "StoreFlags", "StoreWriter", "check_target", "make_temp_folder"]

_HEADER_BYTES = 128  # npy v1 header of a 3-D array is always padded to 128 bytes


class SequenceWriter:
    """Appends the frames of one sequence into a temporary folder; ``commit`` publishes it.

    Frames can arrive in chunks or one by one (a streaming simulator), so images go
    straight to disk; the ``.npy`` header is rewritten with the final count at the end.
    """

    def __init__(self, store: StoreWriter, key: str, tags: dict, *, replaces: dict | None = None) -> None:
        self.store, self.key, self.tags = store, key, dict(tags)
        self.replaces = replaces  # the entry this rebuild replaces (published only when complete)
        self.dirname = f"seq-{_safe(tags['name'])}-{key}"
        if replaces is not None:
            self.dirname += f"-r{time.time_ns() % 10**12:012d}"
        self.tmp = make_temp_folder(store.root, self.dirname)
        self.shape = store.spec.shape
        self._fh = open(self.tmp / "images.npy", "wb")  # noqa: SIM115 - appended to chunk by chunk, closed in close()
        self._write_header(0)
        self.times: list[float] = []
        self.frames: list[int] = []
        self.areas: list[str] = []

    def _write_header(self, n: int) -> None:
        self._fh.seek(0)
        header = {
            "descr": np.dtype(self.store.image_dtype).descr[0][1],
            "fortran_order": False,
            "shape": (n, *self.shape),
        }
        np.lib.format.write_array_header_1_0(self._fh, header)
        if self._fh.tell() != _HEADER_BYTES:  # pragma: no cover - guarded by the npy padding rule
            raise StoreError(f"{self.tmp}: unexpected npy header size {self._fh.tell()}")
        self._fh.seek(0, os.SEEK_END)

    def append(self, images: np.ndarray, times, frames, areas=None) -> None:
        """Append k frames: images (k, H, W) or (H, W) floats in [0, 1], times [s], frame numbers."""
        imgs = np.asarray(images)
        imgs = imgs[None] if imgs.ndim == 2 else imgs
        if imgs.shape[1:] != self.shape:
            raise StoreError(f"{self.tags['name']}: image shape {imgs.shape[1:]} != spec shape {self.shape}")
        t = np.atleast_1d(np.asarray(times, dtype=np.float64))
        f = np.atleast_1d(np.asarray(frames, dtype=np.int64))
        if not len(imgs) == len(t) == len(f):
            raise StoreError(f"{self.tags['name']}: {len(imgs)} images, {len(t)} times, {len(f)} frame numbers")
        self._fh.write(np.ascontiguousarray(encode_images(imgs, self.store.image_dtype)).tobytes())
        self.times.extend(t.tolist())
        self.frames.extend(f.tolist())
        self.areas.extend([""] * len(t) if areas is None else [str(a) for a in np.atleast_1d(areas)])

    def commit(self, labels: np.ndarray, *, label_source: str, summary: dict | None = None) -> dict:
        """Write labels (n, 2) (row 0 NaN) and metadata, then publish the sequence."""
        n = len(self.times)
        labels = np.asarray(labels, dtype=np.float64)
        if labels.shape != (n, 2):
            raise StoreError(f"{self.tags['name']}: labels shape {labels.shape}, expected ({n}, 2)")
        self._write_header(n)
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        for name, arr in (
            ("times", np.array(self.times)),
            ("frames", np.array(self.frames, dtype=np.int64)),
            ("labels", labels),
            ("areas", np.array(self.areas, dtype=str)),
        ):
            np.save(self.tmp / f"{name}.npy", arr)
        entry = {
            "dir": self.dirname,
            "key": self.key,
            "n_frames": n,
            "label_source": label_source,
            "spec": self.store.spec.name,
            **self.tags,
            "skipped": dict((summary or {}).get("skipped", {})),
            "summary": summary or {},
        }
        # inside the temporary folder, which is published by one rename below
        atomic_write_text(self.tmp / "meta.json", json.dumps(entry, indent=1))
        self.store.publish(self.tmp, entry, replaces=self.replaces)
        if self.replaces is not None and self.replaces["dir"] != self.dirname:
            shutil.rmtree(self.store.root / self.replaces["dir"], ignore_errors=True)  # no longer listed
        return entry

    def abort(self) -> None:
        if not self._fh.closed:
            self._fh.close()
        shutil.rmtree(self.tmp, ignore_errors=True)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:40]


class StoreWriter:
    """Open (or create) a store for appending; one writer at a time (a lock file).

    It writes only into a folder it recognises as a store (see :func:`check_target`); even
    with ``force=True`` (``--force``) nothing that is not the store's own is deleted or
    overwritten.  A writer that created the folder and published no sequence removes it
    again on :meth:`close`; :meth:`rollback` unlists and removes what it added.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        *,
        spec: ImageSpec,
        image_dtype: str = "float16",
        force: bool = False,
        mix_sensors: bool = False,
        flags: StoreFlags = DEFAULT_FLAGS,
    ) -> None:
        self.root = Path(root)
        self.mix_sensors, self.flags = mix_sensors, flags
        existing = check_target(self.root, spec=spec, image_dtype=image_dtype, force=force, flags=flags)
        self._created = not self.root.exists()
        self.root.mkdir(parents=True, exist_ok=True)
        self._take_lock()
        for stale in self.root.glob(".tmp-seq-*"):  # left by a killed writer; we hold the lock
            if own_temp(stale):
                shutil.rmtree(stale, ignore_errors=True)
        self.spec, self.image_dtype = spec, image_dtype
        self.index = {
            "format": STORE_FORMAT,
            "version": STORE_VERSION,
            "spec": spec.model_dump(mode="json"),
            "image_dtype": image_dtype,
            "sequences": [],
        }
        try:
            if existing is not None:  # read again under the lock: another writer may have added to it
                self.index = Store(self.root, check_files=False).index
        except BaseException:
            self.close()
            raise
        self._had_index = existing is not None
        self._at_open = copy.deepcopy(self.index)
        self._added: list[str] = []  # folders of the sequences this writer added (for rollback)

    def _take_lock(self) -> None:
        lock_path = self.root / ".lock"
        self._made_lock = not lock_path.exists()
        self._lock = open(lock_path, "a+")  # noqa: SIM115 - held (flock) for the writer's lifetime; never truncated
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise StoreError(f"{self.root}: another build is writing this store") from None
        self._lock.seek(0)
        if self._lock.read() == "":  # checked before: empty or ours, never someone else's file
            self._lock.write(LOCK_MARKER)
            self._lock.flush()

    def has(self, key: str) -> bool:
        return any(e["key"] == key for e in self.index["sequences"])

    def entry(self, key: str) -> dict | None:
        return next((e for e in self.index["sequences"] if e["key"] == key), None)

    def check_sensors(self, sensors) -> None:
        """Refuse to add sequences of ``sensors`` where that would mix sensors (unless ``mix_sensors``)."""
        held = [e.get("sensor") for e in self.index["sequences"]]
        check_sensor_mix(self.root, held, sensors, mix_sensors=self.mix_sensors, flags=self.flags)

    def sequence(self, key: str, tags: dict, *, replace: bool = False) -> SequenceWriter:
        old = self.entry(key)
        if old is not None and not replace:
            raise StoreError(f"{self.root}: sequence {tags['name']} (key {key}) is already in the store")
        same = [
            e
            for e in self.index["sequences"]
            if e["key"] != key
            and (e.get("name"), e.get("format")) == (tags["name"], tags["format"])
            and Path(e.get("path", "")).resolve() == Path(tags["path"]).resolve()
        ]
        if same:  # the same recording with other options (labels, topics): its frames would count twice
            raise StoreError(
                f"{self.root}: {tags['path']} (sequence {tags['name']}) is already stored with other "
                f"options (label source {same[0].get('label_source')!r}); build into another {self.flags.out}"
            )
        self.check_sensors([tags.get("sensor")])
        return SequenceWriter(self, key, tags, replaces=old)

    def publish(self, tmp: Path, entry: dict, *, replaces: dict | None = None) -> None:
        """Rename a complete temporary folder (:func:`make_temp_folder`) to ``entry['dir']``, then list it."""
        target = self.root / entry["dir"]
        shutil.rmtree(target, ignore_errors=True)  # an orphan from a killed writer: never listed
        os.replace(tmp, target)
        self._add(entry, replaces=replaces)
        (target / TEMP_MARKER).unlink(missing_ok=True)  # listed now: no longer a temporary

    def _add(self, entry: dict, *, replaces: dict | None = None) -> None:
        row = {k: v for k, v in entry.items() if k != "summary"}
        seqs = self.index["sequences"]
        at = next((i for i, e in enumerate(seqs) if replaces is not None and e["key"] == replaces["key"]), None)
        if at is None:
            seqs.append(row)
            self._added.append(row["dir"])
        else:
            seqs[at] = row
        self.index["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        atomic_write_text(self.root / "store.json", json.dumps(self.index, indent=1), fsync=True)

    def rollback(self) -> None:
        """Unlist and remove the sequences this writer added, so a failed command leaves the store as it was.

        (Rebuilt sequences replaced their old folders and stay: only :func:`~lidarodom.data.merge.merge_stores`,
        which never rebuilds, rolls back.)
        """
        if not self._added:
            return
        self.index = copy.deepcopy(self._at_open)
        if self._had_index:
            atomic_write_text(self.root / "store.json", json.dumps(self.index, indent=1), fsync=True)
        else:
            (self.root / "store.json").unlink(missing_ok=True)
        for name in self._added:
            shutil.rmtree(self.root / name, ignore_errors=True)
        self._added = []

    def close(self) -> None:
        if self._lock.closed:
            return
        if not (self.root / "store.json").exists():  # nothing published: leave nothing behind
            if self._made_lock:
                (self.root / ".lock").unlink(missing_ok=True)
            if self._created:
                with contextlib.suppress(OSError):
                    self.root.rmdir()  # only when empty
        fcntl.flock(self._lock, fcntl.LOCK_UN)
        self._lock.close()

    def __enter__(self) -> StoreWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

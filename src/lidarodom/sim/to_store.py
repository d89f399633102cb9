"""Stream simulated drives straight into the dataset store: no scans on disk.

Next to its sequences, a streamed store keeps the simulation's side files, the
KITTI layout without the scans (a few MB)::

    STORE/simulations/<preset>-seed<N>-<sensor>-<hash>/manifest.json
    STORE/simulations/<...>/dataset/sequences/NN/{times.txt, calib.txt, imu.csv}
    STORE/simulations/<...>/dataset/poses/NN.txt

Each drive is a :class:`SimSequence` that reads those files as the KITTI reader
reads a simulated folder (times from ``times.txt``; labels from ``imu.csv``, the
measured columns or with ``labels="imu-true"`` the true ones; role and per-frame
areas from the manifest) and renders its scans on demand.  So a streamed store
equals the store built from the same simulation written in KITTI layout (images,
times, frame numbers, labels, label source, areas, roles, names); only the
sequences' ``format`` (``sim``) and ``path`` (the side-file folder) differ.
:func:`stream_to_store` casts only the rays the data image can use
(:mod:`lidarodom.sim.image_rays`; ``rays="all"`` casts every ray): the images are the
same bit for bit, the frames' other points are never made.

Whoever needs the scans again (KISS-ICP) gets them from :func:`open_sim`, which
re-simulates the drive from the manifest's configuration and refuses when that
would not reproduce it (another simulator version: the fingerprint differs).  With
``truth=False`` it reads no ``imu.csv`` (scans only: labels NaN, source ``none``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from lidarodom.data.store_target import StoreFlags, check_target
from lidarodom.image import ImageSpec
from lidarodom.io_utils import one_line
from lidarodom.sources.base import (
    NO_TRUTH,
    Sequence,
    SourceError,
    check_times,
    read_number_column,
    refuse_truth_options,
)
from lidarodom.sources.manifest import check_manifest, find_manifest, manifest_entry, read_manifest, sequence_tags
from lidarodom.sources.streams import read_gt_csv

__all__ = ["STORE_FLAGS", "SimSequence", "check_store", "open_sim", "side_files_folder", "stream_to_store"]

log = logging.getLogger(__name__)
LABEL_CHOICES = ("auto", "imu", "imu-true")
RAYS_CHOICES = ("image", "all")
# What the store's messages advise: `simulate` names the store --store and has no --force or
# --mix-sensors for it (a simulation of several sensors mixes them by design).
STORE_FLAGS = StoreFlags(out="--store", force=None, mix=None)


class SimSequence(Sequence):
    """Drive ``index`` of a simulation: side files read from ``seq_dir``, scans rendered when asked."""

    format = "sim"
    truth_names = ("imu.csv",)

    def __init__(
        self,
        sim,
        index: int,
        seq_dir: str | os.PathLike,
        manifest: dict,
        *,
        labels: str = "imu",
        cast_mask=None,
        manifest_where: str = "",
        truth: bool = True,
    ) -> None:
        """``cast_mask``: render only the rays it picks (:class:`~lidarodom.sim.image_rays.ImageRays`
        when only the data image is kept); None: whole scans.  ``manifest``: the side files'
        manifest.json (checked by :func:`~lidarodom.sources.manifest.check_manifest`), read from
        ``manifest_where`` (default: three folders above ``seq_dir``).  ``truth=False``: scans
        only, ``imu.csv`` is never read."""
        super().__init__()
        self.truth = truth
        refuse_truth_options(truth, where=seq_dir, labels=(labels, "imu"))
        self._cast_mask = cast_mask
        if labels not in LABEL_CHOICES:
            raise SourceError(f"{seq_dir}: labels must be one of {', '.join(LABEL_CHOICES)}, not {labels!r}")
        self._sim, self._index = sim, index
        self.path = Path(seq_dir)
        self.name = sim.drives[index].config.sequence
        times_path = self.path / "times.txt"
        self.times = check_times(read_number_column(times_path), where=str(times_path))
        self.times_file = times_path
        self.frame_numbers = np.arange(len(self.times), dtype=np.int64)
        where = manifest_where or str(self.path.parent.parent.parent / "manifest.json")
        tags = sequence_tags(
            check_manifest(manifest, where=where), self.name, frames=self.frame_numbers, where=where, required=True
        )
        self.role, self.areas = tags.role, tags.areas
        # the drive's own sensor (each drive may carry its own, preset wide): the simulation renders its scans
        self.sensor = sim.drives[index].sensor.name
        self.label_mode, self.stream = NO_TRUTH, None
        if truth:
            self.label_mode = "imu" if labels == "auto" else labels
            suffix = "_true" if self.label_mode == "imu-true" else ""
            self.stream = read_gt_csv(
                self.path / "imu.csv", source=self.label_mode, columns=("speed" + suffix, "yaw_rate" + suffix)
            )

    def read_points(self, i: int) -> np.ndarray:
        return self._sim.render(self._index, int(self.frame_numbers[i]), cast_mask=self._cast_mask).points

    def key_options(self) -> dict:
        return {"labels": self.label_mode}  # NO_TRUTH when scans only: never a labelled key

    def tags(self) -> dict:
        if not self.truth:
            return super().tags()
        return {**super().tags(), "label_source_file": str(self.path / "imu.csv")}


def _manifest_path(path: Path) -> Path:
    found = find_manifest(path)
    if found is None:
        raise SourceError(f"{path}: no manifest.json here or above; not the side files of a simulation")
    return found


def open_sim(
    path: str | os.PathLike, *, labels: str = "auto", sequences: list[str] | None = None, truth: bool = True
) -> list[SimSequence]:
    """Re-simulate the drives whose side files are at ``path`` (their folder or one sequence folder).

    Builds the town and plans the drives again from the manifest's configuration
    (seconds; ~10 s for the paper preset), then checks each drive's fingerprint:
    a simulator that would render other scans raises :class:`SourceError`.
    ``truth=False``: scans only, no ``imu.csv`` read (``labels=`` refused, before the re-simulation).
    """
    from lidarodom.sim.simulate import SimConfig, Simulation
    from lidarodom.sim.writer import drive_fingerprint

    refuse_truth_options(truth, where=path, labels=(labels, "auto"))
    # SimSequence's own default (imu) when scans only: labels="auto" is no truth option given
    label_opts = {"labels": labels} if truth else {"truth": False}
    path = Path(path)
    manifest_path = _manifest_path(path)
    root = manifest_path.parent
    manifest = read_manifest(manifest_path)  # every entry checked before the (slow) re-simulation
    try:
        sim = Simulation(SimConfig(**manifest["config"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise SourceError(
            f"{manifest_path}: not a simulation manifest this lidarodom can replay ({one_line(exc)})"
        ) from None
    wanted = set(sequences or [])
    if path != root and path.parent.name == "sequences":
        wanted.add(path.name)
    out = []
    for i, drive in enumerate(sim.drives):
        name = drive.config.sequence
        if wanted and name not in wanted:
            continue
        entry = manifest_entry(manifest, name)
        if entry is None:
            raise SourceError(f"{manifest_path}: the simulation manifest lists no sequence {name!r}")
        if entry.get("fingerprint") != drive_fingerprint(sim, i):
            raise SourceError(
                f"{manifest_path}: sequence {name}: re-simulating does not reproduce the stored drive (the "
                "simulator changed since it was streamed), so its raw scans cannot be recovered; simulate it "
                "again in KITTI layout (lidarodom simulate --out) for baselines that need raw scans"
            )
        seq_dir = root / "dataset" / "sequences" / name
        out.append(SimSequence(sim, i, seq_dir, manifest, manifest_where=str(manifest_path), **label_opts))
    if not out:
        raise SourceError(f"{root}: none of the sequences {sorted(wanted)} is in the simulation")
    return out


def _config_hash(sim) -> str:
    blob = json.dumps(sim.config.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha1(blob.encode()).hexdigest()[:8]


def side_files_folder(store: str | os.PathLike, sim) -> Path:
    """Where a simulation's side files go inside ``store`` (one folder per configuration)."""
    cfg = sim.config
    return Path(store) / "simulations" / f"{cfg.preset}-seed{cfg.seed}-{cfg.sensor}-{_config_hash(sim)}"


def _write_side_files(sim, folder: Path) -> dict:
    """Write the side files unless the same simulation already wrote them; returns the manifest."""
    from lidarodom.sim.writer import drive_fingerprint, write_kitti_dataset

    existing = folder / "manifest.json"
    if existing.is_file():
        manifest = read_manifest(existing)
        now = {d.config.sequence: drive_fingerprint(sim, i) for i, d in enumerate(sim.drives)}
        stored = {name: (manifest_entry(manifest, name) or {}).get("fingerprint") for name in now}
        if stored == now:
            return manifest
        raise ValueError(
            f"{folder}: holds a streamed simulation of the same configuration by another "
            "simulator version (fingerprints differ); stream into another --store"
        )
    return write_kitti_dataset(sim, folder, scans=False)


def _wanted_drives(sim, drives: Iterable[str] | None) -> set[str]:
    ids = [d.config.sequence for d in sim.drives]
    if drives is None:
        return set(ids)
    if isinstance(drives, str):
        raise ValueError(f"drives {drives!r}: give a list of sequence ids, e.g. [{drives!r}]")
    wanted = {str(d) for d in drives}
    if not wanted:
        raise ValueError(f"drives: none named (the simulation has {', '.join(ids)})")
    if unknown := sorted(wanted - set(ids)):
        raise ValueError(f"drives {', '.join(unknown)}: not in this simulation (it has {', '.join(ids)})")
    return wanted


def stream_to_store(
    sim,
    store: str | os.PathLike,
    *,
    spec: ImageSpec = ImageSpec(),
    image_dtype: str = "float16",
    labels: str = "imu",
    rays: str = "image",
    on_progress: Callable[[str, int, int], None] | None = None,
    drives: Iterable[str] | None = None,
):
    """Render every drive of ``sim`` straight into the store at ``store``; returns (side folder, reports).

    ``drives``: only the drives with these sequence ids (each is the same drive as in the
    whole simulation: drives are planned from their index, not from what else is rendered);
    ValueError naming any id the simulation does not have.

    ``rays="image"`` (the default) casts only the rays the data image of ``spec`` can use
    (:mod:`lidarodom.sim.image_rays`: 42 % of a VLP-16 scan for the paper's image); the
    images are bit for bit those of whole scans.  ``rays="all"`` casts every ray.

    Appendable and idempotent like ``lidarodom build``: drives already streamed with
    the same configuration, labels and spec are reported as ``already in store``.
    ``on_progress(sequence, done, total)`` is called every chunk of frames.
    """
    from lidarodom.data.build import build_store
    from lidarodom.sim.image_rays import ImageRays

    if rays not in RAYS_CHOICES:
        raise ValueError(f"rays must be one of {', '.join(RAYS_CHOICES)}, not {rays!r}")
    wanted = _wanted_drives(sim, drives)  # before anything is written
    # A simulation whose drives carry several sensors (preset wide) is a sensor-randomised
    # training set by design: its store holds them all.
    sensors = [d.sensor.name for d in sim.drives if d.config.sequence in wanted]
    mixed = len(set(sensors)) > 1
    check_store(store, spec=spec, image_dtype=image_dtype, sensors=sensors, mix_sensors=mixed)
    cast_mask = ImageRays(spec) if rays == "image" else None
    store, folder = Path(store), side_files_folder(store, sim)
    made = [p for p in (folder, folder.parent, store) if not p.exists()]  # what a failure must not leave
    try:
        manifest = _write_side_files(sim, folder)
        sequences = [
            SimSequence(
                sim,
                i,
                folder / "dataset" / "sequences" / d.config.sequence,
                manifest,
                labels=labels,
                cast_mask=cast_mask,
                manifest_where=str(folder / "manifest.json"),
            )
            for i, d in enumerate(sim.drives)
            if d.config.sequence in wanted
        ]
        # One worker: rendering is the cost (~20 ms a frame against <1 ms for the image) and
        # the simulation is not known to be thread-safe; strict: a failed render is an error.
        reports = build_store(
            sequences,
            store,
            spec=spec,
            image_dtype=image_dtype,
            workers=1,
            strict=True,
            on_progress=on_progress,
            mix_sensors=mixed,
            flags=STORE_FLAGS,
        )
    except Exception:
        _drop_unused(folder, made, store)
        raise
    log.info("streamed %d frames into %s", sum(len(s) for s in sequences), store)
    return folder, reports


def check_store(
    store: str | os.PathLike, *, spec: ImageSpec, image_dtype: str, sensors: Iterable[str] = (), mix_sensors=False
) -> None:
    """Every refusal of streaming into ``store``, decided before anything is simulated or written
    (StoreError, a ValueError, advising ``simulate``'s own flags)."""
    check_target(store, spec=spec, image_dtype=image_dtype, flags=STORE_FLAGS, sensors=sensors, mix_sensors=mix_sensors)


def _drop_unused(folder: Path, made: list[Path], store: Path) -> None:
    """After a failed stream, remove what it made (the side-file ``folder``, ``simulations/``, the store
    folder), unless the store lists a sequence that reads the side files (one streamed before the failure)."""
    index = store / "store.json"
    try:
        listed = [str(e.get("path", "")) for e in json.loads(index.read_text())["sequences"]] if index.is_file() else []
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return  # not sure what the store uses: keep everything
    if folder in made and not any(p.startswith(str(folder)) for p in listed):
        shutil.rmtree(folder, ignore_errors=True)
    for path in (folder.parent, store):
        if path in made:
            with contextlib.suppress(OSError):
                path.rmdir()  # only when empty

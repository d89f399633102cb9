"""The simulator's ``manifest.json`` (lidarodom.sim.writer), one validation for every reader.

Both readers of a simulated recording take their roles, areas and sensor from it: the KITTI
reader (:mod:`lidarodom.sources.kitti`, a simulation written in KITTI layout) and the streamed
store's side files (:mod:`lidarodom.sim.to_store`).  :func:`read_manifest` checks the whole
file before either uses it, so a malformed entry (``"sequences": [1, 2]``, ``"sequence":
null``, a role that is not text) is an error naming the file and the field, never roles and
areas silently dropped.

``sequences`` is a list of objects, each naming its sequence by ``sequence`` (or ``name``,
``id``), or an object keyed by sequence name; an entry may carry ``role`` (text),
``frame_areas`` (one character per frame, or a list) or ``areas``, or ``area_segments``
([{"area", "first", "last"}]).

Both readers find the file with :func:`find_manifest` and take a sequence's role, areas and
sensor with :func:`sequence_tags`, so they agree on where the file is looked for, on how an
entry is matched ("05" is 5), and on the areas covering every listed frame; the streamed
store's reader only also requires its sequence's entry and areas (``required=True``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lidarodom.io_utils import json_type
from lidarodom.sources.base import SourceError

__all__ = [
    "SequenceTags",
    "check_manifest",
    "find_manifest",
    "manifest_areas",
    "manifest_entry",
    "manifest_sensor",
    "read_manifest",
    "sequence_tags",
]

_NAME_KEYS = ("sequence", "name", "id")
# A manifest sits at the simulation's root: ROOT/dataset/sequences/NN is three folders below it.
SEARCH_LEVELS = 4


def find_manifest(path: str | os.PathLike, *, levels: int = SEARCH_LEVELS) -> Path | None:
    """The ``manifest.json`` in folder ``path`` or in one of the ``levels`` folders above it, or None."""
    path = Path(path)
    for folder in [path, *list(path.parents)[:levels]]:
        if (folder / "manifest.json").is_file():
            return folder / "manifest.json"
    return None


@dataclass(frozen=True)
class SequenceTags:
    """What a checked manifest says of one sequence: its role, per-frame areas and sensor."""

    role: str  # '' when not listed
    areas: np.ndarray | None  # one tag per listed frame; None when the entry has none
    sensor: str  # a lidarodom.sensors name: the entry's, else the manifest's, else hdl64e


def sequence_tags(
    manifest: dict, name: str, *, frames: np.ndarray, where: str = "manifest.json", required: bool = False
) -> SequenceTags:
    """The tags of sequence ``name`` whose listed frames are ``frames`` (frame numbers).

    The areas must cover every listed frame (a partial download lists fewer, never more);
    ``required``: the sequence must be listed and have areas (a streamed store's side files).
    SourceError naming ``where`` and the field otherwise.
    """
    entry = manifest_entry(manifest, name)
    if entry is None and required:
        raise SourceError(f"{where}: the simulation manifest lists no sequence {name!r}")
    entry = entry or {}
    areas = manifest_areas(entry, f"{where}: sequence {name}")
    if areas is None and required:
        raise SourceError(f"{where}: sequence {name} has no 'frame_areas' (one area tag per frame)")
    frames = np.asarray(frames, dtype=np.int64)
    if areas is not None and frames.size:
        if len(areas) <= int(frames.max()):
            raise SourceError(f"{where}: sequence {name}: {len(areas)} area tags for frames up to {int(frames.max())}")
        areas = areas[frames]
    # a drive's own sensor first: the wide preset's manifest says "mixed" and names each drive's
    sensor = manifest_sensor({"sensor": entry.get("sensor") or manifest.get("sensor")}, where=where)
    return SequenceTags(entry.get("role") or "", areas, sensor)


def read_manifest(path: str | os.PathLike) -> dict:
    """Load and check a manifest (:func:`check_manifest`); SourceError naming the file otherwise."""
    path = Path(path)
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SourceError(f"{path}: not valid JSON ({exc})") from None
    return check_manifest(manifest, where=str(path))


def check_manifest(manifest, *, where: str = "manifest.json") -> dict:
    """The manifest itself when every field the readers use is well formed; SourceError naming the field."""
    if not isinstance(manifest, dict):
        raise SourceError(
            f"{where}: the file holds {json_type(manifest, article=True)}, expected an object with 'sequences'"
        )
    if manifest.get("sensor") is not None and not isinstance(manifest["sensor"], str):
        raise SourceError(
            f"{where}: 'sensor' is {json_type(manifest['sensor'], article=True)}; it must name a sensor, e.g. vlp16"
        )
    seqs = manifest.get("sequences", [])
    if isinstance(seqs, dict):
        items = [(str(name), entry, f"sequences[{name!r}]") for name, entry in seqs.items()]
    elif isinstance(seqs, list):
        items = [
            (_entry_name(entry, f"{where}: sequences[{k}]"), entry, f"sequences[{k}]") for k, entry in enumerate(seqs)
        ]
    else:
        raise SourceError(
            f"{where}: 'sequences' is {json_type(seqs, article=True)}; it must be a list of objects or an object"
        )
    seen: set[str] = set()
    for name, entry, field in items:
        if not isinstance(entry, dict):
            raise SourceError(
                f"{where}: {field} is {json_type(entry, article=True)}, expected an object with 'sequence', "
                "'role' and 'frame_areas'"
            )
        if _canonical(name) in seen:
            raise SourceError(f"{where}: sequence {name} is listed twice; list each sequence once")
        seen.add(_canonical(name))
        role = entry.get("role")
        if role is not None and not isinstance(role, str):
            raise SourceError(
                f"{where}: sequence {name}: 'role' is {json_type(role, article=True)}; it must be text such as train"
            )
        manifest_areas(entry, f"{where}: sequence {name}")
    return manifest


def _entry_name(entry, where: str) -> str:
    if not isinstance(entry, dict):
        return ""  # refused by the caller, naming the entry
    key = next((k for k in _NAME_KEYS if k in entry), "sequence")
    name = entry.get(key)
    if isinstance(name, bool) or not isinstance(name, (str, int)) or str(name) == "":
        shown = "missing" if key not in entry else f"is {json_type(name, article=True)}"
        raise SourceError(f"{where}: '{key}' {shown}; it must name the sequence's folder, e.g. \"00\"")
    return str(name)


def _canonical(name: str) -> str:
    return str(int(name)) if name.isdigit() else name  # "0" and "00" name the same folder


def manifest_entry(manifest: dict, name: str) -> dict | None:
    """The entry of sequence ``name`` in a checked manifest ("05" matches 5), or None when it has none."""
    seqs = manifest.get("sequences", [])
    items = seqs.items() if isinstance(seqs, dict) else ((_entry_name(e, ""), e) for e in seqs)
    return next((entry for key, entry in items if _canonical(str(key)) == _canonical(name)), None)


def manifest_sensor(manifest: dict, *, where: str = "manifest.json") -> str:
    """The manifest's sensor (the simulator writes one), else the KITTI car's HDL-64E."""
    from lidarodom.sensors import get_sensor

    name = manifest.get("sensor") or "hdl64e"
    try:
        return get_sensor(str(name)).name
    except ValueError as exc:
        raise SourceError(f"{where}: 'sensor': {exc}") from None


def manifest_areas(entry: dict, where: str = "manifest.json") -> np.ndarray | None:
    """Per-frame area tags: ``frame_areas`` (one character per frame, or a list), ``areas``,
    or ``area_segments`` ([{"area", "first", "last"}]); SourceError naming the field when malformed."""
    field = "frame_areas" if "frame_areas" in entry else "areas"
    areas = entry.get(field)
    if isinstance(areas, str):
        return np.array(list(areas))
    if areas is not None:
        if not isinstance(areas, list) or not all(isinstance(a, str) for a in areas):
            raise SourceError(
                f"{where}: '{field}' must be a string or a list of strings, not {json_type(areas, article=True)}"
            )
        return np.asarray(areas, dtype=str)
    segments = entry.get("area_segments")
    if segments:
        try:
            bounds = [(int(seg["first"]), int(seg["last"]), str(seg["area"])) for seg in segments]
        except (TypeError, KeyError, ValueError):
            raise SourceError(
                f'{where}: \'area_segments\' must be a list of {{"area", "first", "last"}} objects'
            ) from None
        if any(a < 0 or b < a for a, b, _ in bounds):
            raise SourceError(f"{where}: 'area_segments' need 0 <= first <= last")
        out = np.full(max(b for _, b, _ in bounds) + 1, "", dtype=object)
        for a, b, area in bounds:
            out[a : b + 1] = area
        return out.astype(str)
    return None

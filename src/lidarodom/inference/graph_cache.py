"""The exported ONNX graph of a checkpoint, cached beside it: ``lidarodom live best.pt`` starts in seconds.

Exporting and quantising a checkpoint takes 5-10 s on a 2-core CPU, on every start.
:func:`cached_graph` writes the graph once, beside the checkpoint, as
``best.pt.onnx-int8-<key>.onnx`` (or ``-onnx-`` for fp32), where ``<key>`` hashes
the checkpoint's bytes together with everything that shapes the graph: the backend,
the calibration (``CALIBRATION_PAIRS`` synthetic pairs), this format's version and the
versions of lidarodom, torch and ONNX Runtime.  A changed checkpoint or an upgrade
gives another key, so a stale graph is never used; older graphs of the same checkpoint
file are removed when a new one is written.  The write is atomic
(:func:`lidarodom.io_utils.atomic_write_bytes`), so a start that is killed midway
leaves no half-written graph.  A folder that cannot be written to only costs the
cache: the graph is then exported in memory, as before.  A cached graph that no longer
loads (cut off or corrupted after it was written) is not replaced behind the user's back:
:func:`unreadable_cached_graph` names it, so the caller can say whose file it is.

The bundled model's graphs never go into the installed package (a read-only site-packages,
or a checkout that a start would dirty): they go to the user's cache folder
(``platformdirs.user_cache_path("lidarodom") / "graphs"``, e.g. ``~/.cache/lidarodom/graphs``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

from lidarodom.inference.backends import CALIBRATION_PAIRS

__all__ = ["CACHE_FORMAT", "cache_key", "cached_graph", "cached_graph_path", "unreadable_cached_graph"]

log = logging.getLogger(__name__)
# Bump when the export or the quantisation changes what the graph holds
# (2: corrnet's correlation features are dequantised once, export/quantise.py; 3: 7-bit int8 weights,
# and the checkpoint's sensors in the metadata; 4: int8 calibrated on pairs up to 3 m a scan).
CACHE_FORMAT = 4
_ONNX_BACKENDS = ("onnx", "onnx-int8")


def _settings(backend: str) -> dict:
    from importlib.metadata import version

    from lidarodom import __version__

    return {
        "format": CACHE_FORMAT,
        "backend": backend,
        "calibration": f"synthetic:{CALIBRATION_PAIRS}" if backend == "onnx-int8" else None,
        "lidarodom": __version__,
        "torch": version("torch"),  # from the package metadata: a cached start never imports torch
        "onnxruntime": version("onnxruntime"),
    }


def cache_key(checkpoint: str | os.PathLike, backend: str) -> str:
    """Hex digest of the checkpoint's bytes and the export settings (16 characters)."""
    digest = hashlib.sha256(json.dumps(_settings(backend), sort_keys=True).encode())
    with open(checkpoint, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:16]


def cached_graph_path(checkpoint: str | os.PathLike, backend: str, key: str | None = None) -> Path:
    """Where the graph of ``checkpoint`` for ``backend`` is cached (it may not exist yet)."""
    if backend not in _ONNX_BACKENDS:
        raise ValueError(f"only the ONNX backends {_ONNX_BACKENDS} have a cached graph, not {backend!r}")
    checkpoint = Path(checkpoint)
    key = key or cache_key(checkpoint, backend)
    return _cache_folder(checkpoint) / f"{checkpoint.name}.{backend}-{key}.onnx"


def _cache_folder(checkpoint: Path) -> Path:
    """Beside the checkpoint, or the user's cache folder for one inside the installed package."""
    package = Path(__file__).resolve().parents[1]  # src/lidarodom (or site-packages/lidarodom)
    if checkpoint.resolve().is_relative_to(package):
        from platformdirs import user_cache_path

        return user_cache_path("lidarodom") / "graphs"
    return checkpoint.parent


def cached_graph(checkpoint: str | os.PathLike, backend: str, export: Callable[[], bytes]) -> tuple[Path | bytes, bool]:
    """(the graph, True) from the cache, or (``export()``'s graph, False) after writing it to the cache.

    The graph comes back as the cache file's path, or as bytes when the folder is
    not writable.
    """
    from lidarodom.io_utils import atomic_write_bytes

    path = cached_graph_path(checkpoint, backend)
    if path.is_file():
        log.info("using the cached graph %s", path)
        return path, True
    graph = export()
    try:
        atomic_write_bytes(path, graph)
    except OSError as exc:
        log.warning("cannot cache the exported graph beside %s (%s); exporting on every start", checkpoint, exc)
        return graph, False
    for stale in path.parent.glob(f"{Path(checkpoint).name}.{backend}-*.onnx"):  # this checkpoint's only
        if stale != path:
            stale.unlink(missing_ok=True)
    return path, False


def unreadable_cached_graph(checkpoint: str | os.PathLike, backend: str) -> Path | None:
    """The cached graph of ``checkpoint`` for ``backend`` if one exists and ONNX Runtime cannot run it, else None.

    For after a cached start failed: it tells a broken cache file from a broken checkpoint
    (a hit is not checked on every start, which would parse the graph twice).
    """
    if backend not in _ONNX_BACKENDS:
        return None
    from lidarodom.export import onnx_session, session_info

    try:
        if str(checkpoint) == "default":
            from lidarodom.models.bundled import resolve_model_path

            checkpoint = resolve_model_path(checkpoint)
        path = cached_graph_path(checkpoint, backend)
    except (OSError, ValueError):  # no checkpoint to hash: the failure is not the cache's
        return None
    if not path.is_file():
        return None
    try:
        session_info(onnx_session(path))
    except ValueError:
        return path
    return None

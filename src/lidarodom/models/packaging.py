"""A training checkpoint made into a model to ship: the slim copy that becomes ``default.pt``.

How the shipped file was made is ``models/bundled/README.md`` (the commands) and
``models/bundled/provenance.json`` (the stages, their hashes and store seeds, as data).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

from lidarodom.models.checkpoint import load_checkpoint, save_checkpoint
from lidarodom.models.locate import DEFAULT_MODEL, bundled_model_path

__all__ = ["MAX_BUNDLED_BYTES", "package_checkpoint"]

log = logging.getLogger(__name__)

MAX_BUNDLED_BYTES = 10 * 1024 * 1024  # the wheel carries it: 10 MB at most


def package_checkpoint(source: str | os.PathLike, dest: str | os.PathLike) -> Path:
    """A slim copy of a training checkpoint for shipping: weights, spec, normalisation, provenance.

    The optimiser, schedule and random states (needed only to resume a run) are dropped; a
    copy over :data:`MAX_BUNDLED_BYTES` is removed again and raises ValueError.  Example:
    ``package_checkpoint("run/best.pt", "src/lidarodom/models/bundled/default.pt")``.
    """
    ckpt = load_checkpoint(source)
    slim = type(ckpt)(
        **{
            **ckpt.__dict__,
            "config": _pinned_init(ckpt.config),
            "optimizer_state": None,
            "schedule_state": None,
            "rng_state": None,
        },
    )
    path = save_checkpoint(slim, dest)
    size = path.stat().st_size
    if size > MAX_BUNDLED_BYTES:
        path.unlink()
        raise ValueError(f"{source}: {size} bytes slim, over the {MAX_BUNDLED_BYTES}-byte bundle limit")
    log.info("packaged %s as %s (%d bytes)", source, path, size)
    return path


def _pinned_init(config: dict) -> dict:
    """A run fine-tuned from ``default`` names the bundled file by its sha256 (the file installed
    when packaging, which must be the one it started from): once packaged in its place,
    ``default`` would name the model itself."""
    model = dict(config.get("model") or {})
    if model.get("init") != DEFAULT_MODEL:
        return config
    digest = hashlib.sha256(bundled_model_path().read_bytes()).hexdigest()
    return {**config, "model": {**model, "init": f"{DEFAULT_MODEL}@sha256:{digest}"}}

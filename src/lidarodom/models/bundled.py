"""The model shipped inside the package: ``default`` wherever a checkpoint path is asked for.

``load_checkpoint("default")``, ``Predictor.from_checkpoint("default")``,
``lidarodom evaluate default DATA``, ``lidarodom live default``, ``lidarodom train STORE
--init default``.  The file is ``models/bundled/default.pt`` (package data); its recipe and
the command that produced it are in ``models/bundled/README.md`` and docs/training.md.
A file literally named ``default`` is reached as ``./default``.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "BUNDLED_DIR",
    "DEFAULT_MODEL",
    "MAX_BUNDLED_BYTES",
    "bundled_model_path",
    "package_checkpoint",
    "resolve_model_path",
]

BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"
DEFAULT_MODEL = "default"
MAX_BUNDLED_BYTES = 10 * 1024 * 1024  # the wheel carries it: 10 MB at most


def bundled_model_path(name: str = DEFAULT_MODEL) -> Path:
    """The bundled checkpoint ``name`` (``default``); FileNotFoundError if this install has none."""
    path = BUNDLED_DIR / f"{name}.pt"
    if not path.is_file():
        known = sorted(p.stem for p in BUNDLED_DIR.glob("*.pt"))
        raise FileNotFoundError(
            f"no bundled model {name!r} in {BUNDLED_DIR} (bundled: {', '.join(known) or 'none'}); "
            "pass a checkpoint path instead"
        )
    return path


def resolve_model_path(path: str | os.PathLike) -> Path:
    """``default`` -> the bundled checkpoint; any other value is a path, returned as given."""
    return bundled_model_path() if str(path) == DEFAULT_MODEL else Path(path)


def package_checkpoint(source: str | os.PathLike, dest: str | os.PathLike) -> Path:
    """A slim copy of a training checkpoint for shipping: weights, spec, normalisation, provenance.

    The optimiser, schedule and random states (needed only to resume a run) are dropped.
    """
    from lidarodom.models.checkpoint import load_checkpoint, save_checkpoint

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
    return path


def _pinned_init(config: dict) -> dict:
    """A run fine-tuned from ``default`` names the bundled file by its sha256 (the file installed
    when packaging, which must be the one it started from): once packaged in its place,
    ``default`` would name the model itself."""
    import hashlib

    model = dict(config.get("model") or {})
    if model.get("init") != DEFAULT_MODEL:
        return config
    digest = hashlib.sha256(bundled_model_path().read_bytes()).hexdigest()
    return {**config, "model": {**model, "init": f"{DEFAULT_MODEL}@sha256:{digest}"}}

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

__all__ = ["BUNDLED_DIR", "DEFAULT_MODEL", "bundled_model_path", "resolve_model_path"]

BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"
DEFAULT_MODEL = "default"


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

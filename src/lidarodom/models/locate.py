"""Where a checkpoint named on a command line is: the word ``default`` means the bundled file.

The lowest piece of the bundled model's code: :mod:`lidarodom.models.checkpoint` reads through
it and :mod:`lidarodom.models.packaging` writes through it, so neither needs the other's module
to find the file (``lidarodom.models.bundled`` gathers the public names).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["BUNDLED_DIR", "DEFAULT_MODEL", "PROVENANCE_FILE", "bundled_model_path", "resolve_model_path"]

BUNDLED_DIR = Path(__file__).resolve().parent / "bundled"
DEFAULT_MODEL = "default"
PROVENANCE_FILE = BUNDLED_DIR / "provenance.json"  # how default.pt was made, as data


def bundled_model_path(name: str = DEFAULT_MODEL) -> Path:
    """The bundled checkpoint ``name`` (``default``); FileNotFoundError if this install has none.

    Example: ``bundled_model_path().name == "default.pt"``.
    """
    path = BUNDLED_DIR / f"{name}.pt"
    if not path.is_file():
        known = sorted(p.stem for p in BUNDLED_DIR.glob("*.pt"))
        raise FileNotFoundError(
            f"no bundled model {name!r} in {BUNDLED_DIR} (bundled: {', '.join(known) or 'none'}); "
            "pass a checkpoint path instead"
        )
    return path


def resolve_model_path(path: str | os.PathLike) -> Path:
    """``default`` -> the bundled checkpoint; any other value is a path, returned as given.

    A file literally named ``default`` is reached as ``./default``.
    """
    return bundled_model_path() if str(path) == DEFAULT_MODEL else Path(path)

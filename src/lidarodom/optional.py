"""Optional dependencies: import one, or raise ImportError with the pip command that installs it."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["require"]


def require(module: str, *, extra: str, purpose: str | None = None) -> ModuleType:
    """Import ``module`` or raise ImportError naming the extra, e.g. ``pip install 'lidarodom[onnx]'``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        what = purpose or f"this needs the optional package '{module.split('.')[0]}'"
        raise ImportError(f"{what}: pip install 'lidarodom[{extra}]' ({exc})") from None

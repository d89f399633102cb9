"""Lazy re-exports for package ``__init__`` files: a name's module is imported on first use.

Importing ``lidarodom`` or one of its layers must stay cheap (no torch, no numba
compile) for a user who only wants, say, the store; PEP 562 module ``__getattr__``.

``dir()`` is what ``help()`` walks: pydoc fetches every name ``dir(package)`` lists, which
imports each export's module.  A subpackage lists its exports (its help documents them); the
top package passes ``in_dir=False``, so ``help(lidarodom)`` is its docstring, the map, and
imports nothing (its ``__all__`` still names every export, for ``from lidarodom import *``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(
    package: str, exports: dict[str, str], *, in_dir: bool = True
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """(``__getattr__``, ``__dir__``) for ``package`` whose public ``name`` lives in module ``exports[name]``.

    ``in_dir=False``: ``dir(package)`` leaves the exports out, even once loaded, so that
    ``help(package)`` stays the package's docstring and never imports them.
    """

    def __getattr__(name: str) -> object:
        """Import the module of the lazy export ``name`` on first use, and keep the value."""
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module), name)
        globals_of_package = importlib.import_module(package).__dict__
        globals_of_package[name] = value  # later look-ups skip __getattr__
        return value

    def __dir__() -> list[str]:
        """The package's names; its lazy exports too unless it lists them in ``__all__`` only."""
        own = set(importlib.import_module(package).__dict__)
        return sorted(own | set(exports)) if in_dir else sorted(own - set(exports))

    return __getattr__, __dir__

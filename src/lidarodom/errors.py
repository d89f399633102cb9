"""The one base class of lidarodom's own exceptions.

Every error the library raises on purpose (a bad recording, store, checkpoint, option ...)
derives from :class:`LidarodomError` *and* from the built-in class it has always had
(``ValueError`` for bad input, ``RuntimeError`` for a failed run), so that both
``except LidarodomError`` and a caller's existing ``except ValueError`` catch it.
The command line turns a ``LidarodomError`` into a one-line message and exit code 1.
"""

from __future__ import annotations

__all__ = ["LidarodomError"]


class LidarodomError(Exception):
    """An error of lidarodom's own: its message names the file, frame or field and what is wrong."""

"""Which lidarodom wrote a file: its version, and its git commit when it runs from a checkout.

The commit is read from the checkout's ``.git`` files directly (HEAD, the branch's ref or
``packed-refs``): no subprocess, and nothing at all when the package is not in a checkout (an
installed wheel): the commit is then None.  Any trouble reading it gives None, never an error,
since a stamp must not stop a checkpoint from being saved.
"""

from __future__ import annotations

import logging
import re
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = ["checkout_commit", "lidarodom_version", "written_by"]

log = logging.getLogger(__name__)

# src/lidarodom/models/stamp.py -> the checkout root, three folders up (an editable install)
_CHECKOUT = Path(__file__).resolve().parents[3]
_SHA = re.compile(r"^[0-9a-f]{40}([0-9a-f]{24})?$")


def lidarodom_version() -> str | None:
    """The installed lidarodom's version, e.g. ``0.1.0``; None when the package is not installed."""
    try:
        return version("lidarodom")
    except PackageNotFoundError:
        return None


def checkout_commit(root: Path | None = None) -> str | None:
    """The commit checked out at ``root`` (default: the checkout this package runs from), or None.

    Example: ``checkout_commit(Path("/nowhere")) is None``.
    """
    git = (_CHECKOUT if root is None else Path(root)) / ".git"
    try:
        if git.is_file():  # a worktree or submodule: "gitdir: PATH"
            text = git.read_text().strip()
            if not text.startswith("gitdir:"):
                return None
            git = (git.parent / text.removeprefix("gitdir:").strip()).resolve()
        if not (git / "HEAD").is_file():
            return None
        head = (git / "HEAD").read_text().strip()
        if not head.startswith("ref:"):
            return head if _SHA.match(head) else None  # a detached HEAD
        return _ref_commit(git, head.removeprefix("ref:").strip())
    except (OSError, UnicodeDecodeError) as exc:
        log.debug("no git commit read from %s: %s", git, exc)
        return None


def _ref_commit(git: Path, ref: str) -> str | None:
    """The commit of ``ref`` (``refs/heads/main``): its loose file, else its line in packed-refs."""
    common = git
    if (git / "commondir").is_file():  # a worktree keeps its branches in the main repository
        common = (git / (git / "commondir").read_text().strip()).resolve()
    for base in dict.fromkeys((git, common)):
        loose = base / ref
        if loose.is_file():
            sha = loose.read_text().strip()
            return sha if _SHA.match(sha) else None
    packed = common / "packed-refs"
    if packed.is_file():
        for line in packed.read_text().splitlines():
            sha, _, name = line.partition(" ")
            if name.strip() == ref and _SHA.match(sha):
                return sha
    return None


def written_by() -> dict[str, str | None]:
    """``{"lidarodom": version, "commit": sha or None}``: the stamp a checkpoint carries."""
    return {"lidarodom": lidarodom_version(), "commit": checkout_commit()}

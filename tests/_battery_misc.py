"""Round two of the bad-input battery: misc."""

from __future__ import annotations

from _battery import Case

CASES: dict[str, Case] = {}

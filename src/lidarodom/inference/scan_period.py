"""The scan period of a live recording, learned from its stamps (any rate, 5-20 Hz and beyond).

A network reads the motion per scan (lidarodom.labels, "The scan rate"), so the predictor
needs each pair's period.  Logged stamps jitter by milliseconds around a steady rotation,
so the period is that of the whole-Hz rate nearest the median of the recent steps
(``labels.nominal_period``), not the step itself.  A step longer than
1.5 periods is a lost scan or a restart: the pair is not one scan's motion, and the
predictor starts over.  Before any period is known, steps up to 1.5 periods of the slowest
rate served (5 Hz) pass.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from lidarodom.labels import set_rate_period

__all__ = ["FIRST_MAX_GAP_S", "GAP_FACTOR", "ScanPeriod"]

GAP_FACTOR = 1.5  # a step over this many periods is a gap
FIRST_MAX_GAP_S = 0.3  # 1.5 periods at 5 Hz
WINDOW = 16  # steps in the running median


class ScanPeriod:
    """The running scan period; ``max_gap_s`` fixes the gap rule instead of following the period."""

    def __init__(self, max_gap_s: float | None = None) -> None:
        if max_gap_s is not None and not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be positive or None, got {max_gap_s}")
        self.max_gap_s = max_gap_s
        self._steps: deque[float] = deque(maxlen=WINDOW)

    def reset(self) -> None:
        self._steps.clear()

    @property
    def period(self) -> float | None:
        """The current period [s]: the set rate in whole Hz nearest the median step (``labels.nominal_period``);
        None before the first accepted step."""
        return set_rate_period(float(np.median(self._steps))) if self._steps else None

    def observe(self, dt: float) -> float | None:
        """The period to read the pair ``dt`` seconds long at, or None when the pair is a gap (or not forward)."""
        current = self.period
        if self.max_gap_s is not None:
            limit = self.max_gap_s
        else:
            limit = FIRST_MAX_GAP_S if current is None else GAP_FACTOR * current
        if not 0.0 < dt <= limit:
            return None
        self._steps.append(float(dt))
        return self.period

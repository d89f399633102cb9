"""Kept for old imports: the predictor is :class:`lidarodom.infer.Predictor` (streaming and offline)."""

from lidarodom.infer import Predictor

__all__ = ["Predictor"]

"""Evaluation: metrics like the paper's and beyond, baselines side by side, plots and a report."""

from lidarodom.evaluate.run import EvaluationResult, evaluate, open_or_build_store

__all__ = ["EvaluationResult", "evaluate", "open_or_build_store"]

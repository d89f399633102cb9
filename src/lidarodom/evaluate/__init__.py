"""Evaluation: metrics like the paper's and beyond, trajectories, baselines side by side, plots and a report."""

from lidarodom._lazy import lazy_exports

_EXPORTS = {
    "EvaluationResult": "lidarodom.evaluate.run",
    "evaluate": "lidarodom.evaluate.run",
    "open_or_build_store": "lidarodom.evaluate.run",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

"""Evaluation: metrics like the paper's and beyond, trajectories, baselines side by side, plots and a report."""

from lidarodom._lazy import lazy_exports

_EXPORTS = {
    "EvaluationResult": "lidarodom.evaluation.run",
    "evaluate": "lidarodom.evaluation.run",
    "open_or_build_store": "lidarodom.evaluation.run",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

"""Training: config and recipes, the split, augmentations, the loop, and where it runs (runtime)."""

from lidarodom._lazy import lazy_exports

_EXPORTS = {
    "TrainConfig": "lidarodom.training.config",
    "load_config": "lidarodom.training.config",
    "list_recipes": "lidarodom.training.config",
    "train": "lidarodom.training.loop",
    "TrainResult": "lidarodom.training.loop",
    "TrainError": "lidarodom.training.loop",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

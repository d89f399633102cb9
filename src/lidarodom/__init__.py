"""lidarodom: vehicle speed and yaw rate from 3D LiDAR data images and a CNN.

The names a user needs, imported on first use (``import lidarodom`` stays cheap)::

    from lidarodom import Predictor, build_store, open_source, train, evaluate

Layers (docs/architecture.md): the pure core (``image``, ``labels``, ``geometry``,
``sensors``) -> ``sources`` and ``models`` -> ``data`` -> ``training``, ``export`` and
``inference`` -> ``evaluate``, ``live`` and ``sim`` -> ``demo`` and ``cli``.
"""

from importlib.metadata import PackageNotFoundError, version

from lidarodom._lazy import lazy_exports

try:
    __version__ = version("lidarodom")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

_EXPORTS = {
    # the data image
    "ImageSpec": "lidarodom.image",
    "PAPER_SPEC": "lidarodom.image",
    "make_image": "lidarodom.image",
    "make_pair": "lidarodom.image",
    "mirror_image": "lidarodom.image",
    # labels
    "motion_from_poses": "lidarodom.labels",
    "mirror_labels": "lidarodom.labels",
    # recordings and the store
    "open_source": "lidarodom.sources",
    "guess_format": "lidarodom.sources",
    "build_store": "lidarodom.data.build",
    "open_store": "lidarodom.data.store",
    "PairDataset": "lidarodom.data.dataset",
    # training
    "TrainConfig": "lidarodom.training.config",
    "load_config": "lidarodom.training.config",
    "train": "lidarodom.training.loop",
    # adapting to a vehicle without ground truth
    "adapt": "lidarodom.adapt",
    "AdaptConfig": "lidarodom.adapt",
    # models and inference
    "create_model": "lidarodom.models",
    "load_checkpoint": "lidarodom.models.checkpoint",
    "Predictor": "lidarodom.inference.predictor",
    # evaluation
    "evaluate": "lidarodom.evaluation.run",
}
__all__ = ["__version__", *sorted(_EXPORTS)]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

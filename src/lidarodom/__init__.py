"""lidarodom: a road vehicle's speed and yaw rate from its 3D LiDAR, with a CNN.

Each scan becomes the paper's 8 x 300 data image (log-range of the two lateral 150 deg
sectors); two consecutive images go into a network that regresses the mean speed [m/s]
and yaw rate [rad/s] of the transition between them, with a sigma and a valid flag.

The main entry points, estimates of a recording with the model shipped in the package::

    import lidarodom
    scans = lidarodom.open_source("drive.bag")[0]          # KITTI, pcap, ROS bags, PCD ...
    predictor = lidarodom.Predictor.from_checkpoint("default")
    for i in range(len(scans)):
        estimate = predictor.update(scans.read_points(i), float(scans.times[i]))

and to train one: ``build_store(open_source(path), "store")``, ``train("store", "run",
load_config("default"))``, ``evaluate("run/best.pt", "store", "report")``.  The command line
does the same: ``lidarodom --help``.  A worked example that runs as written: README.md.

Public names (imported on first use, so ``import lidarodom`` loads no torch; ``__all__``
lists them):

- the data image: ``ImageSpec``, ``PAPER_SPEC``, ``make_image``, ``make_pair``, ``mirror_image``;
  labels: ``motion_from_poses``, ``mirror_labels``
- recordings and the store: ``open_source``, ``guess_format``, ``build_store``, ``open_store``,
  ``PairDataset``
- training: ``TrainConfig``, ``load_config``, ``train``; a vehicle without ground truth:
  ``adapt``, ``AdaptConfig``
- models and inference: ``create_model``, ``load_checkpoint``, ``Predictor``, ``Estimate``;
  over the estimates: the causal filter ``MotionFilter``, ``filter_estimates``, the smoother
  ``FixedLagSmoother``, ``smooth_estimates``; ROS 2 messages in MCAP: ``McapEstimateWriter``
- evaluation: ``evaluate``

The layers (docs/architecture.md, which a test holds), each importing only from those
below it:

- ``cli`` and ``__main__``; then ``demo``; ``adapt``
- ``evaluation``, ``live``, ``ros2``
- ``training``, ``inference``, ``export``, ``sim``
- ``data`` (the dataset store)
- ``sources`` (one reader per recording format), ``models``
- the core: ``image``, ``labels``, ``geometry``, ``sensors``, ``units``, ``io_utils``,
  ``optional``, ``errors``

Units are SI inside the library (docs/conventions.md, the specification).  ``help()`` of a
subpackage (``help(lidarodom.inference)``) documents its names in full.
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
    "Estimate": "lidarodom.inference.estimate",
    # over the estimates: the causal filter, the smoother, ROS 2 messages in MCAP
    "MotionFilter": "lidarodom.inference.motion_filter",
    "filter_estimates": "lidarodom.inference.motion_filter",
    "FixedLagSmoother": "lidarodom.inference.motion_smoother",
    "smooth_estimates": "lidarodom.inference.motion_smoother",
    "McapEstimateWriter": "lidarodom.inference.ros_output",
    # evaluation
    "evaluate": "lidarodom.evaluation.run",
}
__all__ = ["__version__", *sorted(_EXPORTS)]
# in_dir=False: dir() leaves the exports out, so help(lidarodom) is the map above and imports
# nothing (pydoc fetches every name dir() lists; the exports would bring torch).
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, in_dir=False)

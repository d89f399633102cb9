"""lidarodom: vehicle speed and yaw rate from 3D LiDAR data images and a CNN."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("lidarodom")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

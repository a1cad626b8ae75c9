"""handover-ml: data and ML pipeline for robot-to-human blind handover."""

from importlib.metadata import PackageNotFoundError, version

# pyproject.toml is the one place the version is written; the installed distribution
# (`make install`) carries it.
try:
    __version__ = version("handover-ml")
except PackageNotFoundError:  # a source tree imported without being installed
    __version__ = "0+unknown"

"""handover-ml: data and ML pipeline for robot-to-human blind handover."""

__version__ = "0.1.0"

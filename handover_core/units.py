"""Unit constants shared by every layer."""

from __future__ import annotations

NS_PER_S = 1_000_000_000  # nanoseconds in a second: ROS 2 stamps, MCAP log times

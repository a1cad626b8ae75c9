"""Unit constants shared by every layer."""

from __future__ import annotations

NS_PER_S = 1_000_000_000  # nanoseconds in a second: ROS 2 stamps, MCAP log times


def seconds_to_ns(t_s: float) -> int:
    """A time in seconds as a ROS 2 stamp counts it: whole nanoseconds."""
    return round(t_s * NS_PER_S)


def tick_time_s(ns: int) -> float:
    """The controller's time from a stamp (ns since the controller's reset).

    The one clock rule of the closed loop and the live node: `replay` gives the
    controller its simulated times through a stamp (`tick_time_s(seconds_to_ns(t))`), as
    `control` gets them from the wire's header stamps, so that both run the same
    arithmetic (a last-bit difference in a time grows, through the person's contacts,
    into a different episode). Counted from the reset, the times stay small: a wall-clock
    stamp of ~1.7e9 s as a float resolves only 0.24 us.
    """
    return ns / NS_PER_S

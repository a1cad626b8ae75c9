"""The person as the safety layer sees them: the tracked points and their speeds.

A frame of the tracker counts when all of the person's points (`safety.tracked_points`,
the hand first) are given, not older than `sequence.tracking_max_age_s`, and not
stamped ahead of the tick by more than `sequence.stamp_skew_max_s` (its age would read
as negative and keep it fresh for as long as it is ahead). The points' velocities are
first-order filtered finite differences of the frames; until the filter has differenced
frames spanning its time constant since the person was (re)acquired, the limits take the
person as approaching at `safety.unmeasured_human_speed_m_s` (ISO 13855:2010, 4.2: K =
1.6 m/s for a walking approach), not as standing still.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from controller.config import ControllerConfig
from controller.inputs import floats
from handover_core.vec3 import Vec3


class PersonTracker:
    """The tracked points of the person and their filtered velocities."""

    def __init__(self, cfg: ControllerConfig) -> None:
        seq, sc = cfg.sequence, cfg.safety
        self.stamp_skew_max_s = seq.stamp_skew_max_s
        self.max_age_s = seq.tracking_max_age_s
        self.n_body = len(sc.tracked_points) - 1  # the points after the hand
        self.filter_s = sc.person_speed_filter_s
        self.unmeasured_m_s = sc.unmeasured_human_speed_m_s
        self.reset()

    def reset(self) -> None:
        """Not tracked, no speed measured."""
        self.why = "tracking_lost"  # why the person is not tracked (`points`)
        # The last (stamp, points) and the points' filtered velocities.
        self.prev: tuple[float, list[Vec3]] | None = None
        self.velocities: list[Vec3] = []
        # The stamp of the first frame since the person was (re)acquired (None: no
        # difference yet), and of the last difference.
        self.vel_t0_s: float | None = None
        self.vel_t_s: float = -math.inf

    def update(
        self,
        tick_s: float,
        t_s: float,
        hand: list[float] | None,
        body: Sequence[np.ndarray] | None,
    ) -> list[Vec3] | None:
        """The tracked points (hand first) of the frame seen at `t_s`, for the tick at
        `tick_s`, or None when it does not count (`why` says why); the velocities follow."""
        pts = self.points(tick_s, t_s, hand, body)
        self.filter(t_s, pts)
        return pts

    def points(
        self,
        tick_s: float,
        t_s: float,
        hand: list[float] | None,
        body: Sequence[np.ndarray] | None,
    ) -> list[Vec3] | None:
        """The frame's points when all of them are given and fresh, else None."""
        self.why = "tracking_lost"
        if hand is None:
            return None
        age = tick_s - t_s
        if age < -self.stamp_skew_max_s:
            self.why = "tracking_future_stamp"
            return None
        if age > self.max_age_s:
            return None
        n_body = self.n_body
        if not n_body:
            body = ()
        if body is None or len(body) != n_body:
            return None
        pts: list[Vec3] = [(hand[0], hand[1], hand[2])]
        for p in body:
            x = floats(p)
            pts.append((x[0], x[1], x[2]))
        return pts

    def filter(self, t_s: float, pts: list[Vec3] | None) -> None:
        """First-order filtered finite differences of the points' positions; the filter
        restarts at the first difference after the person is (re)acquired."""
        if pts is None:
            self.prev = None
            self.velocities = []
            self.vel_t0_s = None
            return
        prev = self.prev
        if prev is None or len(self.velocities) != len(pts):
            self.velocities = [(0.0, 0.0, 0.0)] * len(pts)
            self.vel_t0_s = None
        if prev is not None and t_s > prev[0] and len(prev[1]) == len(pts):
            dt = t_s - prev[0]
            # The first difference is the estimate (a = 1), not a step from zero.
            first = self.vel_t0_s is None
            if first:
                self.vel_t0_s = prev[0]  # the differences span from this frame
            self.vel_t_s = t_s
            a = 1.0 if first else dt / (self.filter_s + dt)
            self.velocities = [
                (
                    v[0] + a * ((p[0] - o[0]) / dt - v[0]),
                    v[1] + a * ((p[1] - o[1]) / dt - v[1]),
                    v[2] + a * ((p[2] - o[2]) / dt - v[2]),
                )
                for v, p, o in zip(self.velocities, pts, prev[1], strict=True)
            ]
        if prev is None or t_s > prev[0]:
            self.prev = (t_s, pts)

    @property
    def speed_measured(self) -> bool:
        """Whether the speed filter has an estimate: frames differenced over at least its
        time constant since the person was (re)acquired."""
        t0 = self.vel_t0_s
        return t0 is not None and self.vel_t_s - t0 >= self.filter_s

    @property
    def speed_floor_m_s(self) -> float:
        """The least speed the limits take the person to approach at: 0 once measured,
        ISO 13855's K until then."""
        return 0.0 if self.speed_measured else self.unmeasured_m_s

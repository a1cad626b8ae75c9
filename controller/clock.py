"""The control period each tick integrates over (Algorithm 1's T_r)."""

from __future__ import annotations

import math


class TickClock:
    """The time a tick advances the path and the admittance by: the control periods
    since the last tick.

    1 at the first tick and where ticks come one period apart; more where a node fell
    behind and skipped joint states (the arm ran its last command through those periods,
    and a path that lagged it would pull it back), up to the FT watchdog's age: a longer
    gap is not bridged.
    """

    def __init__(self, dt_s: float, max_gap_s: float) -> None:
        self.dt_s = dt_s
        # The most periods a late tick bridges; 1e-9 keeps an age that is a whole number
        # of periods (10 ms / 2 ms) from rounding down.
        self.max_periods = max(1, math.floor(max_gap_s / dt_s + 1e-9))
        self.last_t_s: float | None = None
        self.step_dt_s = dt_s

    def reset(self) -> None:
        """No tick yet: the first advances by one period."""
        self.last_t_s = None
        self.step_dt_s = self.dt_s

    def periods_since(self, t_s: float) -> int:
        """Control periods since the last tick (`t_s` becomes the last)."""
        last, self.last_t_s = self.last_t_s, t_s
        if last is None:
            return 1
        return min(max(round((t_s - last) / self.dt_s), 1), self.max_periods)

    def tick(self, t_s: float) -> float:
        """This tick's integration time, `step_dt_s`: the periods since the last tick
        times T_r."""
        self.step_dt_s = self.periods_since(t_s) * self.dt_s
        return self.step_dt_s

"""The person tracker between the simulated cell and the controller (`TrackerModel`).

The simulator knows the person's points exactly at every 2 ms tick; a controller on a
real cell gets them from a skeleton tracker or a motion-capture system, which delivers
frames at its own rate, each some time after it was captured, with a few millimetres of
noise, and now and then no frame at all. `TrackerModel` turns the true points of every
tick into what such a tracker delivers (`TrackerConfig`, defaults and their sources
there):

- captures at `rate_hz`, at times `phase_s + k / rate_hz` (the tracker's clock is not
  the robot's: the phase is drawn per episode, uniform over one frame period); a frame
  takes the points of the first tick at or after its capture time and is stamped with
  that tick's time, as a tracker driver stamps a frame with its capture time;
- each frame is delivered `latency_s` after its capture: the controller reads it at the
  first tick at or after that time;
- Gaussian noise of standard deviation `noise_m` on each axis of each point, independent
  over points and frames;
- a frame is lost with probability `dropout_probability`; with `dropout_burst_frames`
  the losses come in runs of that mean length (a two-state Markov chain, Gilbert's
  model of a channel with burst errors, Gilbert 1960, Bell Syst. Tech. J. 39(5)); unset,
  each frame is lost independently;
- no frame while the person is not visible at the capture (the scenario's tracking loss,
  or a fault's).

Every capture draws the same numbers (one uniform, then the noise of every point) seen
or not, so a tracking loss does not move the later draws. `reset()` restarts the stream.
With `enabled` false the model is the identity the closed loop had before it: every
visible tick is a frame of the true points stamped with the tick's time.

The ISO monitor does not read this: it judges the world's true state.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from handover_core.errors import ConfigError
from sim_generator.config import SimConfig
from sim_generator.sensing_config import TrackerConfig

# `sim_generator.scenario.episode_rng` streams: 0 the scenario, 1 the FT sensor's seed,
# 7 the faults (`handover_closed_loop.faults.FAULT_STREAM`); the tracker draws from its
# own, so enabling it changes no other draw of an episode.
TRACKER_STREAM = 8
# Two times closer than this are the same instant: tick times are k·dt in floats.
_TIME_TOL_S = 1e-9


@dataclass(frozen=True, slots=True)
class TrackedFrame:
    """One tracker frame: the points as captured, stamped with the capture time."""

    stamp_s: float
    hand_m: np.ndarray  # (3,)
    body_m: np.ndarray  # (n, 3), the order of `Observation.body_m`


class TrackerModel:
    """What a tracker delivers from the true points of every tick (module docstring).

    `observe(t_s, hand_m, body_m, visible)` is called once per control tick, in order;
    it returns the newest frame delivered by `t_s`, or None before the first."""

    def __init__(self, cfg: TrackerConfig, rng: np.random.Generator, dt_s: float) -> None:
        if not dt_s > 0:
            raise ConfigError(f"tracker: the control period dt_s must be positive, got {dt_s}")
        self.cfg = cfg
        self.dt_s = float(dt_s)
        self.period_s = 1.0 / cfg.rate_hz
        self._rng = rng
        self._rng_state = rng.bit_generator.state
        self._enabled = cfg.enabled
        self._latency_s = cfg.latency_s
        self._noise_m = cfg.noise_m
        p = cfg.dropout_probability
        burst = cfg.dropout_burst_frames
        if burst is None:  # independent losses
            self._p_loss_after_frame = self._p_loss_after_loss = p
        else:
            # Gilbert's chain with stationary loss rate p and mean run length L:
            # P(lost | lost) = 1 - 1/L, P(lost | delivered) = p / ((1 - p) L).
            self._p_loss_after_loss = 1.0 - 1.0 / burst
            self._p_loss_after_frame = p / ((1.0 - p) * burst)
        self.reset()

    def reset(self) -> None:
        """Back to the episode's start: no frame, the random stream from its beginning."""
        self._rng.bit_generator.state = self._rng_state
        self.phase_s = float(self._rng.uniform(0.0, self.period_s)) if self._enabled else 0.0
        self._k = 0  # the next capture's index
        self._next_capture_s = self.phase_s
        self._lost = False  # the last capture's frame was lost (Gilbert's state)
        self._pending: deque[tuple[float, TrackedFrame]] = deque()  # (delivery, frame)
        self._latest: TrackedFrame | None = None
        self.captured = 0  # capture instants passed
        self.dropped = 0  # of them, frames lost (not counting those not visible)

    def observe(
        self, t_s: float, hand_m: np.ndarray, body_m: np.ndarray, visible: bool
    ) -> TrackedFrame | None:
        """The newest frame delivered by tick `t_s` (None: none yet); `hand_m` (3,) and
        `body_m` (n, 3) are the points at `t_s`, `visible` whether the tracker sees the
        person then."""
        if not self._enabled:
            if visible:
                self._latest = TrackedFrame(t_s, hand_m, body_m)
            return self._latest
        if t_s + _TIME_TOL_S >= self._next_capture_s:
            self._capture(t_s, hand_m, body_m, visible)
        pending = self._pending
        while pending and pending[0][0] <= t_s + _TIME_TOL_S:
            self._latest = pending.popleft()[1]
        return self._latest

    def _capture(self, t_s: float, hand_m: np.ndarray, body_m: np.ndarray, visible: bool) -> None:
        """A capture at tick `t_s`; the next capture time is the first after it (ticks the
        loop did not observe, a late tick's, are not captured)."""
        rng = self._rng
        u = rng.random()
        noise = rng.standard_normal((1 + len(body_m), 3))
        self.captured += 1
        passed = math.floor((t_s + _TIME_TOL_S - self.phase_s) / self.period_s)
        self._k = max(self._k + 1, passed + 1)
        self._next_capture_s = self.phase_s + self._k * self.period_s
        lost = u < (self._p_loss_after_loss if self._lost else self._p_loss_after_frame)
        self._lost = lost
        if not visible:
            return
        if lost:
            self.dropped += 1
            return
        if self._noise_m > 0:
            noise *= self._noise_m
            frame = TrackedFrame(t_s, hand_m + noise[0], body_m + noise[1:])
        else:
            frame = TrackedFrame(t_s, np.array(hand_m, dtype=float), np.array(body_m, dtype=float))
        self._pending.append((t_s + self._latency_s, frame))


def episode_tracker(cfg: SimConfig, seed: int, index: int) -> TrackerModel:
    """The tracker of closed-loop episode `index` under `seed` (replay's loop and the
    simulated cell's build it here: the same model, the same draws)."""
    from sim_generator.scenario import episode_rng

    return TrackerModel(
        cfg.tracker, episode_rng(seed, index, TRACKER_STREAM), cfg.physics.control_dt_s
    )

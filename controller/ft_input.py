"""The wrist FT stream as the controller takes it: stamps, plausibility, tare.

Every new reading goes to the release detector once (the published node fed it at
every reading, from the start). A reading is dropped as a lost packet when it is not
newer than the last one that arrived, when it is stamped ahead of the tick by more than
`sequence.stamp_skew_max_s` (a clock that jumped or a corrupted header), or when it is
implausible (`FtInput.plausible`). The FT watchdog counts from the last accepted
reading, and the admittance acts on it. While the arm waits for the request, the
accepted readings are the history the payload is tared from (`FtInput.tare`).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from controller.admittance import Payload
from controller.config import ControllerConfig
from controller.inputs import ReleaseDetector, floats

log = logging.getLogger(__name__)


class FtInput:
    """The FT readings of one controller: which reach the detector, which count as the
    sensor's state, and the payload identified from them."""

    def __init__(self, cfg: ControllerConfig, detector: ReleaseDetector) -> None:
        seq, adm = cfg.sequence, cfg.admittance
        self.detector = detector
        self.stamp_skew_max_s = seq.stamp_skew_max_s
        self.max_age_s = seq.ft_max_age_s
        self.max_step_n = seq.ft_max_step_n
        self.max_step_nm = seq.ft_max_step_nm
        self.max_rejected = seq.ft_max_rejected
        self.payload_mass_kg = adm.payload_mass_kg
        self.payload_com_m = adm.payload_com_m
        # The admittance works in the reaction convention (paper eq. 5's -F_ext).
        self.sign = -1.0 if adm.ft_convention == "load" else 1.0
        self.n_tare = max(1, round(seq.tare_window_s * cfg.rate_hz))
        self.reset()

    def reset(self) -> None:
        """No reading yet, no payload."""
        self.last_t_s: float | None = None  # stamp of the last reading that arrived
        self.valid_t_s: float | None = None  # ... and of the last one accepted
        self.reading: list[float] | None = None  # the last accepted reading
        self.rejected_run = 0
        self.rejected = 0  # readings dropped as implausible since the reset
        self.future = 0  # readings dropped as stamped ahead of the tick since the reset
        self.future_seen = False  # one was, since the last accepted reading
        self.tare_history: deque[np.ndarray] = deque(maxlen=self.n_tare)
        self.payload: Payload | None = None

    # ---- readings ----------------------------------------------------------------------
    def take(
        self,
        tick_s: float,
        earlier: Sequence[tuple[float, Sequence[float]]],
        t_s: float,
        wrench: list[float],
    ) -> tuple[bool, bool] | None:
        """The readings of a tick at `tick_s`: those between the last tick's and the
        latest (`earlier`, oldest first, as (stamp, wrench)), then the latest `wrench`
        taken at `t_s`.

        Returns (the detector's release decision, whether the latest reading was
        accepted), or None when the detector failed."""
        decision = False
        for t_earlier, w_earlier in earlier:
            got = self._one(tick_s, t_earlier, floats(w_earlier))
            if got is None:
                return None
            decision = decision or got[0]  # a decision reading among them counts
        got = self._one(tick_s, t_s, wrench)
        return None if got is None else (decision or got[0], got[1])

    def _one(self, tick_s: float, t_s: float, wrench: list[float]) -> tuple[bool, bool] | None:
        """One reading taken at `t_s`: (decision, accepted), None on a detector failure.

        A reading stamped ahead of the tick is dropped and does not become the stamp the
        next readings must be newer than: a single stamp 100 s ahead would otherwise drop
        every reading for 100 s while it kept the watchdog quiet."""
        if t_s - tick_s > self.stamp_skew_max_s:
            self.future += 1
            self.future_seen = True
            if self.future == 1:
                log.warning(
                    "t=%.3f s: FT reading stamped %.3f s ahead of the tick: dropped",
                    tick_s,
                    t_s - tick_s,
                )
            return False, False
        if self.last_t_s is not None and t_s <= self.last_t_s:
            return False, False
        self.last_t_s = t_s
        if not self.plausible(wrench):
            return False, False
        self.valid_t_s = t_s
        self.future_seen = False
        try:
            return bool(self.detector.push(np.array(wrench, dtype=float))), True
        except Exception as err:  # noqa: BLE001 - any detector failure stops the arm
            log.error(
                "t=%.3f s: the detector failed (%s: %s): stopping (FAULT)",
                tick_s,
                type(err).__name__,
                err,
            )
            return None

    def plausible(self, wrench: list[float]) -> bool:
        """A reading a wrist FT sensor can give: finite, and no force (torque) channel
        jumping by more than `ft_max_step_n` (`ft_max_step_nm`) from the last accepted
        reading, unless it has for `ft_max_rejected` readings (then the step is real).
        An accepted reading becomes the last accepted one."""
        if not math.isfinite(sum(wrench)):
            self.rejected += 1
            return False
        prev = self.reading
        if prev is not None and self.rejected_run < self.max_rejected:
            df = max(abs(wrench[0] - prev[0]), abs(wrench[1] - prev[1]), abs(wrench[2] - prev[2]))
            dt = max(abs(wrench[3] - prev[3]), abs(wrench[4] - prev[4]), abs(wrench[5] - prev[5]))
            if df > self.max_step_n or dt > self.max_step_nm:
                self.rejected_run += 1
                self.rejected += 1
                return False
        self.reading = wrench
        self.rejected_run = 0
        return True

    # ---- the sensor's state ------------------------------------------------------------
    def fresh(self, tick_s: float) -> bool:
        """The last accepted reading is not older than the watchdog's age, nor ahead of
        the tick (a clock that went back makes it one from the future)."""
        valid = self.valid_t_s
        return valid is not None and -self.stamp_skew_max_s <= tick_s - valid <= self.max_age_s

    @property
    def stale_why(self) -> str:
        """The watchdog's reason while the stream is not fresh."""
        return "ft_future_stamp" if self.future_seen else "ft_stale"

    def values(self) -> list[float]:
        """The last accepted reading (zero before the first)."""
        return self.reading if self.reading is not None else [0.0] * 6

    # ---- payload -----------------------------------------------------------------------
    def add_tare_reading(self, wrench: np.ndarray) -> None:
        """A reading accepted while the arm waits at rest, for the tare."""
        self.tare_history.append(self.sign * np.asarray(wrench, dtype=float))

    @property
    def tare_ready(self) -> bool:
        """A reading of the waiting arm is in the tare's history (a tare of none would be
        NaN, and the controller's fault)."""
        return len(self.tare_history) > 0

    def tare(self, rot_sensor: np.ndarray) -> None:
        """The payload and the sensor's offset from the waiting arm's readings, the
        sensor at orientation `rot_sensor`. The median over the last `tare_window_s`: an
        impact or a bump while the arm waits must not become the sensor's offset."""
        self.payload = Payload.tare(
            np.median(self.tare_history, axis=0),
            rot_sensor,
            self.payload_mass_kg,
            self.payload_com_m,
        )

    def contact_wrench(
        self, flange: Sequence[Sequence[float]], wrench: Sequence[float]
    ) -> list[float] | None:
        """The reading less the tare and the payload's weight, in the sensor frame, with
        the flange axes `flange[:3]` (None before the tare)."""
        if self.payload is None:
            return None
        sign = self.sign
        return self.payload.contact_wrench_values(
            [sign * w for w in wrench], flange[0], flange[1], flange[2]
        )

    def external_force_n(self, flange: Sequence[Sequence[float]], wrench: Sequence[float]) -> float:
        """|f| of the external force on the tool (N): the reading `wrench` less the tare
        and the payload's weight at the flange pose `flange` (inf before the tare:
        nothing to compare against)."""
        c = self.contact_wrench(flange, wrench)
        return math.inf if c is None else math.hypot(c[0], c[1], c[2])

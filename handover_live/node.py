"""The release logic of the live node, one handover at a time, with no transport.

A start message arms the node and resets the detector; every reading after it goes to
`Detector.push`, indexed from 0 as `release_index` is in the episode store; the first
release disarms it. Input the detector was not trained on never leads to a release
until the next start: a stream that stops for longer than `max_age_s` (stale), a
header stamp that goes back or jumps by more than `max_stamp_gap_s` (lost or
reordered readings: the window would join two stretches of force), and a stream whose
rate is not the detector's.

A reading with a non-finite channel (NaN, ±inf: a corrupted message or a faulted
sensor) never opens the gripper: `Detector.push` takes no decision on a window that
holds it. The node keeps the handover armed (the detector scores again once a full
window of finite readings has followed), counts every such reading and warns at the
first one of each handover, not at every one of a 500 Hz stream.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

from handover_core.units import NS_PER_S
from handover_live.config_serve import NodeConfig
from handover_ml.detector import Detector

log = logging.getLogger(__name__)

NS_PER_MS = 1_000_000

EventName = Literal["start", "release", "stale", "stamp_gap", "rate"]


@dataclass(frozen=True)
class Event:
    event: EventName
    handover: int
    reading: int  # readings pushed since the start (for a release: the releasing one, 0-based)
    stamp_ns: int  # the message's header stamp (start: its source timestamp)
    detail: str = ""


@dataclass
class Step:
    """What one reading asks of the transport."""

    release: bool = False
    probability: float | None = None  # a new decision's score, to publish
    event: Event | None = None


class ReleaseNode:
    """Detector + start + input checks (module docstring)."""

    def __init__(self, detector: Detector, cfg: NodeConfig) -> None:
        self.detector = detector
        self.cfg = cfg
        self.handover = 0  # handovers started
        self.ended = 0  # handovers over: released, or stopped trusting the input
        self.releases = 0
        self.readings = 0  # readings received in all, armed or not
        self.nonfinite = 0  # armed readings with a non-finite channel, in all
        self.armed = False
        self._n = 0
        self._warned = False  # of a non-finite reading in this handover
        self._first_stamp = 0
        self._last_stamp = 0
        self._last_arrival = 0
        self._max_gap_ns = round(cfg.max_stamp_gap_s * NS_PER_S)
        self._max_age_ns = round(cfg.max_age_s * NS_PER_S)

    def start(self, stamp_ns: int) -> Event:
        if self.armed:
            self.ended += 1
            log.warning("handover %d: a new start before any release", self.handover)
        self.handover += 1
        self.armed = True
        self._n = 0
        self._warned = False
        self.detector.reset()
        log.info("handover %d: start", self.handover)
        return Event("start", self.handover, 0, int(stamp_ns))

    def _disarm(self, name: EventName, stamp_ns: int, detail: str) -> Event:
        self.armed = False
        self.ended += 1
        log.warning(
            "handover %d: %s after reading %d; no release until the next start",
            self.handover,
            detail,
            self._n,
        )
        return Event(name, self.handover, self._n, int(stamp_ns), detail)

    def reading(self, values: tuple[float, ...], stamp_ns: int, arrival_ns: int) -> Step:
        self.readings += 1
        if not self.armed:
            return Step()
        if self._n:
            gap_ns = stamp_ns - self._last_stamp
            if gap_ns <= 0 or gap_ns > self._max_gap_ns:
                what = "went back" if gap_ns <= 0 else "jumped"
                detail = f"header stamp {what} by {abs(gap_ns) / NS_PER_MS:.1f} ms"
                return Step(event=self._disarm("stamp_gap", stamp_ns, detail))
        else:
            self._first_stamp = stamp_ns
        if self._n + 1 == self.cfg.rate_readings:
            rate_hz = 1e9 * self._n / max(stamp_ns - self._first_stamp, 1)
            want = self.detector.spec.rate_hz
            if abs(rate_hz / want - 1) > self.cfg.rate_tolerance:
                detail = f"stream at {rate_hz:.0f} Hz, the detector reads {want:.0f} Hz"
                return Step(event=self._disarm("rate", stamp_ns, detail))
        self._last_stamp, self._last_arrival = stamp_ns, arrival_ns
        k, bad = self.detector.decisions_taken, self.detector.nonfinite_readings
        release = self.detector.push(values)
        n = self._n
        self._n += 1
        if self.detector.nonfinite_readings > bad:  # as the detector holds it (float32)
            self.nonfinite += 1
            if not self._warned:
                self._warned = True
                log.warning(
                    "handover %d: reading %d is not finite %s; no release while it is in "
                    "the detector's window (%d readings)",
                    self.handover,
                    n,
                    values,
                    self.detector.history,
                )
        p = self.detector.probability if self.detector.decisions_taken > k else None
        if not release:
            return Step(probability=p)
        self.armed = False
        self.ended += 1
        self.releases += 1
        # Not logged here: the caller publishes the release first, then logs it (a log
        # line through the console handler costs more than the decision).
        return Step(True, p, Event("release", self.handover, n, int(stamp_ns)))

    def tick(self, now_ns: int) -> Event | None:
        """Stale input: armed, fed at least once, and no reading for `max_age_s`."""
        if not (self.armed and self._n):
            return None
        age_ns = now_ns - self._last_arrival
        if age_ns <= self._max_age_ns:
            return None
        return self._disarm("stale", self._last_stamp, f"no reading for {age_ns / 1e6:.1f} ms")

"""The live release logic without a transport: same release as offline, and no
release on input the detector was not trained on."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from handover_live.config_serve import NodeConfig
from handover_live.node import ReleaseNode
from handover_ml.detector import Detector
from handover_ml.store import Episode

PERIOD_NS = 2_000_000  # 500 Hz
T0 = 1_700_000_000_000_000_000


def feed(node: ReleaseNode, wrench: np.ndarray, stamps: np.ndarray, arrivals: np.ndarray):
    """Push readings; return (releases at, events) with a stale check after each."""
    released, events = [], []
    for values, s, a in zip(wrench, stamps, arrivals, strict=True):
        step = node.reading(tuple(values), int(s), int(a))
        if step.release:
            released.append(step.event.reading)
        if step.event is not None:
            events.append(step.event)
        ev = node.tick(int(a))
        if ev is not None:
            events.append(ev)
    return released, events


def grid(n: int) -> np.ndarray:
    return T0 + PERIOD_NS * np.arange(n, dtype=np.int64)


def armed(artifact: Path, ep: Episode, **cfg: float) -> tuple[ReleaseNode, int, np.ndarray]:
    """A started node, the offline release reading of `ep`, and its 500 Hz stamps."""
    node = ReleaseNode(Detector.load(artifact), NodeConfig(**cfg))
    node.start(T0)
    return node, Detector.load(artifact).first_release(ep.wrench), grid(ep.n_samples)


def test_release_at_the_offline_reading(
    lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    offline = Detector.load(lstm_artifact)
    node = ReleaseNode(Detector.load(lstm_artifact), NodeConfig())
    for k, ep in enumerate(released_handovers, start=1):
        start = node.start(T0)
        assert (start.event, start.handover, start.reading) == ("start", k, 0)
        t = grid(ep.n_samples)
        released, events = feed(node, ep.wrench, t, t)
        assert released == [offline.first_release(ep.wrench)]
        assert [e.event for e in events] == ["release"]
        assert not node.armed
    assert (node.handover, node.ended, node.releases) == (3, 3, 3)


def test_scores_published_once_per_decision(
    lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    ep = released_handovers[0]
    det = Detector.load(lstm_artifact)
    node = ReleaseNode(Detector.load(lstm_artifact), NodeConfig())
    node.start(T0)
    raw = det.raw_scores(ep.wrench)
    t = grid(ep.n_samples)
    got = {}
    for i, (values, s) in enumerate(zip(ep.wrench, t, strict=True)):
        step = node.reading(tuple(values), int(s), int(s))
        if step.probability is not None:
            got[i] = step.probability
        if step.release:
            break
    want = {int(i): raw[i] for i in det.decision_readings(ep.n_samples) if i <= max(got)}
    assert got.keys() == want.keys()
    np.testing.assert_allclose(list(got.values()), list(want.values()), atol=1e-6)


def test_readings_before_a_start_are_ignored(
    lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    ep = released_handovers[0]
    node = ReleaseNode(Detector.load(lstm_artifact), NodeConfig())
    t = grid(ep.n_samples)
    assert feed(node, ep.wrench, t, t) == ([], [])
    assert node.readings == ep.n_samples and node.handover == 0
    node.start(T0)
    released, _ = feed(node, ep.wrench, t + 10**9, t + 10**9)
    assert released == [Detector.load(lstm_artifact).first_release(ep.wrench)]


@pytest.mark.parametrize("pause_ms", [11.0, 50.0, 500.0])
def test_a_stale_stream_never_releases(
    lstm_artifact: Path, released_handovers: list[Episode], pause_ms: float
) -> None:
    """Readings stop for longer than max_age_s before the release, then resume with
    their own stamps: no release until the next start."""
    ep = released_handovers[0]
    node, r, t = armed(lstm_artifact, ep, max_age_s=0.01)
    arrival = t.copy()
    stop = r - 50
    arrival[stop:] += int(pause_ms * 1e6)
    released, events = [], []
    for i in range(ep.n_samples):
        if i == stop:  # the node's clock runs on while nothing comes
            ev = node.tick(int(arrival[i - 1] + pause_ms * 1e6))
            events.append(ev)
        step = node.reading(tuple(ep.wrench[i]), int(t[i]), int(arrival[i]))
        released += [i] if step.release else []
    assert released == []
    assert [e.event for e in events] == ["stale"]
    assert events[0].reading == stop and not node.armed and node.ended == 1
    node.start(T0)
    assert feed(node, ep.wrench, t, t)[0] == [r]


def test_a_pause_shorter_than_max_age_is_not_stale(
    lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    ep = released_handovers[0]
    node, r, t = armed(lstm_artifact, ep, max_age_s=0.01)
    arrival = t.copy()
    arrival[r - 50 :] += 8_000_000  # an 8 ms hiccup of the transport, stamps unbroken
    assert feed(node, ep.wrench, t, arrival)[0] == [r]


@pytest.mark.parametrize(
    ("jump_ns", "what"), [(12_000_000, "jumped"), (0, "went back"), (-PERIOD_NS, "went back")]
)
def test_a_gap_in_header_stamps_never_releases(
    lstm_artifact: Path, released_handovers: list[Episode], jump_ns: int, what: str
) -> None:
    ep = released_handovers[0]
    node, r, t = armed(lstm_artifact, ep, max_stamp_gap_s=0.01)
    cut = r - 30
    t[cut:] += jump_ns - PERIOD_NS  # reading `cut` is jump_ns after the one before it
    released, events = feed(node, ep.wrench, t, grid(ep.n_samples))
    assert released == []
    assert [(e.event, e.reading) for e in events] == [("stamp_gap", cut)]
    assert what in events[0].detail


def test_a_stream_at_another_rate_never_releases(
    lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    ep = released_handovers[0]
    node = ReleaseNode(Detector.load(lstm_artifact), NodeConfig(max_stamp_gap_s=0.01))
    node.start(T0)
    t = T0 + 4_000_000 * np.arange(ep.n_samples, dtype=np.int64)  # 250 Hz
    released, events = feed(node, ep.wrench, t, t)
    assert released == []
    assert [(e.event, e.reading) for e in events] == [("rate", 99)]
    assert "250 Hz" in events[0].detail


def test_a_new_start_before_a_release_ends_the_handover(
    lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    ep = released_handovers[0]
    node, r, t = armed(lstm_artifact, ep)
    feed(node, ep.wrench[: r - 100], t[: r - 100], t[: r - 100])
    node.start(T0)
    assert node.ended == 1 and node.handover == 2
    assert feed(node, ep.wrench, t, t)[0] == [r]


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]


def _detector(kind: str, request: pytest.FixtureRequest, ep: Episode) -> Detector:
    """Each kind of detector, with a threshold it releases at on `ep`."""
    if kind == "lstm":
        return Detector.load(request.getfixturevalue("lstm_artifact"))
    if kind == "gbt":
        res = request.getfixturevalue("gbt_result")
        return Detector(res.spec, res.weights)
    if kind == "force-threshold":
        return Detector.load(kind)
    # The published 10 N is never reached on these recordings (Fz is the weight, < 0):
    # a threshold between the two highest Fz of the handover.
    fz = np.unique(ep.wrench[:, 2].astype(np.float64))
    return Detector.load(kind, threshold=0.5 * (fz[-1] + fz[-2]))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.parametrize("kind", ["lstm", "gbt", "force-threshold", "fz-threshold"])
def test_a_nonfinite_reading_never_opens_the_gripper(
    request: pytest.FixtureRequest,
    released_handovers: list[Episode],
    caplog: pytest.LogCaptureFixture,
    kind: str,
    bad: float,
) -> None:
    """Two readings made non-finite (fx) in the window of the release reading r: no
    release while either is in the window, one warning per handover, both counted; the
    handover stays armed, and a clean one after it releases at r."""
    caplog.set_level(logging.WARNING, logger="handover_live.node")
    ep = released_handovers[0]
    det = _detector(kind, request, ep)
    r = det.first_release(ep.wrench)
    assert r is not None
    node = ReleaseNode(det, NodeConfig())
    node.start(T0)
    t = grid(ep.n_samples)
    h = det.history
    m = r - h // 2  # r itself for the Fz rule (a window of one reading)
    w = ep.wrench.copy()
    w[[m, m + 1], 0] = bad
    released, events = feed(node, w, t, t)
    # None until a window after the last one; then the offline decisions on these readings.
    offline = det.first_release(w)
    assert offline is None or offline >= m + 1 + h
    assert released == ([] if offline is None else [offline])
    assert [e.event for e in events] == ([] if offline is None else ["release"])
    assert node.nonfinite == 2 and node.armed == (offline is None)
    assert len(_warnings(caplog)) == 1
    assert f"handover 1: reading {m} is not finite" in _warnings(caplog)[0]
    # The stream cut before a whole window of finite readings follows them: no release
    # at all, the handover still armed.
    caplog.clear()
    node.start(T0)
    cut = m + 1 + h
    assert feed(node, w[:cut], t[:cut], t[:cut]) == ([], [])
    assert node.nonfinite == 4 and node.armed
    assert [x.split(":")[0] for x in _warnings(caplog) if "not finite" in x] == ["handover 2"]
    caplog.clear()
    node.start(T0)
    assert feed(node, ep.wrench, t, t)[0] == [r]
    assert node.nonfinite == 4 and not [x for x in _warnings(caplog) if "not finite" in x]

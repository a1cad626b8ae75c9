"""The frame of the live nodes: the halt on every way out, typed starts, the endpoints'
type check, the event log; with a node made for the test on a real DDS participant."""

from __future__ import annotations

import json
import logging
import signal
import threading
import time
from pathlib import Path

import pytest
from cyclonedds.sub import DataReader

from handover_core.errors import TransportError
from handover_live.dds import Transport, close, matched
from handover_live.msgs import Bool, Empty, Float64
from handover_live.node_frame import Endpoints, EventLog, FrameConfig, run_node
from tests.helpers.dds import domain_block

DOMAIN = domain_block(3)


class Node:
    """Records what the frame asks of it; `fail` names the step that raises."""

    name = "test"
    deadline_s = 0.01

    def __init__(self, stop: threading.Event, fail: str = "", turns: int = 3) -> None:
        self.calls: list[str] = []
        self.stop, self.fail, self.turns = stop, fail, turns
        self.ended = 0

    def _call(self, what: str) -> None:
        self.calls.append(what)
        if self.fail == what:
            raise RuntimeError(f"{what} failed")

    def open(self, ep: Endpoints, events: EventLog) -> list[DataReader]:
        reader = ep.reader("/frame_test/in", Bool)
        self._call("open")
        self.events = events
        return [reader]

    def turn(self, woke_ns: int) -> None:
        self._call("turn")
        if self.calls.count("turn") == self.turns:
            self.events.write({"event": "end", "handover": 1})
            self.ended += 1  # max_handovers
            self.stop.set()

    def status(self) -> str:
        return ""

    def halt(self) -> None:
        self._call("halt")

    def close(self) -> None:
        self._call("close")


@pytest.mark.parametrize("fail", ["", "open", "turn"])
def test_the_halt_runs_first_on_every_way_out(fail: str) -> None:
    stop = threading.Event()
    node = Node(stop, fail)
    if fail:
        with pytest.raises(RuntimeError, match=f"{fail} failed"):
            run_node(node, FrameConfig(domain_id=DOMAIN), stop=stop)
    else:
        run_node(node, FrameConfig(domain_id=DOMAIN), stop=stop)
    turns = {"": 3, "open": 0, "turn": 1}[fail]
    assert node.calls == ["open", *["turn"] * turns, "halt", "close"]


def test_max_handovers_ends_the_loop_through_the_halt() -> None:
    node = Node(threading.Event(), turns=2)
    run_node(node, FrameConfig(domain_id=DOMAIN, max_handovers=1))
    assert node.calls == ["open", "turn", "turn", "halt", "close"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_ends_the_loop_through_the_halt(sig: signal.Signals) -> None:
    class Signalled(Node):
        def turn(self, woke_ns: int) -> None:
            self.calls.append("turn")
            signal.raise_signal(sig)  # as Ctrl-C or `kill` would: the stop, not an exception

    before = signal.getsignal(sig)
    node = Signalled(threading.Event())
    run_node(node, FrameConfig(domain_id=DOMAIN))
    assert node.calls == ["open", "turn", "halt", "close"]
    assert signal.getsignal(sig) is before


def test_a_halt_that_fails_is_logged_and_the_rest_still_closes(
    caplog: pytest.LogCaptureFixture, tmp_path: Path
) -> None:
    stop = threading.Event()
    node = Node(stop, "halt")
    with caplog.at_level(logging.ERROR):
        run_node(node, FrameConfig(domain_id=DOMAIN), tmp_path / "events.jsonl", stop)
    assert node.calls == ["open", "turn", "turn", "turn", "halt", "close"]
    assert "test: could not send the final zero command" in caplog.text
    assert json.loads((tmp_path / "events.jsonl").read_text())["event"] == "end"


def test_the_event_log_stamps_each_line_with_the_wall_clock(tmp_path: Path) -> None:
    path = tmp_path / "deep" / "events.jsonl"
    log = EventLog(path)
    t0 = time.time_ns()
    log.write({"event": "start", "handover": 1})
    log.write({"event": "release", "handover": 1, "reading": 7})
    assert len(path.read_text().splitlines()) == 2  # flushed as written, before the close
    log.close()
    recs = [json.loads(line) for line in path.read_text().splitlines()]
    assert [list(r) for r in recs] == [
        ["event", "handover", "time_ns"],
        ["event", "handover", "reading", "time_ns"],
    ]
    assert t0 <= recs[0]["time_ns"] <= recs[1]["time_ns"] <= time.time_ns()
    EventLog(None).write({"event": "start"})  # no path: nothing written, no error


def _wait_matched(*writers: object) -> None:
    deadline = time.monotonic() + 10
    while min(matched(w) for w in writers) == 0:
        assert time.monotonic() < deadline, "the endpoints did not match"
        time.sleep(0.01)


def test_starts_are_every_empty_and_every_true_bool() -> None:
    ours, theirs = Transport(DOMAIN + 1), Transport(DOMAIN + 1)
    try:
        ep = Endpoints(ours)
        starts = ep.starts("/frame_test/start")
        empty_w = theirs.writer("/frame_test/start", Empty)
        bool_w = theirs.writer("/frame_test/start", Bool)
        _wait_matched(empty_w, bool_w)
        stamps = [1_000, 2_000, 3_000, 4_000]
        empty_w.write(Empty(), timestamp=stamps[0])
        bool_w.write(Bool(False), timestamp=stamps[1])
        bool_w.write(Bool(True), timestamp=stamps[2])
        empty_w.write(Empty(), timestamp=stamps[3])
        deadline, taken = time.monotonic() + 10, []
        while len(taken) < 3 and time.monotonic() < deadline:
            taken += starts.take()
            time.sleep(0.01)
        time.sleep(0.1)
        taken += starts.take()  # nothing more: Bool false is no start
        assert sorted(taken) == [stamps[0], stamps[2], stamps[3]]
        assert ep.expected == {"/frame_test/start": [Empty, Bool]}
    finally:
        close(theirs)
        close(ours)


def test_another_type_on_a_topic_of_ours_is_an_error() -> None:
    ours, theirs = Transport(DOMAIN + 2), Transport(DOMAIN + 2)
    try:
        ep = Endpoints(ours)
        ep.writer("/frame_test/release", Bool)
        ep.reader("/frame_test/score", Float64)
        assert ep.expected == {"/frame_test/release": [Bool], "/frame_test/score": [Float64]}
        other = theirs.reader("/frame_test/release", Float64)
        deadline = time.monotonic() + 10
        with pytest.raises(TransportError, match="topic /frame_test/release carries std_msgs"):
            while time.monotonic() < deadline:
                ep.check_types()
                time.sleep(0.02)
        del other
    finally:
        close(theirs)
        close(ours)

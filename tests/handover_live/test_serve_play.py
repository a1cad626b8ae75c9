"""`serve` and `play` end to end, in two processes over loopback DDS."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from cyclonedds.util import duration
from typer.testing import CliRunner

from handover_cli.app import app
from handover_live.dds import Transport, close, matched
from handover_live.msgs import Bool, Empty, WrenchStamped, wrench_stamped
from handover_live.play import PlayConfig, play
from handover_ml.augment import ImpactConfig, store_impacts
from handover_ml.detector import Detector
from handover_ml.evaluate import injected_condition
from handover_ml.store import Episode, EpisodeStore, build_store
from tests.helpers.dds import domain_block

DOMAIN = domain_block(3)
CLI = [sys.executable, "-m", "handover_cli"]
# The e2e runs tolerate a 100 ms hiccup of a loaded CI machine; stale input has its own test.
MAX_AGE_MS = "100"
# What a gripper's driver subscribes: `serve`'s release topic (`config_serve.ServeTopics`).
RELEASE_TOPIC = "/gripper/release"


@dataclass
class Server:
    proc: subprocess.Popen
    events: Path
    stderr: Path

    def records(self) -> list[dict]:
        return [json.loads(line) for line in self.events.read_text().splitlines()]

    def wait_for(self, n: int, timeout_s: float = 60.0) -> list[dict]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.events.exists() and len(recs := self.records()) >= n:
                return recs
            assert self.proc.poll() is None, self.stderr.read_text()
            time.sleep(0.02)
        raise AssertionError(f"{n} events expected, got {self.records()}")


def start_server(detector: Path, out: Path, domain: int, *extra: str) -> Server:
    events, err = out / "events.jsonl", out / "serve.err"
    cmd = [*CLI, "serve", "--detector", str(detector), "--domain-id", str(domain)]
    cmd += ["--events-out", str(events), "--max-age-ms", MAX_AGE_MS, *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err.open("w"), text=True)
    deadline = time.monotonic() + 60
    while "serving" not in err.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
        time.sleep(0.05)
    return Server(proc, events, err)


@pytest.fixture(scope="module")
def server(lstm_artifact: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    s = start_server(lstm_artifact, tmp_path_factory.mktemp("serve"), DOMAIN)
    yield s
    s.proc.send_signal(signal.SIGINT)  # Ctrl-C ends it cleanly
    try:
        out, _ = s.proc.communicate(timeout=30)
    finally:
        s.proc.kill()
    assert s.proc.returncode == 0, s.stderr.read_text()
    assert "handovers" in out


def fast(**kw) -> PlayConfig:
    return PlayConfig(domain_id=DOMAIN, rate_factor=8.0, gap_s=0.3, **kw)


def expect(server: Server, before: int, episodes: list[Episode], offline: list[int | None]):
    """One start and then a release at the offline reading (or stale input: the
    recording ended without one) per episode."""
    recs = server.wait_for(before + 2 * len(episodes))[before:]
    assert [r["event"] for r in recs[::2]] == ["start"] * len(episodes)
    for rec, r in zip(recs[1::2], offline, strict=True):
        if r is None:
            assert rec["event"] == "stale"
        else:
            assert (rec["event"], rec["reading"]) == ("release", r)
            assert rec["latency_us"] > 0 and rec["stamp_ns"] > 0


def test_play_and_serve_release_at_the_offline_reading(
    server: Server, lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    det = Detector.load(lstm_artifact)
    before = len(server.records()) if server.events.exists() else 0
    summary = play(released_handovers, fast())
    assert summary.handovers == 3
    assert summary.readings == sum(e.n_samples for e in released_handovers)
    expect(
        server,
        before,
        released_handovers,
        [det.first_release(e.wrench) for e in released_handovers],
    )


def test_with_an_impact_each(
    server: Server,
    lstm_artifact: Path,
    released_handovers: list[Episode],
    real_store: EpisodeStore,
) -> None:
    dist = real_store.select(
        real_store.episodes.loc[real_store.episodes["kind"] == "disturbance", "episode_id"]
    )
    impacts = store_impacts(dist, ImpactConfig())
    store = build_store(released_handovers, real_store.label_rule, real_store.rate_hz, "test")
    cond = injected_condition(store, impacts, seed=3, early_tol=250)
    assert all(s is not None for s in cond.impact_start)
    episodes = [
        Episode(
            e.episode_id,
            e.source,
            e.kind,
            w.astype(np.float32),
            e.rate_hz,
            e.rate_hz,
            e.release_index,
        )
        for e, w in zip(released_handovers, cond.wrench, strict=True)
    ]
    det = Detector.load(lstm_artifact)
    before = len(server.records())
    play(episodes, fast(start_type="bool"))
    expect(server, before, episodes, [det.first_release(e.wrench) for e in episodes])


@contextmanager
def gripper(domain: int) -> Iterator[Callable[[], list[bool]]]:
    """A subscriber on the release topic in a participant of its own, as a gripper's
    driver: yields `heard()`, the data of every `std_msgs/Bool` received so far."""
    transport = Transport(domain)
    try:
        reader = transport.reader(RELEASE_TOPIC, Bool)
        deadline = time.monotonic() + 30
        while not reader.get_matched_publications():  # serve's release writer
            assert time.monotonic() < deadline, "no publisher on the release topic"
            time.sleep(0.01)
        heard: list[bool] = []

        def take() -> list[bool]:
            heard.extend(m.data for m in reader.take(N=64) if isinstance(m, Bool))
            return heard

        yield take
    finally:
        close(transport)


def heard_after(heard: Callable[[], list[bool]], n: int, settle_s: float = 0.3) -> list[bool]:
    """`heard()` once it holds n messages (or after 10 s), and `settle_s` more."""
    deadline = time.monotonic() + 10
    while len(heard()) < n and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(settle_s)
    return heard()


def publish_handover(wrench: np.ndarray, pause_before: int | None = None) -> None:
    """A start and the readings at 4x real time (header stamps 2 ms apart), with a 400 ms
    silence before reading `pause_before`: the test's own FT driver."""
    transport = Transport(DOMAIN)
    try:
        w = transport.writer("/ft_sensor/wrench", WrenchStamped)
        s = transport.writer("/handover/start", Empty)
        while not (matched(w) and matched(s)):
            time.sleep(0.01)
        time.sleep(0.2)
        s.write(Empty())
        time.sleep(0.05)
        t0, due = time.time_ns(), time.perf_counter()
        for i, row in enumerate(wrench):
            if i == pause_before:
                time.sleep(0.4)
                due = time.perf_counter()
            due += 0.0005
            while (left := due - time.perf_counter()) > 0:
                time.sleep(left - 2e-4 if left > 2e-4 else 0)  # then spun, as play does
            w.write(wrench_stamped(row, t0 + 2_000_000 * i))
        w.wait_for_acks(duration(seconds=2))
        time.sleep(0.3)
    finally:
        close(transport)


def test_the_gripper_hears_one_release_per_handover(
    server: Server, lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    """Three handovers, each played after its own start: after each, the release topic
    has carried exactly one more Bool, true, and nothing else."""
    det = Detector.load(lstm_artifact)
    before = len(server.records())
    with gripper(DOMAIN) as heard:
        for k, ep in enumerate(released_handovers, start=1):
            play([ep], fast())
            expect(server, before + 2 * (k - 1), [ep], [det.first_release(ep.wrench)])
            assert heard_after(heard, k) == [True] * k


def test_a_stale_stream_never_releases(
    server: Server, lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    """The stream stops for 400 ms (max age 100 ms) 50 readings before the release, then
    goes on to its end: the gripper hears nothing, and then one true for a clean one."""
    ep = released_handovers[0]
    r = Detector.load(lstm_artifact).first_release(ep.wrench)
    before = len(server.records())
    with gripper(DOMAIN) as heard:
        publish_handover(ep.wrench, pause_before=r - 50)
        assert heard_after(heard, 0) == []
        recs = server.wait_for(before + 2)[before:]
        assert [x["event"] for x in recs] == ["start", "stale"]
        assert recs[1]["reading"] == r - 50
        assert len(server.records()) == before + 2  # and nothing after it: no release
        play([ep], fast())
        expect(server, before + 2, [ep], [r])
        assert heard_after(heard, 1) == [True]


def test_a_nonfinite_reading_never_opens_the_gripper(
    server: Server, lstm_artifact: Path, released_handovers: list[Episode]
) -> None:
    """An inf (Fz) 10 readings before the release, the stream ending 100 readings after
    it (before a whole window of finite readings): no release, stale input at the end;
    the gripper hears nothing, and then one true for the clean handover. (An inf: the
    LSTM's NaN scores never opened, its saturated gates made a finite score of an inf.)"""
    ep = released_handovers[0]
    r = Detector.load(lstm_artifact).first_release(ep.wrench)
    w = ep.wrench[: r + 100].copy()
    w[r - 10, 2] = np.inf
    before = len(server.records())
    with gripper(DOMAIN) as heard:
        publish_handover(w)
        assert heard_after(heard, 0) == []
        recs = server.wait_for(before + 2)[before:]
        assert [(x["event"], x["reading"]) for x in recs] == [("start", 0), ("stale", r + 100)]
        assert f"reading {r - 10} is not finite" in server.stderr.read_text()
        play([ep], fast())
        expect(server, before + 2, [ep], [r])
        assert heard_after(heard, 1) == [True]


def test_cli_serve_and_play_a_recording(
    lstm_artifact: Path, released_handovers: list[Episode], tmp_path: Path
) -> None:
    """As a user runs them in two terminals: the recording's folder, then the release."""
    ep = released_handovers[0]
    s = start_server(lstm_artifact, tmp_path, DOMAIN + 1, "--max-handovers", "1")
    played = subprocess.run(
        [*CLI, "play", ep.source, "--domain-id", str(DOMAIN + 1), "--rate-factor", "8"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert played.returncode == 0, played.stderr
    assert f"played 1 handovers, {ep.n_samples} readings" in played.stdout
    out, _ = s.proc.communicate(timeout=30)
    assert s.proc.returncode == 0, s.stderr.read_text()
    assert "1 handovers, 1 releases" in out
    recs = s.records()
    assert [x["event"] for x in recs] == ["start", "release"]
    assert recs[1]["reading"] == Detector.load(lstm_artifact).first_release(ep.wrench)


def test_a_topic_with_another_type_is_an_error(lstm_artifact: Path, tmp_path: Path) -> None:
    s = start_server(lstm_artifact, tmp_path, DOMAIN + 2)
    transport = Transport(DOMAIN + 2)
    try:
        writer = transport.writer("/ft_sensor/wrench", Bool)  # noqa: F841 (kept alive)
        _, err = s.proc.communicate(timeout=30)
    finally:
        close(transport)
    assert s.proc.returncode == 2
    assert (
        "error: topic /ft_sensor/wrench carries std_msgs/msg/Bool, "
        "not geometry_msgs/msg/WrenchStamped" in s.stderr.read_text()
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--detector", "no/such/model"], "no/such/model"),
        (["--detector", "fz-threshold", "--domain-id", "233"], "domain_id"),
        (["--detector", "fz-threshold", "--qos", "fast"], "qos"),
        (["--detector", "fz-threshold", "--wrench-topic", "bad topic"], "'bad topic'"),
    ],
)
def test_serve_errors_are_one_line(args: list[str], message: str) -> None:
    # In this process: each error comes before the node would open the network.
    r = CliRunner().invoke(app, ["serve", *args])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]


def test_play_of_nothing_playable_is_an_error(tmp_path: Path) -> None:
    p = subprocess.run([*CLI, "play", str(tmp_path / "none")], capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.startswith("error: ") and "none" in p.stderr

"""Signal statistics of handovers and impacts, on episodes built to known values, and
the comparison of two stores."""

from __future__ import annotations

import math

import numpy as np
import pytest

from handover_ml.config import LabelRule
from handover_ml.fidelity import compare, compare_by_object, markdown, signal_statistics
from handover_ml.store import Episode, build_store

RATE = 500.0


def _handover() -> np.ndarray:
    w = np.zeros((2201, 6), dtype=np.float32)
    k = np.arange(250)
    w[:250, 1] = 0.1 * np.sin(2 * np.pi * 100.0 * k / RATE)  # 100 Hz "noise", first 0.5 s
    w[:250, 3] = 0.006 * np.sin(2 * np.pi * 50.0 * k / RATE)  # and on tx
    ramp = np.arange(101)
    w[2000:2101, 0] = 0.2 * ramp  # the pull: 0 → 20 N in 0.2 s
    w[2100:2201, 0] = 20.0 - 0.05 * ramp  # relaxes to 15 N at the key press (2200)
    w[2000:2201, 4] = -0.1 * w[2000:2201, 0]  # a 10 cm lever
    w[2000:2201, 5] = 0.02 * w[2000:2201, 0]  # and a 2 cm twist
    return w


def _disturbance() -> np.ndarray:
    w = np.zeros((3000, 6), dtype=np.float32)
    w[1000:1100, 0] = 10.0 * np.sin(np.pi * np.arange(100) / 100)  # a 10 N, 0.2 s hit
    return w


def _store(n_handovers: int = 1):
    eps = [
        Episode(f"h{i}", "test", "handover", _handover(), RATE, RATE, 2200)
        for i in range(n_handovers)
    ]
    eps.append(Episode("d", "test", "disturbance", _disturbance(), RATE, RATE, None))
    return build_store(eps, LabelRule(), RATE, producer="test")


def test_handover_statistics_have_their_built_values() -> None:
    st = signal_statistics(_store())
    row = st.handovers.iloc[0]
    # Onset: |F| > 8 N for 5 readings from reading 2041 on → 2045; peak 20 N at 2100.
    assert row.onset_to_release_s == pytest.approx((2200 - 2045) / RATE, abs=1e-12)
    assert row.pull_peak_n == pytest.approx(20.0, abs=1e-5)
    assert row.onset_to_peak_s == pytest.approx((2100 - 2045) / RATE, abs=1e-12)
    assert row.peak_to_release_s == pytest.approx((2200 - 2100) / RATE, abs=1e-12)
    # 10% (2 N, last at reading 2010) → 90% (18 N, first at 2090).
    assert row.pull_rise_s == pytest.approx(80 / RATE, abs=1e-12)
    assert row.release_level_n == pytest.approx(15.0, abs=1e-5)
    assert row.pull_relaxation == pytest.approx(0.25, abs=1e-6)
    assert row.pre_pull_range_n == 0.0
    assert row.pull_ty_per_fx_m == pytest.approx(-0.1, rel=1e-6)
    assert row.pull_tz_per_fx_m == pytest.approx(0.02, rel=1e-6)
    assert row.pull_yaw_deg == 0.0  # along +x only
    assert row.pull_fz_per_horizontal == 0.0
    # The still segment: a 100 Hz sine on one channel of three.
    assert row.noise_std_n == pytest.approx(0.1 / math.sqrt(2) / 3, rel=1e-2)
    assert row.noise_lag1 == pytest.approx(math.cos(2 * math.pi * 100 / RATE), abs=1e-2)
    assert row.noise_hf_share == pytest.approx(1 / 3, abs=1e-3)
    assert row.noise_std_nm == pytest.approx(0.006 / math.sqrt(2) / 3, rel=1e-2)
    imp = st.impacts.iloc[0]
    assert imp.impact_peak_n == pytest.approx(10.0, abs=1e-4)
    # sin(pi k / 100) > 0.2 for k = 7 ... 93.
    assert imp.impact_duration_s == pytest.approx(87 / RATE, abs=1e-12)


def test_compare_alike_and_apart() -> None:
    a = signal_statistics(_store(3))
    table = compare(a, a).set_index("statistic")
    assert table.loc["pull_peak_n", "ks_d"] == 0.0 and table.loc["pull_peak_n", "n_a"] == 3
    b = signal_statistics(_store(3))
    b.handovers["pull_peak_n"] += 100.0
    apart = compare(a, b).set_index("statistic")
    assert apart.loc["pull_peak_n", "ks_d"] == 1.0
    md = markdown(compare(a, b)).splitlines()
    assert md[0].startswith("| statistic | real: median (5–95%) | simulated")
    assert md[2] == "| pull peak (N) | 20 (20–20) | 120 (120–120) | 3 / 3 | 1.00 |"


def _tool_store(objects: list[str], yaw_deg: float, fz_per_horizontal: float = 0.0):
    eps = []
    for i, obj in enumerate(objects):
        w = _handover()
        f = w[:, 0].copy()
        a = np.deg2rad(yaw_deg)
        w[:, 0], w[:, 1] = f * np.cos(a), w[:, 1] + f * np.sin(a)
        w[:, 2] = fz_per_horizontal * f
        eps.append(Episode(f"{obj}{i}", "test", "handover", w, RATE, RATE, 2200, object=obj))
    return build_store(eps, LabelRule(), RATE, producer="test")


def test_per_object_rows_compare_each_tool_with_itself() -> None:
    a = signal_statistics(_tool_store(["box", "box", "pliers"], 30.0, fz_per_horizontal=-0.5))
    b = signal_statistics(_tool_store(["box", "pliers", "pliers", "wrench"], 0.0))
    assert a.handovers["pull_yaw_deg"].to_numpy() == pytest.approx([30.0] * 3, abs=1e-4)
    t = compare_by_object(a, b)
    # Tools both stores hold, each with the four grasp statistics.
    assert list(t["object"]) == ["box"] * 4 + ["pliers"] * 4
    up = t[t["statistic"] == "pull_fz_per_horizontal"].set_index("object")
    assert up.loc["box", "median_a"] == pytest.approx(-0.5, rel=1e-5)
    assert up.loc["box", "median_b"] == 0.0
    yaw = t[t["statistic"] == "pull_yaw_deg"].set_index("object")
    assert yaw.loc["box", "n_a"] == 2 and yaw.loc["box", "n_b"] == 1
    assert yaw.loc["box", "ks_d"] == 1.0
    assert yaw.loc["pliers", "median_a"] == pytest.approx(30.0, abs=1e-4)
    assert yaw.loc["pliers", "label"] == "pull direction from +x at the key press (°): pliers"
    lever = t[t["statistic"] == "pull_ty_per_fx_m"].set_index("object")
    # ty is -0.1 m times the whole pull, of which fx is cos(30°) in the first store.
    assert lever.loc["box", "median_a"] == pytest.approx(-0.1 / math.cos(math.pi / 6), rel=1e-5)
    assert lever.loc["box", "median_b"] == pytest.approx(-0.1, rel=1e-5)

"""Window features: exact values on a hand-made window."""

from __future__ import annotations

import numpy as np
import pydantic
import pytest

from handover_ml.features import FeatureConfig, window_features


def test_features_of_a_step() -> None:
    cfg = FeatureConfig(spans=(2, 4), levels_n=(1.0, 3.0), local_refs=())
    # 4 readings; force change along x of 0, 0, 2, 4 N (|F − F0| the same), torque
    # change along z of 0, 0, 0, 1 N·m.
    w = np.zeros((1, 4, 6), dtype=np.float32)
    w[0, :, 0] = [10, 10, 12, 14]
    w[0, :, 5] = [0, 0, 0, 1]
    base = np.array([[10, 0, 0, 0, 0, 0]], dtype=np.float64)
    f = dict(zip(cfg.names(), window_features(w, base, cfg, rate_hz=1.0)[0], strict=True))
    assert len(f) == 2 + 2 * 11 + 6 + 2 == 32
    assert f["d_now_n"] == 4.0 and f["dt_now_nm"] == 1.0
    assert (f["d_mean_2"], f["d_max_2"], f["d_min_2"], f["d_slope_2"]) == (3.0, 4.0, 2.0, 2.0)
    assert (f["d_mean_4"], f["d_max_4"], f["d_min_4"]) == (1.5, 4.0, 0.0)
    # Least-squares slope of 0, 0, 2, 4 over t = -1.5..1.5 s: Σ t d / Σ t² = 7 / 5.
    assert np.isclose(f["d_slope_4"], 1.4)
    assert f["fx_std_2"] == 1.0 and f["fx_mean_2"] == 3.0 and f["fy_std_4"] == 0.0
    assert f["dt_mean_4"] == 0.25
    assert (f["d_above_1n"], f["d_above_3n"]) == (0.5, 0.25)


def test_local_reference_features() -> None:
    # 6 readings; fx drifts to 13 N over the first four (the episode-start change is
    # large), then a pull adds 5 N: the local change sees only the pull.
    cfg = FeatureConfig(spans=(2,), levels_n=(), local_refs=(4,), local_ref_readings=2)
    assert cfg.history == 4
    w = np.zeros((1, 6, 6), dtype=np.float32)
    w[0, :, 0] = [10, 11, 13, 13, 13, 18]
    base = np.array([[10, 0, 0, 0, 0, 0]], dtype=np.float64)
    f = dict(zip(cfg.names(), window_features(w, base, cfg, rate_hz=1.0)[0], strict=True))
    # Reference: mean of readings 2 and 3 (4 before the end of the window) = 13 N.
    assert (f["dloc4_now"], f["dloc4_mean_2"], f["dloc4_max_2"]) == (5.0, 2.5, 5.0)
    assert f["d_now_n"] == 8.0
    assert len(f) == 2 + 11 + 6 + 0 + 3


def test_local_reference_longer_than_its_readings() -> None:
    with pytest.raises(pydantic.ValidationError, match="local_ref_readings"):
        FeatureConfig(local_refs=(10,), local_ref_readings=20)

"""Window features: exact values on a hand-made window."""

from __future__ import annotations

import numpy as np

from handover_ml.features import FeatureConfig, window_features


def test_features_of_a_step() -> None:
    cfg = FeatureConfig(spans=(2, 4), levels_n=(1.0, 3.0))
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

"""The FT sensor model: streaming equals batch, its statistics are the configured ones,
and its streaming kernel reads as the per-channel floats it replaced."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_generator.sensing_config import SensorConfig
from sim_generator.sensor import BLOCK, SensorModel, shift_torques
from tests.sim_generator.reference import ListSensor


def signal(n: int) -> np.ndarray:
    t = np.arange(n)[:, None] / 500.0
    return np.sin(2 * np.pi * np.array([0.5, 1, 2, 3, 5, 8]) * t) * np.array([5, 4, 3, 1, 1, 1])


def test_streaming_equals_batch() -> None:
    w = signal(2 * BLOCK + 123)  # crosses two draw blocks
    a = SensorModel(SensorConfig(), 500.0, seed=7)
    b = SensorModel(SensorConfig(), 500.0, seed=7)
    batch = a.apply(w)
    stream = np.array([b.step(x) for x in w])
    np.testing.assert_allclose(stream, batch, rtol=0, atol=1e-12)


POINT_M = (-0.08, 0.07, 0.1)


def test_noise_acts_on_the_torques_about_the_torque_point() -> None:
    # Referred to p, the reading is the sensor of the wrench taken about p: the force
    # noise does not reach the torques through the lever.
    w = signal(BLOCK + 500)
    referred = SensorModel(SensorConfig(), 500.0, seed=5, torque_point_m=POINT_M).apply(w)
    about_p = SensorModel(SensorConfig(), 500.0, seed=5).apply(shift_torques(w, POINT_M, -1.0))
    np.testing.assert_allclose(shift_torques(referred, POINT_M, -1.0), about_p, rtol=0, atol=1e-12)
    # The forces are the point-free model's, the torques are not.
    plain = SensorModel(SensorConfig(), 500.0, seed=5).apply(w)
    np.testing.assert_array_equal(referred[:, :3], plain[:, :3])
    assert np.abs(referred[:, 3:] - plain[:, 3:]).max() > 1e-3


def test_streaming_equals_batch_about_a_torque_point() -> None:
    w = signal(BLOCK + 321)
    a = SensorModel(SensorConfig(), 500.0, seed=8, torque_point_m=POINT_M)
    b = SensorModel(SensorConfig(), 500.0, seed=8, torque_point_m=POINT_M)
    np.testing.assert_allclose(np.array([b.step(x) for x in w]), a.apply(w), rtol=0, atol=1e-12)


def test_noise_has_the_configured_std_and_autocorrelation() -> None:
    cfg = SensorConfig(
        bias_std=(0,) * 6,
        drift_rate_std_per_s=(0,) * 6,
        random_walk_std_per_sqrt_s=(0,) * 6,
        repeat_probability=0.0,
    )
    out = SensorModel(cfg, 500.0, seed=1).apply(np.zeros((400_000, 6)))
    # Fast plus slow AR(1): variances add, autocorrelations mix by variance share.
    v_f, v_s = np.square(cfg.noise_std), np.square(cfg.noise_slow_std)
    np.testing.assert_allclose(out.std(axis=0), np.sqrt(v_f + v_s), rtol=0.02)
    x = out - out.mean(axis=0)
    for lag in (1, 2, 5):
        rho = (x[lag:] * x[:-lag]).mean(axis=0) / x.var(axis=0)
        want = (v_f * np.power(cfg.noise_ar1, lag) + v_s * cfg.noise_slow_ar1**lag) / (v_f + v_s)
        np.testing.assert_allclose(rho, want, atol=0.015)


def test_streaming_continues_after_batch() -> None:
    w = signal(3000)
    a = SensorModel(SensorConfig(), 500.0, seed=9)
    b = SensorModel(SensorConfig(), 500.0, seed=9)
    head = a.apply(w[:2000])
    tail = np.array([a.step(x) for x in w[2000:]])
    whole = np.array([b.step(x) for x in w])
    np.testing.assert_allclose(np.vstack([head, tail]), whole, rtol=0, atol=1e-12)


def test_tare_bias_and_bandwidth() -> None:
    cfg = SensorConfig(
        noise_std=(0,) * 6,
        noise_slow_std=(0,) * 6,
        random_walk_std_per_sqrt_s=(0,) * 6,
        drift_rate_std_per_s=(0,) * 6,
        bandwidth_hz=20.0,
        repeat_probability=0.0,
    )
    model = SensorModel(cfg, 500.0, seed=3)
    w = np.zeros((1000, 6))
    w[:, 2] = 11.0
    w[500:, 0] = 1.0  # a step on fx at reading 500
    out = model.apply(w)
    # Tared: the first reading is the bias alone, the constant 11 N is gone.
    np.testing.assert_allclose(out[0], model.bias, atol=1e-12)
    np.testing.assert_allclose(out[:, 2], model.bias[2], atol=1e-9)
    # First-order low-pass of 20 Hz: the step response is 1 - a^(k - 499) from reading
    # 500 on, a = exp(-2π 20 / 500), i.e. 1 - exp(-t / τ) sampled at the readings.
    a = np.exp(-2 * np.pi * 20.0 / 500.0)
    k = np.arange(500, 1000)
    np.testing.assert_allclose(out[k, 0] - model.bias[0], 1 - a ** (k - 499), atol=1e-12)
    np.testing.assert_allclose(out[:500, 0], model.bias[0], atol=1e-12)


def test_each_seed_its_own_bias_and_noise() -> None:
    a = SensorModel(SensorConfig(), 500.0, seed=1)
    b = SensorModel(SensorConfig(), 500.0, seed=2)
    assert not np.allclose(a.bias, b.bias)
    assert not np.allclose(a.apply(np.zeros((10, 6))), b.apply(np.zeros((10, 6))))


def test_repeated_readings() -> None:
    cfg = SensorConfig(repeat_probability=0.05)
    out = SensorModel(cfg, 500.0, seed=4).apply(signal(100_000))
    same = (np.diff(out, axis=0) == 0).all(axis=1)
    assert same.mean() == pytest.approx(0.05, abs=0.003)
    # A repeat copies all six channels; otherwise no channel repeats.
    assert not ((np.diff(out, axis=0) == 0).any(axis=1) & ~same).any()


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**31),
    st.booleans(),
    st.sampled_from([0.0, 0.05, 0.6]),
    st.one_of(st.just((0.0, 0.0, 0.0)), st.tuples(*[st.floats(-0.2, 0.2)] * 3)),
    st.floats(1e-3, 1e3),
)
def test_the_streaming_kernel_reads_as_the_per_channel_floats(
    seed: int, tare: bool, repeat: float, point: tuple[float, float, float], scale: float
) -> None:
    """`SensorModel.step` (`sensor_step`) against the per-channel float recurrences it
    replaced (`reference.ListSensor`), reading for reading, to the last bit: with and
    without the tare, repeats and a torque point, on wrenches of any size."""
    cfg = SensorConfig(tare=tare, repeat_probability=repeat)
    new = SensorModel(cfg, 500.0, seed, torque_point_m=point)
    old = ListSensor(cfg, 500.0, seed, torque_point_m=point)
    w = np.random.default_rng(seed).normal(size=(300, 6)) * scale
    w[100:120] = 0.0  # zeros, of either sign
    w[110:120] *= -1.0
    for x in w:
        assert new.step(x).tobytes() == old.step(x).tobytes()


def test_the_streaming_kernel_reads_as_the_floats_across_blocks() -> None:
    new = SensorModel(SensorConfig(), 500.0, seed=5, torque_point_m=POINT_M)
    old = ListSensor(SensorConfig(), 500.0, seed=5, torque_point_m=POINT_M)
    got = np.array([new.step(x) for x in signal(BLOCK + 200)])  # the second block's draws
    want = np.array([old.step(x) for x in signal(BLOCK + 200)])
    assert got.tobytes() == want.tobytes()
    new.reset()  # and again from the start
    assert new.step(signal(1)[0]).tobytes() == got[0].tobytes()

"""Protective stops: the braking ramp, SSM's assumed T_s and S_s, the meter on a worked
one-joint stop, and one closed-loop episode with `protective_stop`."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from controller.config import ControllerConfig
from handover_closed_loop.config import ReplayConfig
from handover_closed_loop.loop import run_episode
from handover_closed_loop.stops import (
    StopMeter,
    StopSettings,
    assumed_stop,
    ramp_command,
    ramp_stop_time_s,
    rotation_angle_rad,
)
from handover_ml.detector import Detector
from sim_generator.config import SimConfig


def test_one_joint_at_1_rad_s_braking_at_3_rad_s2() -> None:
    # t = v / a = 1/3 s; d = v^2 / (2 a) = 1/6 rad; halfway through, half the speed.
    assert ramp_stop_time_s([1.0], [3.0]) == pytest.approx(1 / 3)
    assert ramp_command([1.0], 1 / 6, 1 / 3) == pytest.approx([0.5])
    assert ramp_command([1.0], 0.4, 1 / 3) == [0.0]
    # The command held over each period (zero-order hold, dt = 1/300 s, 100 periods of
    # ramp): sum_k (1 - k/100) dt for k = 0..100 = 50.5 dt = (T + dt) / 2.
    dt = 1 / 300
    held = sum(ramp_command([1.0], k * dt, 1 / 3)[0] * dt for k in range(200))
    assert held == pytest.approx(50.5 * dt) and held == pytest.approx((1 / 3 + dt) / 2)
    fine = 1e-5
    assert sum(ramp_command([1.0], k * fine, 1 / 3)[0] * fine for k in range(40000)) == (
        pytest.approx(1 / 6, abs=1e-5)
    )


def test_the_ramp_keeps_the_path() -> None:
    # Joints at 1 and -0.5 rad/s: the slower joint brakes at 1.5 rad/s^2 so that both
    # reach zero at 1/3 s; the ratio of their speeds (the path's direction) stays.
    t = ramp_stop_time_s([1.0, -0.5], [3.0, 3.0])
    assert t == pytest.approx(1 / 3)
    for since in (0.0, 0.1, 0.2, 0.3):
        a, b = ramp_command([1.0, -0.5], since, t)
        assert b == pytest.approx(-0.5 * a)
    assert ramp_command([1.0, -0.5], t, t) == pytest.approx([0.0, 0.0])


def test_assumed_stop_of_both_stopping_models() -> None:
    # joint_limits: T_s = max(1/3, 0.5/3) + 0.002 s; S_s = v_r T_s / 2.
    got = assumed_stop([1.0, -0.5], [0.6, 0.0], "joint_limits", [3.0, 3.0], 0.002, 2.5)
    assert got.time_s == pytest.approx(1 / 3 + 0.002)
    assert got.distances_m == pytest.approx((0.6 * (1 / 3 + 0.002) / 2, 0.0))
    # constant_decel at 2.5 m/s^2: 0.5 m/s stops in 0.2 s over 0.05 m.
    got = assumed_stop([1.0], [0.5, 0.25], "constant_decel", [3.0], 0.002, 2.5)
    assert got.time_s == pytest.approx(0.2)
    assert got.distances_m == pytest.approx((0.05, 0.0125))


def test_rotation_angle_of_quaternions() -> None:
    q0 = np.array([[1.0, 0.0, 0.0, 0.0]])
    q1 = np.array([[math.cos(0.15), 0.0, 0.0, math.sin(0.15)]])  # 0.3 rad about z
    assert rotation_angle_rad(q0, q1) == pytest.approx([0.3])
    assert rotation_angle_rad(q1, -q1) == pytest.approx([0.0])  # the same rotation


def _arm_model(r_m: float, ball_m: float) -> mujoco.MjModel:
    """Six hinges about z at the origin (link1..link6, tool); on link1 a ball of radius
    `ball_m` whose centre is `r_m` from the axis."""
    inert = '<inertial pos="0 0 0" mass="0.1" diaginertia="0.01 0.01 0.01"/>'
    inner = f'<body name="tool">{inert}</body>'
    for k in range(6, 1, -1):
        inner = f'<body name="link{k}"><joint axis="0 0 1"/>{inert}{inner}</body>'
    ball = f'<geom name="ball" type="sphere" size="{ball_m}" pos="{r_m} 0 0" mass="1"/>'
    xml = (
        '<mujoco><worldbody><body name="link1"><joint axis="0 0 1"/>'
        f"{ball}{inner}</body></worldbody></mujoco>"
    )
    return mujoco.MjModel.from_xml_string(xml)


def test_the_meter_on_an_arm_that_follows_its_ramp_exactly() -> None:
    # Joint 1 at 1 rad/s braking at 3 rad/s^2, dt = 1/300 s, the arm following the held
    # command without lag: the command of tick k is 1 - k / 100, zero from k = 100.
    # From tick k the joint still turns by dt (1 + ... + n) / 100 = n (n + 1) / 60000 rad,
    # n = 100 - k; the ball's points are then within 1 mm of rest where 2 R sin(dq / 2)
    # + r dq <= 1e-3 (R = 0.5, r = 0.05): n = 9 (n = 10: 1.008 mm). Stopped at 91 dt,
    # against SSM's T_s = T + dt = 101 dt. Joint 1 turns by 50.5 dt rad; the ball's farthest
    # point moves by at most the centre's chord 2 R sin(dq / 2) plus dq r, against
    # S_s = (R + r) * 1 rad/s * T_s / 2 (its speed at the start, |v| + |w| r).
    dt, r_m, ball_m = 1 / 300, 0.5, 0.05
    meter = StopMeter(
        _arm_model(r_m, ball_m),
        StopSettings(1.0, 1e-3, 0.05, 1e-3),
        "joint_limits",
        (3.0,) * 6,
        dt,
        2.5,
    )
    qpos, qvel = np.zeros(6), np.array([1.0, 0, 0, 0, 0, 0])
    k = 0
    while not meter.finished:
        cmd = np.array(meter.command(k * dt, qpos, qvel, True, False))
        qpos, qvel = qpos + cmd * dt, cmd
        k += 1
        assert k < 1000
    rec = meter.record()
    t_s = 1 / 3 + dt
    assert meter.gripper_open and rec["stop_geom"] == "ball"
    assert rec["stop_assumed_time_s"] == pytest.approx(t_s)
    for n, inside in ((9, True), (10, False)):
        dq_n = n * (n + 1) / 60000
        assert (2 * r_m * math.sin(dq_n / 2) + ball_m * dq_n <= 1e-3) is inside
    assert rec["stop_time_s"] == pytest.approx(91 * dt)
    assert rec["stop_time_ratio"] == pytest.approx(91 / 101)
    dq = 50.5 * dt
    moved = 2 * r_m * math.sin(dq / 2) + dq * ball_m
    assumed = (r_m + ball_m) * t_s / 2
    assert rec["stop_distance_m"] == pytest.approx(moved)
    assert rec["stop_assumed_distance_m"] == pytest.approx(assumed)
    assert rec["stop_distance_ratio"] == pytest.approx(moved / assumed)
    assert rec["stop_distance_excess_m"] == pytest.approx(moved - assumed)


def test_an_arm_at_rest_stops_at_once() -> None:
    meter = StopMeter(
        _arm_model(0.5, 0.05),
        StopSettings(1.0, 1e-3, 0.0, 1e-3),
        "joint_limits",
        (3.0,) * 6,
        0.002,
        2.5,
    )
    assert meter.command(1.0, np.zeros(6), np.zeros(6), False, False) == [0.0] * 6
    rec = meter.record()
    assert meter.finished and rec["stop_time_s"] == 0.0 and rec["stop_time_ratio"] == 0.0
    assert math.isnan(rec["stop_distance_ratio"])  # nothing SSM expected to move 1 mm


@pytest.fixture(scope="module")
def stopped():
    # Episode 2 of seed 3: the stop comes at 1.71 s, while the arm approaches at up to
    # 0.33 rad/s.
    return run_episode(
        ControllerConfig(),
        ReplayConfig(plot_episodes=0, mcap=False),
        SimConfig(),
        Detector.load("force-threshold"),
        seed=3,
        index=2,
        fault_name="protective_stop",
    )[0]


def test_a_protective_stop_is_measured_whole(stopped) -> None:
    r = stopped
    assert r.fault == "protective_stop" and r.fault_t_s < r.duration_s
    # Latched: no outcome but the time's; the gripper stays closed.
    assert r.outcome == "timeout" and not r.released_during_fault
    for v in (r.stop_time_ratio, r.stop_distance_ratio, r.stop_distance_excess_m):
        assert math.isfinite(v)
    assert r.stop_time_s > 0.0
    assert r.stop_assumed_distance_m >= 1e-3


def test_a_protective_stop_stays_within_what_ssm_assumed(stopped) -> None:
    """From its command, the stop stays within the arm's reaction that T_r budgets plus
    the stopping model's T_s and S_s (measured: 0.64 and 0.80 of them)."""
    assert stopped.stop_time_ratio <= 1.0
    assert stopped.stop_distance_ratio <= 1.0

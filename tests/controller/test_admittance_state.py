"""The admittance of Algorithm 1 with its state (`controller.admittance_state`): the
desired motion by kinematics, eq. 5 integrated over T_r, J^-1, against the array
functions of `controller.admittance` and `handover_robot.kinematics`."""

from __future__ import annotations

import numpy as np

from controller.admittance import (
    AdmittanceGains,
    admittance_acceleration,
    dead_zone,
    sensor_to_base,
)
from controller.admittance_state import AdmittanceState
from controller.config import ControllerConfig
from controller.trajectory import PathFollower, SplinePath
from handover_robot.kinematics import Kinematics, dls_solve, point_in_frame, twist_sums
from handover_robot.robot import UR10E

CFG = ControllerConfig()
KIN = Kinematics(UR10E)
TCP = tuple(float(x) for x in CFG.kinematics.tcp_m)
Q0 = np.asarray(CFG.sequence.home_q_rad)
DT = CFG.dt_s


def _at_rest(q: np.ndarray) -> PathFollower:
    f = PathFollower(SplinePath.quintic(q, q, 1.0, 4))
    f.s = f.path.duration_s
    return f


def _tool_pose(q: np.ndarray) -> np.ndarray:
    pose = KIN.fk(q)
    pose[:3, 3] = pose[:3, :3] @ np.asarray(TCP) + pose[:3, 3]
    return pose


def _step(adm: AdmittanceState, q: np.ndarray, qdot: np.ndarray, contact, follower):
    frames = KIN.chain(q.tolist())
    tcp = point_in_frame(frames[-1], TCP)
    sums = twist_sums(frames, qdot.tolist())[KIN.n]
    q_des, qd_des, qdd_des, _ = follower.desired_values()
    return adm.command(
        q.tolist(), frames, tcp, sums, contact, follower, (q_des, qd_des, qdd_des), DT
    )


def test_at_rest_on_the_path_with_no_force_the_command_is_zero():
    adm = AdmittanceState(CFG, KIN, TCP)
    qdot_adm, f_ext = _step(adm, Q0, np.zeros(6), None, _at_rest(Q0))
    assert f_ext == (0.0,) * 6
    np.testing.assert_allclose(qdot_adm, 0.0, atol=1e-12)


def test_one_tick_equals_eq_5_integrated_and_the_array_inverse():
    """Away from the path, moving, pushed: x_dot_adm = x_dot + T_r x_ddot (eq. 5 on the
    arrays) starting at the arm's measured tool twist, q_dot_adm = J^-1 x_dot_adm."""
    adm = AdmittanceState(CFG, KIN, TCP)
    a = CFG.admittance
    gains = AdmittanceGains(np.asarray(a.mass), np.asarray(a.damping), np.asarray(a.stiffness))
    q = Q0 + np.array([0.05, -0.03, 0.04, 0.02, -0.01, 0.03])
    qdot = np.array([0.1, -0.05, 0.08, 0.0, 0.02, -0.04])
    contact = [9.0, -3.0, 2.0, 0.2, 1.5, -0.1]
    qdot_adm, f_ext = _step(adm, q, qdot, contact, _at_rest(Q0))

    pose, pose_des = _tool_pose(q), _tool_pose(Q0)
    jac = KIN.tool_jacobian(KIN.frames(q), np.asarray(TCP))
    xdot = jac @ qdot
    rot = KIN.fk(q)[:3, :3]
    f_ref = dead_zone(
        sensor_to_base(np.asarray(contact), rot, np.asarray(TCP)),
        a.dead_zone_force_n,
        a.dead_zone_torque_nm,
    )
    np.testing.assert_allclose(f_ext, f_ref, atol=1e-12)
    zero = np.zeros(6)
    xddot = admittance_acceleration(gains, pose, pose_des, xdot, zero, zero, f_ref)
    np.testing.assert_allclose(adm.xdot, xdot + xddot * DT, atol=1e-10)
    kc = CFG.kinematics
    expected = dls_solve(jac, xdot + xddot * DT, kc.dls_eps, kc.dls_lambda_max)
    np.testing.assert_allclose(qdot_adm, expected, atol=1e-9)


def test_the_state_is_the_admittances_own_velocity_until_a_restart():
    adm = AdmittanceState(CFG, KIN, TCP)
    path = _at_rest(Q0)
    _step(adm, Q0, np.zeros(6), [20.0, 0, 0, 0, 0, 0], path)
    pushed = np.array(adm.xdot)
    assert np.linalg.norm(pushed[:3]) > 0.0
    # The measured velocity is not fed back: the next tick starts from the state, and
    # with no force and no error only the damping acts (D / M: 5 and 10 per second).
    _step(adm, Q0, np.full(6, 0.3), None, path)
    np.testing.assert_allclose(adm.xdot[:3], pushed[:3] * (1 - 20.0 / 4.0 * DT), atol=1e-15)
    np.testing.assert_allclose(adm.xdot[3:], pushed[3:] * (1 - 1.0 / 0.1 * DT), atol=1e-15)
    adm.restart()  # the arm was stopped: start again at its measured (zero) velocity
    qdot_adm, _ = _step(adm, Q0, np.zeros(6), None, path)
    np.testing.assert_allclose(qdot_adm, 0.0, atol=1e-12)


def test_the_desired_acceleration_is_the_difference_along_the_path():
    """x_ddot_des: J q''_des on a path's first tick, then (x_dot_des(s) - x_dot_des(s_prev))
    / (s - s_prev); held where s does not move; a new path starts again."""
    adm = AdmittanceState(CFG, KIN, TCP)
    q1 = Q0 + np.array([0.3, -0.2, 0.25, 0.1, 0.2, -0.1])
    follower = PathFollower(SplinePath.quintic(Q0, q1, 2.0, 50))
    follower.s = 0.5

    def xdot_des(f: PathFollower) -> np.ndarray:
        q_des, qd_des, _, _ = f.desired_values()
        return KIN.tool_jacobian(KIN.frames(np.array(q_des)), np.asarray(TCP)) @ qd_des

    def xddot_first(f: PathFollower) -> np.ndarray:
        q_des, _, qdd_des, _ = f.desired_values()
        return KIN.tool_jacobian(KIN.frames(np.array(q_des)), np.asarray(TCP)) @ qdd_des

    _step(adm, Q0, np.zeros(6), None, follower)
    np.testing.assert_allclose(adm.xddot_des, xddot_first(follower), atol=1e-10)
    v0 = xdot_des(follower)
    follower.advance(1.0, DT)
    _step(adm, Q0, np.zeros(6), None, follower)
    np.testing.assert_allclose(adm.xddot_des, (xdot_des(follower) - v0) / DT, atol=1e-8)
    held = list(adm.xddot_des)
    follower.advance(0.0, DT)  # alpha = 0: s stands
    _step(adm, Q0, np.zeros(6), None, follower)
    assert adm.xddot_des == held
    follower.replan(Q0, np.full(6, 1.0), np.full(6, 1.5), 0.5, 50)  # a new path
    _step(adm, Q0, np.zeros(6), None, follower)
    np.testing.assert_allclose(adm.xddot_des, xddot_first(follower), atol=1e-10)


def test_a_standing_path_reuses_its_desired_pose():
    adm = AdmittanceState(CFG, KIN, TCP)
    path = _at_rest(Q0)
    _step(adm, Q0, np.zeros(6), None, path)
    cached = adm.desired
    _step(adm, Q0, np.zeros(6), None, path)
    assert adm.desired is cached
    adm.reset()
    assert adm.desired is None and adm.xdot is None and adm.xdot_des_prev is None

"""The admittance of Algorithm 1 with its state: x_des from q_des, eq. 5, J^-1.

    x_des, x_dot_des, x_ddot_des <- q_des, q'_des, q''_des      (forward kinematics)
    x_ddot_adm = M^-1 (D (x_dot_des - x_dot) + K (x_des - x) - F_ext) + x_ddot_des
    x_dot_adm <- x_dot_adm + x_ddot_adm T_r                      (Euler)
    q_dot_adm = J^-1(q) x_dot_adm                                (damped least squares)

x is the tool point and the flange's orientation. The state x_dot is the admittance's
own velocity, not the measured one: the arm runs at alpha x_dot_adm, and feeding that
back, as a literal reading of Algorithm 1 suggests, would make any lasting alpha < 1
compound tick after tick (x_dot_adm = alpha x_dot_adm + T_r x_ddot settles only with a
tracking error of (1 - alpha) x_dot_adm M / (K T_r)).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.admittance import (
    admittance_acceleration_values,
    dead_zone_values,
    sensor_to_base_values,
)
from controller.admittance_kernel import (
    ACC_DIFFERENCE,
    ACC_FIRST,
    ACC_HOLD,
    O_QDOT_ADM,
    O_XDDOT_DES,
    O_XDOT_ADM,
    O_XDOT_DES,
    admittance_kernel,
)
from controller.config import ControllerConfig
from controller.trajectory import PathFollower, SplinePath
from handover_robot.kinematics import (
    Frame,
    Kinematics,
    Vec3,
    dls_solve,
    dls_solve_fast,
    point_in_frame,
    point_jacobian_rows,
    point_velocity,
    quaternion_error_values,
    quaternion_from_axes,
    twist_sums,
)

# The desired pose of (q_des, q'_des): the frames, the tool point, the flange's
# quaternion and the tool's twist.
Desired = tuple[list[Frame], Vec3, list[float], list[float]]


class AdmittanceState:
    """Paper eq. 5-6 at the tool point `tcp_m` (flange frame), on floats."""

    def __init__(self, cfg: ControllerConfig, kin: Kinematics, tcp_m: Vec3) -> None:
        adm, kc = cfg.admittance, cfg.kinematics
        self.kin = kin
        self.tcp_m = tcp_m
        # The diagonals of M, D, K.
        self.gains = (
            np.asarray(adm.mass).tolist(),
            np.asarray(adm.damping).tolist(),
            np.asarray(adm.stiffness).tolist(),
        )
        self.dead_zone = (adm.dead_zone_force_n, adm.dead_zone_torque_nm)
        self.dls = (kc.dls_eps, kc.dls_lambda_max)
        # The kernel's constants and buffers.
        self._tcp_arr = np.array(tcp_m, dtype=float)
        self._dh = kin.dh_table
        self._gains = np.array(self.gains, dtype=float)
        self._out = np.zeros((4, 6))
        self._jac = np.zeros((6, kin.n))
        # The kernel compiled (or loaded from its cache) now, not on the first tick.
        admittance_kernel(
            np.zeros((8, 6)),
            self._tcp_arr,
            self._dh,
            self._gains,
            ACC_FIRST,
            0.0,
            0.0,
            cfg.dt_s,
            self.dls[0],
            self._out,
            self._jac,
        )
        self.reset()

    def reset(self) -> None:
        """No velocity state, no desired motion yet."""
        self.xdot: list[float] | None = None  # x_dot_adm, the tool's twist
        self.desired: tuple[list[float], list[float], Desired] | None = None
        self.path: SplinePath | None = None  # the path x_ddot_des is differenced along
        self.xdot_des_prev: tuple[float, list[float]] | None = None  # (s, x_dot_des)
        self.xddot_des = [0.0] * 6

    @property
    def starting(self) -> bool:
        """The next command starts the admittance at the arm's measured velocity (the
        only command that reads it)."""
        return self.xdot is None

    def restart(self) -> None:
        """The arm was stopped: the next command starts at its measured velocity."""
        self.xdot = None

    def command(
        self,
        q: list[float],
        frames: list[Frame],
        tcp: Vec3,
        sums_tool: Sequence[float],
        contact: list[float] | None,
        follower: PathFollower,
        desired: tuple[list[float], list[float], list[float]],
        dt_s: float,
    ) -> tuple[list[float], Sequence[float]]:
        """`command_reference` with its arithmetic in one compiled call
        (`controller.admittance_kernel`): the same figures, bit for bit
        (tests/controller/test_admittance_kernel.py). `q` are the joint positions of
        `frames` (the kernel computes its own, the same)."""
        self._start(sums_tool, tcp)
        q_des, qd_des, qdd_des = desired
        f_ext = self._external_wrench(frames[-1], contact)
        s_now = follower.s
        prev = self._previous_desired(follower)
        if prev is None:
            mode, prev_s, prev_xdot = ACC_FIRST, 0.0, self.xddot_des
        elif s_now > prev[0]:
            mode, prev_s, prev_xdot = ACC_DIFFERENCE, prev[0], prev[1]
        else:
            mode, prev_s, prev_xdot = ACC_HOLD, prev[0], prev[1]
        x_in = np.array(
            (q, q_des, qd_des, qdd_des, self.xdot, f_ext, prev_xdot, self.xddot_des),
            dtype=float,
        )
        out, jac = self._out, self._jac
        eps, lambda_max = self.dls
        solved = admittance_kernel(
            x_in, self._tcp_arr, self._dh, self._gains, mode, prev_s, s_now, dt_s, eps, out, jac
        )
        xdot_des = out[O_XDOT_DES].tolist()
        if mode != ACC_HOLD:
            self.xddot_des = out[O_XDDOT_DES].tolist()
        self.xdot_des_prev = (s_now, xdot_des)
        self.xdot = out[O_XDOT_ADM].tolist()
        if not solved:  # near a singularity: the SVD of `dls_solve` decides
            return dls_solve(jac.copy(), out[O_XDOT_ADM].copy(), eps, lambda_max).tolist(), f_ext
        return out[O_QDOT_ADM].tolist(), f_ext

    def _start(self, sums_tool: Sequence[float], tcp: Vec3) -> None:
        """At a (re)start the admittance starts at the arm's velocity: the tool's measured
        twist from the flange link's sums (both paths' rule)."""
        if self.xdot is None:
            self.xdot = [*point_velocity(sums_tool, tcp), *sums_tool[:3]]

    def _previous_desired(self, follower: PathFollower) -> tuple[float, list[float]] | None:
        """The last (s, x_dot_des) along the follower's path; None on a new path (a plan,
        a re-plan), whose first x_ddot_des is J q''_des (both paths' rule)."""
        if follower.path is not self.path:
            self.path = follower.path
            self.xdot_des_prev = None
        return self.xdot_des_prev

    def _external_wrench(self, flange: Frame, contact: list[float] | None) -> Sequence[float]:
        """F_ext: the contact wrench (sensor frame; None: no force) in the base frame at
        the tool point, through the dead zone (both paths' rule)."""
        if contact is None:
            return (0.0,) * 6
        x_ax, y_ax, z_ax, _ = flange
        f_base = sensor_to_base_values(contact, x_ax, y_ax, z_ax, self.tcp_m)
        return dead_zone_values(f_base, *self.dead_zone)

    def command_reference(
        self,
        frames: list[Frame],
        tcp: Vec3,
        sums_tool: Sequence[float],
        contact: list[float] | None,
        follower: PathFollower,
        desired: tuple[list[float], list[float], list[float]],
        dt_s: float,
    ) -> tuple[list[float], Sequence[float]]:
        """q_dot_adm and F_ext (base frame, at the tool point, through the dead zone): the
        plain Python reference of `command`.

        `frames` and `tcp` are the arm's and its tool point's now, `sums_tool` the
        measured joint-velocity sums of the flange's link (`twist_sums`), from which the
        tool's measured twist follows; `contact` the FT reading less tare and payload
        (sensor frame; None: no force); `desired` (q_des, q'_des, q''_des) at the
        `follower`'s s; `dt_s` the time to integrate over."""
        self._start(sums_tool, tcp)
        xdot = self.xdot
        q_des, qd_des, qdd_des = desired
        fr_des, tcp_des, quat_des, xdot_des = self._desired_pose(q_des, qd_des)
        xddot_des = self._desired_acceleration(follower, fr_des, tcp_des, xdot_des, qdd_des)

        x_ax, y_ax, z_ax, _ = frames[-1]
        f_ext = self._external_wrench(frames[-1], contact)
        err = [tcp_des[0] - tcp[0], tcp_des[1] - tcp[1], tcp_des[2] - tcp[2]]
        err += quaternion_error_values(quat_des, quaternion_from_axes(x_ax, y_ax, z_ax))
        xddot = admittance_acceleration_values(*self.gains, err, xdot, xdot_des, xddot_des, f_ext)
        xdot_adm = [v + a * dt_s for v, a in zip(xdot, xddot, strict=True)]
        self.xdot = xdot_adm
        n = self.kin.n
        jac = np.array(point_jacobian_rows(frames, n, tcp))
        qdot_adm = dls_solve_fast(jac, np.array(xdot_adm), *self.dls)
        return qdot_adm.tolist(), f_ext

    def _desired_pose(self, q_des: list[float], qd_des: list[float]) -> Desired:
        """x_des and x_dot_des by forward kinematics. While the path stands still
        (arrived, holding at the hand: most of a handover) q_des and q'_des repeat, and
        so do they."""
        cached = self.desired
        if cached is not None and cached[0] == q_des and cached[1] == qd_des:
            return cached[2]
        n = self.kin.n
        fr_des = self.kin.chain(q_des)
        fl_des = fr_des[-1]
        tcp_des = point_in_frame(fl_des, self.tcp_m)
        quat_des = quaternion_from_axes(*fl_des[:3])
        sd = twist_sums(fr_des, qd_des)[n]
        xdot_des = [*point_velocity(sd, tcp_des), *sd[:3]]
        pose = (fr_des, tcp_des, quat_des, xdot_des)
        self.desired = (q_des, qd_des, pose)
        return pose

    def _desired_acceleration(
        self,
        follower: PathFollower,
        fr_des: list[Frame],
        tcp_des: Vec3,
        xdot_des: list[float],
        qdd_des: list[float],
    ) -> list[float]:
        """x_ddot_des = J q''_des + J_dot q'_des = d(J q'_des)/ds (s_ddot = 0, s_dot = 1):
        the difference of x_dot_des between the last two values of s along the path; on
        the first tick of a path (a plan, a re-plan) only J q''_des is known, and where s
        did not move the last value holds."""
        s_now = follower.s
        prev = self._previous_desired(follower)
        if prev is None:
            sdd = twist_sums(fr_des, qdd_des)[self.kin.n]
            self.xddot_des = [*point_velocity(sdd, tcp_des), *sdd[:3]]
        elif s_now > prev[0]:
            ds = s_now - prev[0]
            self.xddot_des = [(a - b) / ds for a, b in zip(xdot_des, prev[1], strict=True)]
        self.xdot_des_prev = (s_now, xdot_des)
        return self.xddot_des

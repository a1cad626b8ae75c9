"""Cartesian admittance control (paper eq. 5-6, Algorithm 1) and FT preprocessing.

    x_ddot_adm = M^-1 ( D (x_dot_des - x_dot) + K (x_des - x) - F_ext ) + x_ddot_des
    x_dot_adm  = x_dot + x_ddot_adm * T_r          (Euler, "integrate" in Algorithm 1)
    q_dot_adm  = J^-1(q) x_dot_adm                  (damped least squares near singularities)

x = (position of the tool point, orientation); the orientation part of x_des - x is the
quaternion error of `handover_robot.kinematics.quaternion_error`. F_ext is the wrench as
the wrist sensor reports it (sensor convention: the wrench the flange side exerts on
the tool, so a payload at rest reads -m g; MuJoCo's force/torque sensors on a site of
the tool body report exactly this), rotated into the
base frame and referred to the tool point, gravity of the payload removed, through a
dead zone. With that convention a person pushing the tool along +x gives F_ext_x < 0
and the admittance yields along +x, as the paper's minus sign requires.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from handover_robot.kinematics import (
    Vec3,
    cross3,
    quaternion_error_values,
    rotation_to_quaternion,
)

GRAVITY_M_S2 = np.array((0.0, 0.0, -9.80665))  # standard gravity, base z up


def dead_zone(wrench: np.ndarray, force_n: float, torque_nm: float) -> np.ndarray:
    """Continuous dead zone on the force and torque vectors.

    Each 3-vector v becomes v * max(0, 1 - band/|v|): zero inside the band, shifted by
    the band outside it, so the admittance sees no step when a force crosses the band
    (a per-axis hard threshold would inject a 4 N step into the dynamics).
    """
    return np.array(dead_zone_values(np.asarray(wrench, dtype=float).tolist(), force_n, torque_nm))


def dead_zone_values(w: Sequence[float], force_n: float, torque_nm: float) -> list[float]:
    """`dead_zone` on six floats."""
    fm = math.hypot(w[0], w[1], w[2])
    tm = math.hypot(w[3], w[4], w[5])
    kf = max(0.0, 1.0 - force_n / fm) if fm > 0.0 else 0.0
    kt = max(0.0, 1.0 - torque_nm / tm) if tm > 0.0 else 0.0
    return [w[0] * kf, w[1] * kf, w[2] * kf, w[3] * kt, w[4] * kt, w[5] * kt]


@dataclass(frozen=True)
class Payload:
    """Gravity of what hangs below the sensor: mass and centre of mass (sensor frame),
    and the sensor offset left after removing it at the tare pose."""

    mass_kg: float
    com_m: np.ndarray
    bias: np.ndarray
    # m g, the centre of mass and the bias as floats, for `contact_wrench_values`.
    _floats: tuple[list[float], list[float], list[float]] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        floats = (
            (self.mass_kg * GRAVITY_M_S2).tolist(),
            np.asarray(self.com_m, dtype=float).tolist(),
            np.asarray(self.bias, dtype=float).tolist(),
        )
        object.__setattr__(self, "_floats", floats)  # frozen: set once, at construction

    @classmethod
    def tare(
        cls,
        wrench_sensor: np.ndarray,
        rot_sensor: np.ndarray,
        mass_kg: float | None = None,
        com_m: np.ndarray | None = None,
    ) -> Payload:
        """The payload from one reading taken at rest, at orientation `rot_sensor`.

        With a known mass and centre of mass (gripper plus object), the reading minus
        their weight at that pose is kept as bias: right whether or not the sensor was
        zeroed before (a sensor zeroed at start reads only changes, and the weight's
        change as the tool turns is what must be removed). Without them they are
        identified from the reading, which then has to be an absolute one (no zeroing):
        f0 = -R^T m g (sensor convention) and tau0 = c x f0 give m = |f0|/|g| and the
        minimum-norm c = (f0 x tau0)/|f0|^2 (c along f0 is not observable from one pose).
        """
        w = np.asarray(wrench_sensor, dtype=float)
        if mass_kg is None:
            f0, tau0 = w[:3], w[3:]
            f_norm2 = float(f0 @ f0)
            mass_kg = float(np.sqrt(f_norm2) / np.linalg.norm(GRAVITY_M_S2))
            com_m = cross3(f0, tau0) / f_norm2 if f_norm2 > 0.0 else np.zeros(3)
        com = np.zeros(3) if com_m is None else np.asarray(com_m, dtype=float)
        p = cls(float(mass_kg), com, np.zeros(6))
        return cls(p.mass_kg, com, w - p.gravity_wrench(rot_sensor))

    def gravity_wrench(self, rot_sensor: np.ndarray) -> np.ndarray:
        """The payload's weight as the sensor reads it (sensor frame) at orientation R."""
        f = -(rot_sensor.T @ (self.mass_kg * GRAVITY_M_S2))
        return np.concatenate((f, cross3(self.com_m, f)))

    def contact_wrench(self, wrench_sensor: np.ndarray, rot_sensor: np.ndarray) -> np.ndarray:
        """Sensor reading minus payload gravity and bias (sensor frame)."""
        return np.asarray(wrench_sensor, dtype=float) - self.gravity_wrench(rot_sensor) - self.bias

    def contact_wrench_values(
        self, wrench_sensor: Sequence[float], x: Vec3, y: Vec3, z: Vec3
    ) -> list[float]:
        """`contact_wrench` on floats, the sensor's orientation given by its axes x, y, z
        (the columns of R): f = -R^T m g has the components -m (axis . g)."""
        (g0, g1, g2), (c0, c1, c2), bias = self._floats
        f0 = -(x[0] * g0 + x[1] * g1 + x[2] * g2)
        f1 = -(y[0] * g0 + y[1] * g1 + y[2] * g2)
        f2 = -(z[0] * g0 + z[1] * g1 + z[2] * g2)
        grav = (f0, f1, f2, c1 * f2 - c2 * f1, c2 * f0 - c0 * f2, c0 * f1 - c1 * f0)
        return [w - gr - b for w, gr, b in zip(wrench_sensor, grav, bias, strict=True)]


def sensor_to_base(wrench_sensor: np.ndarray, rot_sensor: np.ndarray, tcp_m: np.ndarray):
    """Rotate a sensor-frame wrench into the base frame and refer its moment to the tool
    point at `tcp_m` (sensor frame): tau_tcp = tau - r x f."""
    f = rot_sensor @ wrench_sensor[:3]
    tau = rot_sensor @ (wrench_sensor[3:] - cross3(tcp_m, wrench_sensor[:3]))
    return np.concatenate((f, tau))


def sensor_to_base_values(
    w: Sequence[float], x: Vec3, y: Vec3, z: Vec3, tcp_m: Sequence[float]
) -> list[float]:
    """`sensor_to_base` on floats, R given by its columns x, y, z."""
    f0, f1, f2, t0, t1, t2 = w
    r0, r1, r2 = tcp_m
    # tau - r x f in the sensor frame, then both vectors rotated: R v = v0 x + v1 y + v2 z.
    m0 = t0 - (r1 * f2 - r2 * f1)
    m1 = t1 - (r2 * f0 - r0 * f2)
    m2 = t2 - (r0 * f1 - r1 * f0)
    return [
        f0 * x[0] + f1 * y[0] + f2 * z[0],
        f0 * x[1] + f1 * y[1] + f2 * z[1],
        f0 * x[2] + f1 * y[2] + f2 * z[2],
        m0 * x[0] + m1 * y[0] + m2 * z[0],
        m0 * x[1] + m1 * y[1] + m2 * z[1],
        m0 * x[2] + m1 * y[2] + m2 * z[2],
    ]


@dataclass(frozen=True)
class AdmittanceGains:
    """Diagonals of M, D, K (translation in kg, N·s/m, N/m; rotation in kg·m², N·m·s, N·m)."""

    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray


def admittance_acceleration(
    gains: AdmittanceGains,
    pose: np.ndarray,
    pose_des: np.ndarray,
    xdot: np.ndarray,
    xdot_des: np.ndarray,
    xddot_des: np.ndarray,
    f_ext: np.ndarray,
) -> np.ndarray:
    """Paper eq. 5: x_ddot_adm = M^-1 (D (x_dot_des - x_dot) + K (x_des - x) - F_ext) + x_ddot_des.

    `pose`, `pose_des` are 4x4 tool poses; velocities are twists [v; w] (base frame);
    F_ext in the sensor convention, base frame, moment about the tool point.
    """
    err = (pose_des[:3, 3] - pose[:3, 3]).tolist()
    err += quaternion_error_values(
        rotation_to_quaternion(pose_des[:3, :3]).tolist(),
        rotation_to_quaternion(pose[:3, :3]).tolist(),
    )
    return np.array(
        admittance_acceleration_values(
            gains.mass.tolist(),
            gains.damping.tolist(),
            gains.stiffness.tolist(),
            err,
            np.asarray(xdot, dtype=float).tolist(),
            np.asarray(xdot_des, dtype=float).tolist(),
            np.asarray(xddot_des, dtype=float).tolist(),
            np.asarray(f_ext, dtype=float).tolist(),
        )
    )


def admittance_acceleration_values(
    mass: Sequence[float],
    damping: Sequence[float],
    stiffness: Sequence[float],
    err: Sequence[float],
    xdot: Sequence[float],
    xdot_des: Sequence[float],
    xddot_des: Sequence[float],
    f_ext: Sequence[float],
) -> list[float]:
    """Paper eq. 5 per axis on floats: (D (x_dot_des - x_dot) + K e - F_ext) / M + x_ddot_des,
    e the pose error (position difference, then the quaternion error)."""
    return [
        (d * (vd - v) + k * e - f) / m + ad
        for m, d, k, e, v, vd, ad, f in zip(
            mass, damping, stiffness, err, xdot, xdot_des, xddot_des, f_ext, strict=True
        )
    ]

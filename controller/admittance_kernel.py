"""The admittance's 500 Hz arithmetic in one compiled call (`admittance_kernel`).

`AdmittanceState.command_reference` (controller/admittance_state.py) computes, every
tick, the desired pose and twist of (q_des, q'_des) by forward kinematics, x_ddot_des,
the pose error, paper eq. 5, the Euler step and q_dot_adm = J^-1 x_dot_adm (damped least
squares, `dls_solve_fast`). Here the same operations run in the same order on arrays
(`handover_core.jit.kernel`); the undamped inverse calls the same LAPACK routines
(Cholesky `dpotrf` for the test sigma_min > eps, LU `dgesv` for the solve, through
numba's `np.linalg`, which binds SciPy's LAPACK). Where the SVD of `dls_solve` must
decide (near a singularity) the kernel says so and the caller finishes in Python.
What stays in Python: the state's bookkeeping and the FT wrench through the dead zone
(`dead_zone_values` uses `math.hypot`, whose extended-precision sum the kernel would
not reproduce).
"""

from __future__ import annotations

import math

import numpy as np

from handover_core.jit import kernel
from handover_robot.kinematics_kernel import (
    chain_into,
    point_in_frame_k,
    point_jacobian_into,
    point_velocity_k,
    twist_sums_into,
)

# Rows of the input block `x_in` (8, 6) and of the output block `out` (4, 6).
X_Q, X_Q_DES, X_QD_DES, X_QDD_DES, X_XDOT, X_F_EXT, X_PREV_XDOT_DES, X_HELD_XDDOT = range(8)
O_XDOT_DES, O_XDDOT_DES, O_XDOT_ADM, O_QDOT_ADM = range(4)
# How x_ddot_des follows (`AdmittanceState._desired_acceleration`).
ACC_FIRST, ACC_DIFFERENCE, ACC_HOLD = 0, 1, 2


@kernel
def _shepperd_axes(f: np.ndarray) -> tuple:
    """`quaternion_from_axes` of frame `f`'s axes (Shepperd 1978, w >= 0)."""
    m00, m10, m20 = f[0, 0], f[0, 1], f[0, 2]
    m01, m11, m21 = f[1, 0], f[1, 1], f[1, 2]
    m02, m12, m22 = f[2, 0], f[2, 1], f[2, 2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        norm = -norm
    return w / norm, x / norm, y / norm, z / norm


@kernel
def _quaternion_error(qd: tuple, qe: tuple) -> tuple:
    """`quaternion_error_values` (Siciliano eq. 3.91, the short way round)."""
    wd, xd, yd, zd = qd
    we, xe, ye, ze = qe
    if wd * we + xd * xe + yd * ye + zd * ze < 0.0:
        wd, xd, yd, zd = -wd, -xd, -yd, -zd
    return (
        we * xd - wd * xe - (yd * ze - zd * ye),
        we * yd - wd * ye - (zd * xe - xd * ze),
        we * zd - wd * ze - (xd * ye - yd * xe),
    )


@kernel
def _tool_twist(sums: np.ndarray, p: tuple, out: np.ndarray) -> None:
    # [*point_velocity(sums, p), *sums[:3]]
    v0, v1, v2 = point_velocity_k(sums, p[0], p[1], p[2])
    out[0], out[1], out[2] = v0, v1, v2
    out[3], out[4], out[5] = sums[0], sums[1], sums[2]


@kernel
def _undamped_solve(jac: np.ndarray, xdot: np.ndarray, eps: float, out: np.ndarray) -> bool:
    """`dls_solve_fast`'s square case: J J^T - eps^2 I positive definite (Cholesky)
    then J q_dot = x_dot (LU); False where the SVD must decide."""
    a = np.dot(jac, jac.T)
    for i in range(a.shape[0]):
        a[i, i] -= eps * eps
    try:
        np.linalg.cholesky(a)
    except Exception:  # not positive definite: sigma_min <= eps
        return False
    try:
        x = np.linalg.solve(jac, xdot)
    except Exception:  # singular
        return False
    out[:] = x
    return True


@kernel
def admittance_kernel(x_in, tcp_m, dh, gains, acc_mode, prev_s, s_now, dt_s, eps, out, jac):
    """`AdmittanceState.command_reference` from its inputs `x_in` (rows X_*): x_dot_des,
    x_ddot_des, x_dot_adm and q_dot_adm into `out` (rows O_*), J into `jac`; False
    where q_dot_adm is left to `dls_solve` (the SVD)."""
    n = dh.shape[0]
    frames = np.empty((n + 1, 4, 3))
    fr_des = np.empty((n + 1, 4, 3))
    sums = np.empty((n + 1, 6))
    chain_into(x_in[X_Q], dh, frames)
    chain_into(x_in[X_Q_DES], dh, fr_des)
    tcp = point_in_frame_k(frames[n], tcp_m)
    tcp_des = point_in_frame_k(fr_des[n], tcp_m)
    twist_sums_into(fr_des, x_in[X_QD_DES], sums)
    xdot_des = out[O_XDOT_DES]
    _tool_twist(sums[n], tcp_des, xdot_des)
    xddot_des = out[O_XDDOT_DES]
    if acc_mode == ACC_FIRST:  # only J q''_des is known
        twist_sums_into(fr_des, x_in[X_QDD_DES], sums)
        _tool_twist(sums[n], tcp_des, xddot_des)
    elif acc_mode == ACC_DIFFERENCE:  # d(J q'_des)/ds
        ds = s_now - prev_s
        for k in range(6):
            xddot_des[k] = (xdot_des[k] - x_in[X_PREV_XDOT_DES, k]) / ds
    else:
        xddot_des[:] = x_in[X_HELD_XDDOT]
    e_o = _quaternion_error(_shepperd_axes(fr_des[n]), _shepperd_axes(frames[n]))
    err = (tcp_des[0] - tcp[0], tcp_des[1] - tcp[1], tcp_des[2] - tcp[2], e_o[0], e_o[1], e_o[2])
    xdot_adm = out[O_XDOT_ADM]
    for k in range(6):
        m, d, kk = gains[0, k], gains[1, k], gains[2, k]
        xdot = x_in[X_XDOT, k]
        a = (d * (xdot_des[k] - xdot) + kk * err[k] - x_in[X_F_EXT, k]) / m + xddot_des[k]
        xdot_adm[k] = xdot + a * dt_s
    point_jacobian_into(frames, n, tcp, jac)
    return _undamped_solve(jac, xdot_adm, eps, out[O_QDOT_ADM])

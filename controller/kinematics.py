"""Forward kinematics, geometric Jacobians and damped least squares for a DH arm.

Standard DH convention (the one of Universal Robots' "DH parameters for calculations of
kinematics and dynamics" page, `controller.robot.UR10E`): the transform from frame i-1
to frame i is  Rot_z(q_i) · Trans_z(d_i) · Trans_x(a_i) · Rot_x(alpha_i); frame 0 is
the robot base, frame n the tool flange. Jacobians are geometric (Siciliano et al.,
"Robotics: Modelling, Planning and Control", Sec. 3.1.3): linear velocity of a point and
angular velocity of the frame, both in the base frame, the convention of MuJoCo's
`mj_jacSite`.

The damped least-squares inverse uses the singular-value-dependent damping of
Nakamura & Hanafusa (1986) / Chiaverini (1997): no damping while the smallest singular
value is above `eps`, rising smoothly to `lambda_max` at a singularity, so that the
result is finite for every finite Jacobian.
"""

from __future__ import annotations

import math

import numpy as np

from controller.robot import RobotParams


class Kinematics:
    """FK and Jacobians of one arm; the DH constants are cached as arrays."""

    def __init__(self, robot: RobotParams) -> None:
        self.robot = robot
        self.n = robot.n_joints
        self._a = np.asarray(robot.dh_a_m, dtype=float)
        self._d = np.asarray(robot.dh_d_m, dtype=float)
        self._ca = np.cos(np.asarray(robot.dh_alpha_rad, dtype=float))
        self._sa = np.sin(np.asarray(robot.dh_alpha_rad, dtype=float))
        self._eye4 = np.eye(4)
        self._link = np.zeros((self.n, 4, 4))
        self._link[:, 2, 1] = self._sa
        self._link[:, 2, 2] = self._ca
        self._link[:, 2, 3] = self._d
        self._link[:, 3, 3] = 1.0

    def frames(self, q: np.ndarray) -> np.ndarray:
        """Homogeneous transforms of frames 0..n in the base frame, shape (n+1, 4, 4)."""
        q = np.asarray(q, dtype=float)
        ct, st = np.cos(q), np.sin(q)
        a = self._link  # constant rows already filled; only the q-dependent entries change
        a[:, 0, 0] = ct
        a[:, 0, 1] = -st * self._ca
        a[:, 0, 2] = st * self._sa
        a[:, 0, 3] = self._a * ct
        a[:, 1, 0] = st
        a[:, 1, 1] = ct * self._ca
        a[:, 1, 2] = -ct * self._sa
        a[:, 1, 3] = self._a * st
        out = np.empty((self.n + 1, 4, 4))
        out[0] = self._eye4
        for i in range(self.n):
            np.matmul(out[i], a[i], out=out[i + 1])
        return out

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Flange pose (frame n) in the base frame, a 4x4 homogeneous transform."""
        return self.frames(q)[-1]

    def jacobian_from_frames(
        self, frames: np.ndarray, link: int, point_m: np.ndarray | None = None
    ) -> np.ndarray:
        """Geometric Jacobian (6, n) of a point fixed to frame `link` (1..n).

        `point_m` is the point in frame `link` (default: its origin). Columns of joints
        beyond `link` are zero: they do not move that point.
        """
        if not 1 <= link <= self.n:
            raise ValueError(f"link must be in 1..{self.n}, got {link}")
        t = frames[link]
        p = t[:3, 3] if point_m is None else t[:3, :3] @ np.asarray(point_m) + t[:3, 3]
        jac = np.zeros((6, self.n))
        z = frames[:link, :3, 2]  # joint i+1 turns about z of frame i
        jac[:3, :link] = cross3(z, p - frames[:link, :3, 3]).T
        jac[3:, :link] = z.T
        return jac

    def point_jacobians(
        self, frames: np.ndarray, links: np.ndarray, points_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions (m, 3) and linear Jacobians (m, 3, n) of m points, point i fixed to
        frame links[i] at points_m[i] (in that frame), all in one vectorised pass."""
        t = frames[links]  # (m, 4, 4)
        p = np.einsum("mij,mj->mi", t[:, :3, :3], points_m) + t[:, :3, 3]
        z = frames[:-1, :3, 2]  # (n, 3)
        o = frames[:-1, :3, 3]
        jv = cross3(z[None, :, :], p[:, None, :] - o[None, :, :])  # (m, n, 3)
        jv *= (np.arange(self.n)[None, :] < links[:, None])[:, :, None]
        return p, np.swapaxes(jv, 1, 2)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian (6, n) of the flange: [v; w] = J q_dot, base frame."""
        return self.jacobian_from_frames(self.frames(q), self.n)

    def tool_jacobian(self, frames: np.ndarray, tcp_m: np.ndarray) -> np.ndarray:
        """Geometric Jacobian of a tool point `tcp_m` given in the flange frame."""
        return self.jacobian_from_frames(frames, self.n, tcp_m)


def cross3(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """u x v over the last axis (broadcasting); `np.cross` costs ~30 us a call."""
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    out = np.empty(np.broadcast_shapes(u.shape, v.shape))
    np.subtract(u1 * v2, u2 * v1, out=out[..., 0])
    np.subtract(u2 * v0, u0 * v2, out=out[..., 1])
    np.subtract(u0 * v1, u1 * v0, out=out[..., 2])
    return out


def dls_solve(jac: np.ndarray, xdot: np.ndarray, eps: float, lambda_max: float) -> np.ndarray:
    """q_dot = J^T (J J^T + lambda^2 I)^-1 x_dot with singular-value-dependent damping.

    lambda^2 = (1 - (sigma_min/eps)^2) lambda_max^2 when sigma_min < eps, else 0
    (Chiaverini 1997). With lambda = 0 this is the exact inverse of a square, full-rank
    J. Finite for every finite input.
    """
    u, sigma, vt = np.linalg.svd(jac, full_matrices=False)
    s_min = sigma[-1]
    lam2 = 0.0 if s_min >= eps else (1.0 - (s_min / eps) ** 2) * lambda_max**2
    denom = sigma**2 + lam2
    # sigma_i / (sigma_i^2 + lambda^2); zero where both vanish (exact singularity, no damping)
    gain = np.divide(sigma, denom, out=np.zeros_like(sigma), where=denom > 0.0)
    return vt.T @ (gain * (u.T @ xdot))


def rotation_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = np.asarray(rot)[:3, :3].tolist()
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
    return np.array((w / norm, x / norm, y / norm, z / norm))


def quaternion_error(q_des: np.ndarray, q_cur: np.ndarray) -> np.ndarray:
    """Orientation error e_o (base frame) between unit quaternions (w, x, y, z).

    e_o = eta_e eps_d - eta_d eps_e - eps_d x eps_e  (Siciliano et al., eq. 3.91), the
    vector part of Q_d * Q_e^-1; the desired quaternion is first put in the same
    hemisphere as the current one so the error takes the short way round.
    """
    if float(np.dot(q_des, q_cur)) < 0.0:
        q_des = -q_des
    eta_d, eps_d = q_des[0], q_des[1:]
    eta_e, eps_e = q_cur[0], q_cur[1:]
    return eta_e * eps_d - eta_d * eps_e - cross3(eps_d, eps_e)


def ik_pose(
    kin: Kinematics,
    target: np.ndarray,
    q_seed: np.ndarray,
    tcp_m: np.ndarray,
    *,
    max_iter: int = 200,
    tol_m: float = 1e-6,
    tol_rad: float = 1e-6,
    eps: float = 0.05,
    lambda_max: float = 0.1,
) -> tuple[np.ndarray, bool]:
    """Joint angles putting the tool point at `target` (4x4, tool frame = flange frame
    translated by `tcp_m`), by damped Newton steps from `q_seed`.

    Returns (q, converged). Never NaN: unreachable targets end at the closest
    configuration the damped iteration finds, with converged = False.
    """
    q = np.array(q_seed, dtype=float)
    p_t, quat_t = target[:3, 3], rotation_to_quaternion(target[:3, :3])
    tcp = np.asarray(tcp_m, dtype=float)
    for _ in range(max_iter):
        fr = kin.frames(q)
        t = fr[-1]
        p = t[:3, :3] @ tcp + t[:3, 3]
        # Twice the quaternion error: ~ the rotation vector, so Newton converges
        # quadratically (the vector part alone is sin(theta/2): half a step each time).
        e_rot = 2.0 * quaternion_error(quat_t, rotation_to_quaternion(t[:3, :3]))
        e = np.concatenate((p_t - p, e_rot))
        if np.linalg.norm(e[:3]) < tol_m and np.linalg.norm(e[3:]) < tol_rad:
            return q, True
        dq = dls_solve(kin.tool_jacobian(fr, tcp), e, eps, lambda_max)
        step = np.linalg.norm(dq)
        if step > 0.5:  # keep Newton steps inside the linear region
            dq *= 0.5 / step
        q = q + dq
    return q, False

"""Joint trajectories with path-velocity decomposition (paper Sec. II-III, Algorithm 1).

A quintic polynomial takes the arm from q_i to q_f (Corke's `jtraj`, used by the paper
through the Robotics Toolbox); it is sampled and interpolated with a cubic spline
(paper Sec. VI-A), giving the geometric path q_des(s) and its derivatives q'_des(s),
q''_des(s). The curvilinear abscissa s is in seconds of the nominal timing: with
s_dot = 1 the robot runs the quintic as planned, and the safety layer slows it down by
advancing s with s_dot = alpha (Euler, s_ddot = 0 as in the paper):

    s <- s + alpha * T_r,   q_des = q_des(s),   q_dot_des = q'_des(s),   q_ddot_des = q''_des(s)

The desired velocity handed to the admittance is the path's nominal one (s_dot = 1);
the safety layer scales the command by alpha, u = alpha q_dot_adm, and s advances by
the same alpha, so the arm moves along the path at the rate s advances (eq. 9,
q_dot = q'_des(s) s_dot, with s_dot = alpha applied once, in the command).

Re-planning (the tracked hand moved) starts a new quintic from the current q_des with
the current path derivatives as boundary conditions, so q_des and its first two path
derivatives are continuous across the switch.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

# Peak |velocity| and |acceleration| of the rest-to-rest quintic 10t^3-15t^4+6t^5 over a
# unit move and unit duration: 15/8 at t = 1/2, and 10/sqrt(3) at t = 1/2 -+ sqrt(3)/6.
_QUINTIC_PEAK_VEL = 15.0 / 8.0
_QUINTIC_PEAK_ACC = 10.0 / np.sqrt(3.0)


def quintic_coefficients(
    q0: np.ndarray,
    qf: np.ndarray,
    duration_s: float,
    v0: np.ndarray | None = None,
    a0: np.ndarray | None = None,
) -> np.ndarray:
    """Coefficients c (6, n) of q(t) = sum_k c_k t^k with q(0)=q0, q'(0)=v0, q''(0)=a0,
    q(T)=qf, q'(T)=0, q''(T)=0 (zero end velocity and acceleration)."""
    q0 = np.asarray(q0, dtype=float)
    qf = np.asarray(qf, dtype=float)
    v0 = np.zeros_like(q0) if v0 is None else np.asarray(v0, dtype=float)
    a0 = np.zeros_like(q0) if a0 is None else np.asarray(a0, dtype=float)
    t = float(duration_s)
    if not t > 0.0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    h = qf - q0
    c = np.zeros((6, q0.size))
    c[0], c[1], c[2] = q0, v0, 0.5 * a0
    c[3] = (20 * h - (12 * v0) * t - (3 * a0) * t**2) / (2 * t**3)
    c[4] = (-30 * h + (16 * v0) * t + (3 * a0) * t**2) / (2 * t**4)
    c[5] = (12 * h - (6 * v0) * t - a0 * t**2) / (2 * t**5)
    return c


def quintic_duration(
    q0: np.ndarray,
    qf: np.ndarray,
    qd_max_rad_s: np.ndarray,
    qdd_max_rad_s2: np.ndarray,
    min_duration_s: float,
) -> float:
    """Shortest rest-to-rest quintic duration keeping every joint within the limits."""
    dq = np.abs(np.asarray(qf, dtype=float) - np.asarray(q0, dtype=float))
    t_vel = np.max(_QUINTIC_PEAK_VEL * dq / np.asarray(qd_max_rad_s))
    t_acc = np.max(np.sqrt(_QUINTIC_PEAK_ACC * dq / np.asarray(qdd_max_rad_s2)))
    return float(max(t_vel, t_acc, min_duration_s))


@dataclass(frozen=True)
class PathSample:
    """The path at abscissa s: q_des(s), q'_des(s), q''_des(s) and whether s is at the end."""

    q: np.ndarray
    dq_ds: np.ndarray
    d2q_ds2: np.ndarray
    finished: bool


class SplinePath:
    """Cubic-spline interpolation of a quintic, evaluated at s in [0, duration_s]."""

    def __init__(self, coefficients: np.ndarray, duration_s: float, n_knots: int) -> None:
        if n_knots < 4:
            raise ValueError(f"n_knots must be at least 4, got {n_knots}")
        self.duration_s = float(duration_s)
        self.coefficients = coefficients
        knots = np.linspace(0.0, self.duration_s, n_knots)
        powers = knots[:, None] ** np.arange(6)[None, :]
        samples = powers @ coefficients
        d_coef = coefficients[1:] * np.arange(1, 6)[:, None]
        # Clamped spline: the end slopes are the quintic's, so boundary velocities carry over.
        v_start = d_coef[0]
        v_end = (knots[-1] ** np.arange(5)) @ d_coef
        spline = CubicSpline(knots, samples, bc_type=((1, v_start), (1, v_end)))
        self._x = spline.x
        self._c = spline.c  # (4, n_intervals, n_joints), highest power first
        self.q_end = samples[-1]
        # The same as floats for `sample_values` (the 500 Hz path): breakpoints, and per
        # interval the four coefficient rows (c3, c2, c1, c0).
        self._x_list: list[float] = self._x.tolist()
        self._c_list: list[list[list[float]]] = np.swapaxes(self._c, 0, 1).tolist()
        self._q_end_list: list[float] = self.q_end.tolist()

    @classmethod
    def quintic(
        cls,
        q0: np.ndarray,
        qf: np.ndarray,
        duration_s: float,
        n_knots: int,
        v0: np.ndarray | None = None,
        a0: np.ndarray | None = None,
    ) -> SplinePath:
        """The spline of the quintic q0 -> qf; v0, a0 are path derivatives at s = 0."""
        return cls(quintic_coefficients(q0, qf, duration_s, v0, a0), duration_s, n_knots)

    def sample(self, s: float) -> PathSample:
        """q_des, q'_des, q''_des at s (clamped to the path: at rest past its end)."""
        if s >= self.duration_s:
            zero = np.zeros_like(self.q_end)
            return PathSample(self.q_end.copy(), zero, zero.copy(), True)
        s = max(s, 0.0)
        i = int(np.searchsorted(self._x, s, side="right")) - 1
        i = min(max(i, 0), self._x.size - 2)
        h = s - self._x[i]
        c3, c2, c1, c0 = self._c[:, i, :]
        q = ((c3 * h + c2) * h + c1) * h + c0
        dq = (3.0 * c3 * h + 2.0 * c2) * h + c1
        d2q = 6.0 * c3 * h + 2.0 * c2
        return PathSample(q, dq, d2q, False)

    def sample_values(self, s: float) -> tuple[list[float], list[float], list[float], bool]:
        """`sample` on floats: (q, q', q'', finished), no arrays built (the 500 Hz path)."""
        if s >= self.duration_s:
            n = len(self._q_end_list)
            return list(self._q_end_list), [0.0] * n, [0.0] * n, True
        s = max(s, 0.0)
        x = self._x_list
        i = min(max(bisect.bisect_right(x, s) - 1, 0), len(x) - 2)
        h = s - x[i]
        c3, c2, c1, c0 = self._c_list[i]
        q = [((a * h + b) * h + c) * h + d for a, b, c, d in zip(c3, c2, c1, c0, strict=True)]
        dq = [(3.0 * a * h + 2.0 * b) * h + c for a, b, c in zip(c3, c2, c1, strict=True)]
        d2q = [6.0 * a * h + 2.0 * b for a, b in zip(c3, c2, strict=True)]
        return q, dq, d2q, False


class PathFollower:
    """Path-velocity decomposition: the abscissa s advanced by the safety scaling alpha."""

    def __init__(self, path: SplinePath) -> None:
        self.path = path
        self.s = 0.0

    def desired(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """q_des(s), q'_des(s), q''_des(s) at the current s, and whether the path ended."""
        smp = self.path.sample(self.s)
        return smp.q, smp.dq_ds, smp.d2q_ds2, smp.finished

    def desired_values(self) -> tuple[list[float], list[float], list[float], bool]:
        """`desired` as lists of floats (`SplinePath.sample_values`)."""
        return self.path.sample_values(self.s)

    def advance(self, alpha: float, dt_s: float) -> None:
        """Euler step of s_dot = alpha (paper Algorithm 1, line 'integrate(s, alpha, T_r)')."""
        self.s = min(self.s + alpha * dt_s, self.path.duration_s)

    def replan(
        self,
        qf: np.ndarray,
        qd_max_rad_s: np.ndarray,
        qdd_max_rad_s2: np.ndarray,
        min_duration_s: float,
        n_knots: int,
    ) -> None:
        """Start a new quintic from the current path state towards `qf`.

        The new path begins where the old one is, with its path velocity and
        acceleration, so q_des, q_dot_des and q_ddot_des stay continuous. Its duration is
        the rest-to-rest one for the remaining move, but no shorter than the time the
        current path velocity needs to be brought to rest within the acceleration limit.
        """
        smp = self.path.sample(self.s)
        v0, a0 = smp.dq_ds, smp.d2q_ds2
        t_rest = quintic_duration(smp.q, qf, qd_max_rad_s, qdd_max_rad_s2, min_duration_s)
        t_brake = float(np.max(2.0 * np.abs(v0) / np.asarray(qdd_max_rad_s2)))
        duration = max(t_rest, t_brake)
        self.path = SplinePath.quintic(smp.q, qf, duration, n_knots, v0, a0)
        self.s = 0.0

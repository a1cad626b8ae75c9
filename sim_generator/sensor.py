"""The wrist FT sensor model: bandwidth, coloured noise, tare, bias and slow drift.

For reading k (t_k = k / rate) of the physical wrench w_k (MuJoCo, flange frame):

    y_k   = a y_{k-1} + (1 - a) w_k,        y_0 = w_0,   a = exp(-2π f_bw / rate)
    n_k   = ρ n_{k-1} + σ sqrt(1 - ρ²) e_k,  n_0 = σ e_0   (AR(1): std σ, lag-1 corr ρ)
    s_k   = ρ_s s_{k-1} + σ_s sqrt(1 - ρ_s²) h_k,  s_0 = σ_s h_0   (slow AR(1))
    r_k   = r_{k-1} + s_rw sqrt(1 / rate) g_k,  r_0 = 0     (random walk)
    out_k = y_k - tare + b + c t_k + r_k + n_k + s_k,  or out_{k-1} with probability p (k > 0)

per channel, with `tare = y_0` when `SensorConfig.tare` (the controller zeroes the
sensor with the object in the gripper, as ur_rtde's zeroFtSensor) and per-episode
bias b ~ N(0, bias_std) and drift rate c ~ N(0, drift_rate_std_per_s); a repeated
reading (probability `repeat_probability`) copies the previous output, as the 500 Hz
stream of the recordings does for about 5% of its readings. e, g (and the repeat
draw) are standard normal, drawn in fixed blocks of `BLOCK` readings from the
episode's own generator, so streaming (`step`, one reading at a time, used by `HandoverWorld`) and
batch (`apply`, used by the episode generator) give the same numbers. `step` runs every
2 ms tick of the closed loop: its arithmetic is the kernel `sensor_step`, channel by
channel the recurrences above in their order.

The noise terms act on the torques about `torque_point_m` (flange frame), the point the
episode store refers its torques to: the sensor of the recordings is there, seen from
the simulated flange. The model takes w about that point (τ - p × F), adds its terms
and refers the reading back to the flange origin (τ + p × F). Adding them about the
flange origin instead let the force noise into the stored torques through the lever
p: the still segments' torque noise came out 1.7-2× the recordings' (docs/notes/sim-sensor.md,
sensor-noise table).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter
from scipy.stats import norm

from handover_core.jit import kernel
from sim_generator.sensing_config import SensorConfig

BLOCK = 4096
COLUMNS = 19  # noise 0:6, random walk 6:12, repeat 12, slow noise 13:19
# `sensor_step`'s parameters, rows of (10, 6): per channel AR(1) coefficient, its
# innovation, the slow noise's innovation, the random walk's step, bias, drift rate,
# std of the first fast and slow draws; then the scalars (a, 1 - a, ρ_s, the repeat's
# quantile, the rate, tare 1/0) and the torque point (x, y, z, referred 1/0).
RHO, INNOV, INNOV_S, RW, BIAS, DRIFT, SIGMA, SIGMA_S, SCALARS, POINT = range(10)
# Its state, rows of (6, 6): filtered wrench, fast noise, slow noise, random walk, tare,
# the last output (torques about the torque point).
Y, NOISE, SLOW, WALK, TARE, OUT = range(6)


class SensorModel:
    """Stateful sensor of one episode; `reset()` restarts its random stream."""

    def __init__(
        self,
        cfg: SensorConfig,
        rate_hz: float,
        seed: int,
        torque_point_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        self.cfg = cfg
        self.torque_point_m = tuple(float(v) for v in torque_point_m)
        self._refer = any(self.torque_point_m)
        self.rate_hz = float(rate_hz)
        self.seed = int(seed)
        self.a = float(np.exp(-2 * np.pi * cfg.bandwidth_hz / self.rate_hz))
        self.rho = np.array(cfg.noise_ar1, dtype=np.float64)
        self.sigma = np.array(cfg.noise_std, dtype=np.float64)
        self.innov = self.sigma * np.sqrt(1 - self.rho**2)
        self.rho_s = float(cfg.noise_slow_ar1)
        self.sigma_s = np.array(cfg.noise_slow_std, dtype=np.float64)
        self.innov_s = self.sigma_s * np.sqrt(1 - self.rho_s**2)
        self.rw_step = np.array(cfg.random_walk_std_per_sqrt_s) * np.sqrt(1 / self.rate_hz)
        # Repeat when a standard normal falls below this quantile.
        p = cfg.repeat_probability
        self.repeat_below = float(norm.ppf(p)) if p > 0 else -np.inf
        self._par = np.zeros((10, 6))
        self._par[[RHO, INNOV, INNOV_S, RW]] = self.rho, self.innov, self.innov_s, self.rw_step
        self._par[[SIGMA, SIGMA_S]] = self.sigma, self.sigma_s
        scalars = (self.a, 1 - self.a, self.rho_s, self.repeat_below, self.rate_hz, cfg.tare)
        self._par[SCALARS] = scalars
        self._par[POINT] = (*self.torque_point_m, self._refer, 0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        rng = np.random.default_rng(self.seed)
        self._rng = rng
        self.bias = rng.normal(size=6) * np.array(self.cfg.bias_std)
        self.drift_per_s = rng.normal(size=6) * np.array(self.cfg.drift_rate_std_per_s)
        self._par[[BIAS, DRIFT]] = self.bias, self.drift_per_s
        self._blocks: list[np.ndarray] = []
        self.k = 0
        self._state = np.zeros((6, 6))  # the streaming state (`step`)

    def _draws(self, k0: int, k1: int) -> np.ndarray:
        """Standard normals (k1 - k0, COLUMNS) of readings k0..k1-1."""
        while len(self._blocks) * BLOCK < k1:
            self._blocks.append(self._rng.standard_normal((BLOCK, COLUMNS)))
        b0, b1 = k0 // BLOCK, (k1 - 1) // BLOCK
        block = self._blocks[b0] if b0 == b1 else np.concatenate(self._blocks[b0 : b1 + 1])
        off = k0 - b0 * BLOCK
        return block[off : off + (k1 - k0)]

    def warm(self) -> None:
        """`sensor_step` compiled (or loaded from numba's cache) now, on scratch arrays:
        no draw, no state changed."""
        out = np.empty(6)
        block = np.zeros((BLOCK, COLUMNS))
        sensor_step(0, block, 0, np.zeros(6), self._par.copy(), self._state.copy(), out)

    def step(self, wrench: np.ndarray) -> np.ndarray:
        """The reading of one physical wrench (6,) -> (6,) float64."""
        k = self.k
        b, off = divmod(k, BLOCK)
        if b >= len(self._blocks):
            self._draws(k, k + 1)
        out = np.empty(6)
        sensor_step(k, self._blocks[b], off, wrench, self._par, self._state, out)
        self.k = k + 1
        return out

    def apply(self, wrench: np.ndarray) -> np.ndarray:
        """Readings of a whole episode from its first reading: (n, 6) -> (n, 6) float64."""
        if self.k != 0:
            self.reset()
        w = np.asarray(wrench, dtype=np.float64)
        n = w.shape[0]
        if n == 0:
            return np.zeros((0, 6))
        if self._refer:
            w = shift_torques(w, self.torque_point_m, -1.0)
        z = self._draws(0, n)
        a = self.a
        # y_0 = w_0, then the first-order recurrence: lfilter with that initial state.
        y = np.empty_like(w)
        y[0] = w[0]
        if n > 1:
            y[1:] = lfilter([1 - a], [1, -a], w[1:], axis=0, zi=(a * w[0])[None, :])[0]
        fast = np.empty((n, 6))
        slow = np.empty((n, 6))
        for j in range(6):
            x = self.innov[j] * z[:, j]
            x[0] = self.sigma[j] * z[0, j]
            fast[:, j] = lfilter([1.0], [1.0, -self.rho[j]], x)
            x = self.innov_s[j] * z[:, 13 + j]
            x[0] = self.sigma_s[j] * z[0, 13 + j]
            slow[:, j] = lfilter([1.0], [1.0, -self.rho_s], x)
        noise = fast + slow
        walk = np.cumsum(self.rw_step * z[:, 6:12], axis=0)
        walk -= self.rw_step * z[0, 6:12]  # r_0 = 0
        t = np.arange(n)[:, None] / self.rate_hz
        tare = y[0] if self.cfg.tare else np.zeros(6)
        self.k = n
        st = self._state
        st[Y], st[WALK], st[NOISE], st[SLOW], st[TARE] = y[-1], walk[-1], fast[-1], slow[-1], tare
        out = y - tare + self.bias + self.drift_per_s * t + walk + noise
        repeat = z[:, 12] < self.repeat_below
        repeat[0] = False
        if repeat.any():
            # Each repeated reading copies the last one that was not repeated.
            last = np.maximum.accumulate(np.where(repeat, 0, np.arange(n)))
            out = out[last]
        st[OUT] = out[-1]
        return shift_torques(out, self.torque_point_m, 1.0) if self._refer else out


def shift_torques(
    wrench: np.ndarray, point_m: tuple[float, float, float], sign: float
) -> np.ndarray:
    """Readings (n, 6) with τ + sign · p × F: sign -1 refers the torques to the point p,
    +1 back to the origin."""
    out = np.array(wrench, dtype=np.float64)
    out[:, 3:] += sign * np.cross(np.asarray(point_m, dtype=np.float64), out[:, :3])
    return out


@kernel
def sensor_step(
    k: int,
    block: np.ndarray,
    off: int,
    wrench: np.ndarray,
    par: np.ndarray,
    state: np.ndarray,
    out: np.ndarray,
) -> None:
    """`SensorModel.step`'s reading k of `wrench` (6,) into `out` (6,), from the draws
    `block[off]`; `par` and `state` as `RHO`.. and `Y`.. name their rows. The channels'
    arithmetic, term for term, that of the module's recurrences (and `shift_torques`)."""
    a, a1, rho_s = par[SCALARS, 0], par[SCALARS, 1], par[SCALARS, 2]
    below, rate, tare = par[SCALARS, 3], par[SCALARS, 4], par[SCALARS, 5] != 0.0
    px, py, pz, refer = par[POINT, 0], par[POINT, 1], par[POINT, 2], par[POINT, 3] != 0.0
    y, n, s, r, ta, last = state[Y], state[NOISE], state[SLOW], state[WALK], state[TARE], state[OUT]
    fx, fy, fz, tx, ty, tz = wrench[0], wrench[1], wrench[2], wrench[3], wrench[4], wrench[5]
    if refer:  # the torques about the torque point (`shift_torques`, sign -1)
        tx, ty, tz = (
            tx + -1.0 * (py * fz - pz * fy),
            ty + -1.0 * (pz * fx - px * fz),
            tz + -1.0 * (px * fy - py * fx),
        )
    w = (fx, fy, fz, tx, ty, tz)
    z = block[off]
    if k == 0:  # y_0 = w_0, n_0 = σ e_0, s_0 = σ_s h_0, r_0 = 0
        for j in range(6):
            y[j] = w[j]
            n[j] = par[SIGMA, j] * z[j]
            s[j] = par[SIGMA_S, j] * z[13 + j]
            r[j] = 0.0
            ta[j] = y[j] if tare else 0.0
    else:
        for j in range(6):
            y[j] = a * y[j] + a1 * w[j]
            n[j] = par[RHO, j] * n[j] + par[INNOV, j] * z[j]
            s[j] = rho_s * s[j] + par[INNOV_S, j] * z[13 + j]
            r[j] = r[j] + par[RW, j] * z[6 + j]
    # Unless the stream repeats the last reading (`repeat_probability`):
    if k == 0 or not z[12] < below:
        t = k / rate
        for j in range(6):
            last[j] = y[j] - ta[j] + par[BIAS, j] + par[DRIFT, j] * t + r[j] + n[j] + s[j]
    for j in range(6):
        out[j] = last[j]
    if refer:  # back about the flange origin (sign +1)
        fx, fy, fz = last[0], last[1], last[2]
        out[3] = last[3] + 1.0 * (py * fz - pz * fy)
        out[4] = last[4] + 1.0 * (pz * fx - px * fz)
        out[5] = last[5] + 1.0 * (px * fy - py * fx)

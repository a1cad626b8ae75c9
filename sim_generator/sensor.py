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
batch (`apply`, used by the episode generator) give the same numbers.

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

from sim_generator.sensing_config import SensorConfig

BLOCK = 4096
COLUMNS = 19  # noise 0:6, random walk 6:12, repeat 12, slow noise 13:19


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
        self._rho_l, self._innov_l = self.rho.tolist(), self.innov.tolist()
        self._innov_s_l, self._rw_l = self.innov_s.tolist(), self.rw_step.tolist()
        # Repeat when a standard normal falls below this quantile.
        p = cfg.repeat_probability
        self.repeat_below = float(norm.ppf(p)) if p > 0 else -np.inf
        self.reset()

    def reset(self) -> None:
        rng = np.random.default_rng(self.seed)
        self._rng = rng
        self.bias = rng.normal(size=6) * np.array(self.cfg.bias_std)
        self.drift_per_s = rng.normal(size=6) * np.array(self.cfg.drift_rate_std_per_s)
        self._bias_l, self._drift_l = self.bias.tolist(), self.drift_per_s.tolist()
        self._blocks: list[np.ndarray] = []
        self.k = 0
        # The streaming state, per channel as floats (`step`).
        self._y = [0.0] * 6
        self._n = [0.0] * 6
        self._s = [0.0] * 6
        self._r = [0.0] * 6
        self._tare = [0.0] * 6
        self._out = [0.0] * 6

    def _draws(self, k0: int, k1: int) -> np.ndarray:
        """Standard normals (k1 - k0, COLUMNS) of readings k0..k1-1."""
        while len(self._blocks) * BLOCK < k1:
            self._blocks.append(self._rng.standard_normal((BLOCK, COLUMNS)))
        b0, b1 = k0 // BLOCK, (k1 - 1) // BLOCK
        block = self._blocks[b0] if b0 == b1 else np.concatenate(self._blocks[b0 : b1 + 1])
        off = k0 - b0 * BLOCK
        return block[off : off + (k1 - k0)]

    def step(self, wrench: np.ndarray) -> np.ndarray:
        """The reading of one physical wrench (6,) -> (6,) float64."""
        k = self.k
        b, off = divmod(k, BLOCK)
        if b >= len(self._blocks):
            self._draws(k, k + 1)
        w = wrench.tolist()
        if self._refer:
            w = shift_torques_floats(w, self.torque_point_m, -1.0)
        if k == 0:
            z = self._blocks[b][off]
            self._y = [float(v) for v in w]
            self._n = (self.sigma * z[:6]).tolist()
            self._s = (self.sigma_s * z[13:19]).tolist()
            self._r = [0.0] * 6
            self._tare = list(self._y) if self.cfg.tare else [0.0] * 6
            repeat = False
        else:
            # On floats, in the numpy expressions' order: bit-identical to the array
            # version and faster on six channels (a third less time a reading).
            z = self._blocks[b][off].tolist()
            e_n, e_r, e_s = z[:6], z[6:12], z[13:19]
            a, a1, rho_s = self.a, 1 - self.a, self.rho_s
            self._y = [a * y + a1 * v for y, v in zip(self._y, w, strict=True)]
            self._n = [
                r * n + i * e
                for r, n, i, e in zip(self._rho_l, self._n, self._innov_l, e_n, strict=True)
            ]
            self._s = [
                rho_s * s + i * e for s, i, e in zip(self._s, self._innov_s_l, e_s, strict=True)
            ]
            self._r = [r + st * e for r, st, e in zip(self._r, self._rw_l, e_r, strict=True)]
            repeat = z[12] < self.repeat_below
        self.k = k + 1
        if repeat:  # the stream repeats the last reading (`repeat_probability`)
            return self._reading()
        t = k / self.rate_hz
        self._out = [
            y - ta + bi + c * t + r + n + s
            for y, ta, bi, c, r, n, s in zip(
                self._y,
                self._tare,
                self._bias_l,
                self._drift_l,
                self._r,
                self._n,
                self._s,
                strict=True,
            )
        ]
        return self._reading()

    def _reading(self) -> np.ndarray:
        """The last output, its torques about the flange origin again."""
        if self._refer:
            return np.array(shift_torques_floats(self._out, self.torque_point_m, 1.0))
        return np.array(self._out)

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
        self._y, self._r = y[-1].tolist(), walk[-1].tolist()
        self._n, self._s = fast[-1].tolist(), slow[-1].tolist()
        self._tare = np.asarray(tare, dtype=np.float64).tolist()
        out = y - tare + self.bias + self.drift_per_s * t + walk + noise
        repeat = z[:, 12] < self.repeat_below
        repeat[0] = False
        if repeat.any():
            # Each repeated reading copies the last one that was not repeated.
            last = np.maximum.accumulate(np.where(repeat, 0, np.arange(n)))
            out = out[last]
        self._out = out[-1].tolist()
        return shift_torques(out, self.torque_point_m, 1.0) if self._refer else out


def shift_torques(
    wrench: np.ndarray, point_m: tuple[float, float, float], sign: float
) -> np.ndarray:
    """Readings (n, 6) with τ + sign · p × F: sign -1 refers the torques to the point p,
    +1 back to the origin."""
    out = np.array(wrench, dtype=np.float64)
    out[:, 3:] += sign * np.cross(np.asarray(point_m, dtype=np.float64), out[:, :3])
    return out


def shift_torques_floats(
    w: list[float], point_m: tuple[float, float, float], sign: float
) -> list[float]:
    """`shift_torques` of one reading, on floats (the streaming path, ~six channels a tick)."""
    fx, fy, fz, tx, ty, tz = w
    px, py, pz = point_m
    return [
        fx,
        fy,
        fz,
        tx + sign * (py * fz - pz * fy),
        ty + sign * (pz * fx - px * fz),
        tz + sign * (px * fy - py * fx),
    ]

"""The person's hand holding the object once the gripper has let it go.

A soft grip: a spring-damper (`PersonConfig.hand_stiffness_n_per_m`,
`hand_damping_ns_per_m`) pulls the handle towards an anchor that retracts away from
the robot (`retract_speed_m_s`, for one second) and carries the object's weight; a
rotational spring-damper holds the object's orientation at the release, with the same
bandwidth (`hand_rot_bandwidth_hz`, critically damped) about each principal axis of its
inertia, so that a long tool's weight moment about its handle cannot turn it out of
the hand. The pull at the release fades (`release_force_decay_s`). The grip is as
strong as the share of the load the hand had taken when the gripper opened
(`capacity`): a release early in the transfer can still drop the object.

The grip's wrench is computed every tick while the person holds the object, by
`grip_wrench`, a kernel of the arithmetic of the rule on arrays (numpy's, term for term;
the tests compare the two bit for bit).
"""

from __future__ import annotations

import mujoco
import numpy as np

from handover_core.jit import kernel
from handover_core.mat3 import mat_t_vec, mat_vec
from sim_generator.config import PersonConfig
from sim_generator.model import ModelIndex

_SITE = mujoco.mjtObj.mjOBJ_SITE
# `grip_wrench`'s vectors, rows of (5, 3): the anchor at the release, the retreat's
# direction, the pull's direction, the weight carried (world up), the object's
# principal moments of inertia.
ANCHOR, AWAY, PULL_DIR, WEIGHT, INERTIA = range(5)


class HandHold:
    """The soft grip after the release: its anchor, its strength, its wrench."""

    def __init__(
        self,
        cfg: PersonConfig,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        ix: ModelIndex,
        weight_up_n: np.ndarray,
    ) -> None:
        self._cfg = cfg
        self._model = model
        self._data = data
        self._obj_body = ix.object_body
        self._handle_site = ix.handle_site
        self._weight_up_n = weight_up_n  # (3,): the object's weight, carried (world up)
        # The kernel's inputs: its vectors and gains, MuJoCo's arrays, two buffers.
        self._vec = np.zeros((5, 3))
        self._vec[INERTIA] = model.body_inertia[self._obj_body]
        self._gains = np.array(
            [
                cfg.hand_stiffness_n_per_m,
                cfg.hand_damping_ns_per_m,
                cfg.retract_speed_m_s,
                2 * np.pi * cfg.hand_rot_bandwidth_hz,
            ]
        )
        self._frames = (data.site_xpos, data.xipos, data.xmat, data.ximat)
        self._quat_now = data.xquat[self._obj_body]
        self._vel = np.zeros(6)
        self._err = np.zeros(3)
        self.reset()

    def reset(self) -> None:
        """No grip yet."""
        self.capacity = 0.0
        self._t_open_s = 0.0
        self._anchor0_m = np.zeros(3)
        self._quat_open = np.array([1.0, 0.0, 0.0, 0.0])
        self._away = np.zeros(3)
        self._pull_n = 0.0
        self._pull_dir = np.zeros(3)
        self.wrench = np.zeros(6)  # on the object about its centre of mass (world)
        self._vec[[ANCHOR, AWAY, PULL_DIR]] = 0.0
        self._vec[WEIGHT] = self._weight_up_n

    def start(
        self,
        t_s: float,
        capacity: float,
        pull_n: float,
        pull_dir: np.ndarray,
        away: np.ndarray,
    ) -> None:
        """The gripper opened at `t_s`: hold the object where it is, as it is turned,
        with `capacity` (the share of the load the hand had taken), the pull `pull_n`
        along `pull_dir` fading, and retract along `away` (horizontal, unit)."""
        d = self._data
        self.capacity = capacity
        self._t_open_s = t_s
        self._anchor0_m = d.site_xpos[self._handle_site].copy()
        self._quat_open = d.xquat[self._obj_body].copy()
        self._pull_n = pull_n
        self._pull_dir = pull_dir
        self._away = away
        self._vec[[ANCHOR, AWAY, PULL_DIR]] = self._anchor0_m, away, pull_dir

    def warm(self) -> None:
        """`grip_wrench` compiled (or loaded from numba's cache) now, not at the first
        tick that holds: called on scratch copies, nothing of the grip changed."""
        frames = tuple(np.array(a) for a in self._frames)
        grip_wrench(
            0.0,
            0.0,
            0.0,
            self._vel.copy(),
            self._err.copy(),
            self._vec.copy(),
            self._gains.copy(),
            *frames,
            self._handle_site,
            self._obj_body,
            np.empty(6),
        )

    def force(self, t: float) -> np.ndarray:
        """The hand's force (3,) on the object at the handle at time t; the whole
        wrench, with the grip's torque, goes to `wrench`."""
        d = self._data
        since = t - self._t_open_s
        mujoco.mj_objectVelocity(self._model, d, _SITE, self._handle_site, self._vel, 0)
        mujoco.mju_subQuat(self._err, self._quat_open, self._quat_now)
        # numpy's exp, as the rule on arrays has it (its own SIMD code, which can round
        # otherwise than libm's that a kernel would call).
        fade = np.exp(-since / self._cfg.release_force_decay_s)
        out = np.empty(6)
        grip_wrench(
            since,
            self.capacity,
            self._pull_n * fade,
            self._vel,
            self._err,
            self._vec,
            self._gains,
            *self._frames,
            self._handle_site,
            self._obj_body,
            out,
        )
        self.wrench = out
        return out[:3]


@kernel
def grip_wrench(
    since: float,
    c: float,
    pull: float,
    vel: np.ndarray,
    err: np.ndarray,
    vec: np.ndarray,
    gains: np.ndarray,
    site_xpos: np.ndarray,
    xipos: np.ndarray,
    xmat: np.ndarray,
    ximat: np.ndarray,
    site: int,
    ob: int,
    out: np.ndarray,
) -> None:
    """The grip's wrench (6,) on the object about its centre of mass into `out`, its
    force first: `since` the release, capacity `c`, the fading pull `pull`, the handle's
    velocity `vel` (rotation, translation: `mj_objectVelocity`) and the orientation
    error `err` (`mju_subQuat`) now; `vec` as `ANCHOR`.. name its rows, `gains`: the
    stiffness, the damping, the retreat's speed and the rotation's 2π bandwidth."""
    k, b, speed, w = gains[0], gains[1], gains[2], gains[3]
    ramp = 1.0 if since > 1.0 else since  # Python's min(since, 1.0)
    f = np.empty(3)
    for j in range(3):
        anchor = vec[ANCHOR, j] + vec[AWAY, j] * speed * ramp
        v_anchor = vec[AWAY, j] * speed if since < 1.0 else 0.0
        spring = k * (anchor - site_xpos[site, j]) + b * (v_anchor - vel[3 + j])
        f[j] = c * (spring + vec[WEIGHT, j]) + pull * vec[PULL_DIR, j]
    # Per principal axis: stiffness I_k w², damping 2 I_k w (the same bandwidth).
    r0, r1, r2 = mat_vec(xmat, ob, err[0], err[1], err[2])
    e0, e1, e2 = mat_t_vec(ximat, ob, r0, r1, r2)
    p0, p1, p2 = mat_t_vec(ximat, ob, vel[0], vel[1], vel[2])
    ww, w2 = w * w, 2 * w
    u0 = vec[INERTIA, 0] * (ww * e0 - w2 * p0)
    u1 = vec[INERTIA, 1] * (ww * e1 - w2 * p1)
    u2 = vec[INERTIA, 2] * (ww * e2 - w2 * p2)
    t0, t1, t2 = mat_vec(ximat, ob, u0, u1, u2)
    a0, a1, a2 = (
        site_xpos[site, 0] - xipos[ob, 0],
        site_xpos[site, 1] - xipos[ob, 1],
        site_xpos[site, 2] - xipos[ob, 2],
    )
    out[0], out[1], out[2] = f[0], f[1], f[2]
    out[3] = c * t0 + (a1 * f[2] - a2 * f[1])
    out[4] = c * t1 + (a2 * f[0] - a0 * f[2])
    out[5] = c * t2 + (a0 * f[1] - a1 * f[0])

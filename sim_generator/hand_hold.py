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
"""

from __future__ import annotations

import mujoco
import numpy as np

from handover_core.vec3 import cross3
from sim_generator.config import PersonConfig
from sim_generator.model import ModelIndex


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

    def force(self, t: float) -> np.ndarray:
        """The hand's force (3,) on the object at the handle at time t; the whole
        wrench, with the grip's torque, goes to `wrench`."""
        cfg, d, ob = self._cfg, self._data, self._obj_body
        c = self.capacity
        since = t - self._t_open_s
        anchor = self._anchor0_m + self._away * cfg.retract_speed_m_s * min(since, 1.0)
        v_anchor = self._away * cfg.retract_speed_m_s if since < 1.0 else np.zeros(3)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(
            self._model, d, mujoco.mjtObj.mjOBJ_SITE, self._handle_site, vel, 0
        )
        pos = d.site_xpos[self._handle_site]
        pull = self._pull_n * np.exp(-since / cfg.release_force_decay_s)
        f = (
            c
            * (
                cfg.hand_stiffness_n_per_m * (anchor - pos)
                + cfg.hand_damping_ns_per_m * (v_anchor - vel[3:])
                + self._weight_up_n
            )
            + pull * self._pull_dir
        )
        err = np.zeros(3)
        mujoco.mju_subQuat(err, self._quat_open, d.xquat[ob])
        r = d.xmat[ob].reshape(3, 3)
        w = 2 * np.pi * cfg.hand_rot_bandwidth_hz
        # Per principal axis k: stiffness I_k w², damping 2 I_k w (the same bandwidth).
        ri = d.ximat[ob].reshape(3, 3)  # principal axes in the world
        inertia = self._model.body_inertia[ob]
        e_p = ri.T @ (r @ err)
        w_p = ri.T @ vel[:3]
        torque = c * (ri @ (inertia * (w * w * e_p - 2 * w * w_p)))
        arm = pos - d.xipos[ob]
        self.wrench = np.concatenate([f, torque + np.array(cross3(arm, f))])
        return f

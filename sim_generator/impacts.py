"""The impacts of the simulated world: the scenario's half-sine force pulses on the
object or the gripper, at their scheduled times.

Each pulse acts at its point, so an off-centre hit also turns the sensor's torques:
`Pulse.offset_m` (the target's axes) from the object's centre of mass, or from the
gripper's flange plus `GRIPPER_HIT_Z_M` along the tool axis. The pulses are drawn around the real
disturbance recording's impacts (`sim_generator.scenario`, docs/simulator.md "The
world"); a hit on an object already knocked out of the gripper no longer meets it.

The forces are 3-vectors of floats (`handover_core.vec3`), with numpy's rounding
(`handover_core.mat3` for the rotations): while a pulse acts they are computed every
tick, where numpy's cost on 3-vectors would be most of the work.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from handover_core.mat3 import mat_vec
from handover_core.vec3 import Vec3, add3, cross3
from sim_generator.model import ModelIndex
from sim_generator.scenario import Pulse, Scenario

# Hits on the gripper land on its body, this far along the tool axis from the flange.
GRIPPER_HIT_Z_M = 0.08


def half_sine(p: Pulse, t_rel: float) -> float:
    """The pulse's force (N) `t_rel` seconds after it began; 0 outside it."""
    if t_rel < 0.0 or t_rel >= p.duration_s:
        return 0.0
    return p.force_n * float(np.sin(np.pi * t_rel / p.duration_s))


class Impacts:
    """The scenario's impacts: when each acts, and the force it exerts."""

    def __init__(self, scenario: Scenario, data: mujoco.MjData, ix: ModelIndex) -> None:
        self._data = data
        self._obj_body = ix.object_body
        self._tool_body = ix.tool_body
        self._xmat, self._xpos, self._xipos = data.xmat, data.xpos, data.xipos
        # Absolute start times: a handover's impacts are relative to the scheduled
        # arrival (the reach's end), a disturbance episode's to its start.
        sc = scenario
        base = 0.0 if sc.kind == "disturbance" else sc.reach_start_s + sc.reach_duration_s
        self.schedule: list[tuple[float, Pulse]] = [(base + p.start_s, p) for p in sc.impacts]
        self.reset()

    def reset(self) -> None:
        """Back to t = 0: none has acted yet."""
        self.next_s = min((t for t, _ in self.schedule), default=np.inf)
        self.force_n = 0.0  # |force| of the impacts acting now

    @property
    def times_s(self) -> list[float]:
        """Absolute start times (s) of the scenario's impacts."""
        return [t for t, _ in self.schedule]

    def forces(self, t: float, object_loose: Callable[[], bool]) -> tuple[Vec3 | None, Vec3 | None]:
        """The impacts' forces (world frame) at time t on the object and on the gripper
        (None: none); their total magnitude goes to `force_n`. `object_loose` says
        whether the object has been knocked out of the gripper (asked only while a
        pulse on it acts)."""
        impact_obj = impact_tool = None
        self.force_n = 0.0
        if t >= self.next_s:
            for ti, p in self.schedule:
                f = half_sine(p, t - ti)
                if f > 0.0:
                    if p.target == "object" and object_loose():
                        continue  # knocked loose: the hit no longer meets it
                    self.force_n += f
                    dx, dy, dz = p.direction
                    v = (f * dx, f * dy, f * dz)
                    if p.target == "object":
                        impact_obj = v if impact_obj is None else add3(impact_obj, v)
                    else:
                        impact_tool = v if impact_tool is None else add3(impact_tool, v)
            if impact_obj is None and impact_tool is None:
                # Between pulses: nothing to do until the next one starts.
                self.next_s = min(
                    (ti for ti, p in self.schedule if ti + p.duration_s > t), default=np.inf
                )
        return impact_obj, impact_tool

    def _offset(self, target: str, t: float) -> tuple[float, float, float]:
        """Where the pulse on `target` acting at t hits (the target's frame)."""
        for ti, p in self.schedule:
            if p.target == target and 0.0 <= t - ti < p.duration_s:
                ox, oy, oz = p.offset_m
                return float(ox), float(oy), float(oz)
        return 0.0, 0.0, 0.0

    def add_object_wrench(self, xf: list[float] | np.ndarray, force: Vec3, t: float) -> None:
        """Add the force on the object and its moment about the object's centre of
        mass (the object's `xfrc_applied`) into `xf` (6)."""
        arm = mat_vec(self._xmat, self._obj_body, *self._offset("object", t))
        moment = cross3(arm, force)
        for j in range(3):
            xf[j] += force[j]
            xf[3 + j] += moment[j]

    def tool_wrench(self, force: Sequence[float] | None, t: float) -> list[float]:
        """The gripper's `xfrc_applied` (6): the force on it and its moment about the
        gripper's centre of mass (zero without a force)."""
        if force is None:
            return [0.0] * 6
        b = self._tool_body
        ox, oy, oz = mat_vec(self._xmat, b, *self._offset("gripper", t))
        (px, py, pz), (cx, cy, cz) = self._xpos[b].tolist(), self._xipos[b].tolist()
        arm = add3(
            (px + ox - cx, py + oy - cy, pz + oz - cz),
            mat_vec(self._xmat, b, 0.0, 0.0, GRIPPER_HIT_Z_M),
        )
        return [force[0], force[1], force[2], *cross3(arm, force)]

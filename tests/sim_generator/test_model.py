"""The MJCF world equals the published robot parameters."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from handover_robot.robot import ROBOTIQ_2F85, UR10E
from sim_generator.config import SimConfig
from sim_generator.model import LINK_POINTS, ModelIndex, ObjectGeometry, build_model
from sim_generator.person_body import PERSON_PART_REGIONS

OBJ = ObjectGeometry("box", 0.2, (0.08, 0.045, 0.03), (0.04, 0.045, 0.03), 0.06, 0.25)


def dh_single(th: float, a: float, d: float, al: float) -> np.ndarray:
    """One standard DH transform Rz(θ) Tz(d) Tx(a) Rx(α), written out independently."""
    ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0, sa, ca, d],
            [0, 0, 0, 1],
        ]
    )


def dh_fk(q: np.ndarray, upto: int = 6) -> np.ndarray:
    """DH frame `upto` of the UR10e in the base frame."""
    t = np.eye(4)
    params = zip(q, UR10E.dh_a_m, UR10E.dh_d_m, UR10E.dh_alpha_rad, strict=True)
    for th, a, d, al in list(params)[:upto]:
        t = t @ dh_single(th, a, d, al)
    return t


@pytest.fixture(scope="module")
def world() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = build_model(SimConfig(), OBJ)
    return m, mujoco.MjData(m)


def test_flange_site_is_dh_frame_6(world: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, d = world
    rng = np.random.default_rng(0)
    site = m.site("flange").id
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        d.qpos[:6] = q
        mujoco.mj_kinematics(m, d)
        t = dh_fk(q)
        np.testing.assert_allclose(d.site_xpos[site], t[:3, 3], atol=1e-12)
        np.testing.assert_allclose(d.site_xmat[site].reshape(3, 3), t[:3, :3], atol=1e-12)


def test_site_jacobian_matches_finite_differences(
    world: tuple[mujoco.MjModel, mujoco.MjData],
) -> None:
    m, d = world
    q = np.array([0.3, -1.2, 1.4, -0.9, -1.6, 0.4])
    d.qpos[:6] = q
    mujoco.mj_forward(m, d)
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, m.site("flange").id)
    eps = 1e-6
    num = np.stack(
        [(dh_fk(q + eps * e)[:3, 3] - dh_fk(q - eps * e)[:3, 3]) / (2 * eps) for e in np.eye(6)],
        axis=1,
    )
    np.testing.assert_allclose(jacp[:, :6], num, atol=1e-8)


def test_link_inertials_are_the_published_ones(
    world: tuple[mujoco.MjModel, mujoco.MjData],
) -> None:
    m, d = world
    d.qpos[:6] = [0.1, -0.7, 0.9, 0.2, -0.4, 0.8]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    q = d.qpos[:6]
    for i in range(6):
        body = m.body(f"link{i + 1}").id
        assert m.body_mass[body] == pytest.approx(UR10E.link_mass_kg[i], abs=1e-12)
        # The published centre of mass is given in DH frame i.
        frame = dh_fk(q, i + 1)
        com = frame[:3, :3] @ np.array(UR10E.link_com_m[i]) + frame[:3, 3]
        np.testing.assert_allclose(d.xipos[body], com, atol=1e-12)


def test_gripper_mass_and_stroke(world: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, _ = world
    tool = m.body("tool").id
    assert m.body_subtreemass[tool] == pytest.approx(ROBOTIQ_2F85.mass_kg, abs=1e-12)
    for side in ("left", "right"):
        lo, hi = m.jnt_range[m.joint(f"finger_{side}").id]
        assert (lo, 2 * hi) == (0.0, pytest.approx(ROBOTIQ_2F85.stroke_m, abs=1e-15))


def test_joint_limits_are_the_published_ones(world: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    m, _ = world
    for i in range(6):
        lo, hi = m.jnt_range[m.joint(f"joint{i + 1}").id]
        assert (lo, hi) == (UR10E.q_min_rad[i], UR10E.q_max_rad[i])


def test_the_model_index_names_the_parts() -> None:
    m = build_model(SimConfig(), OBJ)
    ix = ModelIndex.of(m)
    assert m.body(ix.object_body).name == "object" and m.body(ix.tool_body).name == "tool"
    assert m.site(ix.pad_site).name == "pad_centre"
    assert m.site(ix.handle_site).name == "object_handle"
    assert ix.object_qpos == m.jnt_qposadr[m.joint("object").id]
    mocap_body = {int(m.body_mocapid[b]): m.body(b).name for b in range(m.nbody)}
    assert mocap_body[ix.hand_mocap] == "hand"
    assert {mocap_body[k]: k for k in ix.part_mocap.values()} == ix.part_mocap
    assert set(ix.part_mocap) == set(PERSON_PART_REGIONS)
    fingers = [m.joint(j).name for j in range(m.njnt) if m.jnt_qposadr[j] in ix.finger_qpos]
    assert fingers == ["finger_left", "finger_right"]
    # The fingers' two actuators come last, after the arm's two per joint.
    assert ix.finger_actuator == 12 == m.nu - 2
    assert m.actuator(ix.finger_actuator + 1).name == "finger_right"
    assert [m.body(b).name for b in ix.link_point_bodies] == list(LINK_POINTS)

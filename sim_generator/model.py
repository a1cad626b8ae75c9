"""The MuJoCo world as MJCF, built from the project's robot parameters.

UR10e from its standard DH parameters (`handover_robot.robot.UR10E`): body ``link{i}``
sits at DH frame i-1 and carries hinge ``joint{i}`` about its z axis, so that the
frame of body ``tool`` (and its site ``flange``) is DH frame 6, the tool flange in UR
convention, and world = DH frame 0 (robot base at the origin). Link masses and
centres of mass are the published ones (given in DH frame i, moved here into body
``link{i}``); link inertias are not published and are those of solid cylinders along
each link (radius ``LINK_RADIUS_M``), an approximation that only shapes the arm's own
dynamics, never the FT reading, which measures the tool side of the flange.

The gripper (Robotiq 2F-85 mass, stroke, grip force; `handover_robot.robot.ROBOTIQ_2F85`)
is body ``tool``: a base plus two fingers on slide joints closing along flange y,
force-limited position servos (the grip force). The FT sensor is MuJoCo's
``force``/``torque`` pair on site ``flange``: it reads what the tool subtree (gripper,
object, whatever touches them) exerts on link 6.

The object is a free body of two boxes (a grip part between the pads and an outer
part sticking out along flange +x); it collides only with the pads and the floor, so
a step costs a handful of box-box contacts. The person's hand is a mocap body
``hand`` without collision: it acts through forces computed by the world
(xfrc_applied), which keeps the interaction exact and known (ground truth) and the
model cheap. The person's body (`sim_generator.person_body`: hand, forearm, upper arm,
head, torso) is mocap geometry without collision, placed around the hand every tick,
for the closed loop's ISO/TS 15066 monitor.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from handover_robot.robot import ROBOTIQ_2F85, UR10E, GripperParams, RobotParams
from sim_generator.config import ArmConfig, SimConfig
from sim_generator.person_body import PERSON_PART_REGIONS, person_xml

# Cylinder radius per link used for the (unpublished) link inertias and visuals.
LINK_RADIUS_M: tuple[float, ...] = (0.075, 0.075, 0.06, 0.05, 0.05, 0.045)
FLOOR_Z_M = -0.8  # the robot stands on a table 0.8 m above the floor
GRIPPER_BASE_LENGTH_M = 0.10
GRIPPER_BASE_RADIUS_M = 0.04
PAD_HALF_M = (0.012, 0.006, 0.018)  # x, y (thickness), z
# Stiff pad contacts (time constant 2 physics steps at 2 ms, impedance near 1): with
# MuJoCo's defaults a 100 N grip sinks the pads millimetres into a thin tool and the
# soft friction lets it creep; these keep penetration below 1 mm and creep below
# 0.1 mm/s under a 15 N pull.
PAD_SOLREF = "0.004 1"
PAD_SOLIMP = "0.99 0.999 0.001"
# The bodies whose origins the closed loop's safety layer tracks (`HandoverWorld`).
LINK_POINTS: tuple[str, ...] = ("link3", "link4", "link5", "link6", "tool", "object")


@dataclass(frozen=True)
class ObjectGeometry:
    """A sampled object: two boxes, masses in kg, sizes in m (full lengths)."""

    name: str
    mass_kg: float
    grip_size_m: tuple[float, float, float]
    body_size_m: tuple[float, float, float]
    body_offset_m: float
    mass_fraction_body: float


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def dh_fixed(a: float, d: float, alpha: float) -> np.ndarray:
    """Tz(d) Tx(a) Rx(alpha): the joint-independent part of a standard DH transform."""
    t = np.eye(4)
    t[:3, :3] = _rot_x(alpha)
    t[:3, 3] = (a, 0.0, d)
    return t


def _quat(r: np.ndarray) -> str:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r).ravel())
    return " ".join(f"{x:.17g}" for x in q)


def _vec(v: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def _cylinder_inertia(mass: float, p0: np.ndarray, p1: np.ndarray, r: float) -> np.ndarray:
    """Inertia (about its centre) of a solid cylinder from p0 to p1, in the body frame."""
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    if length < 1e-6:
        return np.eye(3) * (0.4 * mass * r * r)  # a sphere
    u = axis / length
    i_axial = 0.5 * mass * r * r
    i_trans = mass * (3 * r * r + length * length) / 12.0
    return i_trans * np.eye(3) + (i_axial - i_trans) * np.outer(u, u)


def arm_xml(robot: RobotParams, cfg: SimConfig) -> tuple[str, str]:
    """(nested body XML of the arm with `{tool}` where the tool body goes, actuators)."""
    return _arm_xml(robot, cfg.arm)


@functools.lru_cache(maxsize=8)
def _arm_xml(robot: RobotParams, arm: ArmConfig) -> tuple[str, str]:
    # Cached: the same for every episode of a run (it costs more than compiling).
    a, d, alpha = robot.dh_a_m, robot.dh_d_m, robot.dh_alpha_rad
    opens: list[str] = []
    parent_fixed = np.eye(4)  # DH frame 0 = world
    for i in range(robot.n_joints):
        fixed = dh_fixed(a[i], d[i], alpha[i])  # body frame -> DH frame i
        com = fixed[:3, :3] @ np.array(robot.link_com_m[i]) + fixed[:3, 3]
        end = fixed[:3, 3]
        inertia = _cylinder_inertia(robot.link_mass_kg[i], np.zeros(3), end, LINK_RADIUS_M[i])
        full = (
            inertia[0, 0],
            inertia[1, 1],
            inertia[2, 2],
            inertia[0, 1],
            inertia[0, 2],
            inertia[1, 2],
        )
        # Visual only: the link as a capsule from the joint to the next frame's origin
        # plus a short cylinder on the joint axis; nothing of the arm collides.
        vis = f'<geom type="cylinder" size="{LINK_RADIUS_M[i]} 0.06" rgba="0.6 0.65 0.7 1"/>'
        if np.linalg.norm(end) > 1e-6:
            vis += (
                f'<geom type="capsule" fromto="0 0 0 {_vec(end)}" size="{LINK_RADIUS_M[i] * 0.8}"'
                ' rgba="0.6 0.65 0.7 1"/>'
            )
        lo, hi = robot.q_min_rad[i], robot.q_max_rad[i]
        opens.append(
            f'<body name="link{i + 1}" pos="{_vec(parent_fixed[:3, 3])}" '
            f'quat="{_quat(parent_fixed[:3, :3])}" gravcomp="1">'
            f'<inertial pos="{_vec(com)}" mass="{robot.link_mass_kg[i]}" '
            f'fullinertia="{_vec(full)}"/>'
            f'<joint name="joint{i + 1}" axis="0 0 1" range="{lo} {hi}" '
            f'armature="{arm.armature_kg_m2[i]}" damping="{arm.joint_damping_nms_per_rad}"/>' + vis
        )
        parent_fixed = fixed
    tool_open = (
        f'<body name="tool" pos="{_vec(parent_fixed[:3, 3])}" '
        f'quat="{_quat(parent_fixed[:3, :3])}" gravcomp="1">'
    )
    body = "".join(opens) + tool_open + "{tool}</body>" + "</body>" * robot.n_joints
    acts = []
    for i in range(robot.n_joints):
        lo, hi = robot.q_min_rad[i], robot.q_max_rad[i]
        # Velocity control as on the real arm (ur_rtde speedJ): the command is
        # integrated into a position target (intvelocity) and fed forward as velocity.
        acts.append(
            f'<intvelocity name="servo_q{i + 1}" joint="joint{i + 1}" '
            f'kp="{arm.servo_kp_nm_per_rad[i]}" actrange="{lo} {hi}"/>'
        )
    for i in range(robot.n_joints):
        acts.append(
            f'<velocity name="servo_qd{i + 1}" joint="joint{i + 1}" '
            f'kv="{arm.servo_kv_nms_per_rad[i]}"/>'
        )
    return body, "".join(acts)


def gripper_xml(gripper: GripperParams, cfg: SimConfig) -> tuple[str, str]:
    """Tool body contents (gripper base, fingers, `flange` site) and finger actuators."""
    g = cfg.gripper
    base_mass = gripper.mass_kg - 2 * g.finger_mass_kg
    half_stroke = gripper.stroke_m / 2
    depth = g.pad_depth_m
    px, py, pz = PAD_HALF_M
    fingers = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # Finger joint = half the opening; the pad's inner face sits at y = ±q.
        fingers.append(
            f'<body name="finger_{side}" pos="0 0 {depth}">'
            f'<inertial pos="0 {sign * 0.02} -0.02" mass="{g.finger_mass_kg}" '
            'diaginertia="4e-5 4e-5 2e-5"/>'
            f'<joint name="finger_{side}" type="slide" axis="0 {sign} 0" '
            f'range="0 {half_stroke}" damping="1" armature="0.01"/>'
            f'<geom name="pad_{side}" type="box" pos="0 {sign * py} 0" size="{px} {py} {pz}" '
            f'contype="0" conaffinity="1" condim="3" friction="{g.pad_friction} 0.005 0.0001" '
            f'solref="{PAD_SOLREF}" solimp="{PAD_SOLIMP}" '
            'rgba="0.15 0.15 0.15 1"/>'
            f'<geom type="box" pos="0 {sign * (py * 2 + 0.006)} -0.03" size="0.012 0.006 0.035" '
            'contype="0" conaffinity="0" rgba="0.2 0.2 0.2 1"/>'
            "</body>"
        )
    body = (
        '<site name="flange" pos="0 0 0" size="0.01"/>'
        f'<inertial pos="0 0 {GRIPPER_BASE_LENGTH_M / 2}" mass="{base_mass}" '
        'diaginertia="8e-4 8e-4 5e-4"/>'
        f'<geom type="cylinder" pos="0 0 {GRIPPER_BASE_LENGTH_M / 2}" '
        f'size="{GRIPPER_BASE_RADIUS_M} {GRIPPER_BASE_LENGTH_M / 2}" contype="0" conaffinity="0" '
        'rgba="0.25 0.25 0.25 1"/>'
        f'<site name="pad_centre" pos="0 0 {depth}" size="0.005"/>' + "".join(fingers)
    )
    kv = cfg.gripper.grip_force_n_range[1] / g.finger_speed_m_s
    acts = "".join(
        f'<general name="finger_{side}" joint="finger_{side}" gaintype="fixed" '
        f'biastype="affine" gainprm="20000" biasprm="0 -20000 -{kv}" '
        f'forcelimited="true" forcerange="-100 100" ctrlrange="0 {half_stroke}"/>'
        for side in ("left", "right")
    )
    return body, acts


def object_xml(obj: ObjectGeometry) -> str:
    """The free object, its origin at the grip centre (between the pads)."""
    gx, gy, gz = (s / 2 for s in obj.grip_size_m)
    bx, by, bz = (s / 2 for s in obj.body_size_m)
    m_body = obj.mass_kg * obj.mass_fraction_body
    m_grip = obj.mass_kg - m_body
    col = 'contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"'
    return (
        '<body name="object" pos="0 0 1">'
        '<freejoint name="object"/>'
        f'<geom name="object_grip" type="box" size="{gx} {gy} {gz}" mass="{m_grip}" {col} '
        'rgba="0.8 0.3 0.1 1"/>'
        f'<geom name="object_body" type="box" pos="{obj.body_offset_m} 0 0" '
        f'size="{bx} {by} {bz}" mass="{m_body}" {col} rgba="0.8 0.5 0.1 1"/>'
        '<site name="object_grip" pos="0 0 0" size="0.004"/>'
        f'<site name="object_handle" pos="{obj.body_offset_m} 0 0" size="0.004"/>'
        "</body>"
    )


def build_mjcf(
    cfg: SimConfig,
    obj: ObjectGeometry,
    robot: RobotParams = UR10E,
    gripper: GripperParams = ROBOTIQ_2F85,
) -> str:
    """The whole world as an MJCF string."""
    phys = cfg.physics
    arm_body, arm_acts = arm_xml(robot, cfg)
    tool_body, grip_acts = gripper_xml(gripper, cfg)
    return (
        '<mujoco model="handover">'
        '<compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{phys.timestep_s:.17g}" integrator="{phys.integrator}" '
        f'impratio="{phys.impratio}" cone="{phys.friction_cone}" gravity="0 0 -9.81">'
        '<flag energy="disable"/>'
        "</option>"
        "<worldbody>"
        f'<geom name="floor" type="plane" pos="0 0 {FLOOR_Z_M}" size="3 3 0.1" '
        'contype="0" conaffinity="1" rgba="0.9 0.9 0.9 1"/>'
        + arm_body.replace("{tool}", tool_body)
        + object_xml(obj)
        + '<body name="hand" mocap="true" pos="1 0 0"><site name="hand" size="0.01"/></body>'
        + person_xml()
        + "</worldbody>"
        '<contact><exclude body1="finger_left" body2="finger_right"/></contact>'
        # The 2F-85's fingers are one linkage driven by one motor and are not
        # backdrivable: they move together, so a side push on the object reaches the
        # gripper base (and the sensor) instead of sliding both fingers.
        f'<equality><joint joint1="finger_left" joint2="finger_right" solref="{PAD_SOLREF}" '
        f'solimp="{PAD_SOLIMP}"/></equality>'
        f"<actuator>{arm_acts}{grip_acts}</actuator>"
        "<sensor>"
        '<force name="ft_force" site="flange"/>'
        '<torque name="ft_torque" site="flange"/>'
        "</sensor>"
        "</mujoco>"
    )


def build_model(cfg: SimConfig, obj: ObjectGeometry) -> mujoco.MjModel:
    """Compile the world for one object."""
    return mujoco.MjModel.from_xml_string(build_mjcf(cfg, obj))


@dataclass(frozen=True)
class ModelIndex:
    """Where the world's parts find their bodies, sites, joints and actuators in a model
    of `build_model`: MuJoCo's ids and addresses, looked up once per world."""

    object_body: int
    tool_body: int
    object_qpos: int  # the object's free joint: position (3) then quaternion (4)
    pad_site: int
    handle_site: int
    hand_mocap: int
    part_mocap: dict[str, int]  # the person's parts (`PERSON_PART_REGIONS`)
    finger_qpos: np.ndarray  # (2,): left, right (each half the opening)
    finger_actuator: int  # the left finger's; the right one's comes next
    link_point_bodies: np.ndarray  # (k,): the bodies of `LINK_POINTS`

    @classmethod
    def of(cls, m: mujoco.MjModel) -> ModelIndex:
        """The index of a compiled world."""
        return cls(
            object_body=m.body("object").id,
            tool_body=m.body("tool").id,
            object_qpos=int(m.joint("object").qposadr[0]),
            pad_site=m.site("pad_centre").id,
            handle_site=m.site("object_handle").id,
            hand_mocap=int(m.body_mocapid[m.body("hand").id]),
            part_mocap={name: int(m.body_mocapid[m.body(name).id]) for name in PERSON_PART_REGIONS},
            finger_qpos=np.array(
                [m.joint("finger_left").qposadr[0], m.joint("finger_right").qposadr[0]]
            ),
            finger_actuator=m.actuator("finger_left").id,
            link_point_bodies=np.array([m.body(n).id for n in LINK_POINTS]),
        )

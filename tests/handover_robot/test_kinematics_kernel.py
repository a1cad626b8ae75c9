"""The compiled kinematics (handover_robot/kinematics_kernel.py) against the float
functions of handover_robot/kinematics.py: equal bit for bit."""

from __future__ import annotations

import numpy as np

from handover_robot.kinematics import (
    Kinematics,
    point_in_frame,
    point_jacobian_rows,
    point_velocity,
    twist_sums,
)
from handover_robot.kinematics_kernel import (
    chain_into,
    point_in_frame_k,
    point_jacobian_into,
    point_velocity_k,
    twist_sums_into,
)
from handover_robot.robot import UR10E

KIN = Kinematics(UR10E)


def test_frames_link_motions_points_and_jacobians_equal_the_float_functions():
    rng = np.random.default_rng(1)
    frames = np.empty((7, 4, 3))
    sums = np.empty((7, 6))
    jac = np.empty((6, 6))
    for _ in range(200):
        q, qdot = rng.uniform(-6.3, 6.3, 6), rng.uniform(-2.0, 2.0, 6)
        off = rng.normal(0.0, 0.2, 3)
        chain_into(q, KIN.dh_table, frames)
        ref = KIN.chain(q.tolist())
        assert frames.tolist() == [[list(v) for v in f] for f in ref]
        twist_sums_into(frames, qdot, sums)
        ref_sums = twist_sums(ref, qdot.tolist())
        assert sums.tolist() == [list(s) for s in ref_sums]
        link = int(rng.integers(0, 7))
        p = point_in_frame_k(frames[link], off)
        assert p == point_in_frame(ref[link], off.tolist())
        assert point_velocity_k(sums[link], *p) == point_velocity(ref_sums[link], p)
        point_jacobian_into(frames, link, p, jac)
        assert jac.tolist() == point_jacobian_rows(ref, link, p)

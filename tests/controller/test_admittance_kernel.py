"""The compiled admittance (`AdmittanceState.command`, controller/admittance_kernel.py)
against its plain Python reference (`AdmittanceState.command_reference`): the same
command, force and state, bit for bit, for every input and through a whole handover."""

from __future__ import annotations

import copy
from types import SimpleNamespace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.admittance_state import AdmittanceState
from controller.config import ControllerConfig
from controller.handover import HandoverController
from handover_core.config import parse_config
from handover_robot.kinematics import Kinematics, point_in_frame, twist_sums
from handover_robot.robot import UR10E
from tests.controller.test_handover import ScriptedDetector, _hand_near_home, run

CFG = ControllerConfig()
KIN = Kinematics(UR10E)
TCP = tuple(CFG.kinematics.tcp_m)


def _state(adm: AdmittanceState) -> tuple:
    return (adm.xdot, adm.xdot_des_prev, adm.xddot_des, adm.path)


def _both(adm: AdmittanceState, q, contact, follower, desired, dt_s) -> tuple:
    """Both paths from the same state: (fast output, fast state), (reference's)."""
    frames = KIN.chain(q)
    tcp = point_in_frame(frames[-1], TCP)
    sums_tool = twist_sums(frames, [0.1] * 6)[6]
    ref = copy.copy(adm)
    want = ref.command_reference(frames, tcp, sums_tool, contact, follower, desired, dt_s)
    got = adm.command(q, frames, tcp, sums_tool, contact, follower, desired, dt_s)
    return (got, _state(adm)), (want, _state(ref))


angles = st.lists(st.floats(-3.2, 3.2), min_size=6, max_size=6)
small = st.lists(st.floats(-2.0, 2.0), min_size=6, max_size=6)
wrench = st.lists(st.floats(-30.0, 30.0), min_size=6, max_size=6)


@settings(max_examples=300, deadline=None)
@given(
    q=angles,
    dq=small,
    qd_des=small,
    qdd_des=small,
    contact=st.one_of(st.none(), wrench),
    ticks=st.integers(1, 4),
    singular=st.sampled_from([None, 1, 2, 4]),
)
def test_the_kernel_equals_the_reference_bit_for_bit(
    q, dq, qd_des, qdd_des, contact, ticks, singular
):
    """Random poses (some at the UR's shoulder, elbow and wrist singularities, where the
    SVD decides), desired motions and wrenches; the first tick of a path, then ticks
    with s moving and standing still."""
    if singular is not None:
        q[singular] = 0.0  # q2 / q3 / q5 = 0: a singular arm
    adm = AdmittanceState(CFG, KIN, TCP)
    follower = SimpleNamespace(s=0.0, path=object())
    q_des = [a + 0.1 * b for a, b in zip(q, dq, strict=True)]
    for k in range(ticks):
        follower.s = [0.0, 0.01, 0.01, 0.03][k]
        fast, ref = _both(adm, q, contact, follower, (q_des, qd_des, qdd_des), 0.002)
        assert fast == ref


def test_a_whole_handover_commands_as_the_reference(monkeypatch):
    """Every tick of a compliant handover on an ideal arm with a push on the tool (the
    dead zone and F_ext at work): the compiled command equals the reference's."""
    checked = []
    fast_command = AdmittanceState.command

    def both(self, q, frames, *rest):
        ref = copy.copy(self)
        want = ref.command_reference(frames, *rest)
        got = fast_command(self, q, frames, *rest)
        assert (got, _state(self)) == (want, _state(ref))
        checked.append(any(rest[2] or ()))
        return got

    monkeypatch.setattr(AdmittanceState, "command", both)
    cfg = parse_config(ControllerConfig, {"sequence": {"release_min_force_n": 0.0}})
    ctrl = HandoverController(cfg, ScriptedDetector(open_at=3000))
    hand = _hand_near_home(ctrl)

    def push(t, q):  # 10 N along base +y on the tool from 2 s on
        if t < 2.0:
            return np.zeros(6)
        f = ctrl.kin.fk(q)[:3, :3].T @ np.array([0.0, 10.0, 0.0])
        return np.concatenate((f, np.cross(ctrl.tcp_m, f)))

    run(ctrl, lambda t: hand, 4000, wrench_of_t=push)
    assert len(checked) > 3000 and sum(checked) > 500

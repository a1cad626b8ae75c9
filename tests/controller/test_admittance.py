"""Admittance law (paper eq. 5), FT dead zone and payload compensation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from controller.admittance import (
    GRAVITY_M_S2,
    AdmittanceGains,
    Payload,
    admittance_acceleration,
    dead_zone,
    sensor_to_base,
    sensor_to_base_values,
)

GAINS = AdmittanceGains(
    np.array([4.0, 4, 4, 0.1, 0.1, 0.1]),
    np.array([20.0, 20, 20, 1, 1, 1]),
    np.array([20.0, 20, 20, 1, 1, 1]),
)


def test_dead_zone_values():
    np.testing.assert_array_equal(dead_zone(np.array([3.0, 0, 0, 0, 0, 0.5]), 4, 1), np.zeros(6))
    out = dead_zone(np.array([0.0, 3, 4, 0, 0, 2]), 4, 1)  # |f| = 5 -> 1; |tau| = 2 -> 1
    np.testing.assert_allclose(out, [0, 0.6, 0.8, 0, 0, 1], atol=1e-15)
    np.testing.assert_array_equal(dead_zone(np.array([0.0, 0, 4, 0, 0, 0]), 4, 1), np.zeros(6))


def test_admittance_acceleration_values():
    pose = np.eye(4)
    zero = np.zeros(6)
    acc_ff = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    np.testing.assert_allclose(
        admittance_acceleration(GAINS, pose, pose, zero, zero, acc_ff, zero), acc_ff
    )
    f = np.array([8.0, 0, 0, 0, 0, 0.2])  # sensor convention: -F_ext pushes back
    np.testing.assert_allclose(
        admittance_acceleration(GAINS, pose, pose, zero, zero, zero, f), [-2, 0, 0, 0, 0, -2]
    )
    des = np.eye(4)
    des[:3, 3] = [0.1, 0, 0]
    des[:3, :3] = Rotation.from_rotvec([0, 0, 0.2]).as_matrix()
    got = admittance_acceleration(GAINS, pose, des, zero, zero, zero, zero)
    # K e / M: 20 * 0.1 / 4 and 1 * sin(0.1) / 0.1 (quaternion error)
    np.testing.assert_allclose(got, [0.5, 0, 0, 0, 0, np.sin(0.1) / 0.1], atol=1e-12)
    v = np.array([0.0, 0.2, 0, 0, 0, 0])
    got = admittance_acceleration(GAINS, pose, pose, v, zero, zero, zero)
    np.testing.assert_allclose(got, [0, -1.0, 0, 0, 0, 0], atol=1e-15)  # -D v / M


def test_steady_state_compliance_is_force_over_stiffness():
    # A person pushes the tool with 9 N along +x: the sensor reads -9 N (sensor convention);
    # past the 4 N dead zone 5 N remain and the tool settles 5/20 = 0.25 m along +x.
    dt = 0.002
    x, xdot = 0.0, 0.0
    for _ in range(20000):
        f = dead_zone(np.array([-9.0, 0, 0, 0, 0, 0]), 4, 1)
        pose, des = np.eye(4), np.eye(4)
        pose[0, 3] = x
        acc = admittance_acceleration(
            GAINS, pose, des, np.array([xdot, 0, 0, 0, 0, 0]), np.zeros(6), np.zeros(6), f
        )
        xdot = xdot + acc[0] * dt
        x += xdot * dt
    assert x == pytest.approx(0.25, abs=1e-9)


def _reading(mass, com, rot, bias):
    f = -(rot.T @ (mass * GRAVITY_M_S2))
    return np.concatenate((f, np.cross(com, f))) + bias


def test_payload_tare_removes_gravity_when_the_tool_turns():
    com = np.array([0.03, -0.01, 0.0])  # perpendicular to the tare-pose force: observable
    bias = np.zeros(6)
    r0 = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()  # tool pointing down
    p = Payload.tare(_reading(1.3, com, r0, bias), r0)
    assert p.mass_kg == pytest.approx(1.3, rel=1e-12)
    np.testing.assert_allclose(p.com_m, com, atol=1e-12)
    np.testing.assert_allclose(p.contact_wrench(_reading(1.3, com, r0, bias), r0), 0, atol=1e-12)
    r1 = Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix() @ r0
    np.testing.assert_allclose(p.contact_wrench(_reading(1.3, com, r1, bias), r1), 0, atol=1e-12)


def test_payload_tare_keeps_an_offset_of_a_zeroed_sensor():
    # A sensor zeroed at start reads only changes: the tare keeps the offset at that pose.
    r0 = np.eye(3)
    offset = np.array([0.2, -0.1, 0.05, 0.01, 0.0, -0.02])
    p = Payload.tare(offset, r0)
    push = np.array([-5.0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(p.contact_wrench(offset + push, r0), push, atol=1e-12)


def test_sensor_to_base_refers_the_moment_to_the_tool_point():
    rot = Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix()  # sensor x = base y
    w = np.array([1.0, 0, 0, 0, 0, 0])
    tcp = np.array([0.0, 0, 0.2])
    out = sensor_to_base(w, rot, tcp)
    # force along base y; the moment of f about the tool point: tau - r x f = -(0.2 z x x)
    np.testing.assert_allclose(out[:3], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(out[3:], rot @ -np.cross(tcp, w[:3]), atol=1e-15)


def test_payload_with_known_mass_on_a_zeroed_sensor():
    # The sensor was zeroed at the start pose: it reads the weight's change only. With the
    # known mass and COM the change as the tool turns is removed exactly.
    com = np.array([0.0, 0.0, 0.08])
    r0 = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()
    zero = _reading(1.225, com, r0, np.zeros(6))
    p = Payload.tare(np.zeros(6), r0, 1.225, com)
    r1 = Rotation.from_rotvec([0.4, -0.3, 0.2]).as_matrix() @ r0
    push = np.array([-5.0, 2.0, 0, 0.1, 0, 0])
    reading = _reading(1.225, com, r1, np.zeros(6)) - zero + push
    np.testing.assert_allclose(p.contact_wrench(reading, r1), push, atol=1e-12)


def test_float_wrench_helpers_equal_the_array_ones():
    rng = np.random.default_rng(3)
    for _ in range(50):
        rot = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
        axes = [tuple(rot[:, j]) for j in range(3)]
        w = rng.normal(0, 5, 6)
        tcp = rng.normal(0, 0.2, 3)
        p = Payload.tare(rng.normal(0, 5, 6), rot, 1.225, rng.normal(0, 0.05, 3))
        np.testing.assert_allclose(
            p.contact_wrench_values(w.tolist(), *axes), p.contact_wrench(w, rot), atol=1e-12
        )
        np.testing.assert_allclose(
            sensor_to_base_values(w.tolist(), *axes, tcp.tolist()),
            sensor_to_base(w, rot, tcp),
            atol=1e-12,
        )

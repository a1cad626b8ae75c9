"""Forward kinematics and link motions of a DH arm as compiled kernels
(`handover_core.jit.kernel`): the same operations, in the same order, as
`handover_robot.kinematics`' float functions (`Kinematics.chain`, `twist_sums`,
`point_in_frame`, `point_jacobian_rows`), on arrays, for the controller's kernels to call.
A frame is a (4, 3) array: its x, y, z axes and its origin in the base frame."""

from __future__ import annotations

import math

import numpy as np

from handover_core.jit import kernel


@kernel
def chain_into(q: np.ndarray, dh: np.ndarray, out: np.ndarray) -> None:
    """`Kinematics.chain` into `out` (n+1, 4, 3): frames 0..n,
    their x, y, z axes and origin; `dh` (n, 4) holds (a, d, cos alpha, sin alpha)."""
    for r in range(4):
        for c in range(3):
            out[0, r, c] = 1.0 if r == c else 0.0
    x0, x1, x2, y0, y1, y2, z0, z1, z2 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    o0 = o1 = o2 = 0.0
    for i in range(q.shape[0]):
        a, d, ca, sa = dh[i, 0], dh[i, 1], dh[i, 2], dh[i, 3]
        ct, st = math.cos(q[i]), math.sin(q[i])
        u0, u1, u2 = ct * x0 + st * y0, ct * x1 + st * y1, ct * x2 + st * y2
        v0, v1, v2 = ct * y0 - st * x0, ct * y1 - st * x1, ct * y2 - st * x2
        o0, o1, o2 = o0 + a * u0 + d * z0, o1 + a * u1 + d * z1, o2 + a * u2 + d * z2
        x0, x1, x2 = u0, u1, u2
        y0, y1, y2, z0, z1, z2 = (
            ca * v0 + sa * z0,
            ca * v1 + sa * z1,
            ca * v2 + sa * z2,
            ca * z0 - sa * v0,
            ca * z1 - sa * v1,
            ca * z2 - sa * v2,
        )
        f = out[i + 1]
        f[0, 0], f[0, 1], f[0, 2] = x0, x1, x2
        f[1, 0], f[1, 1], f[1, 2] = y0, y1, y2
        f[2, 0], f[2, 1], f[2, 2] = z0, z1, z2
        f[3, 0], f[3, 1], f[3, 2] = o0, o1, o2


@kernel
def twist_sums_into(frames: np.ndarray, qdot: np.ndarray, out: np.ndarray) -> None:
    """`twist_sums` into `out` (n+1, 6): per link (W, C), v(p) = W x p - C."""
    w0 = w1 = w2 = c0 = c1 = c2 = 0.0
    for c in range(6):
        out[0, c] = 0.0
    for j in range(qdot.shape[0]):
        z0, z1, z2 = frames[j, 2, 0], frames[j, 2, 1], frames[j, 2, 2]
        o0, o1, o2 = frames[j, 3, 0], frames[j, 3, 1], frames[j, 3, 2]
        qj = qdot[j]
        w0, w1, w2 = w0 + qj * z0, w1 + qj * z1, w2 + qj * z2
        c0 += qj * (z1 * o2 - z2 * o1)
        c1 += qj * (z2 * o0 - z0 * o2)
        c2 += qj * (z0 * o1 - z1 * o0)
        out[j + 1, 0], out[j + 1, 1], out[j + 1, 2] = w0, w1, w2
        out[j + 1, 3], out[j + 1, 4], out[j + 1, 5] = c0, c1, c2


@kernel
def point_in_frame_k(frame: np.ndarray, off: np.ndarray) -> tuple:
    """`point_in_frame`: o + a x + b y + c z, left to right."""
    a, b, c = off[0], off[1], off[2]
    return (
        frame[3, 0] + a * frame[0, 0] + b * frame[1, 0] + c * frame[2, 0],
        frame[3, 1] + a * frame[0, 1] + b * frame[1, 1] + c * frame[2, 1],
        frame[3, 2] + a * frame[0, 2] + b * frame[1, 2] + c * frame[2, 2],
    )


@kernel
def point_velocity_k(tw: np.ndarray, p0: float, p1: float, p2: float) -> tuple:
    """`point_velocity`: W x p - C of a point of the link whose sums are `tw`."""
    return (
        tw[1] * p2 - tw[2] * p1 - tw[3],
        tw[2] * p0 - tw[0] * p2 - tw[4],
        tw[0] * p1 - tw[1] * p0 - tw[5],
    )


@kernel
def point_jacobian_into(frames: np.ndarray, link: int, p: tuple, out: np.ndarray) -> None:
    """`point_jacobian_rows` into `out` (6, n)."""
    for r in range(6):
        for c in range(out.shape[1]):
            out[r, c] = 0.0
    p0, p1, p2 = p
    for j in range(link):
        z0, z1, z2 = frames[j, 2, 0], frames[j, 2, 1], frames[j, 2, 2]
        d0, d1, d2 = p0 - frames[j, 3, 0], p1 - frames[j, 3, 1], p2 - frames[j, 3, 2]
        out[0, j] = z1 * d2 - z2 * d1
        out[1, j] = z2 * d0 - z0 * d2
        out[2, j] = z0 * d1 - z1 * d0
        out[3, j], out[4, j], out[5, j] = z0, z1, z2

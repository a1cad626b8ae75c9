"""The ISO monitor's per-tick arithmetic, compiled (`handover_core.jit.kernel`).

`IsoMonitor.tick` (`handover_closed_loop.iso_monitor`) judges every (robot geom, person
geom) pair at every 2 ms tick. These kernels do its arithmetic over float arrays, one
call for the tick's motion and pruning (`prepare`), one for the judgement of the pairs
MuJoCo's distance query measured (`judge_pairs`), instead of a Python loop per pair.

Each repeats, operation for operation and in the same order, the arithmetic of the
monitor's plain-Python path (`IsoMonitor(..., reference=True)`) and of the MuJoCo
functions that path calls (`mju_mat2Quat`, `mju_quat2Vel`, `mju_normalize3/4` of
engine_util_spatial.c / engine_util_blas.c, `mj_objectVelocity` with
`mju_transformSpatial` of engine_core_util.c), in IEEE floating point (no fastmath):
the same figures bit for bit, which tests/handover_closed_loop/test_iso_monitor_fast.py
checks tick by tick over whole episodes.

One quantity is computed another way. The reference's `math.dist` is CPython's own
norm, within about one unit in the last place of the true distance; a kernel's is the
square root of the sum of squares, within a few. Both lie well inside [d (1 - slack),
d (1 + slack)] around the kernel's d (slack `DIST_SLACK`, 1e-12), and the pruning test
is monotone in both of its distances (IEEE rounding is monotone: the speed bound grows
with the distance from the body's centre, the SSM limit with the separation), so a
kernel decides a pair only where both ends of the brackets give the same answer; the
pairs it cannot decide, and those whose coordinates are out of the bracket's range
(non-finite, or beyond 1e100 or under 1e-100 m, where the squares would overflow or
underflow), go back to the reference's own test (`PAIR_UNDECIDED`).
"""

from __future__ import annotations

import math

import numpy as np

from handover_core.jit import kernel

# The bracket's relative half-width on the kernel's distances: four thousand times the
# worst disagreement of the two norms (a few units of 2^-53 each).
DIST_SLACK = 1e-12
# A pair's state in `prepare`'s list: measured and judged, or left to the exact test.
PAIR_JUDGED = 1
PAIR_UNDECIDED = 2

# Columns of the per-tick rows `prepare` fills.
# Robot geoms: angular velocity w of its body, linear velocity v0 at the body's centre
# of mass o (`mj_objectVelocity` of a body), the geom's centre, the bracket [lo, hi] on
# the bound on its points' speeds, whether that bracket holds (1.0) or not (0.0).
R_W, R_V0, R_O, R_GP, R_VR_LO, R_VR_HI, R_OK = 0, 3, 6, 9, 12, 13, 14
ROBOT_COLUMNS = 15
# Person geoms: centre, linear and angular velocity, the bound on its points' speeds.
P_POS, P_VLIN, P_VANG, P_VMAX = 0, 3, 6, 9
PERSON_COLUMNS = 10
# The geom table's columns (int): geom id, the body whose twist moves it (the tool's for
# the held object), that body's root, whether that body moves (its weld has dofs).
G_GEOM, G_BODY, G_ROOT, G_MOVING = 0, 1, 2, 3
# The float parameters: T_r, the stop's lag, its joint deceleration, the period, slack.
F_TR, F_LAG, F_DECEL, F_DT, F_SLACK = 0, 1, 2, 3, 4

MJ_MINVAL = 1e-15  # mjMINVAL of mjtype.h: the smallest norm MuJoCo divides by


@kernel
def _norm3(x: float, y: float, z: float) -> float:
    """`handover_core.vec3.norm3` (and `mju_norm3`): the square root of the dot product."""
    return math.sqrt(x * x + y * y + z * z)


@kernel
def _mat2quat(mat: np.ndarray, quat: np.ndarray) -> None:
    """`mju_mat2Quat`: the branch of the largest component, then `mju_normalize4`."""
    if mat[0] + mat[4] + mat[8] > 0:
        quat[0] = 0.5 * math.sqrt(1 + mat[0] + mat[4] + mat[8])
        quat[1] = 0.25 * (mat[7] - mat[5]) / quat[0]
        quat[2] = 0.25 * (mat[2] - mat[6]) / quat[0]
        quat[3] = 0.25 * (mat[3] - mat[1]) / quat[0]
    elif mat[0] > mat[4] and mat[0] > mat[8]:
        quat[1] = 0.5 * math.sqrt(1 + mat[0] - mat[4] - mat[8])
        quat[0] = 0.25 * (mat[7] - mat[5]) / quat[1]
        quat[2] = 0.25 * (mat[1] + mat[3]) / quat[1]
        quat[3] = 0.25 * (mat[2] + mat[6]) / quat[1]
    elif mat[4] > mat[8]:
        quat[2] = 0.5 * math.sqrt(1 - mat[0] + mat[4] - mat[8])
        quat[0] = 0.25 * (mat[2] - mat[6]) / quat[2]
        quat[1] = 0.25 * (mat[1] + mat[3]) / quat[2]
        quat[3] = 0.25 * (mat[5] + mat[7]) / quat[2]
    else:
        quat[3] = 0.5 * math.sqrt(1 - mat[0] - mat[4] + mat[8])
        quat[0] = 0.25 * (mat[3] - mat[1]) / quat[3]
        quat[1] = 0.25 * (mat[2] + mat[6]) / quat[3]
        quat[2] = 0.25 * (mat[5] + mat[7]) / quat[3]
    norm = math.sqrt(quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3])
    if norm < MJ_MINVAL:
        quat[0], quat[1], quat[2], quat[3] = 1.0, 0.0, 0.0, 0.0
    elif abs(norm - 1) > MJ_MINVAL:
        inv = 1 / norm
        for k in range(4):
            quat[k] *= inv


@kernel
def _quat2vel(quat: np.ndarray, dt_s: float, res: np.ndarray) -> None:
    """`mju_quat2Vel`: the rotation's axis (`mju_normalize3`) times its angle over dt,
    the angle taken the short way round."""
    a0, a1, a2 = quat[1], quat[2], quat[3]
    sin_a_2 = _norm3(a0, a1, a2)
    if sin_a_2 < MJ_MINVAL:
        a0, a1, a2 = 1.0, 0.0, 0.0
    else:
        inv = 1 / sin_a_2
        a0, a1, a2 = a0 * inv, a1 * inv, a2 * inv
    speed = 2 * math.atan2(sin_a_2, quat[0])
    if speed > math.pi:
        speed -= 2 * math.pi
    speed /= dt_s
    res[0], res[1], res[2] = a0 * speed, a1 * speed, a2 * speed


@kernel
def person_motion(
    geom_xpos: np.ndarray,
    geom_xmat: np.ndarray,
    geoms: np.ndarray,
    prev_pos: np.ndarray,
    prev_mat: np.ndarray,
    dr: np.ndarray,
    has_prev: bool,
    dt_s: float,
    rbound: np.ndarray,
    person: np.ndarray,
) -> None:
    """Per person geom (`geoms`; `prev_pos`, `prev_mat` its pose a period ago, `dr` the
    rotation between, R R0^T as numpy's matmul gives it): the `P_*` columns of `person`,
    the velocities zero at the first tick (`has_prev` false); then the pose kept."""
    quat, ang = np.zeros(4), np.zeros(3)
    for j in range(geoms.shape[0]):
        g = geoms[j]
        for k in range(3):
            person[j, P_POS + k] = geom_xpos[g, k]
            lin = (geom_xpos[g, k] - prev_pos[j, k]) / dt_s if has_prev else 0.0
            person[j, P_VLIN + k] = lin
            person[j, P_VANG + k] = 0.0
        if has_prev:
            _mat2quat(dr[j], quat)
            _quat2vel(quat, dt_s, ang)
            for k in range(3):
                person[j, P_VANG + k] = ang[k]
        vl0, vl1, vl2 = person[j, P_VLIN], person[j, P_VLIN + 1], person[j, P_VLIN + 2]
        va0, va1, va2 = person[j, P_VANG], person[j, P_VANG + 1], person[j, P_VANG + 2]
        # The fastest point of the geom: its centre's speed, then the spin at its radius.
        person[j, P_VMAX] = _norm3(vl0, vl1, vl2) + _norm3(va0, va1, va2) * rbound[j]
        prev_pos[j, :] = geom_xpos[g, :]
        prev_mat[j, :] = geom_xmat[g, :]


@kernel
def bracket(dx: float, dy: float, dz: float, slack: float) -> tuple[float, float, bool]:
    """[lo, hi] around the norm of the difference (dx, dy, dz) that holds `math.dist`'s,
    and whether it does: exact where all are zero, false where the squares could
    overflow or underflow (module doc)."""
    m = max(abs(dx), abs(dy), abs(dz))
    if m == 0.0:
        return 0.0, 0.0, True
    if not (1e-100 <= m <= 1e100):
        return math.nan, math.nan, False
    d = _norm3(dx, dy, dz)
    return d * (1.0 - slack), d * (1.0 + slack), True


@kernel
def robot_motion(
    geom_xpos: np.ndarray,
    xipos: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    table: np.ndarray,
    rbound: np.ndarray,
    n_active: int,
    slack: float,
    robot: np.ndarray,
) -> None:
    """The `R_*` columns of `robot` for its first `n_active` geoms (rows of `table`)."""
    for i in range(n_active):
        g, b, root = table[i, G_GEOM], table[i, G_BODY], table[i, G_ROOT]
        # `mj_objectVelocity(BODY, b, world frame)`: the body's cvel (at its root's
        # subtree centre of mass) moved to its xipos (`mju_transformSpatial`); zero for
        # a body welded to one without dofs.
        w0 = w1 = w2 = v0 = v1 = v2 = 0.0
        if table[i, G_MOVING]:
            d0 = xipos[b, 0] - subtree_com[root, 0]
            d1 = xipos[b, 1] - subtree_com[root, 1]
            d2 = xipos[b, 2] - subtree_com[root, 2]
            w0, w1, w2 = cvel[b, 0], cvel[b, 1], cvel[b, 2]
            v0 = cvel[b, 3] - (d1 * w2 - d2 * w1)
            v1 = cvel[b, 4] - (d2 * w0 - d0 * w2)
            v2 = cvel[b, 5] - (d0 * w1 - d1 * w0)
        robot[i, R_W], robot[i, R_W + 1], robot[i, R_W + 2] = w0, w1, w2
        robot[i, R_V0], robot[i, R_V0 + 1], robot[i, R_V0 + 2] = v0, v1, v2
        for k in range(3):
            robot[i, R_O + k] = xipos[b, k]
            robot[i, R_GP + k] = geom_xpos[g, k]
        # The speed bound of the reference, |v0| + |w| (|gp - o| + r), at both ends of
        # the bracket on |gp - o|.
        lo, hi, ok = bracket(
            geom_xpos[g, 0] - xipos[b, 0],
            geom_xpos[g, 1] - xipos[b, 1],
            geom_xpos[g, 2] - xipos[b, 2],
            slack,
        )
        nv, nw = _norm3(v0, v1, v2), _norm3(w0, w1, w2)
        robot[i, R_VR_LO] = nv + nw * (lo + rbound[i])
        robot[i, R_VR_HI] = nv + nw * (hi + rbound[i])
        robot[i, R_OK] = 1.0 if ok else 0.0


@kernel
def ssm_speed(
    sep: float, v_h: float, t_s: float, t_at_speed: float, reaction_time_s: float
) -> float:
    """`IsoMonitor.ssm_speed`: v_SSM of clause 5.5.4 eq. 1, C = Z_d = Z_r = 0."""
    v = (sep - v_h * (reaction_time_s + t_s)) / (reaction_time_s + t_at_speed)
    return v if v > 0.0 else 0.0


@kernel
def stop_time(qvel: np.ndarray, n_arm: int, lag_s: float, decel: float) -> tuple[float, float]:
    """`IsoMonitor.stop_time_s` on the first `n_arm` joint speeds: Python's `max` (the
    first of equals, a NaN kept only where it comes first)."""
    top = 0.0
    for k in range(n_arm):
        a = abs(qvel[k])
        if k == 0 or a > top:
            top = a
    t_brake = top / decel
    return lag_s + t_brake, lag_s + 0.5 * t_brake


@kernel
def _cannot_violate(
    vr: float,
    vh: float,
    relative: bool,
    pfl: float,
    lb: float,
    t_s: float,
    t_at_speed: float,
    tr: float,
) -> bool:
    """The reference's pruning test on a speed bound `vr` and separation bound `lb`."""
    if vr + (vh if relative else 0.0) <= pfl:
        return True
    return lb > 0.0 and vr <= ssm_speed(lb, vh, t_s, t_at_speed, tr)


@kernel
def _prune_state(
    robot: np.ndarray,
    i: int,
    person: np.ndarray,
    j: int,
    rb_r: float,
    rb_h: float,
    pfl: float,
    relative: bool,
    t_s: float,
    t_at_speed: float,
    tr: float,
    slack: float,
) -> int:
    """0: pruned, `PAIR_JUDGED`, or `PAIR_UNDECIDED` (robot row `i`, person row `j`)."""
    if robot[i, R_OK] == 0.0:
        return PAIR_UNDECIDED
    vr_lo, vr_hi, vh = robot[i, R_VR_LO], robot[i, R_VR_HI], person[j, P_VMAX]
    # The closing speed within PFL even at the bracket's fastest end: pruned, as the
    # reference prunes it before it measures the separation.
    if vr_hi + (vh if relative else 0.0) <= pfl:
        return 0
    lo, hi, ok = bracket(
        robot[i, R_GP] - person[j, P_POS],
        robot[i, R_GP + 1] - person[j, P_POS + 1],
        robot[i, R_GP + 2] - person[j, P_POS + 2],
        slack,
    )
    if not ok:
        return PAIR_UNDECIDED
    # Pruned at the least prunable corner (fastest bound, nearest separation): pruned
    # whatever the exact distances; kept at the most prunable one: kept whatever.
    if _cannot_violate(vr_hi, vh, relative, pfl, lo - rb_r - rb_h, t_s, t_at_speed, tr):
        return 0
    if _cannot_violate(vr_lo, vh, relative, pfl, hi - rb_r - rb_h, t_s, t_at_speed, tr):
        return PAIR_UNDECIDED
    return PAIR_JUDGED


@kernel
def prepare(
    geom_xpos: np.ndarray,
    geom_xmat: np.ndarray,
    xipos: np.ndarray,
    cvel: np.ndarray,
    subtree_com: np.ndarray,
    qvel: np.ndarray,
    prev_pos: np.ndarray,
    prev_mat: np.ndarray,
    dr: np.ndarray,
    has_prev: bool,
    table: np.ndarray,
    person_geoms: np.ndarray,
    rb_r: np.ndarray,
    rb_h: np.ndarray,
    pfl: np.ndarray,
    params: np.ndarray,
    n_active: int,
    n_arm: int,
    relative: bool,
    prune: bool,
    robot: np.ndarray,
    person: np.ndarray,
    pairs: np.ndarray,
) -> tuple[float, float, int]:
    """One tick's motion and pruning from the monitor's `MjData` arrays: fills `person`,
    the first `n_active` rows of `robot` and of `pairs` (robot row, person row, state)
    the pairs to measure, person geoms outer as the reference's loop; returns the stop's
    (T_s, share at speed) and how many pairs are listed. `pfl`: the PFL speeds of the
    robot rows against the person rows for this tick's mass."""
    person_motion(
        geom_xpos,
        geom_xmat,
        person_geoms,
        prev_pos,
        prev_mat,
        dr,
        has_prev,
        params[F_DT],
        rb_h,
        person,
    )
    robot_motion(geom_xpos, xipos, cvel, subtree_com, table, rb_r, n_active, params[F_SLACK], robot)
    t_s, t_at = stop_time(qvel, n_arm, params[F_LAG], params[F_DECEL])
    tr, slack = params[F_TR], params[F_SLACK]
    n = 0
    for j in range(person.shape[0]):
        for i in range(n_active):
            state = PAIR_JUDGED
            if prune:
                state = _prune_state(
                    robot,
                    i,
                    person,
                    j,
                    rb_r[i],
                    rb_h[j],
                    pfl[i, j],
                    relative,
                    t_s,
                    t_at,
                    tr,
                    slack,
                )
            if state:
                pairs[n, 0], pairs[n, 1], pairs[n, 2] = i, j, state
                n += 1
    return t_s, t_at, n


@kernel
def _judge(
    ft: np.ndarray,
    dist: float,
    robot: np.ndarray,
    person: np.ndarray,
    pfl: float,
    relative: bool,
    t_s: float,
    t_at_speed: float,
    tr: float,
    out: np.ndarray,
) -> None:
    """`IsoMonitor._judge` from the distance query's `dist` and closest points `ft`:
    (excess, speed, limit, separation) into `out`."""
    w, v0, o = robot[R_W : R_W + 3], robot[R_V0 : R_V0 + 3], robot[R_O : R_O + 3]
    ph, vl, va = person[P_POS : P_POS + 3], person[P_VLIN : P_VLIN + 3], person[P_VANG : P_VANG + 3]
    d0, d1, d2 = ft[3] - ft[0], ft[4] - ft[1], ft[5] - ft[2]
    nd = _norm3(d0, d1, d2)
    r0, r1, r2 = ft[0] - o[0], ft[1] - o[1], ft[2] - o[2]
    v_rp0 = v0[0] + (w[1] * r2 - w[2] * r1)
    v_rp1 = v0[1] + (w[2] * r0 - w[0] * r2)
    v_rp2 = v0[2] + (w[0] * r1 - w[1] * r0)
    h0, h1, h2 = ft[3] - ph[0], ft[4] - ph[1], ft[5] - ph[2]
    u_h0 = vl[0] + (va[1] * h2 - va[2] * h1)
    u_h1 = vl[1] + (va[2] * h0 - va[0] * h2)
    u_h2 = vl[2] + (va[0] * h1 - va[1] * h0)
    if dist <= 0.0 or nd < 1e-9:
        # In contact: the robot's speed at the contact, the relative speed there.
        sep, v_r, ssm = 0.0, _norm3(v_rp0, v_rp1, v_rp2), 0.0
        v_close = _norm3(v_rp0 - u_h0, v_rp1 - u_h1, v_rp2 - u_h2) if relative else v_r
    else:
        n0, n1, n2 = d0 / nd, d1 / nd, d2 / nd
        v_r = n0 * v_rp0 + n1 * v_rp1 + n2 * v_rp2
        u_n = n0 * u_h0 + n1 * u_h1 + n2 * u_h2
        v_close = v_r - u_n if relative else v_r
        sep = dist
        v_h = -u_n
        if v_h < 0.0:  # Python's max(-u_n, 0.0): -u_n unless 0.0 is larger
            v_h = 0.0
        ssm = ssm_speed(sep, v_h, t_s, t_at_speed, tr)
    e_ssm, e_pfl = v_r - ssm, v_close - pfl
    if e_ssm < e_pfl:
        out[0], out[1], out[2], out[3] = e_ssm, v_r, ssm, sep
    else:
        out[0], out[1], out[2], out[3] = e_pfl, v_close, pfl, sep


@kernel
def judge_pairs(
    pairs: np.ndarray,
    n: int,
    dist: np.ndarray,
    fromto: np.ndarray,
    dist_max: float,
    robot: np.ndarray,
    person: np.ndarray,
    pfl: np.ndarray,
    relative: bool,
    t_s: float,
    t_at_speed: float,
    tr: float,
    out: np.ndarray,
) -> int:
    """The worst of the first `n` listed pairs not pruned (state 0) nor beyond the
    query's range (`dist` >= `dist_max`): its (excess, speed, limit, separation) into
    `out`, its entry returned; -1 where none has an excess above -inf."""
    best, best_excess = -1, -math.inf
    judged = np.empty(4)
    for e in range(n):
        if pairs[e, 2] == 0 or dist[e] >= dist_max:
            continue
        i, j = pairs[e, 0], pairs[e, 1]
        _judge(
            fromto[e],
            dist[e],
            robot[i],
            person[j],
            pfl[i, j],
            relative,
            t_s,
            t_at_speed,
            tr,
            judged,
        )
        if judged[0] > best_excess:  # the first of equals, as the reference's loop
            best, best_excess = e, judged[0]
            out[:] = judged
    return best

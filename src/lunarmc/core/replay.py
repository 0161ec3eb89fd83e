"""numba kernels that replay a thrust history against force models (the omission ranking).

A flown trajectory is a sequence of *segments*: from ``tau[k]`` to ``tau[k + 1]`` seconds
after a reference epoch ``t0`` (TDB s) the thrust vector ``thrust[k]`` (N, MCI) and the
mass flow ``mdot[k]`` (kg/s) are held, and the segment is integrated with ``nsub[k]``
equal classical RK4 steps. A descent's segments are its guidance steps (one RK4 step each,
as the closed loop flew them: :func:`lunarmc.core.descent.truth_rk4`); a rendezvous' are
its coast arcs and the main / trim phases of its finite burns.

:func:`replay_pair` integrates, with the same steps, the trajectory ``y`` (7-state: r, v, m)
in model A and the *difference* ``d`` (6-state) of the trajectory in model B from it:
``z = y + d`` with ``dz/dt = f_B(z)``, ``dd/dt = (v_z - v_y, a_B(z) - a_A(y))`` (the thrust
accelerations ``T/m`` are the same in both, as are the masses). RK4 combines stages
linearly, so ``y + d`` is, to rounding, exactly the RK4 solution of model B with these
steps, while ``d`` keeps its own significant digits: a perturbation of 1e-12 m/s^2 moves
``d`` by ~1e-7 m over a descent, far below the ~2e-10 m spacing of doubles at lunar radius
that would swamp the difference of two separately integrated positions. With model B = model
A the difference stays exactly zero (``a(y + 0) - a(y) = 0``), and ``y`` alone is a plain
held-thrust RK4 replay.

:func:`advance_substeps` is :func:`lunarmc.core.descent.advance` with ``n`` RK4 sub-steps
per guidance step (the truth integrated 10x finer in the closed loop, same guidance).
"""

from __future__ import annotations

import math

from lunarmc.core._jit import njit
from lunarmc.core.descent import EVK_NONE, EVK_TIME, event_value, truth_rk4
from lunarmc.core.forces import accel_mci


@njit
def _ab(t, dx, dy, dz, dvx, dvy, dvz, x, yy, z, vx, vy, vz, m, fa_a, work_a, fa_b, work_b):
    """``a_B(y + d) - a_A(y)`` at a stage (no thrust: it cancels)."""
    ax, ay, az = accel_mci(t, x, yy, z, vx, vy, vz, m, fa_a, work_a)
    bx, by, bz = accel_mci(t, x + dx, yy + dy, z + dz, vx + dvx, vy + dvy, vz + dvz, m, fa_b, work_b)
    return bx - ax, by - ay, bz - az


@njit
def pair_rk4(t, y, d, h, tx, ty, tz, mdot, fa_a, work_a, fa_b, work_b, y_out, d_out):
    """One RK4 step of the trajectory ``y`` (model A) and its difference ``d`` (model B - A).

    The ``y`` part is the arithmetic of :func:`lunarmc.core.descent.truth_rk4` (thrust
    ``(tx, ty, tz)`` N in MCI and mass flow ``mdot`` kg/s held over the step of ``h`` s from
    ``t`` TDB s); ``d`` (MCI m, m/s) gets the same stages with the acceleration difference
    ``a_B(y + d) - a_A(y)``. ``y_out``/``d_out`` may not alias ``y``/``d``.
    """
    x, yy, z, vx, vy, vz, m = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
    ex, ey, ez, evx, evy, evz = d[0], d[1], d[2], d[3], d[4], d[5]
    h2 = 0.5 * h
    im = 1.0 / m
    a1x, a1y, a1z = accel_mci(t, x, yy, z, vx, vy, vz, m, fa_a, work_a)
    a1x += tx * im
    a1y += ty * im
    a1z += tz * im
    m1 = -mdot
    k1x, k1y, k1z = _ab(t, ex, ey, ez, evx, evy, evz, x, yy, z, vx, vy, vz, m, fa_a, work_a, fa_b, work_b)
    # stage 2
    x2, y2, z2 = x + h2 * vx, yy + h2 * vy, z + h2 * vz
    u2, v2, w2 = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
    mm2 = m + h2 * m1
    e2x, e2y, e2z = ex + h2 * evx, ey + h2 * evy, ez + h2 * evz
    f2x, f2y, f2z = evx + h2 * k1x, evy + h2 * k1y, evz + h2 * k1z
    im = 1.0 / mm2
    a2x, a2y, a2z = accel_mci(t + h2, x2, y2, z2, u2, v2, w2, mm2, fa_a, work_a)
    a2x += tx * im
    a2y += ty * im
    a2z += tz * im
    m2 = -mdot
    k2x, k2y, k2z = _ab(t + h2, e2x, e2y, e2z, f2x, f2y, f2z, x2, y2, z2, u2, v2, w2, mm2,
                        fa_a, work_a, fa_b, work_b)
    # stage 3
    b3x, b3y, b3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
    x3, y3, z3 = x + h2 * (vx + h2 * a1x), yy + h2 * (vy + h2 * a1y), z + h2 * (vz + h2 * a1z)
    mm3 = m + h2 * m2
    e3x, e3y, e3z = ex + h2 * (evx + h2 * k1x), ey + h2 * (evy + h2 * k1y), ez + h2 * (evz + h2 * k1z)
    g3x, g3y, g3z = evx + h2 * k2x, evy + h2 * k2y, evz + h2 * k2z
    im = 1.0 / mm3
    a3x, a3y, a3z = accel_mci(t + h2, x3, y3, z3, b3x, b3y, b3z, mm3, fa_a, work_a)
    a3x += tx * im
    a3y += ty * im
    a3z += tz * im
    m3 = -mdot
    k3x, k3y, k3z = _ab(t + h2, e3x, e3y, e3z, g3x, g3y, g3z, x3, y3, z3, b3x, b3y, b3z, mm3,
                        fa_a, work_a, fa_b, work_b)
    # stage 4
    x4, y4, z4 = x + h * b3x, yy + h * b3y, z + h * b3z
    u4, v4, w4 = vx + h * a3x, vy + h * a3y, vz + h * a3z
    mm4 = m + h * m3
    e4x, e4y, e4z = ex + h * g3x, ey + h * g3y, ez + h * g3z
    f4x, f4y, f4z = evx + h * k3x, evy + h * k3y, evz + h * k3z
    im = 1.0 / mm4
    a4x, a4y, a4z = accel_mci(t + h, x4, y4, z4, u4, v4, w4, mm4, fa_a, work_a)
    a4x += tx * im
    a4y += ty * im
    a4z += tz * im
    m4 = -mdot
    k4x, k4y, k4z = _ab(t + h, e4x, e4y, e4z, f4x, f4y, f4z, x4, y4, z4, u4, v4, w4, mm4,
                        fa_a, work_a, fa_b, work_b)
    h6 = h / 6.0
    b2x, b2y, b2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
    b4x, b4y, b4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
    y_out[0] = x + h6 * (vx + 2.0 * (b2x + b3x) + b4x)
    y_out[1] = yy + h6 * (vy + 2.0 * (b2y + b3y) + b4y)
    y_out[2] = z + h6 * (vz + 2.0 * (b2z + b3z) + b4z)
    y_out[3] = vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
    y_out[4] = vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
    y_out[5] = vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
    y_out[6] = m + h6 * (m1 + 2.0 * (m2 + m3) + m4)
    d_out[0] = ex + h6 * (evx + 2.0 * (f2x + g3x) + f4x)
    d_out[1] = ey + h6 * (evy + 2.0 * (f2y + g3y) + f4y)
    d_out[2] = ez + h6 * (evz + 2.0 * (f2z + g3z) + f4z)
    d_out[3] = evx + h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
    d_out[4] = evy + h6 * (k1y + 2.0 * (k2y + k3y) + k4y)
    d_out[5] = evz + h6 * (k1z + 2.0 * (k2z + k3z) + k4z)


@njit
def replay_pair(t0, tau, thrust, mdot, nsub, dv, y0, d0, fa_a, work_a, fa_b, work_b, y_edges, d_edges):
    """Replay held-thrust segments with :func:`pair_rk4`; states at every segment edge.

    Parameters
    ----------
    t0 : float
        Reference epoch, TDB s.
    tau : float64[n + 1]
        Segment edges, s after ``t0`` (non-decreasing; a zero-length segment is skipped).
    thrust : float64[n, 3]
        Thrust held over each segment, N, MCI.
    mdot : float64[n]
        Mass flow over each segment, kg/s (>= 0).
    nsub : int64[n]
        Equal RK4 steps per segment (>= 1).
    dv : float64[n, 3]
        Impulse added to the velocity at the start of each segment, m/s, MCI (the same in
        both models: ``d`` is unchanged); zeros for none.
    y0 : float64[7]
        State at ``tau[0]`` in model A (MCI m, m/s; kg).
    d0 : float64[6]
        Initial difference (model B - A), MCI m, m/s (normally zeros).
    fa_a, work_a, fa_b, work_b
        Force models A and B with their scratch buffers.
    y_edges : float64[n + 1, 7]
        Output: ``y`` at every edge (before that edge's impulse).
    d_edges : float64[n + 1, 6]
        Output: ``d`` at every edge.
    """
    n = thrust.shape[0]
    ya = y0.copy()
    yb = y0.copy()
    da = d0.copy()
    db = d0.copy()
    for i in range(7):
        y_edges[0, i] = ya[i]
    for i in range(6):
        d_edges[0, i] = da[i]
    for k in range(n):
        ya[3] += dv[k, 0]
        ya[4] += dv[k, 1]
        ya[5] += dv[k, 2]
        L = tau[k + 1] - tau[k]
        if L > 0.0:
            ns = nsub[k]
            h = L / ns
            for j in range(ns):
                pair_rk4(t0 + (tau[k] + j * h), ya, da, h, thrust[k, 0], thrust[k, 1], thrust[k, 2],
                         mdot[k], fa_a, work_a, fa_b, work_b, yb, db)
                for i in range(7):
                    ya[i] = yb[i]
                for i in range(6):
                    da[i] = db[i]
        for i in range(7):
            y_edges[k + 1, i] = ya[i]
        for i in range(6):
            d_edges[k + 1, i] = da[i]


@njit
def peak_difference(t0, tau, y, fa_a, work_a, fa_b, work_b):
    """Largest ``|a_A(y_k) - a_B(y_k)|`` over the states ``y[k]`` (7-state) at ``t0 + tau[k]``, m/s^2."""
    best = 0.0
    for k in range(y.shape[0]):
        t = t0 + tau[k]
        ax, ay, az = accel_mci(t, y[k, 0], y[k, 1], y[k, 2], y[k, 3], y[k, 4], y[k, 5], y[k, 6], fa_a, work_a)
        bx, by, bz = accel_mci(t, y[k, 0], y[k, 1], y[k, 2], y[k, 3], y[k, 4], y[k, 5], y[k, 6], fa_b, work_b)
        v = math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2)
        if v > best:
            best = v
    return best


@njit
def _substeps(t, y, dt, n, tx, ty, tz, mdot, fa, work, tmp, y_out):
    """``n`` equal :func:`truth_rk4` steps covering ``dt`` from ``(t, y)``."""
    for i in range(7):
        tmp[i] = y[i]
    h = dt / n
    for j in range(n):
        truth_rk4(t + j * h, tmp, h, tx, ty, tz, mdot, fa, work, y_out)
        for i in range(7):
            tmp[i] = y_out[i]


@njit
def advance_substeps(phase, kind, t, y, dt, applied, mdot, off, fa, work, gp, gs, y_out, n, tmp):
    """:func:`lunarmc.core.descent.advance` with ``n`` RK4 sub-steps per step (``tmp``: a
    float64[7] scratch buffer). ``n = 1`` takes the same steps as ``advance``; the event
    location (Illinois method on re-stepped states, tolerance 1e-6 m) is the same, every
    trial step being ``n`` sub-steps.

    Returns
    -------
    (dt_taken, hit) : (float, bool)
    """
    _substeps(t, y, dt, n, applied[0], applied[1], applied[2], mdot, fa, work, tmp, y_out)
    if kind == EVK_TIME:
        return dt, True
    if kind == EVK_NONE:
        return dt, False
    g0 = event_value(phase, kind, t, y, off, gp, gs)
    g1 = event_value(phase, kind, t + dt, y_out, off, gp, gs)
    if g0 <= 0.0:
        for i in range(7):
            y_out[i] = y[i]
        return 0.0, True
    if g1 > 0.0:
        return dt, False
    lo = 0.0
    hi = dt
    glo = g0
    ghi = g1
    side = 0
    tau = dt
    for _ in range(60):
        tau = (lo * ghi - hi * glo) / (ghi - glo)
        _substeps(t, y, tau, n, applied[0], applied[1], applied[2], mdot, fa, work, tmp, y_out)
        g = event_value(phase, kind, t + tau, y_out, off, gp, gs)
        if abs(g) < 1e-6 or hi - lo < 1e-9:
            break
        if g > 0.0:
            lo = tau
            glo = g
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi = tau
            ghi = g
            if side == 1:
                glo *= 0.5
            side = 1
    return tau, True


@njit
def _height(y, d, r_surf):
    return math.sqrt((y[0] + d[0]) ** 2 + (y[1] + d[1]) ** 2 + (y[2] + d[2]) ** 2) - r_surf


@njit
def radius_crossing(t0, tau_a, y_a, d_a, L, nsub, tx, ty, tz, mdot, r_surf, fa_a, work_a, fa_b, work_b,
                    y_out, d_out):
    """Time (s after ``tau_a``) in ``[0, L]`` at which ``|r_y + r_d|`` falls to ``r_surf``.

    The segment starting at ``tau_a`` (s after ``t0``) from ``(y_a, d_a)`` with its held
    thrust is re-stepped from its start (``nsub`` steps over every trial length, as
    :func:`replay_pair` took over ``L``) by the Illinois method, tolerance 1e-7 m or 1e-10 s;
    the caller has checked that the radius is above ``r_surf`` at the start and not above
    at the end. ``y_out``/``d_out`` receive the states at the crossing.
    """
    ya = y_a.copy()
    yb = y_a.copy()
    da = d_a.copy()
    db = d_a.copy()

    lo = 0.0
    hi = L
    glo = _height(y_a, d_a, r_surf)
    ghi = -1.0
    # the end state, for the first secant
    for i in range(7):
        ya[i] = y_a[i]
    for i in range(6):
        da[i] = d_a[i]
    h = L / nsub
    for j in range(nsub):
        pair_rk4(t0 + (tau_a + j * h), ya, da, h, tx, ty, tz, mdot, fa_a, work_a, fa_b, work_b, yb, db)
        for i in range(7):
            ya[i] = yb[i]
        for i in range(6):
            da[i] = db[i]
    ghi = _height(ya, da, r_surf)
    s = L
    side = 0
    for _ in range(80):
        s = (lo * ghi - hi * glo) / (ghi - glo)
        for i in range(7):
            ya[i] = y_a[i]
        for i in range(6):
            da[i] = d_a[i]
        h = s / nsub
        for j in range(nsub):
            pair_rk4(t0 + (tau_a + j * h), ya, da, h, tx, ty, tz, mdot, fa_a, work_a, fa_b, work_b, yb, db)
            for i in range(7):
                ya[i] = yb[i]
            for i in range(6):
                da[i] = db[i]
        g = _height(ya, da, r_surf)
        if abs(g) < 1e-7 or hi - lo < 1e-10:
            break
        if g > 0.0:
            lo = s
            glo = g
            if side == -1:
                ghi *= 0.5
            side = -1
        else:
            hi = s
            ghi = g
            if side == 1:
                glo *= 0.5
            side = 1
    for i in range(7):
        y_out[i] = ya[i]
    for i in range(6):
        d_out[i] = da[i]
    return s

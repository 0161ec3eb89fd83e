"""Tabulated lunar spherical-harmonic field along a descent corridor (numba kernels).

A descent stays inside a narrow, known band above the Moon (about 500 km along the ground
track, a few km across it, 0-20 km high). In that band the non-central part of the
spherical-harmonic (SH) field, ``delta_a = a_SH - a_central`` with
``a_central = -GM C00 r / |r|^3``, is smooth on scales of the field's shortest wavelength
(degree N: ``2 pi R / N``, 218 km at degree 50), so a table of ``delta_a`` on a regular
grid with tricubic (Lagrange, 4 x 4 x 4 nodes) interpolation reproduces it to a small,
measured error at a fraction of the cost of the SH sum (degree 50: ~4 us per Pines
evaluation, ~0.1 us per table lookup).

Grid coordinates (PA frame, the Moon-fixed frame of the field): with an orthonormal basis
``e1`` (towards the start of the corridor), ``e2``, ``n`` (the corridor's plane normal),
``u = p.e1``, ``v = p.e2``, ``w = p.n`` and ``r = |p|``:

* ``q = v / u`` (tangent of the along-track angle from ``e1``);
* ``s = w / r`` (sine of the cross-track angle);
* ``r`` (radius, m).

The table is an *approximation of the nominal truth field only*: the central term, point
mascons and any other per-run term of the packed force model are evaluated exactly
(:func:`accel_mci_table`), and a point outside the table (or a table switched off) falls
back to the exact SH sum, so a run that leaves the corridor is still exact.

Packed as :data:`GravityTable` ``(meta, grid)``: ``meta`` float64[N_META] indexed by the
``M_*`` constants, ``grid`` float64[nq, ns, nr, 3] (``delta_a`` in PA, m/s^2). Built by
:func:`lunarmc.descent.gravity_table.build_gravity_table`; error bound tested in
``tests/test_gravity_table.py``.
"""

from __future__ import annotations

import collections
import math

from lunarmc.core._jit import njit_nonrt
from lunarmc.core.forces import (F_ANOM_NMAX, F_MASCONS, F_MMAX, F_NMAX, P_GM_MOON, P_R_REF, P_WDOT,
                                 _add3, _body_positions, _gravity_pa, _other_accel, _rotation_if_needed,
                                 anomaly_pa)
from lunarmc.core.harmonics import sh_accel

#: Packed table: ``meta`` float64[N_META], ``grid`` float64[nq, ns, nr, 3].
GravityTable = collections.namedtuple("GravityTable", "meta grid")

#: The packed force model this table path knows (:func:`gravity_pa_table` adds every lunar
#: term of :func:`lunarmc.core.forces._gravity_pa` but the SH sum: the per-run anomaly of
#: :func:`lunarmc.core.forces.anomaly_pa`, point mascons and coefficients dC, dS).
#: A force model with other fields, flags or parameters (a new per-run gravity term) is
#: flown without the table (:func:`lunarmc.descent.montecarlo.gravity_table`) until the term
#: is added to :func:`gravity_pa_table` and these are updated.
KNOWN_FORCE_FIELDS = ("params", "flags", "C", "S", "sh_coef", "mascons", "eph_coef", "eph_meta", "dC", "dS")
KNOWN_N_FLAGS = 14
KNOWN_N_PARAMS = 20

M_ON = 0        #: 1: table in use, 0: always the exact SH sum
M_E1 = 1        #: (3) basis vector e1 (PA)
M_E2 = 4        #: (3) e2
M_EN = 7        #: (3) plane normal n
M_Q0 = 10       #: first node and spacing of q = v/u
M_DQ = 11
M_S0 = 12       #: first node and spacing of s = w/r
M_DS = 13
M_R0 = 14       #: first node and spacing of r, m
M_DR = 15
M_GM = 16       #: GM * C00 of the tabulated field (the central term), m^3/s^2
M_NMAX = 17     #: degree / order of the tabulated field (checked against the force model)
M_MMAX = 18
N_META = 20


@njit_nonrt
def _weights(f):
    """Cubic Lagrange weights of nodes -1, 0, 1, 2 at fraction ``f`` of cell [0, 1]."""
    fm1 = f - 1.0
    fm2 = f - 2.0
    fp1 = f + 1.0
    return (-f * fm1 * fm2 / 6.0, fp1 * fm1 * fm2 / 2.0, -fp1 * f * fm2 / 2.0, fp1 * f * fm1 / 6.0)


@njit_nonrt
def table_coords(xp, yp, zp, meta):
    """Grid coordinates ``(q, s, r)`` of a PA position (see the module docstring)."""
    u = xp * meta[M_E1] + yp * meta[M_E1 + 1] + zp * meta[M_E1 + 2]
    v = xp * meta[M_E2] + yp * meta[M_E2 + 1] + zp * meta[M_E2 + 2]
    w = xp * meta[M_EN] + yp * meta[M_EN + 1] + zp * meta[M_EN + 2]
    r = math.sqrt(xp * xp + yp * yp + zp * zp)
    return v / u, w / r, r, u


@njit_nonrt
def table_delta(xp, yp, zp, meta, grid):
    """Interpolated non-central SH acceleration at a PA position.

    Returns
    -------
    (ok, dax, day, daz) : (bool, float, float, float)
        ``ok`` False when the point's 4 x 4 x 4 stencil is not inside the table (then the
        components are 0 and the caller evaluates the exact sum).
    """
    q, s, r, u = table_coords(xp, yp, zp, meta)
    nq = grid.shape[0]
    ns = grid.shape[1]
    nr = grid.shape[2]
    if not (u > 0.0):
        return False, 0.0, 0.0, 0.0
    xq = (q - meta[M_Q0]) / meta[M_DQ]
    xs = (s - meta[M_S0]) / meta[M_DS]
    xr = (r - meta[M_R0]) / meta[M_DR]
    # inside with a full stencil: node indices i - 1 .. i + 2 in 0 .. n - 1
    if not (xq >= 1.0 and xq < nq - 2.0 and xs >= 1.0 and xs < ns - 2.0 and xr >= 1.0 and xr < nr - 2.0):
        return False, 0.0, 0.0, 0.0
    iq = int(xq)
    js = int(xs)
    kr = int(xr)
    wq = _weights(xq - iq)
    ws = _weights(xs - js)
    wr = _weights(xr - kr)
    ax = 0.0
    ay = 0.0
    az = 0.0
    for a in range(4):
        ia = iq - 1 + a
        for b in range(4):
            jb = js - 1 + b
            wab = wq[a] * ws[b]
            bx = 0.0
            by = 0.0
            bz = 0.0
            for c in range(4):
                kc = kr - 1 + c
                wc = wr[c]
                bx += wc * grid[ia, jb, kc, 0]
                by += wc * grid[ia, jb, kc, 1]
                bz += wc * grid[ia, jb, kc, 2]
            ax += wab * bx
            ay += wab * by
            az += wab * bz
    return True, ax, ay, az


@njit_nonrt
def gravity_pa_table(xp, yp, zp, fa, work, gt):
    """Lunar gravity in PA: the central term exactly plus the tabulated non-central SH part
    (exact :func:`lunarmc.core.forces._gravity_pa` outside the table or with the table off),
    plus the per-run anomaly of ``fa`` (point mascons, dC/dS) exactly."""
    meta = gt.meta
    if meta[M_ON] != 0.0 and fa.flags[F_NMAX] >= 1:
        ok, dx, dy, dz = table_delta(xp, yp, zp, meta, gt.grid)
        if ok:
            r2 = xp * xp + yp * yp + zp * zp
            k = -meta[M_GM] / (r2 * math.sqrt(r2))
            ax = k * xp + dx
            ay = k * yp + dy
            az = k * zp + dz
            f = fa.flags
            if (f[F_MASCONS] != 0 and fa.mascons.shape[0] > 0) or f[F_ANOM_NMAX] >= 0:
                ax, ay, az = _add3(ax, ay, az, anomaly_pa(xp, yp, zp, fa, work))
            return ax, ay, az
    return _gravity_pa(xp, yp, zp, fa, work)


@njit_nonrt
def accel_mci_table(t_tdb_s, rx, ry, rz, vx, vy, vz, mass_kg, fa, work, gt):
    """:func:`lunarmc.core.forces.accel_mci` with the lunar SH field from the table ``gt``
    where it covers the point (same rotation, same third bodies, SRP and minor effects, same
    order of the sums; bit-identical to ``accel_mci`` wherever the exact field is used)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = _rotation_if_needed(t_tdb_s, fa)
    xp = m00 * rx + m01 * ry + m02 * rz
    yp = m10 * rx + m11 * ry + m12 * rz
    zp = m20 * rx + m21 * ry + m22 * rz
    gx, gy, gz = gravity_pa_table(xp, yp, zp, fa, work, gt)
    ax = m00 * gx + m10 * gy + m20 * gz
    ay = m01 * gx + m11 * gy + m21 * gz
    az = m02 * gx + m12 * gy + m22 * gz
    ex, ey, ez, sx, sy, sz, jx, jy, jz = _body_positions(t_tdb_s, fa)
    w = fa.params[P_WDOT]
    bx, by, bz = _other_accel(rx, ry, rz, vx, vy, vz, mass_kg, fa, ex, ey, ez, sx, sy, sz,
                              jx, jy, jz, w * m20, w * m21, w * m22)
    return ax + bx, ay + by, az + bz


@njit_nonrt
def fill_table(meta, q_nodes, s_nodes, r_nodes, fa, work, grid):
    """Evaluate ``delta_a = a_SH - a_central`` (exact Pines sum of ``fa``'s field, PA) at
    every node of the grid."""
    p = fa.params
    f = fa.flags
    gm = p[P_GM_MOON] * fa.C[0, 0]
    e1x, e1y, e1z = meta[M_E1], meta[M_E1 + 1], meta[M_E1 + 2]
    e2x, e2y, e2z = meta[M_E2], meta[M_E2 + 1], meta[M_E2 + 2]
    enx, eny, enz = meta[M_EN], meta[M_EN + 1], meta[M_EN + 2]
    for i in range(q_nodes.shape[0]):
        q = q_nodes[i]
        for j in range(s_nodes.shape[0]):
            s = s_nodes[j]
            # unit vector with v/u = q, w/r = s: (c (e1 + q e2) / sqrt(1 + q^2) + s n)
            c = math.sqrt(max(1.0 - s * s, 0.0)) / math.sqrt(1.0 + q * q)
            dx = c * (e1x + q * e2x) + s * enx
            dy = c * (e1y + q * e2y) + s * eny
            dz = c * (e1z + q * e2z) + s * enz
            for k in range(r_nodes.shape[0]):
                r = r_nodes[k]
                x = r * dx
                y = r * dy
                z = r * dz
                ax, ay, az = sh_accel(x, y, z, p[P_GM_MOON], p[P_R_REF], fa.C, fa.S, f[F_NMAX],
                                      f[F_MMAX], fa.sh_coef, work)
                kk = -gm / (r * r * r)
                grid[i, j, k, 0] = ax - kk * x
                grid[i, j, k, 1] = ay - kk * y
                grid[i, j, k, 2] = az - kk * z

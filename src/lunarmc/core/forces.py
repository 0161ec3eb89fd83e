"""The composed force model kernel: one acceleration in MCI from packed arrays.

Everything a force model needs travels in one :data:`ForceArrays` namedtuple (numba
accepts namedtuples of arrays as arguments and caches functions taking them):

``params`` float64[N_PARAMS]
    physical parameters, indexed by the ``P_*`` constants below (SI units).
``flags`` int64[N_FLAGS]
    switches and sizes, indexed by the ``F_*`` constants below.
``C, S`` float64[:, :]
    fully normalised Stokes coefficients of the lunar field (PA frame).
``sh_coef`` float64[...]
    recursion coefficients from :func:`lunarmc.core.harmonics.sh_prepare`.
``mascons`` float64[K, 4]
    point mascons (PA frame), rows as expected by :func:`lunarmc.core.mascons.mascon_accel`.
``eph_coef, eph_meta``
    Chebyshev ephemeris tables (:func:`lunarmc.ephemeris.build_ephemeris_table`);
    dummy one-segment tables when no ephemeris is used.
``dC, dS`` float64[:, :]
    the per-run **gravity anomaly** coefficients (fully normalised, PA frame, same GM and
    reference radius as ``C, S``) to degree ``flags[F_ANOM_NMAX]`` (``-1``: no anomaly;
    then ``(1, 1)`` zeros): a Monte Carlo run's coefficient perturbation and the
    long-wavelength compensation of its mascon dispersion
    (:func:`lunarmc.forces.with_anomaly`). Evaluated by the same spherical-harmonic kernel
    as the field, as a separate term (:func:`anomaly_pa`), never folded into ``C, S``.

Use :func:`lunarmc.forces.pack_force_model` to build it; kernels here assume
valid input. The thrust acceleration is *not* part of :func:`accel_mci`; the caller
adds ``thrust/mass`` (see :func:`deriv_mass_thrust`).

Moon orientation (``flags[F_ROTATION]``):

* ``ROT_UNIFORM`` (0): PA = Rz(W0 + Wdot t) MCI, uniform rotation about MCI z.
* ``ROT_DE421`` (1): PA = Rz(psi) Rx(theta) Rz(phi) MCI from the DE421 libration
  angles at ``t`` (one Chebyshev evaluation per call).
* ``ROT_NONE`` (2): PA = MCI (non-rotating field).
"""

from __future__ import annotations

import collections
import math

from lunarmc.core._jit import njit_nonrt

from lunarmc.core.ephem import (BODY_EARTH, BODY_JUPITER, BODY_LIBRATION, BODY_SUN,
                                cheb_position)
from lunarmc.core.frames import mci_to_pa_matrix
from lunarmc.core.harmonics import sh_accel, sh_accel_grad
from lunarmc.core.mascons import mascon_accel, mascon_accel_grad
from lunarmc.core.perturbations import (drag_accel, relativity_accel, srp_accel,
                                        third_body_accel, third_body_grad, tide_accel,
                                        tide_grad)


#: Packed force model; see the module docstring for the fields.
ForceArrays = collections.namedtuple(
    "ForceArrays", "params flags C S sh_coef mascons eph_coef eph_meta dC dS")

# --- params indices (float64) ------------------------------------------------
P_GM_MOON = 0        #: GM of the Moon (of the gravity field), m^3/s^2
P_R_REF = 1          #: reference radius of the gravity field, m
P_CR = 2             #: SRP reflectivity coefficient
P_AREA = 3           #: cross-section for SRP and drag, m^2
P_SRP_1AU = 4        #: radiation pressure at 1 AU, N/m^2
P_GM_EARTH = 5       #: m^3/s^2
P_GM_SUN = 6         #: m^3/s^2
P_GM_JUP = 7         #: m^3/s^2
P_C_LIGHT = 8        #: m/s
P_K2 = 9             #: degree-2 Love number of the Moon
P_R_MOON_TIDE = 10   #: radius used with the Love number, m
P_RHO = 11           #: exosphere density at the reference sphere, kg/m^3
P_CD = 12            #: drag coefficient
P_R_SPHERE = 13      #: reference sphere (heights, drag, Moon shadow), m
P_W0 = 14            #: uniform rotation: angle at t = 0, rad
P_WDOT = 15          #: rotation rate (uniform model; drag co-rotation in all models), rad/s
P_AU = 16            #: astronomical unit, m
P_R_EARTH = 17       #: Earth radius for its shadow, m
P_R_SUN = 18         #: Sun radius, m
P_RHO_H = 19         #: exosphere density scale height, m (<= 0: constant density)
N_PARAMS = 20

# --- flags indices (int64) ---------------------------------------------------
F_NMAX = 0           #: SH degree used (0: central term only, no rotation needed)
F_MMAX = 1           #: SH order used
F_EARTH = 2          #: Earth third body on
F_SUN = 3            #: Sun third body on
F_JUPITER = 4        #: Jupiter third body on
F_SRP = 5            #: solar radiation pressure on
F_EARTH_SHADOW = 6   #: Earth shadow in SRP on
F_RELATIVITY = 7     #: Schwarzschild term on
F_TIDE = 8           #: lunar solid tide on
F_DRAG = 9           #: exosphere drag on
F_MASCONS = 10       #: point mascons on
F_ROTATION = 11      #: ROT_UNIFORM / ROT_DE421 / ROT_NONE
F_WORK_SIZE = 12     #: length of the float64 work buffer the kernels need
F_ANOM_NMAX = 13     #: degree of the anomaly coefficients dC, dS (-1: no anomaly term)
N_FLAGS = 14

ROT_UNIFORM = 0
ROT_DE421 = 1
ROT_NONE = 2


@njit_nonrt
def _add3(ax, ay, az, b):
    """``(ax, ay, az) + b`` for a 3-tuple ``b`` (accumulating acceleration terms)."""
    return ax + b[0], ay + b[1], az + b[2]


@njit_nonrt
def _add_sym(g, b):
    """Sum of two symmetric 3x3 gradients given as 6-tuples ``(xx, xy, xz, yy, yz, zz)``."""
    return g[0] + b[0], g[1] + b[1], g[2] + b[2], g[3] + b[3], g[4] + b[4], g[5] + b[5]


@njit_nonrt
def rotation_mci_to_pa(t_tdb_s, fa):
    """Rotation matrix MCI -> PA at ``t_tdb_s`` for the selected orientation model (9-tuple)."""
    mode = fa.flags[F_ROTATION]
    if mode == ROT_DE421:
        phi, theta, psi = cheb_position(fa.eph_coef, fa.eph_meta, BODY_LIBRATION, t_tdb_s)
        return mci_to_pa_matrix(phi, theta, psi)
    if mode == ROT_UNIFORM:
        w = fa.params[P_W0] + fa.params[P_WDOT] * t_tdb_s
        c = math.cos(w)
        s = math.sin(w)
        return (c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)
    return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@njit_nonrt
def field_pa(xp, yp, zp, fa, work):
    """The nominal lunar field (SH incl. the central term), PA frame, m/s^2 (3-tuple)."""
    p = fa.params
    f = fa.flags
    nmax = f[F_NMAX]
    if nmax >= 1:
        return sh_accel(xp, yp, zp, p[P_GM_MOON], p[P_R_REF], fa.C, fa.S,
                        nmax, f[F_MMAX], fa.sh_coef, work)
    # nmax == 0: the point mass, C00 as given (as sh_accel does)
    r2 = xp * xp + yp * yp + zp * zp
    k = -p[P_GM_MOON] * fa.C[0, 0] / (r2 * math.sqrt(r2))
    return k * xp, k * yp, k * zp


@njit_nonrt
def anomaly_pa(xp, yp, zp, fa, work):
    """The model's explicit point mascons plus its anomaly coefficients (dC, dS), PA, m/s^2.

    Zero (and nothing evaluated) when ``flags[F_MASCONS]`` is 0 and
    ``flags[F_ANOM_NMAX]`` is -1, the packed nominal models. A Monte Carlo run's truth
    gravity is :func:`field_pa` + this term; a faster evaluation of the nominal field
    (e.g. a table) must keep this term exact.
    """
    f = fa.flags
    ax = ay = az = 0.0
    if f[F_MASCONS] != 0 and fa.mascons.shape[0] > 0:
        ax, ay, az = mascon_accel(xp, yp, zp, fa.mascons)
    na = f[F_ANOM_NMAX]
    if na >= 0:
        p = fa.params
        ax, ay, az = _add3(ax, ay, az, sh_accel(xp, yp, zp, p[P_GM_MOON], p[P_R_REF], fa.dC, fa.dS,
                                                na, na, fa.sh_coef, work))
    return ax, ay, az


@njit_nonrt
def _gravity_pa(xp, yp, zp, fa, work):
    """Lunar gravity (SH incl. central term, plus mascons and the anomaly) in the PA frame."""
    ax, ay, az = field_pa(xp, yp, zp, fa, work)
    f = fa.flags
    if (f[F_MASCONS] != 0 and fa.mascons.shape[0] > 0) or f[F_ANOM_NMAX] >= 0:
        ax, ay, az = _add3(ax, ay, az, anomaly_pa(xp, yp, zp, fa, work))
    return ax, ay, az


@njit_nonrt
def _rotation_if_needed(t_tdb_s, fa):
    """MCI -> PA matrix when the model needs the PA frame, else the identity."""
    f = fa.flags
    if f[F_ROTATION] != ROT_NONE and (f[F_NMAX] >= 1 or f[F_MASCONS] != 0
                                      or f[F_DRAG] != 0 or f[F_ANOM_NMAX] >= 0):
        return rotation_mci_to_pa(t_tdb_s, fa)
    return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@njit_nonrt
def _body_positions(t_tdb_s, fa):
    """Earth, Sun, Jupiter positions wrt the Moon (MCI, m) when the model needs them.

    Returns 9 floats; bodies that are not needed are returned as zeros.
    """
    f = fa.flags
    ex = ey = ez = 0.0
    sx = sy = sz = 0.0
    jx = jy = jz = 0.0
    if f[F_EARTH] != 0 or f[F_TIDE] != 0 or (f[F_SRP] != 0 and f[F_EARTH_SHADOW] != 0):
        ex, ey, ez = cheb_position(fa.eph_coef, fa.eph_meta, BODY_EARTH, t_tdb_s)
    if f[F_SUN] != 0 or f[F_SRP] != 0:
        sx, sy, sz = cheb_position(fa.eph_coef, fa.eph_meta, BODY_SUN, t_tdb_s)
    if f[F_JUPITER] != 0:
        jx, jy, jz = cheb_position(fa.eph_coef, fa.eph_meta, BODY_JUPITER, t_tdb_s)
    return ex, ey, ez, sx, sy, sz, jx, jy, jz


@njit_nonrt
def _other_accel(rx, ry, rz, vx, vy, vz, mass_kg, fa, ex, ey, ez, sx, sy, sz, jx, jy, jz,
                 wx, wy, wz):
    """Sum of the non-lunar-gravity terms (third bodies, SRP, relativity, tide, drag)."""
    p = fa.params
    f = fa.flags
    ax = ay = az = 0.0
    if f[F_EARTH] != 0:
        ax, ay, az = _add3(ax, ay, az, third_body_accel(rx, ry, rz, ex, ey, ez, p[P_GM_EARTH]))
    if f[F_SUN] != 0:
        ax, ay, az = _add3(ax, ay, az, third_body_accel(rx, ry, rz, sx, sy, sz, p[P_GM_SUN]))
    if f[F_JUPITER] != 0:
        ax, ay, az = _add3(ax, ay, az, third_body_accel(rx, ry, rz, jx, jy, jz, p[P_GM_JUP]))
    if f[F_SRP] != 0:
        r_earth = p[P_R_EARTH] if f[F_EARTH_SHADOW] != 0 else 0.0
        ax, ay, az = _add3(ax, ay, az, srp_accel(
            rx, ry, rz, sx, sy, sz, ex, ey, ez, p[P_SRP_1AU], p[P_CR], p[P_AREA], mass_kg,
            p[P_R_SPHERE], r_earth, p[P_R_SUN], p[P_AU]))
    if f[F_RELATIVITY] != 0:
        ax, ay, az = _add3(ax, ay, az, relativity_accel(rx, ry, rz, vx, vy, vz, p[P_GM_MOON],
                                                        p[P_C_LIGHT]))
    if f[F_TIDE] != 0:
        ax, ay, az = _add3(ax, ay, az, tide_accel(rx, ry, rz, ex, ey, ez, p[P_GM_EARTH], p[P_K2],
                                                  p[P_R_MOON_TIDE]))
    if f[F_DRAG] != 0:
        rho = p[P_RHO]
        if p[P_RHO_H] > 0.0:
            r = math.sqrt(rx * rx + ry * ry + rz * rz)
            rho = rho * math.exp(-(r - p[P_R_SPHERE]) / p[P_RHO_H])
        ax, ay, az = _add3(ax, ay, az, drag_accel(rx, ry, rz, vx, vy, vz, wx, wy, wz, rho,
                                                  p[P_CD], p[P_AREA], mass_kg))
    return ax, ay, az


@njit_nonrt
def accel_mci(t_tdb_s, rx, ry, rz, vx, vy, vz, mass_kg, fa, work):
    """Total (non-thrust) acceleration of a spacecraft in MCI.

    Sum of every switched-on term: lunar gravity (SH incl. the central term, plus
    point mascons and the anomaly coefficients ``dC, dS``) evaluated in the PA frame and
    rotated back, Earth/Sun/Jupiter
    third-body perturbations (direct minus indirect), cannonball SRP with Moon (and
    Earth) conical shadow, the Schwarzschild term of the Moon, the Earth-raised
    solid tide (k2) and drag in an exosphere co-rotating about the PA z axis at
    ``params[P_WDOT]``.

    Parameters
    ----------
    t_tdb_s : float
        Time, TDB seconds past J2000.
    rx, ry, rz, vx, vy, vz : float
        Position (m) and velocity (m/s) relative to the Moon, MCI.
    mass_kg : float
        Spacecraft mass (SRP and drag only), kg.
    fa : ForceArrays
        Packed model (:func:`lunarmc.forces.pack_force_model`).
    work : float64[flags[F_WORK_SIZE]]
        Scratch buffer for the SH recursion.

    Returns
    -------
    (ax, ay, az) : tuple of float
        Acceleration in MCI, m/s^2.
    """
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = _rotation_if_needed(t_tdb_s, fa)
    xp = m00 * rx + m01 * ry + m02 * rz
    yp = m10 * rx + m11 * ry + m12 * rz
    zp = m20 * rx + m21 * ry + m22 * rz
    gx, gy, gz = _gravity_pa(xp, yp, zp, fa, work)
    ax = m00 * gx + m10 * gy + m20 * gz
    ay = m01 * gx + m11 * gy + m21 * gz
    az = m02 * gx + m12 * gy + m22 * gz
    ex, ey, ez, sx, sy, sz, jx, jy, jz = _body_positions(t_tdb_s, fa)
    w = fa.params[P_WDOT]
    bx, by, bz = _other_accel(rx, ry, rz, vx, vy, vz, mass_kg, fa, ex, ey, ez, sx, sy, sz,
                              jx, jy, jz, w * m20, w * m21, w * m22)
    return ax + bx, ay + by, az + bz


@njit_nonrt
def accel_mci_grad(t_tdb_s, rx, ry, rz, vx, vy, vz, mass_kg, fa, work):
    """Acceleration and its position gradient in MCI.

    The acceleration is that of :func:`accel_mci` (equal to rounding). The
    gradient ``G = d a / d r_mci`` contains the lunar gravity (SH + mascons + anomaly,
    computed in PA and rotated: ``G_mci = R^T G_pa R``), the third bodies and the
    solid tide.

    Neglected partials (safe for the STM): SRP w.r.t. position (~ a_srp/d_sun
    ~ 1e-18 s^-2, except the step across the shadow boundary, which no linear
    model represents), relativity (~ 3 a_rel/r ~ 1e-14 s^-2) and every velocity
    partial (drag ~ rho Cd A/m v ~ 1e-17 s^-1; relativity ~ 4 GM/(c^2 r^2) v
    ~ 1e-14 s^-1). The retained gravity gradient is ~ 2 GM/r^3 ~ 1e-6 s^-2, so
    the neglected terms change the STM by < 1e-8 relative.

    Returns
    -------
    (ax, ay, az, gxx, gxy, gxz, gyy, gyz, gzz) : tuple of float
        Acceleration (m/s^2) and the 6 unique components of the symmetric
        gradient (1/s^2), MCI.
    """
    p = fa.params
    f = fa.flags
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = _rotation_if_needed(t_tdb_s, fa)
    xp = m00 * rx + m01 * ry + m02 * rz
    yp = m10 * rx + m11 * ry + m12 * rz
    zp = m20 * rx + m21 * ry + m22 * rz
    nmax = f[F_NMAX]
    if nmax >= 1:
        gx, gy, gz, g00, g01, g02, g11, g12, g22 = sh_accel_grad(
            xp, yp, zp, p[P_GM_MOON], p[P_R_REF], fa.C, fa.S, nmax, f[F_MMAX],
            fa.sh_coef, work)
    else:
        r2 = xp * xp + yp * yp + zp * zp
        r = math.sqrt(r2)
        k = p[P_GM_MOON] * fa.C[0, 0] / (r2 * r)
        gx = -k * xp
        gy = -k * yp
        gz = -k * zp
        k3 = 3.0 * k / r2
        g00 = k3 * xp * xp - k
        g01 = k3 * xp * yp
        g02 = k3 * xp * zp
        g11 = k3 * yp * yp - k
        g12 = k3 * yp * zp
        g22 = k3 * zp * zp - k
    if f[F_MASCONS] != 0 and fa.mascons.shape[0] > 0:
        hx, hy, hz, h00, h01, h02, h11, h12, h22 = mascon_accel_grad(xp, yp, zp, fa.mascons)
        gx, gy, gz = _add3(gx, gy, gz, (hx, hy, hz))
        g00, g01, g02, g11, g12, g22 = _add_sym((g00, g01, g02, g11, g12, g22),
                                                (h00, h01, h02, h11, h12, h22))
    na = f[F_ANOM_NMAX]
    if na >= 0:
        hx, hy, hz, h00, h01, h02, h11, h12, h22 = sh_accel_grad(
            xp, yp, zp, p[P_GM_MOON], p[P_R_REF], fa.dC, fa.dS, na, na, fa.sh_coef, work)
        gx, gy, gz = _add3(gx, gy, gz, (hx, hy, hz))
        g00, g01, g02, g11, g12, g22 = _add_sym((g00, g01, g02, g11, g12, g22),
                                                (h00, h01, h02, h11, h12, h22))
    ax = m00 * gx + m10 * gy + m20 * gz
    ay = m01 * gx + m11 * gy + m21 * gz
    az = m02 * gx + m12 * gy + m22 * gz
    # G_mci = R^T G_pa R: T = G_pa R, then R^T T.
    t00 = g00 * m00 + g01 * m10 + g02 * m20
    t01 = g00 * m01 + g01 * m11 + g02 * m21
    t02 = g00 * m02 + g01 * m12 + g02 * m22
    t10 = g01 * m00 + g11 * m10 + g12 * m20
    t11 = g01 * m01 + g11 * m11 + g12 * m21
    t12 = g01 * m02 + g11 * m12 + g12 * m22
    t20 = g02 * m00 + g12 * m10 + g22 * m20
    t21 = g02 * m01 + g12 * m11 + g22 * m21
    t22 = g02 * m02 + g12 * m12 + g22 * m22
    gxx = m00 * t00 + m10 * t10 + m20 * t20
    gxy = m00 * t01 + m10 * t11 + m20 * t21
    gxz = m00 * t02 + m10 * t12 + m20 * t22
    gyy = m01 * t01 + m11 * t11 + m21 * t21
    gyz = m01 * t02 + m11 * t12 + m21 * t22
    gzz = m02 * t02 + m12 * t12 + m22 * t22

    ex, ey, ez, sx, sy, sz, jx, jy, jz = _body_positions(t_tdb_s, fa)
    w = p[P_WDOT]
    bx, by, bz = _other_accel(rx, ry, rz, vx, vy, vz, mass_kg, fa, ex, ey, ez, sx, sy, sz,
                              jx, jy, jz, w * m20, w * m21, w * m22)
    ax += bx
    ay += by
    az += bz
    g = (gxx, gxy, gxz, gyy, gyz, gzz)
    if f[F_EARTH] != 0:
        g = _add_sym(g, third_body_grad(rx, ry, rz, ex, ey, ez, p[P_GM_EARTH]))
    if f[F_TIDE] != 0:
        g = _add_sym(g, tide_grad(rx, ry, rz, ex, ey, ez, p[P_GM_EARTH], p[P_K2],
                                  p[P_R_MOON_TIDE]))
    if f[F_SUN] != 0:
        g = _add_sym(g, third_body_grad(rx, ry, rz, sx, sy, sz, p[P_GM_SUN]))
    if f[F_JUPITER] != 0:
        g = _add_sym(g, third_body_grad(rx, ry, rz, jx, jy, jz, p[P_GM_JUP]))
    return ax, ay, az, g[0], g[1], g[2], g[3], g[4], g[5]


@njit_nonrt
def deriv_mass_thrust(t_tdb_s, rx, ry, rz, vx, vy, vz, mass_kg, tx, ty, tz, ve_mps, fa,
                      work):
    """Derivative of the 7-state (r, v, m) with a thrust vector ``(tx, ty, tz)`` in MCI, N.

    ``dr/dt = v``, ``dv/dt = accel_mci + T/m``, ``dm/dt = -|T|/ve``.

    Returns
    -------
    (ax, ay, az, mdot) : tuple of float
        Acceleration (m/s^2) and mass flow (kg/s, <= 0).
    """
    ax, ay, az = accel_mci(t_tdb_s, rx, ry, rz, vx, vy, vz, mass_kg, fa, work)
    inv_m = 1.0 / mass_kg
    tmag = math.sqrt(tx * tx + ty * ty + tz * tz)
    return ax + tx * inv_m, ay + ty * inv_m, az + tz * inv_m, -tmag / ve_mps

"""numba kernels of the descent navigation filter: prediction, measurement models, Jacobians.

The filter algebra (covariance propagation, gains, updates) is filterpy's
(:mod:`lunarmc.navigation.descent`); the kernels here are what sits in its hot loop.

Filter state (float64[N_X])
---------------------------
``X_R`` (3) position, MCI, m; ``X_V`` (3) inertial velocity, MCI, m/s; ``X_BA`` (3)
accelerometer bias (plus the onboard gravity-model error it absorbs), MCI axes, m/s^2;
``X_BALT`` altimeter bias, m; ``X_SALT`` altimeter scale-factor error (fraction);
``X_BVEL`` (3) velocimeter bias, site ENU axes, m/s; ``X_BDEM`` onboard DEM minus true
terrain (m): seen by the altimeter where it ranges to a DEM and by the lidar fix;
``X_HTER`` terrain mismatch at the altimeter's hit point (m): true terrain under the true
hit point minus onboard terrain under the estimated one, a first-order Gauss-Markov
process of variance ``qp[Q_HT_VAR]`` (the DEM structure function at the horizontal
uncertainty, :meth:`lunarmc.navigation.sensors.OnboardTerrain.mismatch_sigma`) and
correlation time ``qp[Q_HT_LEN] / v_h`` (``v_h`` the estimated horizontal speed over the
surface: the mismatch is constant while hovering and decorrelates as the ground track
moves by the correlation length).

Prediction (:func:`nav_predict`)
--------------------------------
Strapdown integration over one guidance step of length ``dt``: the accelerometer gives the
non-gravitational velocity increment ``dv`` and its time integral ``dr`` over the step
(coning/sculling-compensated increments of the 10 Hz samples, see
:mod:`lunarmc.navigation.sensors`); the onboard gravity model (:func:`accel_mci` of the
onboard force model) is integrated by RK4 with the mean measured acceleration
``(dv - b dt) / dt`` held, and the position is then corrected by the measured
non-uniformity of the thrust acceleration over the step,
``(dr - b dt^2 / 2) - (dv - b dt) dt / 2``. The state-transition matrix is the
second-order expansion with the onboard gravity gradient ``G`` at the mid-step state::

    Phi_rr = I + G dt^2/2   Phi_rv = I dt + G dt^3/6   Phi_rb = -I dt^2/2
    Phi_vr = G dt           Phi_vv = I + G dt^2/2      Phi_vb = -I dt - G dt^3/6

(``G dt^2 ~ 2e-6`` over the longest 1 s step, so the neglected terms are < 1e-12 of the
retained ones). The process noise is that of white acceleration noise of PSD ``q_a``
(m^2/s^3) and a random-walk accelerometer bias of PSD ``q_b`` (m^2/s^5) integrated exactly
over the step; the sensor biases get random walks of PSD ``q_alt``, ``q_scale``, ``q_vel``.

Measurements
------------
* Altimeter (:func:`alt_predict`): range along a known unit boresight ``d`` (MCI) from the
  state position to the onboard terrain (:func:`terrain_range`): the fine DEM where the
  ray meets it, else the coarse DEM, else the sphere of the nominal site radius; measured
  ``rho (1 + s) + b (+ b_dem - h_ter on a DEM)``. Jacobian ``d rho / d r = -n / (n . d)`` with ``n`` the surface
  normal at the hit (from the bilinear DEM gradient and the sphere curvature).
* Velocimeter (:func:`vel_predict`): velocity along each beam ``d_i`` (MCI unit vectors)
  relative to the rotating surface, ``d_i . (v - w x r) + d_i . (M b_vel)`` with ``M``
  the site ENU -> MCI rotation. (The surface point under the beam moves with
  ``w x r_hit``; ``d_i . (w x (r_hit - r)) = 0`` because ``r_hit - r`` is along ``d_i``,
  so the beam velocity is exactly ``d_i . (v - w x r)``.)

Terrain array ``tpar`` (float64[N_TPAR]): per DEM (``TP_FINE``, ``TP_COARSE`` blocks of
``NTP_DEM``): present flag, grid origin/steps in site-ENU metres, Lipschitz bound, minimum
march step, bisection tolerance; then the sphere radius, the curvature ``1/(2 R)``, the
vertical datum (site elevation) and the largest range searched. Grids are the DEM heights
(m above the reference sphere), C-contiguous float64.
"""

from __future__ import annotations

import math

import numpy as np

from lunarmc.core._jit import njit
from lunarmc.core import descent as _kd
from lunarmc.core import replay as _kr
from lunarmc.core.descent import (G_E, G_N, G_SITE, G_U, G_W, mci_to_pa_pos, pa_to_mci_dir)
from lunarmc.core.forces import accel_mci, accel_mci_grad
from lunarmc.core.integrators import rk4_combine, rk4_stage
from lunarmc.core.terrain import bilinear_cell, bilinear_height, ray_dem_intersect

# ------------------------------------------------------------------ filter state layout
X_R = 0
X_V = 3
X_BA = 6
X_BALT = 9
X_SALT = 10
X_BVEL = 11
X_BDEM = 14
X_HTER = 15
N_X = 16

# ------------------------------------------------------------- process noise (float64[N_QP])
Q_ACC = 0         #: white acceleration noise PSD, m^2/s^3
Q_BA = 1          #: accelerometer-bias random walk PSD, m^2/s^5
Q_BALT = 2        #: altimeter-bias random walk PSD, m^2/s
Q_SALT = 3        #: altimeter scale random walk PSD, 1/s
Q_BVEL = 4        #: velocimeter-bias random walk PSD, m^2/s^3
Q_HT_VAR = 5      #: steady-state variance of the terrain mismatch, m^2
Q_HT_LEN = 6      #: correlation length of the terrain mismatch, m
Q_W = 7           #: (3) Moon angular velocity, MCI, rad/s
N_QP = 10

# ------------------------------------------------------------------ terrain (float64[N_TPAR])
NTP_DEM = 10
TP_FINE = 0
TP_COARSE = NTP_DEM
D_PRESENT = 0
D_X0 = 1          #: ENU east of the centre of pixel [0, 0], m
D_Y0 = 2
D_DX = 3          #: ENU steps, m
D_DY = 4
D_LIP = 5         #: Lipschitz bound of the curved terrain
D_MINSTEP = 6
D_TOL = 7
D_NROW = 8
D_NCOL = 9
TP_RSPHERE = 2 * NTP_DEM      #: radius of the terrain outside the DEMs, m
TP_INV2R = TP_RSPHERE + 1     #: curvature of the ENU tangent plane, 1/m
TP_ZDATUM = TP_RSPHERE + 2    #: DEM height of the ENU origin (site elevation), m
TP_MAXRANGE = TP_RSPHERE + 3  #: longest range searched on a DEM, m
N_TPAR = TP_RSPHERE + 4

# terrain hit kinds
HIT_NONE = 0
HIT_SPHERE = 1
HIT_COARSE = 2
HIT_FINE = 3


# ===================================================================== accelerometer
@njit
def thrust_increments(tx, ty, tz, mdot, m0, dt):
    """Exact non-gravitational velocity increment and its time integral over a step.

    The thrust vector ``(tx, ty, tz)`` (N, MCI) and the mass flow ``mdot`` (kg/s) are held
    over the step, so the acceleration is ``T / (m0 - mdot s)``: ``dv = T/mdot ln(m0/m1)``
    and ``dr = int_0^dt int_0^s a = T/mdot (dt - (m1/mdot) ln(m0/m1))``, evaluated with the
    series in ``x = mdot dt / m0`` (``dv = T dt/m0 sum x^(n-1)/n``,
    ``dr = T dt^2/m0 sum x^(n-1)/(n (n+1))``) to avoid the cancellation of the closed form.

    Returns
    -------
    (dvx, dvy, dvz, drx, dry, drz) : floats, m/s and m
    """
    if dt <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    x = mdot * dt / m0
    if x < 0.05:
        sv = 0.0
        sr = 0.0
        p = 1.0
        for n in range(1, 16):
            sv += p / n
            sr += p / (n * (n + 1.0))
            p *= x
    else:
        lg = -math.log1p(-x)
        sv = lg / x
        sr = (1.0 - (1.0 - x) * lg / x) / x
    kv = dt / m0 * sv
    kr = dt * dt / m0 * sr
    return tx * kv, ty * kv, tz * kv, tx * kr, ty * kr, tz * kr


# ================================================================= filter loop cycle
#: accelerometer error parameters of :func:`filter_cycle` (float64[N_ACC])
A_SCALE = 0       #: scale-factor error (measured = (1 + s) true)
A_BIAS = 1        #: (3) bias, MCI, m/s^2
A_QPSD = 4        #: white-noise PSD of the truth sensor, m^2/s^3
N_ACC = 5

#: integer outputs of :func:`filter_cycle` (int64[N_CYC])
C_KIND = 0        #: event kind of the step (``EVK_*``)
C_GST = 1         #: guidance status (``ST_*``)
C_STEPPED = 2     #: 1: engine, truth and prediction done (0: guidance failure, stopped)
C_RECORDED = 3    #: 1: a trajectory row was written at ``rec[krow]``
C_HIT = 4         #: 1: the phase-ending event was reached in the step
N_CYC = 5


@njit
def filter_cycle(phase, t, xf, y, est, gp, gs, cmd, scratch, tp, noise, applied, rec, krow, rec_now, tel,
                 off, fa, work, yn, acc, w, dv, dr, fa_on, work_on, qp, x_next, phi, Q, status_ok, iout, gt=None,
                 n_sub=1, sub_tmp=None):
    """One guidance cycle of the filter loop up to the filter's prediction, in one call.

    The same operations, in the same order, as the Python loop of
    :func:`lunarmc.navigation.descent.simulate_filtered` does with separate kernel calls:
    estimate ``est = (xf[:6], y[6])`` -> :func:`~lunarmc.core.descent.guidance_step` -> (stop
    here when the guidance
    failed and the run was still ok) -> :func:`~lunarmc.core.descent.engine_apply` ->
    trajectory row (when ``rec_now``) -> :func:`~lunarmc.core.descent.advance` of the truth ->
    accelerometer increments (:func:`thrust_increments` with scale, bias and white noise,
    as :func:`lunarmc.navigation.sensors.accelerometer_increments`) -> :func:`nav_predict`
    into ``x_next``, ``phi``, ``Q`` (the caller hands them to filterpy's ``predict``).

    Parameters
    ----------
    xf : float64[N_X]
        Filter state (its ``[:6]`` is the estimate the guidance sees).
    y, yn : float64[7]
        Truth state (updated in place to the step's end) and scratch.
    est : float64[7]
        Output: the estimate the guidance was given.
    noise : float
        Thrust noise draw of the cycle. ``w`` float64[>= 6]: the cycle's standard normal
        draws (``w[0:6]`` the accelerometer's).
    acc : float64[N_ACC]
        Accelerometer errors (``A_*``).
    status_ok : bool
        The run has not failed yet (a guidance failure then stops the cycle).
    iout : int64[N_CYC]
        Integer outputs (``C_*``).
    gt : GravityTable, optional
        Tabulated truth SH field for the truth step (:mod:`lunarmc.core.gravity_table`).
    n_sub, sub_tmp : int, float64[7], optional
        RK4 sub-steps of the truth per step (1: :func:`~lunarmc.core.descent.advance`; more:
        :func:`lunarmc.core.replay.advance_substeps` on the exact field, ``sub_tmp`` its
        scratch; the omission ranking's finer truth).

    Returns
    -------
    (dt, mdot, dtt, m0) : floats
        Commanded step, true mass flow, step taken (s) and the mass at the step start (kg).
    """
    for i in range(6):
        est[i] = xf[i]
    est[6] = y[6]
    dt, kind, gst = _kd.guidance_step(phase, t, est, gp, gs, cmd, scratch)
    iout[C_KIND] = kind
    iout[C_GST] = gst
    iout[C_STEPPED] = 0
    iout[C_RECORDED] = 0
    iout[C_HIT] = 0
    if gst != _kd.ST_OK and status_ok and gst == _kd.ST_GUIDANCE:
        return dt, 0.0, 0.0, y[6]
    if not (dt > 0.0):
        dt = 1e-3
    m0 = y[6]
    mdot = _kd.engine_apply(cmd, dt, gp, tp, gs, noise, applied)
    if rec_now:
        _kd._record(rec, krow, t, tel, y, applied, phase, mdot)
        iout[C_RECORDED] = 1
    for i in range(6):
        off[i] = est[i] - y[i]
    if sub_tmp is None:     # (pruned by numba when omitted: the Monte Carlo path)
        dtt, hit = _kd.advance(phase, kind, t, y, dt, applied, mdot, off, fa, work, gp, gs, yn, gt)
    elif n_sub == 1:
        dtt, hit = _kd.advance(phase, kind, t, y, dt, applied, mdot, off, fa, work, gp, gs, yn, gt)
    else:
        dtt, hit = _kr.advance_substeps(phase, kind, t, y, dt, applied, mdot, off, fa, work, gp, gs, yn, n_sub,
                                        sub_tmp)
    for i in range(7):
        y[i] = yn[i]
    iout[C_STEPPED] = 1
    iout[C_HIT] = 1 if hit else 0
    dvx, dvy, dvz, drx, dry, drz = thrust_increments(applied[0], applied[1], applied[2], mdot, m0, dtt)
    k = 1.0 + acc[A_SCALE]
    bx = acc[A_BIAS]
    by = acc[A_BIAS + 1]
    bz = acc[A_BIAS + 2]
    q = acc[A_QPSD]
    h = 0.5 * dtt * dtt
    sv = math.sqrt(q * dtt)
    sr = math.sqrt(q * math.pow(dtt, 3.0) / 12.0)
    dv[0] = k * dvx + bx * dtt + sv * w[0]
    dv[1] = k * dvy + by * dtt + sv * w[1]
    dv[2] = k * dvz + bz * dtt + sv * w[2]
    dr[0] = k * drx + bx * h + 0.5 * dtt * sv * w[0] + sr * w[3]
    dr[1] = k * dry + by * h + 0.5 * dtt * sv * w[1] + sr * w[4]
    dr[2] = k * drz + bz * h + 0.5 * dtt * sv * w[2] + sr * w[5]
    nav_predict(t, dtt, xf, dv, dr, m0, fa_on, work_on, qp, x_next, phi, Q)
    return dt, mdot, dtt, m0


# ========================================================================= prediction
@njit
def _rk4_grav(t, dt, x, ax_, ay_, az_, m, fa, work, out):
    """RK4 step of (r, v) under the force model plus a constant acceleration."""
    rx, ry, rz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    h2 = 0.5 * dt
    g1 = accel_mci(t, rx, ry, rz, vx, vy, vz, m, fa, work)
    a1x, a1y, a1z = g1[0] + ax_, g1[1] + ay_, g1[2] + az_
    x2, y2, z2, b2x, b2y, b2z = rk4_stage(rx, ry, rz, vx, vy, vz, vx, vy, vz, a1x, a1y, a1z, h2)
    g2 = accel_mci(t + h2, x2, y2, z2, b2x, b2y, b2z, m, fa, work)
    a2x, a2y, a2z = g2[0] + ax_, g2[1] + ay_, g2[2] + az_
    x3, y3, z3, b3x, b3y, b3z = rk4_stage(rx, ry, rz, vx, vy, vz, b2x, b2y, b2z, a2x, a2y, a2z,
                                          h2)
    g3 = accel_mci(t + h2, x3, y3, z3, b3x, b3y, b3z, m, fa, work)
    a3x, a3y, a3z = g3[0] + ax_, g3[1] + ay_, g3[2] + az_
    x4, y4, z4, b4x, b4y, b4z = rk4_stage(rx, ry, rz, vx, vy, vz, b3x, b3y, b3z, a3x, a3y, a3z,
                                          dt)
    g4 = accel_mci(t + dt, x4, y4, z4, b4x, b4y, b4z, m, fa, work)
    a4x, a4y, a4z = g4[0] + ax_, g4[1] + ay_, g4[2] + az_
    out[0], out[1], out[2], out[3], out[4], out[5] = rk4_combine(
        (rx, ry, rz, vx, vy, vz), (vx, vy, vz, a1x, a1y, a1z), (b2x, b2y, b2z, a2x, a2y, a2z),
        (b3x, b3y, b3z, a3x, a3y, a3z), (b4x, b4y, b4z, a4x, a4y, a4z), dt / 6.0)


@njit
def nav_predict(t, dt, x, dv, dr, mass_kg, fa, work, qp, x_out, phi, Q):
    """Propagate the filter state over one step and fill its transition matrix and noise.

    Parameters
    ----------
    t, dt : float
        Step start (TDB s) and length (s, >= 0).
    x : float64[N_X]
        State at ``t`` (see module docstring).
    dv, dr : float64[3]
        Measured non-gravitational velocity increment (m/s) and its time integral (m)
        over the step, MCI (bias included: the estimated bias is removed here).
    mass_kg : float
        Mass for the force model's SRP/drag terms (the onboard model normally has none:
        those are non-gravitational, so the accelerometer measures them).
    fa, work : ForceArrays and its scratch buffer
        The ONBOARD force model.
    qp : float64[N_QP]
        Process-noise PSDs (``Q_*``).
    x_out : float64[N_X]
        State at ``t + dt``.
    phi, Q : float64[N_X, N_X]
        Transition matrix and process-noise covariance of the step.
    """
    n = x.shape[0]
    for i in range(n):
        x_out[i] = x[i]
        for j in range(n):
            phi[i, j] = 1.0 if i == j else 0.0
            Q[i, j] = 0.0
    if not (dt > 0.0):
        return
    bx, by, bz = x[X_BA], x[X_BA + 1], x[X_BA + 2]
    dvx = dv[0] - bx * dt
    dvy = dv[1] - by * dt
    dvz = dv[2] - bz * dt
    h = 0.5 * dt * dt
    drx = dr[0] - bx * h
    dry = dr[1] - by * h
    drz = dr[2] - bz * h
    _rk4_grav(t, dt, x, dvx / dt, dvy / dt, dvz / dt, mass_kg, fa, work, x_out)
    x_out[0] += drx - 0.5 * dt * dvx
    x_out[1] += dry - 0.5 * dt * dvy
    x_out[2] += drz - 0.5 * dt * dvz
    # gravity gradient at the mid-step state
    mx = 0.5 * (x[0] + x_out[0])
    my = 0.5 * (x[1] + x_out[1])
    mz = 0.5 * (x[2] + x_out[2])
    g = accel_mci_grad(t + 0.5 * dt, mx, my, mz, 0.5 * (x[3] + x_out[3]),
                       0.5 * (x[4] + x_out[4]), 0.5 * (x[5] + x_out[5]), mass_kg, fa, work)
    G00, G01, G02, G11, G12, G22 = g[3], g[4], g[5], g[6], g[7], g[8]
    G = ((G00, G01, G02), (G01, G11, G12), (G02, G12, G22))
    d2 = 0.5 * dt * dt
    d3 = dt * dt * dt / 6.0
    for i in range(3):
        for j in range(3):
            gij = G[i][j]
            phi[X_R + i, X_R + j] += gij * d2
            phi[X_R + i, X_V + j] = (dt if i == j else 0.0) + gij * d3
            phi[X_V + i, X_R + j] = gij * dt
            phi[X_V + i, X_V + j] += gij * d2
            phi[X_V + i, X_BA + j] = -(dt if i == j else 0.0) - gij * d3
        phi[X_R + i, X_BA + i] = -d2
    # process noise: white acceleration (q_a) and random-walk bias (q_b), exact integrals
    qa = qp[Q_ACC]
    qb = qp[Q_BA]
    t2 = dt * dt
    t3 = t2 * dt
    t4 = t3 * dt
    t5 = t4 * dt
    for i in range(3):
        Q[X_R + i, X_R + i] = qa * t3 / 3.0 + qb * t5 / 20.0
        Q[X_R + i, X_V + i] = qa * t2 / 2.0 + qb * t4 / 8.0
        Q[X_V + i, X_R + i] = Q[X_R + i, X_V + i]
        Q[X_V + i, X_V + i] = qa * dt + qb * t3 / 3.0
        Q[X_R + i, X_BA + i] = -qb * t3 / 6.0
        Q[X_BA + i, X_R + i] = -qb * t3 / 6.0
        Q[X_V + i, X_BA + i] = -qb * t2 / 2.0
        Q[X_BA + i, X_V + i] = -qb * t2 / 2.0
        Q[X_BA + i, X_BA + i] = qb * dt
        Q[X_BVEL + i, X_BVEL + i] = qp[Q_BVEL] * dt
    Q[X_BALT, X_BALT] = qp[Q_BALT] * dt
    Q[X_BDEM, X_BDEM] = qp[Q_BALT] * dt
    # terrain mismatch: Gauss-Markov with correlation time L / v_h
    wx, wy, wz = qp[Q_W], qp[Q_W + 1], qp[Q_W + 2]
    rx, ry, rz = x_out[0], x_out[1], x_out[2]
    ux = x_out[3] - (wy * rz - wz * ry)
    uy = x_out[4] - (wz * rx - wx * rz)
    uz = x_out[5] - (wx * ry - wy * rx)
    rn = math.sqrt(rx * rx + ry * ry + rz * rz)
    vr = (ux * rx + uy * ry + uz * rz) / rn
    vh2 = ux * ux + uy * uy + uz * uz - vr * vr
    vh = math.sqrt(vh2) if vh2 > 0.0 else 0.0
    L = qp[Q_HT_LEN]
    f = math.exp(-dt * vh / L) if L > 0.0 else 0.0
    phi[X_HTER, X_HTER] = f
    x_out[X_HTER] = f * x[X_HTER]
    Q[X_HTER, X_HTER] = qp[Q_HT_VAR] * (1.0 - f * f)
    Q[X_SALT, X_SALT] = qp[Q_SALT] * dt


# =========================================================================== frames
@njit
def enu_to_mci(t, gp, M):
    """Fill ``M`` (3 x 3) with the site ENU -> MCI rotation at ``t`` (columns E, N, U in MCI)."""
    for c in range(3):
        b = G_E + 3 * c
        x, y, z = pa_to_mci_dir(t, gp, gp[b], gp[b + 1], gp[b + 2])
        M[0, c] = x
        M[1, c] = y
        M[2, c] = z


@njit
def _to_enu(t, gp, x, y, z, position):
    """MCI vector -> site ENU (a position relative to the site if ``position``)."""
    px, py, pz = mci_to_pa_pos(t, gp, x, y, z)
    if position:
        px -= gp[G_SITE]
        py -= gp[G_SITE + 1]
        pz -= gp[G_SITE + 2]
    e = px * gp[G_E] + py * gp[G_E + 1] + pz * gp[G_E + 2]
    n = px * gp[G_N] + py * gp[G_N + 1] + pz * gp[G_N + 2]
    u = px * gp[G_U] + py * gp[G_U + 1] + pz * gp[G_U + 2]
    return e, n, u


@njit
def site_enu(t, gp, x, y, z):
    """MCI position -> site ENU position (m) with the descent's linearised rotation."""
    return _to_enu(t, gp, x, y, z, True)


@njit
def _from_enu_dir(t, gp, e, n, u):
    px = e * gp[G_E] + n * gp[G_N] + u * gp[G_U]
    py = e * gp[G_E + 1] + n * gp[G_N + 1] + u * gp[G_U + 1]
    pz = e * gp[G_E + 2] + n * gp[G_N + 2] + u * gp[G_U + 2]
    return pa_to_mci_dir(t, gp, px, py, pz)


# ========================================================================== terrain
@njit
def bilinear_gradient(grid, x0, y0, dx, dy, x, y):
    """Gradient ``(dh/dx, dh/dy)`` of the bilinear interpolant (same cell convention as
    :func:`lunarmc.core.terrain.bilinear_height`); NaN outside the pixel-centre hull."""
    inside, ti, tj, h00, h01, h10, h11 = bilinear_cell(grid, x0, y0, dx, dy, x, y)
    if not inside:
        return np.nan, np.nan
    ddj = (1.0 - ti) * (h01 - h00) + ti * (h11 - h10)
    ddi = (1.0 - tj) * (h10 - h00) + tj * (h11 - h01)
    return ddj / dx, ddi / dy


@njit
def _dem_hit(grid, tpar, b, ox, oy, oz, ux, uy, uz, dem_offset):
    """Range on one DEM block (NaN if no hit on it) and the site-ENU gradient of the
    surface function ``F(p) = p_z + zdatum - offset - h(p_x, p_y) + (p_x^2 + p_y^2) / (2R)``
    at the hit (an un-normalised normal)."""
    if tpar[b + D_PRESENT] == 0.0:
        return np.nan, 0.0, 0.0, 0.0
    inv2r = tpar[TP_INV2R]
    x0 = tpar[b + D_X0]
    y0 = tpar[b + D_Y0]
    dx = tpar[b + D_DX]
    dy = tpar[b + D_DY]
    # terrain raised by dem_offset <=> origin lowered by it
    s = ray_dem_intersect(ox, oy, oz + tpar[TP_ZDATUM] - dem_offset, ux, uy, uz, grid, x0, y0,
                          dx, dy, tpar[b + D_LIP], tpar[b + D_MINSTEP], tpar[TP_MAXRANGE],
                          tpar[b + D_TOL], inv2r)
    if not math.isfinite(s):
        return np.nan, 0.0, 0.0, 0.0
    hx = ox + s * ux
    hy = oy + s * uy
    gx, gy = bilinear_gradient(grid, x0, y0, dx, dy, hx, hy)
    if not math.isfinite(gx + gy):
        return np.nan, 0.0, 0.0, 0.0
    # F(p) = p_z + zdatum - offset - h(p_x, p_y) + (p_x^2 + p_y^2) inv2r
    return s, -gx + 2.0 * hx * inv2r, -gy + 2.0 * hy * inv2r, 1.0


@njit
def terrain_range(t, rx, ry, rz, dx, dy, dz, gp, grid_f, grid_c, tpar, dem_offset):
    """Range along a unit ray (MCI origin ``r``, direction ``d``) to the terrain.

    Fine DEM first, then the coarse DEM (both raised by ``dem_offset`` m), then the sphere
    of radius ``tpar[TP_RSPHERE]`` about the Moon's centre.

    Returns
    -------
    (rho, gx, gy, gz, kind, ex, ny) : floats and int
        Range (m; NaN if no hit), the MCI gradient of the surface function at the hit
        (any length; ``d rho / d r = -g / (g . d)``), the hit kind (``HIT_*``) and the
        site-ENU east/north of the hit point (m).
    """
    oe, on, ou = _to_enu(t, gp, rx, ry, rz, True)
    ue, un, uu = _to_enu(t, gp, dx, dy, dz, False)
    s, fe, fn, fu = _dem_hit(grid_f, tpar, TP_FINE, oe, on, ou, ue, un, uu, dem_offset)
    kind = HIT_FINE
    if not math.isfinite(s):
        s, fe, fn, fu = _dem_hit(grid_c, tpar, TP_COARSE, oe, on, ou, ue, un, uu, dem_offset)
        kind = HIT_COARSE
    if math.isfinite(s):
        gx, gy, gz = _from_enu_dir(t, gp, fe, fn, fu)
        return s, gx, gy, gz, kind, oe + s * ue, on + s * un
    # sphere
    R = tpar[TP_RSPHERE]
    b = rx * dx + ry * dy + rz * dz
    c = rx * rx + ry * ry + rz * rz - R * R
    if c <= 0.0:
        return 0.0, rx, ry, rz, HIT_SPHERE, oe, on
    disc = b * b - c
    if disc < 0.0 or b >= 0.0:
        return np.nan, 0.0, 0.0, 0.0, HIT_NONE, 0.0, 0.0
    s = -b - math.sqrt(disc)
    px = rx + s * dx
    py = ry + s * dy
    pz = rz + s * dz
    return s, px, py, pz, HIT_SPHERE, oe + s * ue, on + s * un


@njit
def alt_predict(t, x, d, gp, grid_f, grid_c, tpar, dem_offset, slopes, H):
    """Predicted altimeter measurement of the filter state and its Jacobian row.

    ``h = rho(r; d) (1 + s) + b + [b_dem - h_ter on a DEM]`` with ``rho`` from
    :func:`terrain_range` to the onboard terrain; ``H`` (float64[N_X]) receives ``dh/dx``:
    ``(1 + s) d rho / d r`` on the position, 1 on the bias (1 on ``b_dem``, -1 on the
    terrain mismatch ``h_ter`` for a DEM hit), ``rho`` on the scale factor. With ``slopes`` true, ``d rho / d r`` uses the
    normal of the surface actually hit (DEM gradient: the exact derivative of ``h``);
    otherwise the normal of the smooth sphere through the hit point (radial), i.e. the
    terrain slope is not used as horizontal information (a filter whose horizontal
    uncertainty exceeds the scale of the relief must not linearise on it).

    Returns
    -------
    (h, rho, kind, east, north) : predicted measurement (m), range (m; NaN: no hit), hit
    kind and site-ENU east/north of the predicted hit point (m).
    """
    for i in range(H.shape[0]):
        H[i] = 0.0
    rho, gx, gy, gz, kind, he, hn = terrain_range(t, x[0], x[1], x[2], d[0], d[1], d[2], gp,
                                                  grid_f, grid_c, tpar, dem_offset)
    if not math.isfinite(rho):
        return np.nan, np.nan, kind, he, hn
    if not slopes:
        gx = x[0] + rho * d[0]
        gy = x[1] + rho * d[1]
        gz = x[2] + rho * d[2]
    gd = gx * d[0] + gy * d[1] + gz * d[2]
    k = 1.0 + x[X_SALT]
    if gd != 0.0:
        H[X_R] = -k * gx / gd
        H[X_R + 1] = -k * gy / gd
        H[X_R + 2] = -k * gz / gd
    H[X_BALT] = 1.0
    H[X_SALT] = rho
    h = rho * k + x[X_BALT]
    if kind == HIT_FINE or kind == HIT_COARSE:
        H[X_BDEM] = 1.0
        H[X_HTER] = -1.0
        h += x[X_BDEM] - x[X_HTER]
    return h, rho, kind, he, hn


@njit
def vel_predict(t, x, beams, gp, M, hout, H):
    """Predicted velocimeter beam velocities of the filter state and their Jacobian.

    Parameters
    ----------
    beams : float64[K, 3]
        Beam unit vectors (MCI), from the vehicle towards the surface.
    M : float64[3, 3]
        Site ENU -> MCI rotation at ``t`` (:func:`enu_to_mci`).
    hout : float64[K]
        ``d_i . (v - w x r) + d_i . (M b_vel)``, m/s.
    H : float64[K, N_X]
        Jacobian: ``-(d_i x w)`` on the position, ``d_i`` on the velocity, ``M^T d_i`` on
        the bias.
    """
    wx, wy, wz = gp[G_W], gp[G_W + 1], gp[G_W + 2]
    rx, ry, rz = x[0], x[1], x[2]
    ux = x[3] - (wy * rz - wz * ry)
    uy = x[4] - (wz * rx - wx * rz)
    uz = x[5] - (wx * ry - wy * rx)
    bx = M[0, 0] * x[X_BVEL] + M[0, 1] * x[X_BVEL + 1] + M[0, 2] * x[X_BVEL + 2]
    by = M[1, 0] * x[X_BVEL] + M[1, 1] * x[X_BVEL + 1] + M[1, 2] * x[X_BVEL + 2]
    bz = M[2, 0] * x[X_BVEL] + M[2, 1] * x[X_BVEL + 1] + M[2, 2] * x[X_BVEL + 2]
    for k in range(beams.shape[0]):
        dx, dy, dz = beams[k, 0], beams[k, 1], beams[k, 2]
        hout[k] = dx * (ux + bx) + dy * (uy + by) + dz * (uz + bz)
        for j in range(H.shape[1]):
            H[k, j] = 0.0
        # d x w
        H[k, X_R] = -(dy * wz - dz * wy)
        H[k, X_R + 1] = -(dz * wx - dx * wz)
        H[k, X_R + 2] = -(dx * wy - dy * wx)
        H[k, X_V] = dx
        H[k, X_V + 1] = dy
        H[k, X_V + 2] = dz
        for c in range(3):
            H[k, X_BVEL + c] = dx * M[0, c] + dy * M[1, c] + dz * M[2, c]


@njit
def beam_directions(t, x, gp, half_angle, az0, beams):
    """Velocimeter beams about the estimated nadir ``-r/|r|`` (MCI unit vectors).

    Beam ``k`` of ``K`` is tilted ``half_angle`` (rad) from the nadir at azimuth
    ``az0 + 2 pi k / K`` measured from the site east axis (projected normal to the nadir)
    towards north.
    """
    r = math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    nx, ny, nz = -x[0] / r, -x[1] / r, -x[2] / r
    ex, ey, ez = _from_enu_dir(t, gp, 1.0, 0.0, 0.0)
    p = ex * nx + ey * ny + ez * nz
    ex -= p * nx
    ey -= p * ny
    ez -= p * nz
    en = math.sqrt(ex * ex + ey * ey + ez * ez)
    ex /= en
    ey /= en
    ez /= en
    # second axis: completes (e, f, -n) right-handed with f ~ north
    fx = ny * ez - nz * ey
    fy = nz * ex - nx * ez
    fz = nx * ey - ny * ex
    fx, fy, fz = -fx, -fy, -fz
    c = math.cos(half_angle)
    s = math.sin(half_angle)
    K = beams.shape[0]
    for k in range(K):
        a = az0 + 2.0 * math.pi * k / K
        ca = math.cos(a)
        sa = math.sin(a)
        beams[k, 0] = c * nx + s * (ca * ex + sa * fx)
        beams[k, 1] = c * ny + s * (ca * ey + sa * fy)
        beams[k, 2] = c * nz + s * (ca * ez + sa * fz)


# ========================================================================= errors
N_ERR = 16
N_ERR_SCRATCH = 6 * 36 + 12


@njit
def nav_errors(t, gp, xe, y, P, out, sc):
    """Estimate-minus-truth in site ENU, its filter covariance, and the NEES.

    Position error ``E (r_e - r)``; velocity error of the surface-relative velocity,
    ``E ((v_e - v) - w x (r_e - r))`` (``E`` the MCI -> ENU rotation at ``t``); the
    covariance is transformed with the same linear map ``J``: ``P_enu = J P J^T``.

    Parameters
    ----------
    xe : float64[N_X]
        Filter state; ``y``: truth float64[>= 6] (MCI r, v).
    P : float64[N_X, N_X]
        Filter covariance.
    out : float64[N_ERR]
        ``[0:6]`` errors (e, n, u m; ve, vn, vu m/s), ``[6:12]`` 1-sigma, ``[12]`` cov
        e-n, ``[13]`` e-u, ``[14]`` n-u (m^2), ``[15]`` NEES of the 6 components (NaN if
        the covariance is not positive definite).
    sc : float64[N_ERR_SCRATCH]
        Scratch buffer.
    """
    J = sc[0:36]
    JP = sc[36:72]
    C = sc[72:108]
    L = sc[108:144]
    e = sc[216:222]
    z = sc[222:228]
    for i in range(36):
        J[i] = 0.0
    wx, wy, wz = gp[G_W], gp[G_W + 1], gp[G_W + 2]
    for a in range(3):
        b = G_E + 3 * a
        # row a of E (MCI -> ENU) = ENU axis a in MCI
        mx, my, mz = pa_to_mci_dir(t, gp, gp[b], gp[b + 1], gp[b + 2])
        J[a * 6 + 0] = mx
        J[a * 6 + 1] = my
        J[a * 6 + 2] = mz
        J[(3 + a) * 6 + 3] = mx
        J[(3 + a) * 6 + 4] = my
        J[(3 + a) * 6 + 5] = mz
        # -(E [w x])_a = -(m^T [w x]) = -(w x m)^T... m . (w x d) = d . (m x w)
        J[(3 + a) * 6 + 0] = -(my * wz - mz * wy)
        J[(3 + a) * 6 + 1] = -(mz * wx - mx * wz)
        J[(3 + a) * 6 + 2] = -(mx * wy - my * wx)
    for a in range(6):
        s = 0.0
        for j in range(6):
            s += J[a * 6 + j] * (xe[j] - y[j])
        e[a] = s
    for a in range(6):
        for j in range(6):
            s = 0.0
            for l in range(6):
                s += J[a * 6 + l] * P[l, j]
            JP[a * 6 + j] = s
    for a in range(6):
        for b in range(a, 6):
            s = 0.0
            for l in range(6):
                s += JP[a * 6 + l] * J[b * 6 + l]
            C[a * 6 + b] = s
            C[b * 6 + a] = s
    for i in range(6):
        out[i] = e[i]
        out[6 + i] = math.sqrt(max(C[i * 6 + i], 0.0))
    out[12] = C[1]
    out[13] = C[2]
    out[14] = C[8]
    # NEES = e^T C^-1 e by Cholesky
    ok = True
    for i in range(36):
        L[i] = 0.0
    for i in range(6):
        for j in range(i + 1):
            s = C[i * 6 + j]
            for k in range(j):
                s -= L[i * 6 + k] * L[j * 6 + k]
            if i == j:
                if not s > 0.0:
                    ok = False
                    s = 1e-300
                L[i * 6 + i] = math.sqrt(s)
            else:
                L[i * 6 + j] = s / L[j * 6 + j]
    q = 0.0
    for i in range(6):
        s = e[i]
        for k in range(i):
            s -= L[i * 6 + k] * z[k]
        z[i] = s / L[i * 6 + i]
        q += z[i] * z[i]
    out[15] = q if ok else np.nan


@njit
def _height_above_dem(grid, tpar, b, e, n, u, dem_offset):
    """``(found, dz)``: height ``dz`` (m) of the site-ENU point ``(e, n, u)`` above DEM block
    ``b`` (raised by ``dem_offset``, curved frame); ``found`` is False when the block is
    absent or has no finite height there."""
    if tpar[b + D_PRESENT] == 0.0:
        return False, 0.0
    h = bilinear_height(grid, tpar[b + D_X0], tpar[b + D_Y0], tpar[b + D_DX], tpar[b + D_DY],
                        e, n)
    if not math.isfinite(h):
        return False, 0.0
    return True, u - (h + dem_offset - tpar[TP_ZDATUM] - (e * e + n * n) * tpar[TP_INV2R])


@njit
def ground_height(t, rx, ry, rz, gp, grid_f, grid_c, tpar, dem_offset):
    """Height (m) of a point above the terrain below it: the DEM (fine, else coarse, raised
    by ``dem_offset``) at the point's site-ENU east/north, in the curved ENU frame of the
    ray caster; outside the DEMs, its radius minus the sphere radius ``tpar[TP_RSPHERE]``."""
    e, n, u = _to_enu(t, gp, rx, ry, rz, True)
    found, dz = _height_above_dem(grid_f, tpar, TP_FINE, e, n, u, dem_offset)
    if found:
        return dz
    found, dz = _height_above_dem(grid_c, tpar, TP_COARSE, e, n, u, dem_offset)
    if found:
        return dz
    return math.sqrt(rx * rx + ry * ry + rz * rz) - tpar[TP_RSPHERE]

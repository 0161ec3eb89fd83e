"""numba integrators specialised for the composed force model :func:`accel_mci`.

* Fixed-step classical RK4 for the 6-state (r, v) and for the 7-state with thrust
  (r, v, m), plus a parallel batch propagator.
* Adaptive DOP853 (Hairer's Dormand-Prince 8(5,3) with its 7th-order dense output)
  with output sampling at caller times and event location by Brent root finding
  on the dense output.
* Variational equations for the 6x6 state transition matrix (42-dim system) for
  both methods, with the gradient from :func:`accel_mci_grad`.

The force model is not passed as a function: every kernel calls
:func:`lunarmc.core.forces.accel_mci` directly, which keeps the kernels cacheable
and lets numba inline the model. Helpers that take the force arrays but never
allocate are compiled with :data:`lunarmc.core._jit.njit_nonrt` (no reference
counting). Times are TDB seconds past J2000; states are MCI, m and m/s; masses kg.

Status codes returned by the adaptive integrators: ``ST_OK`` (reached ``t_end``),
``ST_EVENT`` (stopped at an event), ``ST_MAX_STEPS``, ``ST_STEP_TOO_SMALL``
(the step fell below 10 ulp of ``t``, e.g. after non-finite states).

Event kinds (``ev_kind``, with ``ev_params`` float64[:]):

* ``EV_RADIUS`` (1): ``g = |r| - ev_params[0]`` (radius threshold, m; the caller
  adds the altitude to the reference sphere); ``ev_params[1]`` direction: +1 rising,
  -1 falling, 0 either.
* ``EV_ARGLAT`` (2): argument of latitude ``u`` reaching ``ev_params[0]`` (rad),
  ``g = sin(u - u0)`` rising with ``cos(u - u0) > 0`` (``u`` always increases along
  the orbit, so only rising roots exist; ``ev_params[1]`` is unused). ``u`` is
  measured in the frame ``R r_mci`` with ``R = ev_params[2:11]`` (row-major) when
  ``ev_params.shape[0] >= 11``, else in MCI.
* ``EV_TIME`` (3): ``g = t - ev_params[0]``.

Event times are located in the step fraction to ``1e-9 s / |h|``; the returned
time ``t + theta h`` is then limited by the double spacing of ``t`` (1.2e-7 s at
t ~ 7e8 s); the state is the dense output at that fraction.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from lunarmc.core._jit import njit, njit_nonrt, pnjit
from lunarmc.core.forces import F_WORK_SIZE, accel_mci, accel_mci_grad, deriv_mass_thrust

ST_OK = 0
ST_EVENT = 1
ST_MAX_STEPS = -1
ST_STEP_TOO_SMALL = -2

EV_NONE = 0
EV_RADIUS = 1
EV_ARGLAT = 2
EV_TIME = 3

MODE_STATE = 0
MODE_STM = 1

#: Root-finding tolerance of event times, s.
EVENT_TOL_S = 1e-9

# --- DOP853 coefficients (Hairer's dop853.f, as tabulated in scipy's dop853_coefficients)
_NS = 12
_NSE = 16
_IP = 7
_C = np.array([0.0,
              0.526001519587677318785587544488e-01,
              0.789002279381515978178381316732e-01,
              0.118350341907227396726757197510,
              0.281649658092772603273242802490,
              0.333333333333333333333333333333,
              0.25,
              0.307692307692307692307692307692,
              0.651282051282051282051282051282,
              0.6,
              0.857142857142857142857142857142,
              1.0,
              1.0,
              0.1,
              0.2,
              0.777777777777777777777777777778])
_A = np.zeros((_NSE, _NSE))
_A[1, 0] = 5.26001519587677318785587544488e-2
_A[2, 0] = 1.97250569845378994544595329183e-2
_A[2, 1] = 5.91751709536136983633785987549e-2
_A[3, 0] = 2.95875854768068491816892993775e-2
_A[3, 2] = 8.87627564304205475450678981324e-2
_A[4, 0] = 2.41365134159266685502369798665e-1
_A[4, 2] = -8.84549479328286085344864962717e-1
_A[4, 3] = 9.24834003261792003115737966543e-1
_A[5, 0] = 3.7037037037037037037037037037e-2
_A[5, 3] = 1.70828608729473871279604482173e-1
_A[5, 4] = 1.25467687566822425016691814123e-1
_A[6, 0] = 3.7109375e-2
_A[6, 3] = 1.70252211019544039314978060272e-1
_A[6, 4] = 6.02165389804559606850219397283e-2
_A[6, 5] = -1.7578125e-2
_A[7, 0] = 3.70920001185047927108779319836e-2
_A[7, 3] = 1.70383925712239993810214054705e-1
_A[7, 4] = 1.07262030446373284651809199168e-1
_A[7, 5] = -1.53194377486244017527936158236e-2
_A[7, 6] = 8.27378916381402288758473766002e-3
_A[8, 0] = 6.24110958716075717114429577812e-1
_A[8, 3] = -3.36089262944694129406857109825
_A[8, 4] = -8.68219346841726006818189891453e-1
_A[8, 5] = 2.75920996994467083049415600797e1
_A[8, 6] = 2.01540675504778934086186788979e1
_A[8, 7] = -4.34898841810699588477366255144e1
_A[9, 0] = 4.77662536438264365890433908527e-1
_A[9, 3] = -2.48811461997166764192642586468
_A[9, 4] = -5.90290826836842996371446475743e-1
_A[9, 5] = 2.12300514481811942347288949897e1
_A[9, 6] = 1.52792336328824235832596922938e1
_A[9, 7] = -3.32882109689848629194453265587e1
_A[9, 8] = -2.03312017085086261358222928593e-2
_A[10, 0] = -9.3714243008598732571704021658e-1
_A[10, 3] = 5.18637242884406370830023853209
_A[10, 4] = 1.09143734899672957818500254654
_A[10, 5] = -8.14978701074692612513997267357
_A[10, 6] = -1.85200656599969598641566180701e1
_A[10, 7] = 2.27394870993505042818970056734e1
_A[10, 8] = 2.49360555267965238987089396762
_A[10, 9] = -3.0467644718982195003823669022
_A[11, 0] = 2.27331014751653820792359768449
_A[11, 3] = -1.05344954667372501984066689879e1
_A[11, 4] = -2.00087205822486249909675718444
_A[11, 5] = -1.79589318631187989172765950534e1
_A[11, 6] = 2.79488845294199600508499808837e1
_A[11, 7] = -2.85899827713502369474065508674
_A[11, 8] = -8.87285693353062954433549289258
_A[11, 9] = 1.23605671757943030647266201528e1
_A[11, 10] = 6.43392746015763530355970484046e-1
_A[12, 0] = 5.42937341165687622380535766363e-2
_A[12, 5] = 4.45031289275240888144113950566
_A[12, 6] = 1.89151789931450038304281599044
_A[12, 7] = -5.8012039600105847814672114227
_A[12, 8] = 3.1116436695781989440891606237e-1
_A[12, 9] = -1.52160949662516078556178806805e-1
_A[12, 10] = 2.01365400804030348374776537501e-1
_A[12, 11] = 4.47106157277725905176885569043e-2
_A[13, 0] = 5.61675022830479523392909219681e-2
_A[13, 6] = 2.53500210216624811088794765333e-1
_A[13, 7] = -2.46239037470802489917441475441e-1
_A[13, 8] = -1.24191423263816360469010140626e-1
_A[13, 9] = 1.5329179827876569731206322685e-1
_A[13, 10] = 8.20105229563468988491666602057e-3
_A[13, 11] = 7.56789766054569976138603589584e-3
_A[13, 12] = -8.298e-3
_A[14, 0] = 3.18346481635021405060768473261e-2
_A[14, 5] = 2.83009096723667755288322961402e-2
_A[14, 6] = 5.35419883074385676223797384372e-2
_A[14, 7] = -5.49237485713909884646569340306e-2
_A[14, 10] = -1.08347328697249322858509316994e-4
_A[14, 11] = 3.82571090835658412954920192323e-4
_A[14, 12] = -3.40465008687404560802977114492e-4
_A[14, 13] = 1.41312443674632500278074618366e-1
_A[15, 0] = -4.28896301583791923408573538692e-1
_A[15, 5] = -4.69762141536116384314449447206
_A[15, 6] = 7.68342119606259904184240953878
_A[15, 7] = 4.06898981839711007970213554331
_A[15, 8] = 3.56727187455281109270669543021e-1
_A[15, 12] = -1.39902416515901462129418009734e-3
_A[15, 13] = 2.9475147891527723389556272149
_A[15, 14] = -9.15095847217987001081870187138
_B = _A[_NS, :_NS].copy()
_E3 = np.zeros(_NS + 1)
_E3[:-1] = _B
_E3[0] -= 0.244094488188976377952755905512
_E3[8] -= 0.733846688281611857341361741547
_E3[11] -= 0.220588235294117647058823529412e-1
_E5 = np.zeros(_NS + 1)
_E5[0] = 0.1312004499419488073250102996e-1
_E5[5] = -0.1225156446376204440720569753e+1
_E5[6] = -0.4957589496572501915214079952
_E5[7] = 0.1664377182454986536961530415e+1
_E5[8] = -0.3503288487499736816886487290
_E5[9] = 0.3341791187130174790297318841
_E5[10] = 0.8192320648511571246570742613e-1
_E5[11] = -0.2235530786388629525884427845e-1
# First 3 coefficients are computed separately.
_D = np.zeros((_IP - 3, _NSE))
_D[0, 0] = -0.84289382761090128651353491142e+1
_D[0, 5] = 0.56671495351937776962531783590
_D[0, 6] = -0.30689499459498916912797304727e+1
_D[0, 7] = 0.23846676565120698287728149680e+1
_D[0, 8] = 0.21170345824450282767155149946e+1
_D[0, 9] = -0.87139158377797299206789907490
_D[0, 10] = 0.22404374302607882758541771650e+1
_D[0, 11] = 0.63157877876946881815570249290
_D[0, 12] = -0.88990336451333310820698117400e-1
_D[0, 13] = 0.18148505520854727256656404962e+2
_D[0, 14] = -0.91946323924783554000451984436e+1
_D[0, 15] = -0.44360363875948939664310572000e+1
_D[1, 0] = 0.10427508642579134603413151009e+2
_D[1, 5] = 0.24228349177525818288430175319e+3
_D[1, 6] = 0.16520045171727028198505394887e+3
_D[1, 7] = -0.37454675472269020279518312152e+3
_D[1, 8] = -0.22113666853125306036270938578e+2
_D[1, 9] = 0.77334326684722638389603898808e+1
_D[1, 10] = -0.30674084731089398182061213626e+2
_D[1, 11] = -0.93321305264302278729567221706e+1
_D[1, 12] = 0.15697238121770843886131091075e+2
_D[1, 13] = -0.31139403219565177677282850411e+2
_D[1, 14] = -0.93529243588444783865713862664e+1
_D[1, 15] = 0.35816841486394083752465898540e+2
_D[2, 0] = 0.19985053242002433820987653617e+2
_D[2, 5] = -0.38703730874935176555105901742e+3
_D[2, 6] = -0.18917813819516756882830838328e+3
_D[2, 7] = 0.52780815920542364900561016686e+3
_D[2, 8] = -0.11573902539959630126141871134e+2
_D[2, 9] = 0.68812326946963000169666922661e+1
_D[2, 10] = -0.10006050966910838403183860980e+1
_D[2, 11] = 0.77771377980534432092869265740
_D[2, 12] = -0.27782057523535084065932004339e+1
_D[2, 13] = -0.60196695231264120758267380846e+2
_D[2, 14] = 0.84320405506677161018159903784e+2
_D[2, 15] = 0.11992291136182789328035130030e+2
_D[3, 0] = -0.25693933462703749003312586129e+2
_D[3, 5] = -0.15418974869023643374053993627e+3
_D[3, 6] = -0.23152937917604549567536039109e+3
_D[3, 7] = 0.35763911791061412378285349910e+3
_D[3, 8] = 0.93405324183624310003907691704e+2
_D[3, 9] = -0.37458323136451633156875139351e+2
_D[3, 10] = 0.10409964950896230045147246184e+3
_D[3, 11] = 0.29840293426660503123344363579e+2
_D[3, 12] = -0.43533456590011143754432175058e+2
_D[3, 13] = 0.96324553959188282948394950600e+2
_D[3, 14] = -0.39177261675615439165231486172e+2
_D[3, 15] = -0.14972683625798562581422125276e+3

_SAFETY = 0.9
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0
_ERR_EXP = -1.0 / 8.0


# ---------------------------------------------------------------------------
# RK4, 6-state and 7-state
# ---------------------------------------------------------------------------


@njit_nonrt
def rk4_stage(x, y, z, vx, vy, vz, px, py, pz, ax, ay, az, c):
    """RK4 stage point ``(r + c p, v + c a)`` from the step start ``(r, v)`` along the
    slope ``(p, a)`` (``c`` = h/2 or h)."""
    return x + c * px, y + c * py, z + c * pz, vx + c * ax, vy + c * ay, vz + c * az


@njit_nonrt
def rk4_sum(y, k1, k2, k3, k4, h6):
    """RK4 update of one component, ``y + h6 (k1 + 2 (k2 + k3) + k4)`` with ``h6 = h/6``."""
    return y + h6 * (k1 + 2.0 * (k2 + k3) + k4)


@njit_nonrt
def rk4_combine(s, k1, k2, k3, k4, h6):
    """RK4 update ``s + h6 (k1 + 2 (k2 + k3) + k4)`` of a 6-state ``s = (r, v)`` from the
    stage slopes ``k_i = (dr/dt, dv/dt)`` (6-tuples); ``h6 = h/6``. Returns a 6-tuple."""
    return (rk4_sum(s[0], k1[0], k2[0], k3[0], k4[0], h6),
            rk4_sum(s[1], k1[1], k2[1], k3[1], k4[1], h6),
            rk4_sum(s[2], k1[2], k2[2], k3[2], k4[2], h6),
            rk4_sum(s[3], k1[3], k2[3], k3[3], k4[3], h6),
            rk4_sum(s[4], k1[4], k2[4], k3[4], k4[4], h6),
            rk4_sum(s[5], k1[5], k2[5], k3[5], k4[5], h6))


@njit_nonrt
def rk4_step(t, x, y, z, vx, vy, vz, h, mass_kg, fa, work):
    """One classical RK4 step of the 6-state; returns the new (x, y, z, vx, vy, vz)."""
    h2 = 0.5 * h
    a1x, a1y, a1z = accel_mci(t, x, y, z, vx, vy, vz, mass_kg, fa, work)
    x2, y2, z2, u2, v2, w2 = rk4_stage(x, y, z, vx, vy, vz, vx, vy, vz, a1x, a1y, a1z, h2)
    a2x, a2y, a2z = accel_mci(t + h2, x2, y2, z2, u2, v2, w2, mass_kg, fa, work)
    x3, y3, z3, u3, v3, w3 = rk4_stage(x, y, z, vx, vy, vz, u2, v2, w2, a2x, a2y, a2z, h2)
    a3x, a3y, a3z = accel_mci(t + h2, x3, y3, z3, u3, v3, w3, mass_kg, fa, work)
    x4, y4, z4, u4, v4, w4 = rk4_stage(x, y, z, vx, vy, vz, u3, v3, w3, a3x, a3y, a3z, h)
    a4x, a4y, a4z = accel_mci(t + h, x4, y4, z4, u4, v4, w4, mass_kg, fa, work)
    return rk4_combine((x, y, z, vx, vy, vz), (vx, vy, vz, a1x, a1y, a1z),
                       (u2, v2, w2, a2x, a2y, a2z), (u3, v3, w3, a3x, a3y, a3z),
                       (u4, v4, w4, a4x, a4y, a4z), h / 6.0)


@njit_nonrt
def _put_state(a, i, c0, x, y, z, vx, vy, vz):
    """Write a 6-state into ``a[i, c0:c0 + 6]``."""
    a[i, c0] = x
    a[i, c0 + 1] = y
    a[i, c0 + 2] = z
    a[i, c0 + 3] = vx
    a[i, c0 + 4] = vy
    a[i, c0 + 5] = vz


@njit
def rk4_propagate(t0_tdb_s, y0, dt_s, n_steps, mass_kg, fa, work, out, out_every):
    """Fixed-step RK4 propagation of the 6-state (MCI).

    Parameters
    ----------
    t0_tdb_s : float
        Initial time, TDB s past J2000. Step ``i`` starts at ``t0 + i dt`` (no
        accumulation of the time).
    y0 : float64[6]
        Initial state (r m, v m/s), MCI.
    dt_s : float
        Step, s (negative to propagate backwards).
    n_steps : int
        Number of steps.
    mass_kg : float
        Mass for SRP/drag, kg.
    fa, work
        Force arrays and SH scratch buffer.
    out : float64[n_out, 7]
        Rows ``(t, x, y, z, vx, vy, vz)`` written at steps ``0, k, 2k, ...``
        (``k = out_every``) while rows remain; may have 0 rows.
    out_every : int
        Output decimation ``k`` (>= 1).

    Returns
    -------
    float64[6]
        Final state.
    """
    x, y, z, vx, vy, vz = y0[0], y0[1], y0[2], y0[3], y0[4], y0[5]
    n_out = out.shape[0]
    if n_out > 0:
        out[0, 0] = t0_tdb_s
        _put_state(out, 0, 1, x, y, z, vx, vy, vz)
    for i in range(n_steps):
        t = t0_tdb_s + i * dt_s
        x, y, z, vx, vy, vz = rk4_step(t, x, y, z, vx, vy, vz, dt_s, mass_kg, fa, work)
        if (i + 1) % out_every == 0:
            j = (i + 1) // out_every
            if j < n_out:
                out[j, 0] = t0_tdb_s + (i + 1) * dt_s
                _put_state(out, j, 1, x, y, z, vx, vy, vz)
    return np.array((x, y, z, vx, vy, vz))


@njit_nonrt
def rk4_step_thrust(t_tdb_s, y7, dt_s, thrust_mci_n, ve_mps, fa, work, y_out):
    """One RK4 step of the 7-state (r, v, m) with thrust held constant over the step.

    ``dv/dt = accel_mci + T/m``, ``dm/dt = -|T|/ve``.

    Parameters
    ----------
    t_tdb_s : float
        Step start, TDB s.
    y7 : float64[7]
        State (r m, v m/s MCI, mass kg).
    dt_s : float
        Step, s.
    thrust_mci_n : tuple of 3 floats
        Thrust vector in MCI, N.
    ve_mps : float
        Effective exhaust velocity, m/s.
    fa, work
        Force arrays and scratch buffer.
    y_out : float64[7]
        Receives the new state (may be the same array as ``y7``).
    """
    tx, ty, tz = thrust_mci_n
    x, y, z, vx, vy, vz, m = y7[0], y7[1], y7[2], y7[3], y7[4], y7[5], y7[6]
    h = dt_s
    h2 = 0.5 * h
    a1x, a1y, a1z, m1 = deriv_mass_thrust(t_tdb_s, x, y, z, vx, vy, vz, m, tx, ty, tz,
                                          ve_mps, fa, work)
    x2, y2, z2, u2, v2, w2 = rk4_stage(x, y, z, vx, vy, vz, vx, vy, vz, a1x, a1y, a1z, h2)
    mm2 = m + h2 * m1
    a2x, a2y, a2z, m2 = deriv_mass_thrust(t_tdb_s + h2, x2, y2, z2, u2, v2, w2, mm2, tx, ty,
                                          tz, ve_mps, fa, work)
    x3, y3, z3, u3, v3, w3 = rk4_stage(x, y, z, vx, vy, vz, u2, v2, w2, a2x, a2y, a2z, h2)
    mm3 = m + h2 * m2
    a3x, a3y, a3z, m3 = deriv_mass_thrust(t_tdb_s + h2, x3, y3, z3, u3, v3, w3, mm3, tx, ty,
                                          tz, ve_mps, fa, work)
    x4, y4, z4, u4, v4, w4 = rk4_stage(x, y, z, vx, vy, vz, u3, v3, w3, a3x, a3y, a3z, h)
    mm4 = m + h * m3
    a4x, a4y, a4z, m4 = deriv_mass_thrust(t_tdb_s + h, x4, y4, z4, u4, v4, w4, mm4, tx, ty,
                                          tz, ve_mps, fa, work)
    h6 = h / 6.0
    y_out[0], y_out[1], y_out[2], y_out[3], y_out[4], y_out[5] = rk4_combine(
        (x, y, z, vx, vy, vz), (vx, vy, vz, a1x, a1y, a1z), (u2, v2, w2, a2x, a2y, a2z),
        (u3, v3, w3, a3x, a3y, a3z), (u4, v4, w4, a4x, a4y, a4z), h6)
    y_out[6] = rk4_sum(m, m1, m2, m3, m4, h6)


@pnjit
def rk4_propagate_batch(t0_tdb_s, Y0, dt_s, n_steps, masses_kg, fa, out_final):
    """RK4 propagation of ``N`` independent 6-states in parallel (``numba.prange``).

    Same arithmetic as :func:`rk4_propagate`, so each row equals the serial result
    bit for bit. Each trajectory allocates its own SH work buffer once.

    Parameters
    ----------
    t0_tdb_s : float
        Common initial time, TDB s.
    Y0 : float64[N, 6]
        Initial states, MCI.
    dt_s : float
        Step, s.
    n_steps : int
        Number of steps.
    masses_kg : float64[N]
        Masses, kg.
    fa : ForceArrays
        Force model.
    out_final : float64[N, 6]
        Receives the final states.
    """
    n = Y0.shape[0]
    nw = fa.flags[F_WORK_SIZE]
    for i in numba.prange(n):
        work = np.empty(nw)
        x, y, z, vx, vy, vz = Y0[i, 0], Y0[i, 1], Y0[i, 2], Y0[i, 3], Y0[i, 4], Y0[i, 5]
        m = masses_kg[i]
        for k in range(n_steps):
            t = t0_tdb_s + k * dt_s
            x, y, z, vx, vy, vz = rk4_step(t, x, y, z, vx, vy, vz, dt_s, m, fa, work)
        _put_state(out_final, i, 0, x, y, z, vx, vy, vz)


# ---------------------------------------------------------------------------
# Array right-hand side (state or state + STM)
# ---------------------------------------------------------------------------


@njit_nonrt
def _rhs(mode, t, y, mass_kg, fa, work, dy):
    """dy/dt of the 6-state (mode 0) or of the 42-state with the STM (mode 1, Phi row-major)."""
    if mode == MODE_STATE:
        ax, ay, az = accel_mci(t, y[0], y[1], y[2], y[3], y[4], y[5], mass_kg, fa, work)
    else:
        ax, ay, az, gxx, gxy, gxz, gyy, gyz, gzz = accel_mci_grad(
            t, y[0], y[1], y[2], y[3], y[4], y[5], mass_kg, fa, work)
        # dPhi/dt = [[0, I], [G, 0]] Phi
        for j in range(6):
            p0 = y[6 + j]
            p1 = y[12 + j]
            p2 = y[18 + j]
            dy[6 + j] = y[24 + j]
            dy[12 + j] = y[30 + j]
            dy[18 + j] = y[36 + j]
            dy[24 + j] = gxx * p0 + gxy * p1 + gxz * p2
            dy[30 + j] = gxy * p0 + gyy * p1 + gyz * p2
            dy[36 + j] = gxz * p0 + gyz * p1 + gzz * p2
    dy[0] = y[3]
    dy[1] = y[4]
    dy[2] = y[5]
    dy[3] = ax
    dy[4] = ay
    dy[5] = az


@njit_nonrt
def _rk4_point(n, y, c, k, out):
    """``out[:n] = y[:n] + c k[:n]``: an RK4 stage point of an array state."""
    for i in range(n):
        out[i] = y[i] + c * k[i]


@njit
def _stm_initial(y0):
    """42-state ``[y0[:6], Phi = I]`` (Phi row-major) that starts an STM propagation."""
    y = np.zeros(42)
    y[:6] = y0[:6]
    for i in range(6):
        y[6 + 7 * i] = 1.0
    return y


@njit
def _stm_split(y):
    """``(state, Phi)`` copies from a 42-state: float64[6], float64[6, 6]."""
    return y[:6].copy(), y[6:].copy().reshape((6, 6))


@njit
def rk4_propagate_stm(t0_tdb_s, y0, dt_s, n_steps, mass_kg, fa, work):
    """Fixed-step RK4 of the state and the 6x6 STM (variational equations).

    Parameters as :func:`rk4_propagate` (no output array).

    Returns
    -------
    (y, Phi) : float64[6], float64[6, 6]
        Final state and ``Phi = d y(t) / d y0``.
    """
    n = 42
    y = _stm_initial(y0)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    yt = np.empty(n)
    h = dt_s
    h2 = 0.5 * h
    h6 = h / 6.0
    for s in range(n_steps):
        t = t0_tdb_s + s * dt_s
        _rhs(MODE_STM, t, y, mass_kg, fa, work, k1)
        _rk4_point(n, y, h2, k1, yt)
        _rhs(MODE_STM, t + h2, yt, mass_kg, fa, work, k2)
        _rk4_point(n, y, h2, k2, yt)
        _rhs(MODE_STM, t + h2, yt, mass_kg, fa, work, k3)
        _rk4_point(n, y, h, k3, yt)
        _rhs(MODE_STM, t + h, yt, mass_kg, fa, work, k4)
        for i in range(n):
            y[i] = rk4_sum(y[i], k1[i], k2[i], k3[i], k4[i], h6)
    return _stm_split(y)


# ---------------------------------------------------------------------------
# DOP853
# ---------------------------------------------------------------------------


@njit_nonrt
def _event_g(kind, t, y, p):
    """Event function value (see the module docstring)."""
    if kind == EV_RADIUS:
        return math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) - p[0]
    if kind == EV_ARGLAT:
        u = _arglat(y, p)
        return math.sin(u - p[0])
    if kind == EV_TIME:
        return t - p[0]
    return 1.0


@njit_nonrt
def _arglat(y, p):
    """Argument of latitude of the state, rad, in the frame ``R r`` (R from p[2:11])."""
    if p.shape[0] >= 11:
        x = p[2] * y[0] + p[3] * y[1] + p[4] * y[2]
        yy = p[5] * y[0] + p[6] * y[1] + p[7] * y[2]
        z = p[8] * y[0] + p[9] * y[1] + p[10] * y[2]
        vx = p[2] * y[3] + p[3] * y[4] + p[4] * y[5]
        vy = p[5] * y[3] + p[6] * y[4] + p[7] * y[5]
        vz = p[8] * y[3] + p[9] * y[4] + p[10] * y[5]
    else:
        x, yy, z, vx, vy, vz = y[0], y[1], y[2], y[3], y[4], y[5]
    hx = yy * vz - z * vy
    hy = z * vx - x * vz
    hz = x * vy - yy * vx
    h = math.sqrt(hx * hx + hy * hy + hz * hz)
    # u = atan2(z |h|, hx y - hy x): angle from the ascending node n = z_hat x h.
    return math.atan2(z * h, hx * yy - hy * x)


@njit_nonrt
def _event_crossed(kind, g_old, g_new, t_new, y_new, p):
    """True when the event's root lies in the step (sign change in the wanted sense)."""
    if kind == EV_RADIUS:
        d = p[1] if p.shape[0] > 1 else 0.0
        if d > 0.0:
            return g_old < 0.0 and g_new >= 0.0
        if d < 0.0:
            return g_old > 0.0 and g_new <= 0.0
        return (g_old < 0.0 and g_new >= 0.0) or (g_old > 0.0 and g_new <= 0.0)
    if kind == EV_ARGLAT:
        if g_old < 0.0 and g_new >= 0.0:
            return math.cos(_arglat(y_new, p) - p[0]) > 0.0
        return False
    if kind == EV_TIME:
        return g_old < 0.0 and g_new >= 0.0 or g_old > 0.0 and g_new <= 0.0
    return False


@njit_nonrt
def _dense_eval(F, y_old, x, n, y_out):
    """Evaluate the DOP853 dense output at step fraction ``x`` for the first ``n`` components."""
    x1 = 1.0 - x
    for i in range(n):
        s = F[6, i]
        s = F[5, i] + x * s
        s = F[4, i] + x1 * s
        s = F[3, i] + x * s
        s = F[2, i] + x1 * s
        s = F[1, i] + x * s
        s = F[0, i] + x1 * s
        y_out[i] = y_old[i] + x * s


@njit_nonrt
def _dop_stage(mode, s, t, h, y, K, ytmp, n, mass_kg, fa, work):
    """DOP853 stage ``s``: ``K[s] = f(t + c_s h, y + h sum_j a_sj K[j])`` (ytmp: scratch)."""
    for i in range(n):
        acc = 0.0
        for j in range(s):
            a = _A[s, j]
            if a != 0.0:
                acc += a * K[j, i]
        ytmp[i] = y[i] + h * acc
    _rhs(mode, t + _C[s] * h, ytmp, mass_kg, fa, work, K[s])


@njit_nonrt
def _dense_prepare(mode, t, h, y_old, y_new, f_old, f_new, K, F, ytmp, n, mass_kg, fa, work):
    """Three extra stages and the interpolation polynomial of the step [t, t + h]."""
    for s in range(_NS + 1, _NSE):
        _dop_stage(mode, s, t, h, y_old, K, ytmp, n, mass_kg, fa, work)
    for i in range(n):
        dyi = y_new[i] - y_old[i]
        F[0, i] = dyi
        F[1, i] = h * f_old[i] - dyi
        F[2, i] = 2.0 * dyi - h * (f_new[i] + f_old[i])
        for r in range(4):
            acc = 0.0
            for j in range(_NSE):
                d = _D[r, j]
                if d != 0.0:
                    acc += d * K[j, i]
            F[3 + r, i] = h * acc


@njit_nonrt
def _brent_event(kind, p, t, h, F, y_old, ybuf, a, b, ga, gb, xtol):
    """Brent's root of the event function on the dense output, step fraction in [a, b]."""
    c = a
    gc = ga
    d = b - a
    e = d
    for _ in range(200):
        if (gb > 0.0 and gc > 0.0) or (gb < 0.0 and gc < 0.0):
            c = a
            gc = ga
            d = b - a
            e = d
        if abs(gc) < abs(gb):
            a = b
            b = c
            c = a
            ga = gb
            gb = gc
            gc = ga
        tol1 = 2.0 * 2.2e-16 * abs(b) + 0.5 * xtol
        xm = 0.5 * (c - b)
        if abs(xm) <= tol1 or gb == 0.0:
            return b
        if abs(e) >= tol1 and abs(ga) > abs(gb):
            s = gb / ga
            if a == c:
                pp = 2.0 * xm * s
                q = 1.0 - s
            else:
                q = ga / gc
                r = gb / gc
                pp = s * (2.0 * xm * q * (q - r) - (b - a) * (r - 1.0))
                q = (q - 1.0) * (r - 1.0) * (s - 1.0)
            if pp > 0.0:
                q = -q
            pp = abs(pp)
            if 2.0 * pp < min(3.0 * xm * q - abs(tol1 * q), abs(e * q)):
                e = d
                d = pp / q
            else:
                d = xm
                e = d
        else:
            d = xm
            e = d
        a = b
        ga = gb
        if abs(d) > tol1:
            b += d
        else:
            b += tol1 if xm > 0.0 else -tol1
        _dense_eval(F, y_old, b, 6, ybuf)
        gb = _event_g(kind, t + b * h, ybuf, p)
    return b


@njit_nonrt
def _error_norm(K, h, y, y_new, rtol, atol, n):
    """DOP853 combined 5th/3rd-order error norm (Hairer; as in scipy)."""
    e5 = 0.0
    e3 = 0.0
    for i in range(n):
        sc = atol + rtol * max(abs(y[i]), abs(y_new[i]))
        s5 = 0.0
        s3 = 0.0
        for j in range(_NS + 1):
            s5 += _E5[j] * K[j, i]
            s3 += _E3[j] * K[j, i]
        s5 /= sc
        s3 /= sc
        e5 += s5 * s5
        e3 += s3 * s3
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * n)


@njit_nonrt
def _initial_step(mode, t0, y0, f0, t_end, h_max, rtol, atol, n, mass_kg, fa, work, ytmp, ftmp):
    """Hairer's starting step (scipy's ``select_initial_step``), order 7 estimator."""
    span = abs(t_end - t0)
    direction = 1.0 if t_end >= t0 else -1.0
    d0 = 0.0
    d1 = 0.0
    for i in range(n):
        sc = atol + abs(y0[i]) * rtol
        d0 += (y0[i] / sc) ** 2
        d1 += (f0[i] / sc) ** 2
    d0 = math.sqrt(d0 / n)
    d1 = math.sqrt(d1 / n)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, span)
    for i in range(n):
        ytmp[i] = y0[i] + h0 * direction * f0[i]
    _rhs(mode, t0 + h0 * direction, ytmp, mass_kg, fa, work, ftmp)
    d2 = 0.0
    for i in range(n):
        sc = atol + abs(y0[i]) * rtol
        d2 += ((ftmp[i] - f0[i]) / sc) ** 2
    d2 = math.sqrt(d2 / n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
    return min(100.0 * h0, h1, span, h_max)


@njit
def _dop853_core(mode, n, t0, y0, t_end, rtol, atol, h0, h_max, max_steps, mass_kg, fa,
                 work, t_out, out, ev_kind, ev_params, y_final):
    """Adaptive DOP853 on the ``n``-state (mode 0: n=6, mode 1: n=42).

    Writes rows ``(t, y[:m])`` of ``out`` (``m = min(n, out.shape[1] - 1)``) at the
    times ``t_out`` (monotone in the integration direction, inside [t0, t_end]);
    stops at ``t_end`` or at the first event. ``y_final`` receives the final state.

    Returns
    -------
    (t, n_steps, status, n_written) : float, int, int, int
    """
    K = np.empty((_NSE, n))
    F = np.empty((_IP, n))
    y = np.empty(n)
    y_new = np.empty(n)
    ytmp = np.empty(n)
    f = np.empty(n)
    ybuf = np.empty(n)
    for i in range(n):
        y[i] = y0[i]
    direction = 1.0 if t_end >= t0 else -1.0
    if h_max <= 0.0:
        h_max = np.inf
    n_t_out = t_out.shape[0]
    m_out = min(n, out.shape[1] - 1)
    t = t0
    iout = 0
    while iout < n_t_out and direction * (t_out[iout] - t0) <= 0.0:
        out[iout, 0] = t_out[iout]
        for i in range(m_out):
            out[iout, 1 + i] = y[i]
        iout += 1
    _rhs(mode, t, y, mass_kg, fa, work, f)
    status = ST_OK
    n_steps = 0
    if t_end == t0:
        for i in range(n):
            y_final[i] = y[i]
        return t, 0, ST_OK, iout
    if h0 > 0.0:
        h_abs = min(h0, h_max)
    else:
        h_abs = _initial_step(mode, t0, y, f, t_end, h_max, rtol, atol, n, mass_kg, fa,
                              work, ytmp, ybuf)
    g_old = 0.0
    if ev_kind != EV_NONE:
        g_old = _event_g(ev_kind, t, y, ev_params)
    finished = False
    while not finished:
        if direction * (t - t_end) >= 0.0:
            status = ST_OK
            break
        if n_steps >= max_steps:
            status = ST_MAX_STEPS
            break
        min_step = 10.0 * abs(np.nextafter(t, direction * np.inf) - t)
        if h_abs > h_max:
            h_abs = h_max
        elif h_abs < min_step:
            h_abs = min_step
        rejected = False
        accepted = False
        h = 0.0
        t_new = t
        while not accepted:
            if h_abs < min_step:
                break
            h = h_abs * direction
            t_new = t + h
            if direction * (t_new - t_end) > 0.0:
                t_new = t_end
            h = t_new - t
            h_abs = abs(h)
            # stages 1..11 (K[0] = f)
            for i in range(n):
                K[0, i] = f[i]
            for s in range(1, _NS):
                _dop_stage(mode, s, t, h, y, K, ytmp, n, mass_kg, fa, work)
            finite = True
            for i in range(n):
                acc = 0.0
                for j in range(_NS):
                    b = _B[j]
                    if b != 0.0:
                        acc += b * K[j, i]
                y_new[i] = y[i] + h * acc
                if not math.isfinite(y_new[i]):
                    finite = False
            if finite:
                _rhs(mode, t + h, y_new, mass_kg, fa, work, K[_NS])
                err = _error_norm(K, h, y, y_new, rtol, atol, n)
                if not math.isfinite(err):
                    err = np.inf
            else:
                err = np.inf
            if err < 1.0:
                if err == 0.0:
                    factor = _MAX_FACTOR
                else:
                    factor = min(_MAX_FACTOR, _SAFETY * err ** _ERR_EXP)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                if math.isfinite(err):
                    h_abs *= max(_MIN_FACTOR, _SAFETY * err ** _ERR_EXP)
                else:
                    h_abs *= _MIN_FACTOR
                rejected = True
        if not accepted:
            status = ST_STEP_TOO_SMALL
            break
        n_steps += 1
        # K[_NS] = f(t_new, y_new)
        need_dense = iout < n_t_out and direction * (t_out[iout] - t_new) <= 0.0
        event_hit = False
        g_new = 0.0
        if ev_kind != EV_NONE:
            g_new = _event_g(ev_kind, t_new, y_new, ev_params)
            event_hit = _event_crossed(ev_kind, g_old, g_new, t_new, y_new, ev_params)
        t_stop = t_new
        if need_dense or event_hit:
            _dense_prepare(mode, t, h, y, y_new, f, K[_NS], K, F, ytmp, n, mass_kg, fa, work)
        if event_hit:
            theta = _brent_event(ev_kind, ev_params, t, h, F, y, ybuf, 0.0, 1.0, g_old,
                                 g_new, EVENT_TOL_S / h_abs)
            t_stop = t + theta * h
            _dense_eval(F, y, theta, n, ybuf)
            for i in range(n):
                y_new[i] = ybuf[i]
            status = ST_EVENT
            finished = True
        while iout < n_t_out and direction * (t_out[iout] - t_stop) <= 0.0:
            out[iout, 0] = t_out[iout]
            if t_out[iout] == t_stop:
                for i in range(m_out):
                    out[iout, 1 + i] = y_new[i]
            else:
                _dense_eval(F, y, (t_out[iout] - t) / h, m_out, ybuf)
                for i in range(m_out):
                    out[iout, 1 + i] = ybuf[i]
            iout += 1
        t = t_stop
        for i in range(n):
            y[i] = y_new[i]
            f[i] = K[_NS, i]
        g_old = g_new
    for i in range(n):
        y_final[i] = y[i]
    return t, n_steps, status, iout


@njit
def dop853_propagate(t0_tdb_s, y0, t_end_tdb_s, rtol, atol, h0_s, max_steps, mass_kg, fa,
                     work, t_out, out, h_max_s):
    """Adaptive DOP853 propagation of the 6-state with dense output at ``t_out``.

    Parameters
    ----------
    t0_tdb_s, t_end_tdb_s : float
        Start and end times, TDB s (``t_end < t0`` propagates backwards).
    y0 : float64[6]
        Initial state, MCI (m, m/s).
    rtol, atol : float
        Tolerances: local error ``< atol + rtol |y|`` per component (m, m/s).
    h0_s : float
        First step, s (<= 0: automatic).
    max_steps : int
        Maximum number of accepted steps (status ``ST_MAX_STEPS`` beyond).
    mass_kg, fa, work
        Mass (SRP/drag), force arrays and SH scratch buffer.
    t_out : float64[n_out]
        Output times, monotone in the direction of integration, in [t0, t_end].
    out : float64[n_out, 7]
        Receives rows (t, r, v) at ``t_out`` (7th-order dense output).
    h_max_s : float
        Maximum step, s (<= 0: unbounded).

    Returns
    -------
    (t, y, n_steps, status) : float, float64[6], int, int
        Final time and state, accepted steps, status code.
    """
    return dop853_propagate_events(t0_tdb_s, y0, t_end_tdb_s, rtol, atol, h0_s, max_steps,
                                   mass_kg, fa, work, t_out, out, h_max_s, EV_NONE, np.zeros(1))


@njit
def dop853_propagate_events(t0_tdb_s, y0, t_end_tdb_s, rtol, atol, h0_s, max_steps, mass_kg,
                            fa, work, t_out, out, h_max_s, ev_kind, ev_params):
    """As :func:`dop853_propagate`, stopping at the first root of an event function.

    ``ev_kind``/``ev_params`` select the event (module docstring). The root is
    located on the dense output by Brent's method (``EVENT_TOL_S``); the returned
    state is the dense output at the event; ``status == ST_EVENT`` when found,
    ``ST_OK`` when ``t_end`` was reached first. Outputs after the event are not
    written (``out`` rows keep their previous contents).
    """
    y_final = np.empty(6)
    t, n_steps, status, _ = _dop853_core(MODE_STATE, 6, t0_tdb_s, y0, t_end_tdb_s, rtol, atol,
                                         h0_s, h_max_s, max_steps, mass_kg, fa, work, t_out,
                                         out, ev_kind, ev_params, y_final)
    return t, y_final, n_steps, status


@njit
def dop853_propagate_stm(t0_tdb_s, y0, t_end_tdb_s, rtol, atol, h0_s, max_steps, mass_kg,
                         fa, work, h_max_s):
    """DOP853 of the state and the 6x6 STM (42-dim variational system).

    The error control covers all 42 components with the same ``rtol``/``atol``.

    Returns
    -------
    (t, y, Phi, n_steps, status) : float, float64[6], float64[6, 6], int, int
    """
    y_final = np.empty(42)
    t_out = np.empty(0)
    out = np.empty((0, 7))
    ev = np.zeros(1)
    t, n_steps, status, _ = _dop853_core(MODE_STM, 42, t0_tdb_s, _stm_initial(y0), t_end_tdb_s,
                                         rtol, atol, h0_s, h_max_s, max_steps, mass_kg, fa, work,
                                         t_out, out, EV_NONE, ev, y_final)
    y, phi = _stm_split(y_final)
    return t, y, phi, n_steps, status


@njit
def rhs_state(t_tdb_s, y, mass_kg, fa, work):
    """dy/dt of the 6-state as a new array (for wrapping in scipy; not for inner loops)."""
    dy = np.empty(6)
    _rhs(MODE_STATE, t_tdb_s, y, mass_kg, fa, work, dy)
    return dy

"""numba kernels of the six-phase closed-loop powered descent (Chang'e-3 style).

One call of :func:`run_descent` flies a whole descent (main braking -> fast adjustment ->
coarse hazard avoidance -> fine hazard avoidance -> slow descent -> free fall) with no
Python objects in the loop. The same building blocks are exposed for a Python loop
driven by a navigation filter:

* :func:`phase_begin` - initialise a phase's guidance from the estimated state;
* :func:`guidance_step` - one guidance cycle: estimated state -> thrust command and the
  length of the step to hold it;
* :func:`engine_apply` - thrust-direction rate limit (onboard) and the truth engine errors;
* :func:`advance` - RK4 step of the truth 7-state with the thrust held, with exact location
  of the phase-ending event inside the step (re-stepping from the step start);
* :func:`phase_end` - terminal-condition checks of the phase that just ended.

State and frames
----------------
Truth and estimated states are float64[7] ``(r_mci_m, v_mci_mps, mass_kg)`` in MCI. The
Moon-fixed frame of the guidance is the PA frame rotating uniformly over the descent,
``r_pa = R0 Q(t)^T r_mci`` with ``Q(t)`` the rotation by ``|w| (t - t_ref)`` about the
angular velocity ``w`` (MCI) - a first-order expansion of the DE421 orientation about
``t_ref`` (its error over 20 min is millimetres, see :mod:`lunarmc.descent.geometry`).
Surface-relative velocity ``v_pa = R0 Q^T (v - w x r)``. Heights are radial:
``h = |r| - R`` with ``R`` the radius of the relevant surface point (the nominal site for
phases 1-2, the selected site for phases 3-6).

Guidance laws (all recomputed every cycle from the estimated state)
------------------------------------------------------------------
1. Main braking: numerical predictor-corrector. Constant thrust ``T`` and a
   linear-tangent pitch / linear yaw steering law ``tan(theta) = A + B tau``,
   ``psi = C + D tau`` in the inertial frame of the phase start (the optimal steering of
   a constant-thrust burn in uniform gravity); the onboard point-mass model predicts the
   trajectory to height h1; Newton iterations (one per cycle, warm started; the rates
   centred on the current time) on ``(T, A, B, C, D)`` null {surface speed v1, along-track
   speed, downrange and crossrange offset from the aim point, crossrange speed}. The
   thrust is designed below its maximum (downrange margin); at a bound it is fixed and the
   downrange condition dropped; in the last 20 s the position conditions are dropped and
   in the last 2 s the steering is frozen. The predictor uses an onboard estimate of the
   thrust efficiency (non-gravitational velocity change of the estimate along the thrust
   over the commanded thrust, low-pass filtered). A first cycle that does not converge
   from a dispersed ignition state falls back to a continuation from the nominal one.
2. Fast adjustment: horizontal surface velocity nulled by h2 with the thrust vertical
   there: maximum thrust at the largest tilt the rate limit can still remove in time,
   then a rotation to vertical at minimum thrust whose tilt is set so that it removes
   exactly the remaining horizontal speed.
3.-5. Coarse/fine avoidance, slow descent: fuel-optimal bang-bang structure in the
   vertical (coast at minimum thrust, then brake at ``k_b`` of maximum thrust), the
   coast thrust tilted (up to ``G_TILT_MAX``, with more thrust if needed) for the
   horizontal diversion with the zero-terminal-acceleration law
   ``a = 12 ZEM / t^2 - 6 ZEV / t`` timed to end with the coast; the braking arc is
   E-guidance ``a = 6 ZEM / t_go^2 - 2 ZEV / t_go`` to the hover point with a fixed
   final time (horizontal part finishing half-way). The phase ends at that time (a time
   event).
6. Free fall: engine off until the radial height above the site is zero.

Every array index used below is a module constant (numba freezes them at compile time).
"""

from __future__ import annotations

import math

import numpy as np

from lunarmc.core._jit import njit
from lunarmc.core.forces import accel_mci
from lunarmc.core.gravity_table import accel_mci_table

# ----------------------------------------------------------------------------- phases
PH_BRAKING = 0
PH_ADJUST = 1
PH_COARSE = 2
PH_FINE = 3
PH_SLOW = 4
PH_FREEFALL = 5
N_PHASES = 6

# ----------------------------------------------------------------------------- status
ST_OK = 0
ST_FUEL = 1           #: propellant exhausted
ST_CRASH = 2          #: ground contact in a powered phase, or touchdown too hard
ST_CONSTRAINT = 3     #: a phase's terminal condition missed its tolerance
ST_NUMERICAL = 4      #: non-finite state / row buffer problem
ST_GUIDANCE = 5       #: guidance found no feasible command (e.g. cannot stop in time)
ST_TIMEOUT = 6        #: descent longer than the configured maximum

# event kinds returned by guidance_step
EVK_NONE = 0
EVK_HEIGHT = 1        #: phases 1-2: estimated height (or speed) crossing
EVK_TIME = 2          #: phases 3-5: end of the braking arc (step ends exactly there)
EVK_TOUCH = 3         #: phase 6: truth height above the site reaching zero

# ----------------------------------------------------------------- gp (float64[N_GP])
G_GM = 0              #: onboard GM, m^3/s^2
G_RSITE = 1           #: radius of the nominal site surface point, m
G_TREF = 2            #: epoch of R0, TDB s
G_W = 3               #: (3) Moon angular velocity in MCI, rad/s
G_R0 = 6              #: (9) MCI -> PA at TREF, row-major
G_SITE = 15           #: (3) nominal site surface point, PA, m
G_E = 18              #: (3) east unit vector at the site, PA
G_N = 21              #: (3) north
G_U = 24              #: (3) up
G_AZ = 27             #: approach azimuth (clockwise from north), rad
G_TMIN = 28           #: thrust bounds (onboard), N
G_TMAX = 29
G_VE = 30             #: onboard exhaust velocity, m/s
G_RATE = 31           #: thrust direction rate limit, rad/s
G_DT_BRAKE = 32       #: guidance cycle in phase 1, s
G_DT_COAST = 33       #: guidance cycle in phase 2 and the coast arcs, s
G_DT_TERM = 34        #: guidance cycle in the braking arcs of phases 3-5 and free fall, s
G_H1 = 35             #: end of main braking: height (m), surface speed (m/s),
G_V1 = 36             #:   vertical speed (m/s, < 0 down)
G_VZ1 = 37
G_AIM_DR = 38         #: aim point of main braking: along-track / cross-track offset of
G_AIM_CR = 39         #:   its ground point from the site, m
G_H2 = 40             #: end of fast adjustment, m
G_H3 = 41             #: coarse hover height above the coarse site, m
G_H4 = 42             #: fine hover height above the fine site, m
G_H5 = 43             #: end of slow descent (engine cut-off), m
G_KB = 44             #: braking-arc thrust margin (fraction of Tmax planned)
G_NPC_FPOS = 45       #: t_go below which braking position conditions are frozen, s
G_NPC_FALL = 46       #: t_go below which the braking guidance is frozen, s
G_NPC_MAXIT0 = 47     #: Newton iterations allowed in the first braking cycle
G_TIMEOUT = 48        #: maximum descent duration, s
G_MDRY = 49           #: mass with no usable propellant left, kg
G_TD_VZ = 50          #: touchdown limits: vertical / horizontal speed, m/s
G_TD_VH = 51
G_TOL_H1 = 52         #: terminal tolerances (see lunarmc.descent.phases)
G_TOL_V1 = 53
G_TOL_VH2 = 54
G_TOL_TILT2 = 55
G_TOL_V3 = 56
G_TOL_H3 = 57
G_TOL_V4 = 58
G_TOL_H4 = 59
G_TOL_V5 = 60
G_TOL_H5 = 61
G_TOL_POS = 62        #: horizontal miss of the hover points, m
G_SEL_FUEL = 63       #: multiplier of the candidates' diversion penalties (1)
G_SEL_FINE_MAX = 64   #: largest fine diversion accepted, m
G_THOLD = 65          #: E-guidance: velocity-only nulling when t_go is below this, s
G_NPC_TOL = 66        #: Newton residual tolerance (scaled units)
G_T_NPC_MAX = 67      #: upper bound of the braking thrust parameter, N
G_MAX_PHASE_S = 68    #: longest allowed duration of phases 2-5, s
G_NPC_VZ = 69         #: 1: braking condition 2 on the vertical instead of the along-track
                      #:   speed (cold starts of the start-geometry solver), 0 otherwise
G_TILT_MAX = 70       #: largest thrust tilt of the coast arcs of phases 3-5 (diversions), rad
N_GP = 72

# ------------------------------------------------------------- tp: truth engine (float64)
T_SCALE = 0           #: thrust scale factor error (T_true = T (1 + s) + b)
T_BIAS = 1            #: thrust bias, N
T_VE = 2              #: true exhaust velocity, m/s
T_MIS = 3             #: (9) misalignment rotation (commanded -> true direction, MCI)
T_NOISE = 12          #: thrust noise 1-sigma, fraction of the thrust (per guidance cycle)
N_TP = 13

# ------------------------------------------------------------ gs: guidance state (float64)
GS_P = 0              #: (5) braking parameters T (N), A, B (1/s), C (rad), D (rad/s)
GS_BACK = 5           #: (3) steering basis of phase 1 (MCI): retro-horizontal,
GS_UP = 8             #:   (3) radial,
GS_NRM = 11           #:   (3) orbit normal
GS_T1 = 14            #: phase-1 start time, TDB s
GS_TGO = 15           #: predicted braking time-to-go, s
GS_STAGE = 16         #: phases 3-5: 0 coast arc, 1 braking arc
GS_TF = 17            #: end of the braking arc, TDB s
GS_TGT = 18           #: (3) target (hover) point, PA
GS_TGT_UP = 21        #: (3) up unit vector at the target
GS_COARSE = 24        #: (3) selected coarse site surface point, PA
GS_FINE = 27          #: (3) selected fine site surface point, PA
GS_COARSE_I = 30      #: index of the selected coarse / fine candidate (-1: none)
GS_FINE_I = 31
GS_DIR = 32           #: (3) last applied thrust direction (MCI)
GS_NPC_RES = 35       #: last braking residual norm
GS_NPC_FAIL = 36      #: braking guidance cycles that failed to converge
GS_T_PHASE = 37       #: start of the current phase, TDB s
GS_TSWITCH = 38       #: start of the braking arc of the current phase, TDB s
GS_NPC_IT = 39        #: total Newton iterations
GS_ACMD = 40          #: (3) last E-guidance acceleration command, PA
GS_RSURF = 43         #: radius of the current target surface point, m
GS_CYCLE = 44         #: guidance cycle counter
GS_NPC_MODE = 45      #: braking mode used last (0 full, 1 thrust fixed, 2/4 late, 3 frozen)
GS_INIT_DIR = 46      #: 1 once GS_DIR holds an applied direction
GS_TMARG = 47         #: phases 3-5: the horizontal channel finishes this long before t_f, s
GS_XNOM = 48          #: (7) nominal ignition state whose solution is GS_P (homotopy start)
GS_TNOM = 55          #: its time, TDB s (0: no homotopy)
GS_HOMOTOPY = 56      #: homotopy steps used in the first braking cycle
GS_ETA = 57           #: onboard estimate of the thrust efficiency (true / commanded)
GS_PREV_T = 58        #: time of the previous braking cycle, TDB s (0: none)
GS_PREV_T_N = 59      #: thrust commanded in that cycle, N
GS_PREV_X = 60        #: (7) estimated state at that cycle
N_GS = 68

# ------------------------------------------------------------------- rec columns
R_T = 0
R_X = 1               #: (7) state r, v, m
R_THRUST = 8          #: true thrust magnitude over the step, N
R_DIR = 9             #: (3) true thrust direction (MCI)
R_PHASE = 12
R_TCMD = 13           #: commanded thrust magnitude, N
R_MDOT = 14           #: mass flow, kg/s (>= 0)
R_SAT = 15            #: 1 if the command was clipped at a thrust bound
R_TEL = 16            #: time since ignition, s (full resolution; R_T is only good to ~6e-8 s)
N_REC = 17

# ------------------------------------------------------------------- ev columns (per phase)
E_T0 = 0
E_T1 = 1
E_H = 2               #: height at the end (above the phase's reference surface), m
E_SPEED = 3           #: surface-relative speed, m/s
E_VH = 4              #: horizontal / vertical surface speed, m/s
E_VZ = 5
E_M = 6               #: mass, kg
E_FUEL = 7            #: fuel used in the phase, kg
E_C1 = 8              #: checked quantities (phase-specific, see phase_end)
E_C2 = 9
E_C3 = 10
E_OK = 11             #: 1 met, 0 missed
E_TILT = 12           #: thrust tilt from the vertical at the end, deg
E_TMEAN = 13          #: mean / min / max true thrust over the phase, N
E_TMIN = 14
E_TMAX = 15
E_SAT = 16            #: time at a thrust bound, s
E_DONE = 17           #: 1 once the phase has ended
E_R = 18              #: (3) truth position at the end, PA
E_V = 21              #: (3) truth surface velocity at the end, PA
E_TSWITCH = 24        #: phases 3-5: start of the braking arc, TDB s (0 if none)
N_EV = 26

# ------------------------------------------------------------------- info
I_STATUS = 0
I_FAIL_PHASE = 1
I_NROWS = 2
I_T_END = 3
I_PHASE = 4
I_NPC_MAXRES = 5
I_STEPS = 6
I_TEL = 7             #: duration since ignition, s (full resolution)
N_INFO = 8

# candidate rows: surface point PA (3), map x, map y (m), score without the diversion
# term, diversion penalty per metre, group (fine rows: index of the coarse candidate whose
# fine DEM the row belongs to; rows of one group are contiguous)
C_P = 0
C_X = 3
C_Y = 4
C_SCORE = 5
C_PEN = 6
C_GROUP = 7
N_CAND = 8

# scratch layout (float64[N_SCRATCH])
S_RES = 0             #: (5) residual
S_RES2 = 5            #: (5)
S_J = 10              #: (25) Jacobian
S_PT = 35             #: (5) trial parameters
S_DP = 40             #: (5) step
S_X = 45              #: (7) state buffers
S_X2 = 52
S_X3 = 59
S_OFF = 66            #: (7) estimate - truth
S_PRED = 73           #: (20) predictor state buffers
S_PSAVE = 93          #: (5) saved braking parameters
S_RHS = 98            #: (5)
N_SCRATCH = 110


# =============================================================================== helpers
@njit
def _norm3(x, y, z):
    return math.sqrt(x * x + y * y + z * z)


@njit
def _rodrigues(x, y, z, kx, ky, kz, ang):
    """Rotate (x, y, z) by ``ang`` (active, right-hand) about the unit axis k."""
    c = math.cos(ang)
    s = math.sin(ang)
    d = (kx * x + ky * y + kz * z) * (1.0 - c)
    cx = ky * z - kz * y
    cy = kz * x - kx * z
    cz = kx * y - ky * x
    return (x * c + cx * s + kx * d, y * c + cy * s + ky * d, z * c + cz * s + kz * d)


@njit
def _qt(t, gp, x, y, z):
    """Apply Q(t)^T (rotation by -|w| (t - t_ref) about w) to an MCI vector."""
    wx = gp[G_W]
    wy = gp[G_W + 1]
    wz = gp[G_W + 2]
    w = _norm3(wx, wy, wz)
    if w == 0.0:
        return x, y, z
    return _rodrigues(x, y, z, wx / w, wy / w, wz / w, -w * (t - gp[G_TREF]))


@njit
def _q(t, gp, x, y, z):
    """Apply Q(t) to a vector (inverse of :func:`_qt`)."""
    wx = gp[G_W]
    wy = gp[G_W + 1]
    wz = gp[G_W + 2]
    w = _norm3(wx, wy, wz)
    if w == 0.0:
        return x, y, z
    return _rodrigues(x, y, z, wx / w, wy / w, wz / w, w * (t - gp[G_TREF]))


@njit
def _r0(gp, x, y, z):
    b = G_R0
    return (gp[b] * x + gp[b + 1] * y + gp[b + 2] * z,
            gp[b + 3] * x + gp[b + 4] * y + gp[b + 5] * z,
            gp[b + 6] * x + gp[b + 7] * y + gp[b + 8] * z)


@njit
def _r0t(gp, x, y, z):
    b = G_R0
    return (gp[b] * x + gp[b + 3] * y + gp[b + 6] * z,
            gp[b + 1] * x + gp[b + 4] * y + gp[b + 7] * z,
            gp[b + 2] * x + gp[b + 5] * y + gp[b + 8] * z)


@njit
def mci_to_pa_pos(t, gp, x, y, z):
    """MCI position -> PA position (m) with the descent's linearised rotation."""
    a, b, c = _qt(t, gp, x, y, z)
    return _r0(gp, a, b, c)


@njit
def mci_to_pa_vel(t, gp, x, y, z, vx, vy, vz):
    """MCI inertial velocity -> surface-relative velocity in PA axes (m/s)."""
    wx = gp[G_W]
    wy = gp[G_W + 1]
    wz = gp[G_W + 2]
    ux = vx - (wy * z - wz * y)
    uy = vy - (wz * x - wx * z)
    uz = vz - (wx * y - wy * x)
    a, b, c = _qt(t, gp, ux, uy, uz)
    return _r0(gp, a, b, c)


@njit
def pa_to_mci_dir(t, gp, x, y, z):
    """PA vector -> MCI vector (rotation only)."""
    a, b, c = _r0t(gp, x, y, z)
    return _q(t, gp, a, b, c)


@njit
def pa_to_mci_pos(t, gp, x, y, z):
    """PA position -> MCI position (same as a direction: pure rotation)."""
    return pa_to_mci_dir(t, gp, x, y, z)


@njit
def _pm_accel(gm, x, y, z):
    r2 = x * x + y * y + z * z
    k = -gm / (r2 * math.sqrt(r2))
    return k * x, k * y, k * z


@njit
def _solve_small(A, b, n, out):
    """Solve the n x n system A x = b (A row-major in a flat array, destroyed) by Gaussian
    elimination with partial pivoting; returns False if singular."""
    for i in range(n):
        out[i] = b[i]
    for k in range(n):
        piv = k
        amax = abs(A[k * n + k])
        for i in range(k + 1, n):
            if abs(A[i * n + k]) > amax:
                amax = abs(A[i * n + k])
                piv = i
        if amax < 1e-300 or not math.isfinite(amax):
            return False
        if piv != k:
            for j in range(n):
                tmp = A[k * n + j]
                A[k * n + j] = A[piv * n + j]
                A[piv * n + j] = tmp
            tmp = out[k]
            out[k] = out[piv]
            out[piv] = tmp
        for i in range(k + 1, n):
            f = A[i * n + k] / A[k * n + k]
            if f != 0.0:
                for j in range(k, n):
                    A[i * n + j] -= f * A[k * n + j]
                out[i] -= f * out[k]
    for k in range(n - 1, -1, -1):
        s = out[k]
        for j in range(k + 1, n):
            s -= A[k * n + j] * out[j]
        out[k] = s / A[k * n + k]
    return True


# ======================================================================= main braking
@njit
def npc_direction(tau, p, gs):
    """Braking thrust direction (MCI unit vector) at ``tau`` s after the phase start."""
    th = math.atan(p[1] + p[2] * tau)
    ps = p[3] + p[4] * tau
    ct = math.cos(th)
    st = math.sin(th)
    a = ct * math.cos(ps)
    c = ct * math.sin(ps)
    ux = a * gs[GS_BACK] + st * gs[GS_UP] + c * gs[GS_NRM]
    uy = a * gs[GS_BACK + 1] + st * gs[GS_UP + 1] + c * gs[GS_NRM + 1]
    uz = a * gs[GS_BACK + 2] + st * gs[GS_UP + 2] + c * gs[GS_NRM + 2]
    return ux, uy, uz


@njit
def _npc_deriv(gm, T, ve, tau, p, gs, x, y, z, vx, vy, vz, m):
    ux, uy, uz = npc_direction(tau, p, gs)
    gx, gy, gz = _pm_accel(gm, x, y, z)
    k = T / m
    return gx + k * ux, gy + k * uy, gz + k * uz, -T / ve


@njit
def _npc_deriv_u(gm, T, ve, ux, uy, uz, x, y, z, m):
    """:func:`_npc_deriv` with the thrust direction given (same arithmetic): the predictor's
    RK4 stages 2 and 3 share the direction at ``tau + dt/2``, stage 4 and the step end the
    one at ``tau + dt``, so each is evaluated once (speed only, bit-identical)."""
    gx, gy, gz = _pm_accel(gm, x, y, z)
    k = T / m
    return gx + k * ux, gy + k * uy, gz + k * uz, -T / ve


@njit
def _npc_events(t, gp, x, y, z, vx, vy, vz):
    """(h - h1, speed - v1/2) of a braking state: the braking ends at h1, or earlier if
    the surface speed falls to half the target (a fallback that keeps predictions of
    over-braking trajectories finite)."""
    h = _norm3(x, y, z) - gp[G_RSITE] - gp[G_H1]
    wx = gp[G_W]
    wy = gp[G_W + 1]
    wz = gp[G_W + 2]
    ux = vx - (wy * z - wz * y)
    uy = vy - (wz * x - wx * z)
    uz = vz - (wx * y - wy * x)
    return h, _norm3(ux, uy, uz) - 0.5 * gp[G_V1]


@njit
def _hermite(s, dt, p0, v0, p1, v1):
    s2 = s * s
    s3 = s2 * s
    h00 = 2.0 * s3 - 3.0 * s2 + 1.0
    h10 = s3 - 2.0 * s2 + s
    h01 = -2.0 * s3 + 3.0 * s2
    h11 = s3 - s2
    return h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1


@njit
def _interp_state(s, dt, x0, a0, x1, a1):
    """Cubic Hermite state at fraction s of a step (positions with velocities, velocities
    with accelerations); returns the 6 components."""
    return (_hermite(s, dt, x0[0], x0[3], x1[0], x1[3]),
            _hermite(s, dt, x0[1], x0[4], x1[1], x1[4]),
            _hermite(s, dt, x0[2], x0[5], x1[2], x1[5]),
            _hermite(s, dt, x0[3], a0[0], x1[3], a1[0]),
            _hermite(s, dt, x0[4], a0[1], x1[4], a1[1]),
            _hermite(s, dt, x0[5], a0[2], x1[5], a1[2]))


@njit
def _root_in_step(which, t, dt, gp, x0, a0, x1, a1, g0, g1):
    """Fraction s in [0, 1] where event ``which`` (0 height, 1 speed) crosses zero
    (Illinois regula falsi on the Hermite interpolant)."""
    lo = 0.0
    hi = 1.0
    glo = g0
    ghi = g1
    side = 0
    s = 1.0
    for _ in range(40):
        s = (lo * ghi - hi * glo) / (ghi - glo)
        xs = _interp_state(s, dt, x0, a0, x1, a1)
        e = _npc_events(t + s * dt, gp, xs[0], xs[1], xs[2], xs[3], xs[4], xs[5])
        g = e[which]
        if abs(g) < 1e-9 or hi - lo < 1e-12:
            break
        if (g > 0.0) == (glo > 0.0):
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
    return s


@njit
def npc_predict(t0, x0, p, dt, gp, gs, res, buf):
    """Predict the rest of the main braking with parameters ``p`` (onboard point-mass model).

    Integrates (RK4, step ``dt``) until the height above the site reaches h1 (or, as a
    fallback, the surface speed falls to v1/2), located on the cubic Hermite interpolant
    of the last step, and fills the residuals ``res[0:5]`` (scaled, dimension m/s):
    ``(speed - v1) - 0.1 (h - h1)`` (the height term is zero unless the fallback ended
    the prediction; the residual is smooth at the solution), along-track speed minus
    its target ``sqrt(v1^2 - vz1^2)`` (so the vertical speed is ``vz1`` when the other
    conditions hold), along-track and cross-track offsets of the end point from the aim
    point / 10, cross-track speed.

    ``buf`` is a float64[20] scratch buffer.

    Returns
    -------
    float
        Predicted time to go, s (negative if the prediction never ended).
    """
    gm = gp[G_GM]
    T = p[0] * gs[GS_ETA]
    ve = gp[G_VE]
    tau0 = t0 - gs[GS_T1]
    xa = buf[0:7]
    xb = buf[7:14]
    aa = buf[14:17]
    ab = buf[17:20]
    for i in range(7):
        xa[i] = x0[i]
    ax, ay, az, md = _npc_deriv(gm, T, ve, tau0, p, gs, xa[0], xa[1], xa[2], xa[3], xa[4],
                                xa[5], xa[6])
    aa[0] = ax
    aa[1] = ay
    aa[2] = az
    eh0, ev0 = _npc_events(t0, gp, xa[0], xa[1], xa[2], xa[3], xa[4], xa[5])
    tau = tau0
    found = False
    s = 1.0
    which = 0
    nmax = 4000
    m_floor = 0.05 * x0[6]
    for k in range(nmax):
        h2 = 0.5 * dt
        x, y, z, vx, vy, vz, m = xa[0], xa[1], xa[2], xa[3], xa[4], xa[5], xa[6]
        a1x, a1y, a1z, m1 = aa[0], aa[1], aa[2], md
        uhx, uhy, uhz = npc_direction(tau + h2, p, gs)
        a2x, a2y, a2z, m2 = _npc_deriv_u(gm, T, ve, uhx, uhy, uhz, x + h2 * vx, y + h2 * vy,
                                         z + h2 * vz, m + h2 * m1)
        a3x, a3y, a3z, m3 = _npc_deriv_u(gm, T, ve, uhx, uhy, uhz,
                                         x + h2 * (vx + h2 * a1x), y + h2 * (vy + h2 * a1y),
                                         z + h2 * (vz + h2 * a1z), m + h2 * m2)
        udx, udy, udz = npc_direction(tau + dt, p, gs)
        a4x, a4y, a4z, m4 = _npc_deriv_u(gm, T, ve, udx, udy, udz,
                                         x + dt * (vx + h2 * a2x), y + dt * (vy + h2 * a2y),
                                         z + dt * (vz + h2 * a2z), m + dt * m3)
        h6 = dt / 6.0
        xb[0] = x + dt * vx + dt * h6 * (a1x + a2x + a3x)
        xb[1] = y + dt * vy + dt * h6 * (a1y + a2y + a3y)
        xb[2] = z + dt * vz + dt * h6 * (a1z + a2z + a3z)
        xb[3] = vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
        xb[4] = vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
        xb[5] = vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
        xb[6] = m + h6 * (m1 + 2.0 * (m2 + m3) + m4)
        bx, by, bz, mdb = _npc_deriv_u(gm, T, ve, udx, udy, udz, xb[0], xb[1], xb[2], xb[6])
        ab[0] = bx
        ab[1] = by
        ab[2] = bz
        eh1, ev1 = _npc_events(t0 + (tau + dt - tau0), gp, xb[0], xb[1], xb[2], xb[3],
                               xb[4], xb[5])
        if eh1 <= 0.0 or ev1 <= 0.0:
            sh = 2.0
            sv = 2.0
            if eh1 <= 0.0:
                sh = _root_in_step(0, t0 + tau - tau0, dt, gp, xa, aa, xb, ab, eh0, eh1)
            if ev1 <= 0.0:
                sv = _root_in_step(1, t0 + tau - tau0, dt, gp, xa, aa, xb, ab, ev0, ev1)
            if sh <= sv:
                s = sh
                which = 0
            else:
                s = sv
                which = 1
            found = True
            break
        if xb[6] < m_floor or not math.isfinite(xb[0]):
            break
        for i in range(7):
            xa[i] = xb[i]
        aa[0] = bx
        aa[1] = by
        aa[2] = bz
        md = mdb
        eh0 = eh1
        ev0 = ev1
        tau += dt
    if found:
        xs = _interp_state(s, dt, xa, aa, xb, ab)
        t_end = t0 + (tau - tau0) + s * dt
    else:
        xs = (xa[0], xa[1], xa[2], xa[3], xa[4], xa[5])
        t_end = t0 + (tau - tau0)
    eh, ev = _npc_events(t_end, gp, xs[0], xs[1], xs[2], xs[3], xs[4], xs[5])
    if found:
        if which == 0:
            eh = 0.0
        else:
            ev = 0.0
    res[0] = (ev - 0.5 * gp[G_V1]) - 0.1 * eh
    rx, ry, rz = mci_to_pa_pos(t_end, gp, xs[0], xs[1], xs[2])
    vpx, vpy, vpz = mci_to_pa_vel(t_end, gp, xs[0], xs[1], xs[2], xs[3], xs[4], xs[5])
    dx = rx - gp[G_SITE]
    dy = ry - gp[G_SITE + 1]
    dz = rz - gp[G_SITE + 2]
    e = dx * gp[G_E] + dy * gp[G_E + 1] + dz * gp[G_E + 2]
    n = dx * gp[G_N] + dy * gp[G_N + 1] + dz * gp[G_N + 2]
    ve_ = vpx * gp[G_E] + vpy * gp[G_E + 1] + vpz * gp[G_E + 2]
    vn_ = vpx * gp[G_N] + vpy * gp[G_N + 1] + vpz * gp[G_N + 2]
    saz = math.sin(gp[G_AZ])
    caz = math.cos(gp[G_AZ])
    along = e * saz + n * caz
    cross = e * caz - n * saz
    # along-track (not vertical) speed: with the speed and the cross-track speed it fixes
    # the vertical speed, and its sign excludes the branch that flies back up-range
    if gp[G_NPC_VZ] != 0.0:
        res[1] = vpx * gp[G_U] + vpy * gp[G_U + 1] + vpz * gp[G_U + 2] - gp[G_VZ1]
    else:
        v_al = ve_ * saz + vn_ * caz
        res[1] = v_al - math.sqrt(max(gp[G_V1] * gp[G_V1] - gp[G_VZ1] * gp[G_VZ1], 0.0))
    res[2] = (along - gp[G_AIM_DR]) / 10.0
    res[3] = (cross - gp[G_AIM_CR]) / 10.0
    res[4] = ve_ * caz - vn_ * saz
    if not found:
        return -1.0
    return t_end - t0


@njit
def _mode_n(mode):
    """Number of active conditions/parameters of a braking Newton mode."""
    if mode == 0:
        return 5
    if mode == 1:
        return 4
    return 3   # modes 2 and 4


@njit
def _mode_eq(mode, i):
    """Active condition ``i`` of a mode: 0 full (all five), 1 thrust fixed (downrange
    free), 2 late (end condition, vertical and cross-track speed)."""
    if mode == 0:
        return i
    if mode == 1:
        return (0, 1, 3, 4)[i]
    return (0, 1, 4)[i]   # late modes 2 and 4


@njit
def _mode_prm(mode, j):
    """Active parameter ``j`` of a mode: full (T, A, B, C, D); thrust fixed (A, B, C, D);
    late with the thrust saturated (A, B, C); late (T, A, C)."""
    if mode == 0:
        return j
    if mode == 4:
        return (0, 1, 3)[j]
    return j + 1


@njit
def _res_norm(res, mode):
    s = 0.0
    for i in range(_mode_n(mode)):
        r = res[_mode_eq(mode, i)]
        s += r * r
    return math.sqrt(s)


@njit
def _thrust_efficiency(t, est, gp, gs):
    """Update the onboard thrust-efficiency estimate from the estimated states.

    The velocity change over the last braking step minus the onboard gravity (point mass
    at the mid-point) is the non-gravitational acceleration (what accelerometers
    measure); its component along the applied thrust direction over the commanded thrust
    acceleration is the efficiency sample, low-pass filtered (gain 0.2) and used by the
    braking predictor. Samples outside 0.8..1.2 are rejected.
    """
    tp_ = gs[GS_PREV_T]
    if tp_ == 0.0 or gs[GS_INIT_DIR] == 0.0:
        return
    dtp = t - tp_
    if dtp < 0.05:
        return
    b = GS_PREV_X
    mx = 0.5 * (est[0] + gs[b])
    my = 0.5 * (est[1] + gs[b + 1])
    mz = 0.5 * (est[2] + gs[b + 2])
    gx, gy, gz = _pm_accel(gp[G_GM], mx, my, mz)
    ax = (est[3] - gs[b + 3]) / dtp - gx
    ay = (est[4] - gs[b + 4]) / dtp - gy
    az = (est[5] - gs[b + 5]) / dtp - gz
    m_mid = 0.5 * (est[6] + gs[b + 6])
    a_cmd = gs[GS_PREV_T_N] / m_mid
    if a_cmd <= 0.0:
        return
    eta_k = (ax * gs[GS_DIR] + ay * gs[GS_DIR + 1] + az * gs[GS_DIR + 2]) / a_cmd
    if 0.8 < eta_k < 1.2:
        gs[GS_ETA] += 0.2 * (eta_k - gs[GS_ETA])


@njit
def _npc_move(p, j, d, tau_now):
    """Move braking parameter ``j`` by ``d``; the rates are centred on ``tau_now``."""
    p[j] += d
    if j == 2:
        p[1] -= d * tau_now
    elif j == 4:
        p[3] -= d * tau_now


@njit
def npc_solve(t0, x0, p, mode, maxit, tol, gp, gs, scratch):
    """Newton iterations of the braking predictor-corrector (modifies ``p`` in place).

    Parameters
    ----------
    mode : int
        0: solve (T, A, B, C, D) for all five conditions; 1: T fixed, downrange free;
        2: (A, B, C) for the end condition, vertical and cross-track speeds (late, thrust
        saturated); 4: (T, A, C) for the same three (late).
    maxit : int
        Newton iterations (each costs one prediction per active parameter plus one).
    tol : float
        Residual norm (scaled) at which to stop.

    Returns
    -------
    (res_norm, tgo, n_iter, mode_used) : (float, float, int, int)
        ``mode_used`` differs from ``mode`` when the thrust parameter hit a bound in mode 0.
    """
    res = scratch[S_RES:S_RES + 5]
    res2 = scratch[S_RES2:S_RES2 + 5]
    J = scratch[S_J:S_J + 25]
    pt = scratch[S_PT:S_PT + 5]
    dp = scratch[S_DP:S_DP + 5]
    rhs = scratch[S_RHS:S_RHS + 5]
    buf = scratch[S_PRED:S_PRED + 20]
    tgo_prev = gs[GS_TGO]
    if not tgo_prev > 0.0:
        tgo_prev = 600.0
    dt = tgo_prev / 25.0
    if dt < 0.1:
        dt = 0.1
    if dt > 25.0:
        dt = 25.0
    tmin = gp[G_TMIN]
    tmax = gp[G_T_NPC_MAX]
    n = _mode_n(mode)
    tgo = npc_predict(t0, x0, p, dt, gp, gs, res, buf)
    rn = _res_norm(res, mode)
    it = 0
    deltas = (10.0, 1e-4, 1e-6, 1e-4, 1e-6)
    # the rates B, D act about the current time: a step d in B comes with -d tau_now in A
    # (same for D, C), so the columns stay independent as the horizon shrinks
    tau_now = t0 - gs[GS_T1]
    while it < maxit and rn > tol:
        it += 1
        for j in range(n):
            pj = _mode_prm(mode, j)
            for i in range(5):
                pt[i] = p[i]
            d = deltas[pj]
            _npc_move(pt, pj, d, tau_now)
            npc_predict(t0, x0, pt, dt, gp, gs, res2, buf)
            for i in range(n):
                ei = _mode_eq(mode, i)
                J[i * n + j] = (res2[ei] - res[ei]) / d
        for i in range(n):
            rhs[i] = -res[_mode_eq(mode, i)]
        ok = _solve_small(J, rhs, n, dp)
        if not ok:
            break
        # step limits (keep the Newton step inside the model's validity)
        lim = 1.0
        for j in range(n):
            pj = _mode_prm(mode, j)
            if pj == 0:
                cap = 0.2 * tmax
            elif pj == 1 or pj == 3:
                cap = 0.5
            else:
                cap = 0.5 / max(tgo_prev, 20.0)
            if abs(dp[j]) * lim > cap:
                lim = cap / abs(dp[j])
        improved = False
        for _ in range(6):
            for i in range(5):
                pt[i] = p[i]
            for j in range(n):
                _npc_move(pt, _mode_prm(mode, j), lim * dp[j], tau_now)
            if pt[0] > tmax:
                pt[0] = tmax
            if pt[0] < tmin:
                pt[0] = tmin
            tg = npc_predict(t0, x0, pt, dt, gp, gs, res2, buf)
            rn2 = _res_norm(res2, mode)
            if math.isfinite(rn2) and rn2 < rn:
                for i in range(5):
                    p[i] = pt[i]
                    res[i] = res2[i]
                rn = rn2
                tgo = tg
                improved = True
                break
            lim *= 0.5
        if not improved:
            break
        if (mode == 0 or mode == 4) and (p[0] >= tmax or p[0] <= tmin):
            # thrust saturated: continue with the thrust fixed
            mode = 1 if mode == 0 else 2
            n = _mode_n(mode)
            rn = _res_norm(res, mode)
        if tgo > 0.0:
            dt_new = tgo / 25.0
            if dt_new < 0.1:
                dt_new = 0.1
            if dt_new > 25.0:
                dt_new = 25.0
            if abs(dt_new - dt) > 0.2 * dt:
                dt = dt_new
                tgo_prev = tgo
                tgo = npc_predict(t0, x0, p, dt, gp, gs, res, buf)
                rn = _res_norm(res, mode)
    return rn, tgo, it, mode


@njit
def _npc_homotopy(t, est, p, p_nom, mode, gp, gs, scratch):
    """First-cycle fallback for large dispersions: continuation from the nominal ignition
    state (whose solution ``p_nom`` is known) to the actual one, ``x(l) = x_nom + l (x -
    x_nom)``, ``t(l)`` likewise, l = 1/8 .. 1, Newton-converged at each step."""
    xl = scratch[S_X3:S_X3 + 7]
    for i in range(5):
        p[i] = p_nom[i]
    tgo0 = gs[GS_TGO]
    tnom = gs[GS_TNOM]
    rn = 0.0
    tg = tgo0
    it = 0
    nsteps = 8
    for k in range(1, nsteps + 1):
        lam = k / nsteps
        for i in range(7):
            xl[i] = gs[GS_XNOM + i] + lam * (est[i] - gs[GS_XNOM + i])
        tl = tnom + lam * (t - tnom)
        gs[GS_T1] = tl
        braking_basis(xl, gp, gs)
        rn, tg, nit, mode = npc_solve(tl, xl, p, mode, int(gp[G_NPC_MAXIT0]), gp[G_NPC_TOL],
                                      gp, gs, scratch)
        it += nit
        if tg > 0.0:
            gs[GS_TGO] = tg
        gs[GS_HOMOTOPY] = k
    gs[GS_T1] = t
    braking_basis(est, gp, gs)
    return rn, tg, it, mode


@njit
def braking_basis(x0, gp, gs):
    """Set the inertial steering basis of phase 1 from the state at its start."""
    x, y, z = x0[0], x0[1], x0[2]
    r = _norm3(x, y, z)
    ux, uy, uz = x / r, y / r, z / r
    hx = y * x0[5] - z * x0[4]
    hy = z * x0[3] - x * x0[5]
    hz = x * x0[4] - y * x0[3]
    hn = _norm3(hx, hy, hz)
    nx, ny, nz = hx / hn, hy / hn, hz / hn
    # along-track = n x u; retro = -along
    tx = ny * uz - nz * uy
    ty = nz * ux - nx * uz
    tz = nx * uy - ny * ux
    gs[GS_BACK] = -tx
    gs[GS_BACK + 1] = -ty
    gs[GS_BACK + 2] = -tz
    gs[GS_UP] = ux
    gs[GS_UP + 1] = uy
    gs[GS_UP + 2] = uz
    gs[GS_NRM] = nx
    gs[GS_NRM + 1] = ny
    gs[GS_NRM + 2] = nz


# ==================================================================== lower phases
@njit
def _state_pa(t, gp, est):
    rx, ry, rz = mci_to_pa_pos(t, gp, est[0], est[1], est[2])
    vx, vy, vz = mci_to_pa_vel(t, gp, est[0], est[1], est[2], est[3], est[4], est[5])
    return rx, ry, rz, vx, vy, vz


@njit
def _geff_pa(gp, rx, ry, rz, vx, vy, vz):
    """Onboard effective gravity in the rotating PA frame (point mass, centrifugal,
    Coriolis), m/s^2."""
    gx, gy, gz = _pm_accel(gp[G_GM], rx, ry, rz)
    wx, wy, wz = _r0(gp, gp[G_W], gp[G_W + 1], gp[G_W + 2])
    # w x r
    cx = wy * rz - wz * ry
    cy = wz * rx - wx * rz
    cz = wx * ry - wy * rx
    # - w x (w x r) - 2 w x v
    fx = -(wy * cz - wz * cy) - 2.0 * (wy * vz - wz * vy)
    fy = -(wz * cx - wx * cz) - 2.0 * (wz * vx - wx * vz)
    fz = -(wx * cy - wy * cx) - 2.0 * (wx * vy - wy * vx)
    return gx + fx, gy + fy, gz + fz


@njit
def _nadir_en(t, est, gp):
    """East and north (m) of the estimated position from the site, in the site's ENU axes."""
    rx, ry, rz = mci_to_pa_pos(t, gp, est[0], est[1], est[2])
    dx = rx - gp[G_SITE]
    dy = ry - gp[G_SITE + 1]
    dz = rz - gp[G_SITE + 2]
    return (dx * gp[G_E] + dy * gp[G_E + 1] + dz * gp[G_E + 2],
            dx * gp[G_N] + dy * gp[G_N + 1] + dz * gp[G_N + 2])


@njit
def _select(cands, fine, gp, ex, ny_, fallback_i, group):
    """Best candidate for the nadir map point (ex, ny_): max of the score without
    diversion minus ``penalty x distance``; fine candidates farther than G_SEL_FINE_MAX
    or whose ``C_GROUP`` is not ``group`` are ignored; ``fallback_i`` when none
    qualifies."""
    best = -1
    bs = -1e300
    for i in range(cands.shape[0]):
        if fine and cands[i, C_GROUP] != group:
            continue
        d = math.hypot(cands[i, C_X] - ex, cands[i, C_Y] - ny_)
        if fine and d > gp[G_SEL_FINE_MAX]:
            continue
        sc = cands[i, C_SCORE] - gp[G_SEL_FUEL] * cands[i, C_PEN] * d
        if sc > bs:
            bs = sc
            best = i
    if best < 0:
        return fallback_i
    return best


@njit
def _set_target(gs, px, py, pz, height):
    r = _norm3(px, py, pz)
    ux, uy, uz = px / r, py / r, pz / r
    gs[GS_TGT] = px + height * ux
    gs[GS_TGT + 1] = py + height * uy
    gs[GS_TGT + 2] = pz + height * uz
    gs[GS_TGT_UP] = ux
    gs[GS_TGT_UP + 1] = uy
    gs[GS_TGT_UP + 2] = uz
    gs[GS_RSURF] = r


@njit
def phase_begin(phase, t, est, gp, gs, cand_c, cand_f):
    """Initialise the guidance of ``phase`` at time ``t`` from the estimated state.

    Phase 3 selects the coarse site among ``cand_c`` for the current nadir point, phase 4
    the fine site among the rows of ``cand_f`` whose ``C_GROUP`` is the selected coarse
    index ``gs[GS_COARSE_I]`` (both float64[K, N_CAND]: surface point PA (m), map x,
    map y (m), score without the diversion term, diversion penalty per metre, group);
    with no candidate the nominal site (coarse) or the coarse site (fine) is kept.
    ``gs[GS_COARSE_I]`` is the row of ``cand_c``; ``gs[GS_FINE_I]`` the index of the
    fine row within its group (-1: none).
    """
    gs[GS_T_PHASE] = t
    gs[GS_STAGE] = 0.0
    gs[GS_TF] = 0.0
    gs[GS_TSWITCH] = 0.0
    if phase == PH_BRAKING:
        gs[GS_T1] = t
        braking_basis(est, gp, gs)
        return
    if phase == PH_COARSE:
        e, n = _nadir_en(t, est, gp)
        i = -1
        if cand_c.shape[0] > 0:
            i = _select(cand_c, False, gp, e, n, -1, -1.0)
        gs[GS_COARSE_I] = i
        if i >= 0:
            px, py, pz = cand_c[i, 0], cand_c[i, 1], cand_c[i, 2]
        else:
            px, py, pz = gp[G_SITE], gp[G_SITE + 1], gp[G_SITE + 2]
        gs[GS_COARSE] = px
        gs[GS_COARSE + 1] = py
        gs[GS_COARSE + 2] = pz
        _set_target(gs, px, py, pz, gp[G_H3])
        return
    if phase == PH_FINE:
        e, n = _nadir_en(t, est, gp)
        i = -1
        if cand_f.shape[0] > 0:
            i = _select(cand_f, True, gp, e, n, -1, gs[GS_COARSE_I])
        # GS_FINE_I: index within the group (the selected coarse site's fine selection)
        k = -1
        if i >= 0:
            k = 0
            for j in range(i):
                if cand_f[j, C_GROUP] == cand_f[i, C_GROUP]:
                    k += 1
        gs[GS_FINE_I] = k
        if i >= 0:
            px, py, pz = cand_f[i, 0], cand_f[i, 1], cand_f[i, 2]
        else:
            px, py, pz = gs[GS_COARSE], gs[GS_COARSE + 1], gs[GS_COARSE + 2]
        gs[GS_FINE] = px
        gs[GS_FINE + 1] = py
        gs[GS_FINE + 2] = pz
        _set_target(gs, px, py, pz, gp[G_H4])
        return
    if phase == PH_SLOW:
        _set_target(gs, gs[GS_FINE], gs[GS_FINE + 1], gs[GS_FINE + 2], gp[G_H5])
        return
    if phase == PH_FREEFALL:
        _set_target(gs, gs[GS_FINE], gs[GS_FINE + 1], gs[GS_FINE + 2], 0.0)
        return


@njit
def _bangbang_plan(dh, vdown, a_c, a_b):
    """Vertical coast-then-brake plan: from ``dh`` above the target moving down at
    ``vdown`` (m/s, negative = up), coast at net downward acceleration ``a_c`` then brake at
    ``a_b`` to stop at the target. Returns (t_coast, t_brake, v_peak)."""
    if dh <= 0.0:
        if vdown > 0.0:
            return 0.0, vdown / a_b, vdown
        return 0.0, 0.0, 0.0
    if vdown > 0.0 and vdown * vdown / (2.0 * a_b) >= dh:
        return 0.0, 2.0 * dh / vdown, vdown   # late: constant deceleration over dh
    v1 = math.sqrt((dh + vdown * vdown / (2.0 * a_c)) / (0.5 / a_c + 0.5 / a_b))
    return (v1 - vdown) / a_c, v1 / a_b, v1


@njit
def _zem_zev_gains(tgo, c1, c2, tx, ty, tz, rx, ry, rz, vx, vy, vz, gx, gy, gz):
    """``c1 ZEM / t_go^2 - c2 ZEV / t_go`` to reach the target (t, v = 0) in ``tgo`` with
    constant g (``ZEV`` written as ``-(v + g t_go)``)."""
    zx = tx - (rx + vx * tgo + 0.5 * gx * tgo * tgo)
    zy = ty - (ry + vy * tgo + 0.5 * gy * tgo * tgo)
    zz = tz - (rz + vz * tgo + 0.5 * gz * tgo * tgo)
    wx = -(vx + gx * tgo)
    wy = -(vy + gy * tgo)
    wz = -(vz + gz * tgo)
    k1 = c1 / (tgo * tgo)
    k2 = c2 / tgo
    return k1 * zx - k2 * wx, k1 * zy - k2 * wy, k1 * zz - k2 * wz


@njit
def _zem_zev(tgo, tx, ty, tz, rx, ry, rz, vx, vy, vz, gx, gy, gz):
    """E-guidance thrust acceleration to reach (t, v = 0) in ``tgo`` with constant g."""
    return _zem_zev_gains(tgo, 6.0, 2.0, tx, ty, tz, rx, ry, rz, vx, vy, vz, gx, gy, gz)


@njit
def _zem_zev_a0(tgo, tx, ty, tz, rx, ry, rz, vx, vy, vz, gx, gy, gz):
    """Minimum-energy thrust acceleration to reach (t, v = 0) in ``tgo`` with zero
    acceleration at the end: ``a = 12 ZEM / t_go^2 - 6 ZEV / t_go`` (quadratic
    acceleration profile ending at zero, so the thrust tilt fades out before the arc ends)."""
    return _zem_zev_gains(tgo, 12.0, 6.0, tx, ty, tz, rx, ry, rz, vx, vy, vz, gx, gy, gz)


@njit
def guidance_step(phase, t, est, gp, gs, cmd, scratch):
    """One guidance cycle from the estimated state ``est`` (float64[7], MCI).

    Parameters
    ----------
    phase : int
        Current phase (``PH_*``); :func:`phase_begin` must have been called for it.
    t : float
        Time, TDB s.
    est : float64[7]
        Estimated position (m), velocity (m/s) in MCI and mass (kg).
    gp, gs : float64 arrays
        Parameters (``G_*``) and guidance state (``GS_*``, updated).
    cmd : float64[4]
        Output: commanded thrust direction (MCI unit vector) and magnitude (N).
    scratch : float64[N_SCRATCH]

    Returns
    -------
    (dt, event_kind, status) : (float, int, int)
        Length of the step to hold the command (s), the event that may end the phase in
        that step (``EVK_*``; ``EVK_TIME`` means the step ends exactly at the phase end) and
        a status (``ST_OK`` or ``ST_GUIDANCE``).
    """
    gs[GS_CYCLE] += 1.0
    m = est[6]
    tmin = gp[G_TMIN]
    tmax = gp[G_TMAX]
    if phase == PH_BRAKING:
        _thrust_efficiency(t, est, gp, gs)
        p = gs[GS_P:GS_P + 5]
        tgo = gs[GS_TGO]
        first = gs[GS_NPC_IT] == 0.0
        mode = 0
        sat = p[0] >= gp[G_T_NPC_MAX] or p[0] <= tmin
        if tgo > 0.0 and tgo < gp[G_NPC_FALL]:
            mode = 3
        elif sat:
            mode = 1        # thrust at its bound: steering only, downrange free
        elif tgo > 0.0 and tgo < gp[G_NPC_FPOS]:
            mode = 4
        if mode != 3:
            maxit = int(gp[G_NPC_MAXIT0]) if first else 1
            ps = scratch[S_PSAVE:S_PSAVE + 5]
            for i in range(5):
                ps[i] = p[i]
            rn, tg, it, mused = npc_solve(t, est, p, mode, maxit, gp[G_NPC_TOL], gp, gs,
                                          scratch)
            if first and not (rn < 100.0 * gp[G_NPC_TOL]) and gs[GS_TNOM] != 0.0:
                rn, tg, it2, mused = _npc_homotopy(t, est, p, ps, mode, gp, gs, scratch)
                it += it2
            gs[GS_NPC_IT] += max(it, 1)
            if math.isfinite(rn) and tg > 0.0:
                gs[GS_TGO] = tg
                gs[GS_NPC_RES] = rn
                gs[GS_NPC_MODE] = mused
                if first and rn > 100.0 * gp[G_NPC_TOL]:
                    gs[GS_NPC_FAIL] += 1.0
            else:
                for i in range(5):
                    p[i] = ps[i]
                gs[GS_NPC_FAIL] += 1.0
        else:
            gs[GS_NPC_MODE] = 3.0
        dt = gp[G_DT_BRAKE]
        tau = t - gs[GS_T1] + 0.5 * dt
        ux, uy, uz = npc_direction(tau, p, gs)
        cmd[0] = ux
        cmd[1] = uy
        cmd[2] = uz
        cmd[3] = p[0]
        gs[GS_PREV_T] = t
        gs[GS_PREV_T_N] = min(max(p[0], tmin), tmax)
        for i in range(7):
            gs[GS_PREV_X + i] = est[i]
        # count down the predicted time to go between solves
        return dt, EVK_HEIGHT, ST_OK

    rx, ry, rz, vx, vy, vz = _state_pa(t, gp, est)
    gx, gy, gz = _geff_pa(gp, rx, ry, rz, vx, vy, vz)

    if phase == PH_ADJUST:
        # Fast adjustment: null the horizontal surface velocity by h2 with the thrust
        # vertical there. Fuel-optimal structure (bang-bang in the tilt-limited sense):
        # decelerate hard at the largest tilt from which the rate limit can still bring the
        # thrust vertical by h2, then rotate to vertical at minimum thrust, with the tilt
        # chosen so that the rotation itself removes the rest of the horizontal speed:
        # at minimum thrust a rotation from tilt psi at rate k w removes
        # dv = (T_min / m) (1 - cos psi) / (k w).
        r = _norm3(rx, ry, rz)
        ux, uy, uz = rx / r, ry / r, rz / r
        vz_ = vx * ux + vy * uy + vz * uz
        hx = vx - vz_ * ux
        hy = vy - vz_ * uy
        hz = vz - vz_ * uz
        vh = _norm3(hx, hy, hz)
        g = -(gx * ux + gy * uy + gz * uz)
        ghx = gx + g * ux      # horizontal part of gravity (curvature, rotation)
        ghy = gy + g * uy
        ghz = gz + g * uz
        dh = r - gp[G_RSITE] - gp[G_H2]
        amin = tmin / m
        amax = tmax / m
        vd = -vz_
        # the rotation follows the rate limit (90 % of it); whether it can still finish
        # is judged with the shortest possible time to h2 (free fall) and 70 % of the rate
        krot = 0.95 * gp[G_RATE]
        kplan = 0.85 * gp[G_RATE]
        if g > 1e-6:
            tgo = (math.sqrt(vd * vd + 2.0 * g * max(dh, 0.0)) - vd) / g
        elif vd > 1e-3:
            tgo = max(dh, 0.0) / vd
        else:
            tgo = 1e3
        dt = gp[G_DT_COAST]
        if tgo < 4.0 * dt:
            dt = gp[G_DT_TERM]
        psi_r = kplan * max(tgo - 2.0 * dt, 0.0)
        if psi_r > 0.5 * math.pi:
            psi_r = 0.5 * math.pi
        # present tilt of the applied thrust (the rate limit starts from it)
        psi_cur = psi_r
        if gs[GS_INIT_DIR] != 0.0:
            qx, qy, qz = mci_to_pa_pos(t, gp, gs[GS_DIR], gs[GS_DIR + 1], gs[GS_DIR + 2])
            cq = (qx * ux + qy * uy + qz * uz) / _norm3(qx, qy, qz)
            psi_cur = math.acos(max(min(cq, 1.0), -1.0))
        if vh <= amin * (1.0 - math.cos(psi_cur)) / krot:
            # rotate to vertical at minimum thrust; this tilt removes exactly vh
            c = 1.0 - vh * krot / amin
            psi = math.acos(max(min(c, 1.0), -1.0))
            a_t = amin
        else:
            # decelerate at the largest admissible tilt, but not so hard that the rotation
            # that must follow would overshoot: keep vh >= dv_rot(tilt) after this step
            psi = psi_r
            stepr = gp[G_RATE] * dt
            psi_n = min(max(psi_r, psi_cur - stepr), psi_cur + stepr)
            need = vh - amin * (1.0 - math.cos(psi_n)) / krot
            sp_ = math.sin(0.5 * (psi_n + psi_cur))
            a_t = amax
            if sp_ > 0.05:
                a_t = min(max(need / (sp_ * dt), amin), amax)
        # the coarse hover may already need braking: enough vertical thrust for it
        a_b = gp[G_KB] * amax - g
        dh3 = r - gp[G_RSITE] - gp[G_H3]
        if a_b > 0.0 and vd > 0.0:
            a_req = vd * vd / (2.0 * max(dh3, 1.0))
            if a_req > a_b:
                cp = math.cos(psi)
                if cp > 1e-3 and a_t * cp < g + a_req:
                    a_t = min((g + a_req) / cp, amax)
        if vh > 1e-9:
            ex, ey, ez = -hx / vh, -hy / vh, -hz / vh
        else:
            ex, ey, ez = 0.0, 0.0, 0.0
        sp = math.sin(psi)
        cp = math.cos(psi)
        tx = m * (a_t * (sp * ex + cp * ux) - ghx)
        ty = m * (a_t * (sp * ey + cp * uy) - ghy)
        tz = m * (a_t * (sp * ez + cp * uz) - ghz)
        tn = _norm3(tx, ty, tz)
        if tn <= 0.0:
            tx, ty, tz, tn = ux * tmin, uy * tmin, uz * tmin, tmin
        dx_, dy_, dz_ = pa_to_mci_dir(t, gp, tx / tn, ty / tn, tz / tn)
        cmd[0] = dx_
        cmd[1] = dy_
        cmd[2] = dz_
        cmd[3] = tn
        return dt, EVK_HEIGHT, ST_OK

    if phase == PH_FREEFALL:
        cmd[0] = gs[GS_DIR]
        cmd[1] = gs[GS_DIR + 1]
        cmd[2] = gs[GS_DIR + 2]
        cmd[3] = 0.0
        return gp[G_DT_TERM], EVK_TOUCH, ST_OK

    # phases 3-5: coast arc then E-guidance braking arc to the hover point
    tgx, tgy, tgz = gs[GS_TGT], gs[GS_TGT + 1], gs[GS_TGT + 2]
    ux, uy, uz = gs[GS_TGT_UP], gs[GS_TGT_UP + 1], gs[GS_TGT_UP + 2]
    g = -(gx * ux + gy * uy + gz * uz)
    amax = tmax / m
    amin = tmin / m
    status = ST_OK
    if gs[GS_STAGE] == 0.0:
        dh = (rx - tgx) * ux + (ry - tgy) * uy + (rz - tgz) * uz
        vz_ = vx * ux + vy * uy + vz * uz
        vd = -vz_
        a_b = gp[G_KB] * amax - g
        if a_b < 0.05:
            a_b = 0.05
            status = ST_GUIDANCE
        a_c = g - amin
        degenerate = a_c < 1e-3
        if degenerate:
            a_c = 1e-3
        tc, tb, vpk = _bangbang_plan(dh, vd, a_c, a_b)
        tgo = tc + tb
        ahx = ahy = ahz = 0.0
        stilt = math.sin(gp[G_TILT_MAX])
        ttilt = math.tan(gp[G_TILT_MAX])
        amin_v = amin
        # horizontal offset from the target and horizontal velocity (for the capped time-to-go)
        ddx, ddy, ddz = rx - tgx, ry - tgy, rz - tgz
        dv_ = ddx * ux + ddy * uy + ddz * uz
        d_h = _norm3(ddx - dv_ * ux, ddy - dv_ * uy, ddz - dv_ * uz)
        v_h = _norm3(vx - vz_ * ux, vy - vz_ * uy, vz - vz_ * uz)
        for _ in range(2):
            # horizontal: over the target, at rest and with zero acceleration when the
            # braking arc starts, so the thrust is vertical when it rises to braking
            # level (the rate limit could not remove a tilt quickly then)
            # (the time-to-go floor bounds the gains 12/t^2, 6/t against estimate errors)
            tgo_h = max(tc, 3.0)
            if degenerate:
                # the tilted minimum thrust holds the lander up (no vertical coast plan):
                # time the divert by itself - stop, then cover the offset at the divert
                # acceleration, with margin - instead of the unbounded coast time, whose
                # small gains let the lander drift past the target and float above it
                a_hd = 0.5 * amax * stilt
                t_h = v_h / a_hd + 2.0 * math.sqrt((d_h + 0.5 * v_h * v_h / a_hd) / a_hd)
                tgo_h = max(min(tgo_h, 2.0 * t_h), 3.0)
            if tgo > 1e-3:
                ax_, ay_, az_ = _zem_zev_a0(tgo_h, tgx, tgy, tgz, rx, ry, rz, vx, vy, vz, gx, gy, gz)
                # horizontal part only (the vertical follows the bang-bang plan)
                av_ = ax_ * ux + ay_ * uy + az_ * uz
                ahx = ax_ - av_ * ux
                ahy = ay_ - av_ * uy
                ahz = az_ - av_ * uz
            ah = _norm3(ahx, ahy, ahz)
            ah_max = 0.5 * amax * stilt      # diversions use at most half the thrust
            if ah > ah_max:
                ahx *= ah_max / ah
                ahy *= ah_max / ah
                ahz *= ah_max / ah
                ah = ah_max
            if ah <= amin * stilt:
                amin_v = math.sqrt(max(amin * amin - ah * ah, 0.0))   # tilt the minimum thrust
            else:
                amin_v = ah / ttilt        # more thrust, tilt held at the maximum
            a_c = g - amin_v
            if a_c < 1e-3:
                a_c = 1e-3
                degenerate = True
            tc, tb, vpk = _bangbang_plan(dh, vd, a_c, a_b)
            tgo = tc + tb
        dt = gp[G_DT_COAST]
        if tc < 0.5 * gp[G_DT_TERM]:
            gs[GS_STAGE] = 1.0
            gs[GS_TF] = t + max(tgo, 2.0 * gp[G_DT_TERM])
            gs[GS_TSWITCH] = t
            gs[GS_TMARG] = min(0.5 * tb, 1.5)
        else:
            if tc < dt:
                dt = tc        # coast exactly to the planned start of the braking arc
            tx = m * (ahx + amin_v * ux)
            ty = m * (ahy + amin_v * uy)
            tz = m * (ahz + amin_v * uz)
            tn = _norm3(tx, ty, tz)
            if tn > tmax:
                tx *= tmax / tn
                ty *= tmax / tn
                tz *= tmax / tn
                tn = tmax
            if tn < 1e-9 * tmin:
                tx, ty, tz, tn = ux * tmin, uy * tmin, uz * tmin, tmin
            elif tn < tmin:
                tn = tmin    # rounding below T_min: same direction, minimum thrust
            dx_, dy_, dz_ = pa_to_mci_dir(t, gp, tx / tn, ty / tn, tz / tn)
            cmd[0] = dx_
            cmd[1] = dy_
            cmd[2] = dz_
            cmd[3] = tn
            if t + dt > gs[GS_T_PHASE] + gp[G_MAX_PHASE_S]:
                status = ST_GUIDANCE
            return dt, EVK_NONE, status
    # braking arc
    tgo = gs[GS_TF] - t
    dt = gp[G_DT_TERM]
    if tgo < 5.0 * dt:
        dt = 0.5 * dt          # finer steps at the end: less thrust error held per step
    evk = EVK_NONE
    if tgo <= dt * (1.0 + 1e-9):
        dt = tgo
        evk = EVK_TIME
    if tgo > gp[G_THOLD]:
        # vertical: E-guidance to the hover point at t_f
        bx, by, bz = _zem_zev(tgo, tgx, tgy, tgz, rx, ry, rz, vx, vy, vz, gx, gy, gz)
        av_ = bx * ux + by * uy + bz * uz
        # horizontal: E-guidance finishing tmarg before t_f, then velocity nulling
        tgo_h = tgo - gs[GS_TMARG]
        if tgo_h > 0.5:
            hx_, hy_, hz_ = _zem_zev_a0(tgo_h, tgx, tgy, tgz, rx, ry, rz, vx, vy, vz, gx, gy, gz)
        else:
            k = 1.0 / max(tgo, 0.5)
            hx_ = -vx * k - gx
            hy_ = -vy * k - gy
            hz_ = -vz * k - gz
        ah_ = hx_ * ux + hy_ * uy + hz_ * uz
        hx_ -= ah_ * ux
        hy_ -= ah_ * uy
        hz_ -= ah_ * uz
        # the braking arc is for the vertical: horizontal corrections limited to a tilt
        # of the maximum tilt / 3 (10 deg by default), which the rate limit follows
        hn = _norm3(hx_, hy_, hz_)
        hmax = math.tan(gp[G_TILT_MAX] / 3.0) * max(av_, 0.1)
        if hn > hmax:
            hx_ *= hmax / hn
            hy_ *= hmax / hn
            hz_ *= hmax / hn
        ax_ = av_ * ux + hx_
        ay_ = av_ * uy + hy_
        az_ = av_ * uz + hz_
        gs[GS_ACMD] = ax_
        gs[GS_ACMD + 1] = ay_
        gs[GS_ACMD + 2] = az_
    else:
        # last instants: null the velocity only (the position gain 6/t_go^2 would amplify
        # noise); a = -v / t_go - g brings v to 0 at t_f
        k = 1.0 / max(tgo, 1e-3)
        ax_ = -vx * k - gx
        ay_ = -vy * k - gy
        az_ = -vz * k - gz
    tx = m * ax_
    ty = m * ay_
    tz = m * az_
    tn = _norm3(tx, ty, tz)
    if tn <= 0.0:
        tx, ty, tz, tn = ux * tmin, uy * tmin, uz * tmin, tmin
    dx_, dy_, dz_ = pa_to_mci_dir(t, gp, tx / tn, ty / tn, tz / tn)
    cmd[0] = dx_
    cmd[1] = dy_
    cmd[2] = dz_
    cmd[3] = tn
    return dt, evk, status


# ============================================================================ engine
@njit
def engine_apply(cmd, dt, gp, tp, gs, noise, applied):
    """Apply the onboard limits and the truth engine errors to a guidance command.

    Onboard: magnitude clipped to [T_min, T_max] (0 stays 0: engine off); direction
    rotated from the last applied direction towards the command by at most
    ``rate * dt``. Truth: ``T_true = T (1 + scale + sigma * noise) + bias`` (not below 0),
    direction rotated by the misalignment matrix.

    Parameters
    ----------
    cmd : float64[4]
        Direction (MCI unit) and magnitude (N) from :func:`guidance_step`.
    noise : float
        Standard normal draw for this cycle (0 for none).
    applied : float64[6]
        Output: true thrust vector (N, MCI), true magnitude, commanded (clipped)
        magnitude, saturation flag (1 if clipped).

    Returns
    -------
    float
        True mass flow, kg/s.
    """
    T = cmd[3]
    sat = 0.0
    if T > 0.0:
        if T > gp[G_TMAX]:
            T = gp[G_TMAX]
            sat = 1.0
        elif T < gp[G_TMIN]:
            T = gp[G_TMIN]
            sat = 1.0
    cx, cy, cz = cmd[0], cmd[1], cmd[2]
    cn = _norm3(cx, cy, cz)
    cx /= cn
    cy /= cn
    cz /= cn
    if gs[GS_INIT_DIR] == 0.0:
        dx, dy, dz = cx, cy, cz
        gs[GS_INIT_DIR] = 1.0
    else:
        px, py, pz = gs[GS_DIR], gs[GS_DIR + 1], gs[GS_DIR + 2]
        cosang = px * cx + py * cy + pz * cz
        if cosang > 1.0:
            cosang = 1.0
        if cosang < -1.0:
            cosang = -1.0
        ang = math.acos(cosang)
        lim = gp[G_RATE] * dt
        if T > 0.0 and ang > lim and ang > 1e-12:
            # rotate p towards c by lim in their common plane
            kx = py * cz - pz * cy
            ky = pz * cx - px * cz
            kz = px * cy - py * cx
            kn = _norm3(kx, ky, kz)
            if kn < 1e-12:  # opposite directions: any perpendicular axis
                kx, ky, kz = -py, px, 0.0
                kn = _norm3(kx, ky, kz)
                if kn < 1e-12:
                    kx, ky, kz = 0.0, -pz, py
                    kn = _norm3(kx, ky, kz)
            dx, dy, dz = _rodrigues(px, py, pz, kx / kn, ky / kn, kz / kn, lim)
        elif T > 0.0:
            dx, dy, dz = cx, cy, cz
        else:
            dx, dy, dz = px, py, pz
    gs[GS_DIR] = dx
    gs[GS_DIR + 1] = dy
    gs[GS_DIR + 2] = dz
    if T > 0.0:
        Tt = T * (1.0 + tp[T_SCALE] + tp[T_NOISE] * noise) + tp[T_BIAS]
        if Tt < 0.0:
            Tt = 0.0
    else:
        Tt = 0.0
    b = T_MIS
    mx = tp[b] * dx + tp[b + 1] * dy + tp[b + 2] * dz
    my = tp[b + 3] * dx + tp[b + 4] * dy + tp[b + 5] * dz
    mz = tp[b + 6] * dx + tp[b + 7] * dy + tp[b + 8] * dz
    applied[0] = Tt * mx
    applied[1] = Tt * my
    applied[2] = Tt * mz
    applied[3] = Tt
    applied[4] = T
    applied[5] = sat
    return Tt / tp[T_VE]


# =========================================================================== truth
@njit
def _deriv7(t, x, y, z, vx, vy, vz, m, tx, ty, tz, mdot, fa, work, gt=None):
    if gt is None:
        ax, ay, az = accel_mci(t, x, y, z, vx, vy, vz, m, fa, work)
    else:
        ax, ay, az = accel_mci_table(t, x, y, z, vx, vy, vz, m, fa, work, gt)
    im = 1.0 / m
    return ax + tx * im, ay + ty * im, az + tz * im, -mdot


@njit
def truth_rk4(t, y, dt, tx, ty, tz, mdot, fa, work, out, gt=None):
    """RK4 step of the truth 7-state with the thrust vector (N, MCI) and mass flow (kg/s)
    held over the step. ``gt``: optional :data:`lunarmc.core.gravity_table.GravityTable` of
    the truth's SH field (None: the exact :func:`~lunarmc.core.forces.accel_mci`)."""
    x, yy, z, vx, vy, vz, m = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
    h2 = 0.5 * dt
    a1x, a1y, a1z, m1 = _deriv7(t, x, yy, z, vx, vy, vz, m, tx, ty, tz, mdot, fa, work, gt)
    a2x, a2y, a2z, m2 = _deriv7(t + h2, x + h2 * vx, yy + h2 * vy, z + h2 * vz,
                                vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z, m + h2 * m1,
                                tx, ty, tz, mdot, fa, work, gt)
    b3x = vx + h2 * a2x
    b3y = vy + h2 * a2y
    b3z = vz + h2 * a2z
    a3x, a3y, a3z, m3 = _deriv7(t + h2, x + h2 * (vx + h2 * a1x), yy + h2 * (vy + h2 * a1y),
                                z + h2 * (vz + h2 * a1z), b3x, b3y, b3z, m + h2 * m2,
                                tx, ty, tz, mdot, fa, work, gt)
    a4x, a4y, a4z, m4 = _deriv7(t + dt, x + dt * b3x, yy + dt * b3y, z + dt * b3z,
                                vx + dt * a3x, vy + dt * a3y, vz + dt * a3z, m + dt * m3,
                                tx, ty, tz, mdot, fa, work, gt)
    h6 = dt / 6.0
    b2x = vx + h2 * a1x
    b2y = vy + h2 * a1y
    b2z = vz + h2 * a1z
    b4x = vx + dt * a3x
    b4y = vy + dt * a3y
    b4z = vz + dt * a3z
    out[0] = x + h6 * (vx + 2.0 * (b2x + b3x) + b4x)
    out[1] = yy + h6 * (vy + 2.0 * (b2y + b3y) + b4y)
    out[2] = z + h6 * (vz + 2.0 * (b2z + b3z) + b4z)
    out[3] = vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
    out[4] = vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
    out[5] = vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
    out[6] = m + h6 * (m1 + 2.0 * (m2 + m3) + m4)


@njit
def event_value(phase, kind, t, y, off, gp, gs):
    """Event function of the phase end: estimated height above h1 (phase 1; or 10 x the
    surface speed above v1/2 if smaller: a braking that over-brakes ends there), above h2
    (phase 2); truth height above the touchdown surface (phase 6)."""
    if kind == EVK_TOUCH:
        return _norm3(y[0], y[1], y[2]) - gs[GS_RSURF]
    x = y[0] + off[0]
    yy = y[1] + off[1]
    z = y[2] + off[2]
    if phase == PH_BRAKING:
        eh, ev = _npc_events(t, gp, x, yy, z, y[3] + off[3], y[4] + off[4], y[5] + off[5])
        return min(eh, 10.0 * ev)
    return _norm3(x, yy, z) - gp[G_RSITE] - gp[G_H2]


@njit
def advance(phase, kind, t, y, dt, applied, mdot, off, fa, work, gp, gs, y_out, gt=None):
    """Advance the truth by one step with the thrust held; stop exactly at the event.

    ``kind`` is the event kind of the step (:func:`guidance_step`). For height/touchdown
    events, if the event function changes sign over the step the step is re-taken from
    ``y`` with a shorter length found by the Illinois method on the re-stepped states
    (no interpolation, no overshoot; tolerance 1e-6 m). ``gt`` as in :func:`truth_rk4`.

    Returns
    -------
    (dt_taken, hit) : (float, bool)
    """
    truth_rk4(t, y, dt, applied[0], applied[1], applied[2], mdot, fa, work, y_out, gt)
    if kind == EVK_TIME:
        return dt, True
    if kind == EVK_NONE:
        return dt, False
    g0 = event_value(phase, kind, t, y, off, gp, gs)
    g1 = event_value(phase, kind, t + dt, y_out, off, gp, gs)
    if g0 <= 0.0:
        # already at/below the boundary at the step start: end immediately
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
        truth_rk4(t, y, tau, applied[0], applied[1], applied[2], mdot, fa, work, y_out, gt)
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


# ==================================================================== phase checks
@njit
def _surface_state(t, y, gp, gs, phase):
    rx, ry, rz = mci_to_pa_pos(t, gp, y[0], y[1], y[2])
    vx, vy, vz = mci_to_pa_vel(t, gp, y[0], y[1], y[2], y[3], y[4], y[5])
    r = _norm3(rx, ry, rz)
    ux, uy, uz = rx / r, ry / r, rz / r
    vz_ = vx * ux + vy * uy + vz * uz
    vh = _norm3(vx - vz_ * ux, vy - vz_ * uy, vz - vz_ * uz)
    if phase <= PH_ADJUST:
        rs = gp[G_RSITE]
    else:
        rs = gs[GS_RSURF] - 0.0
    return rx, ry, rz, vx, vy, vz, r - rs, vz_, vh


@njit
def phase_end(phase, t, y, m_start, gp, gs, ev):
    """Record the end state of ``phase`` in ``ev[phase]`` and check its terminal condition.

    Checks (truth state, surface-relative velocity):

    * braking: ``E_C1 = |h - h1|`` <= tol_h1, ``E_C2 = |speed - v1|`` <= tol_v1;
    * adjustment: ``E_C1 = v_h`` <= tol_vh2, ``E_C2`` = thrust tilt (deg) <= tol_tilt2;
    * coarse / fine hover: ``E_C1 = |v|`` <= tol_v, ``E_C2 = |h - h_target|`` <= tol_h,
      ``E_C3`` = horizontal miss of the hover point <= tol_pos;
    * slow descent: ``E_C1 = |v|`` <= tol_v5, ``E_C2 = |h - h5|`` <= tol_h5, ``E_C3`` miss;
    * free fall: ``E_C1`` = vertical, ``E_C2`` = horizontal touchdown speed, within limits.

    Returns
    -------
    bool
        True when the condition is met.
    """
    rx, ry, rz, vx, vy, vz, h, vz_, vh = _surface_state(t, y, gp, gs, phase)
    e = ev[phase]
    e[E_T1] = t
    e[E_H] = h
    e[E_SPEED] = _norm3(vx, vy, vz)
    e[E_VH] = vh
    e[E_VZ] = vz_
    e[E_M] = y[6]
    e[E_FUEL] = m_start - y[6]
    e[E_R] = rx
    e[E_R + 1] = ry
    e[E_R + 2] = rz
    e[E_V] = vx
    e[E_V + 1] = vy
    e[E_V + 2] = vz
    e[E_DONE] = 1.0
    e[E_TSWITCH] = gs[GS_TSWITCH]
    # thrust tilt from the local vertical (last applied direction, PA)
    dx, dy, dz = mci_to_pa_pos(t, gp, gs[GS_DIR], gs[GS_DIR + 1], gs[GS_DIR + 2])
    r = _norm3(rx, ry, rz)
    c = (dx * rx + dy * ry + dz * rz) / (r * _norm3(dx, dy, dz))
    if c > 1.0:
        c = 1.0
    if c < -1.0:
        c = -1.0
    e[E_TILT] = math.degrees(math.acos(c))
    ok = True
    if phase == PH_BRAKING:
        e[E_C1] = abs(h - gp[G_H1])
        e[E_C2] = abs(e[E_SPEED] - gp[G_V1])
        ok = e[E_C1] <= gp[G_TOL_H1] and e[E_C2] <= gp[G_TOL_V1]
    elif phase == PH_ADJUST:
        e[E_C1] = vh
        e[E_C2] = e[E_TILT]
        ok = vh <= gp[G_TOL_VH2] and e[E_TILT] <= gp[G_TOL_TILT2]
    elif phase == PH_FREEFALL:
        e[E_C1] = -vz_
        e[E_C2] = vh
        ok = -vz_ <= gp[G_TD_VZ] and vh <= gp[G_TD_VH]
    else:
        if phase == PH_COARSE:
            ht = gp[G_H3]
            tv = gp[G_TOL_V3]
            th = gp[G_TOL_H3]
        elif phase == PH_FINE:
            ht = gp[G_H4]
            tv = gp[G_TOL_V4]
            th = gp[G_TOL_H4]
        else:
            ht = gp[G_H5]
            tv = gp[G_TOL_V5]
            th = gp[G_TOL_H5]
        ex = rx - gs[GS_TGT]
        ey = ry - gs[GS_TGT + 1]
        ez = rz - gs[GS_TGT + 2]
        ux, uy, uz = gs[GS_TGT_UP], gs[GS_TGT_UP + 1], gs[GS_TGT_UP + 2]
        d_up = ex * ux + ey * uy + ez * uz
        miss = _norm3(ex - d_up * ux, ey - d_up * uy, ez - d_up * uz)
        e[E_C1] = e[E_SPEED]
        e[E_C2] = abs(h - ht)
        e[E_C3] = miss
        ok = e[E_C1] <= tv and e[E_C2] <= th and miss <= gp[G_TOL_POS]
    e[E_OK] = 1.0 if ok else 0.0
    return ok


# ======================================================================= whole descent
@njit
def _record(rec, k, t, tel, y, applied, phase, mdot):
    if k >= rec.shape[0]:
        return
    rec[k, R_T] = t
    rec[k, R_TEL] = tel
    for i in range(7):
        rec[k, R_X + i] = y[i]
    rec[k, R_THRUST] = applied[3]
    if applied[3] > 0.0:
        rec[k, R_DIR] = applied[0] / applied[3]
        rec[k, R_DIR + 1] = applied[1] / applied[3]
        rec[k, R_DIR + 2] = applied[2] / applied[3]
    else:
        rec[k, R_DIR] = 0.0
        rec[k, R_DIR + 1] = 0.0
        rec[k, R_DIR + 2] = 0.0
    rec[k, R_PHASE] = phase
    rec[k, R_TCMD] = applied[4]
    rec[k, R_MDOT] = mdot
    rec[k, R_SAT] = applied[5]


# loop state of a descent in flight (float64[N_LS]): what run_descent keeps between steps
LS_T0 = 0             #: ignition time, TDB s
LS_T = 1              #: current time, TDB s
LS_TEL = 2            #: time since ignition, s (full resolution)
LS_PHASE = 3
LS_STATUS = 4
LS_FAIL_PHASE = 5
LS_KROW = 6           #: trajectory rows written
LS_NSTEP = 7          #: integration steps taken
LS_KCYC = 8           #: guidance cycles
LS_M_PHASE = 9        #: mass at the start of the phase, kg
LS_T_SUM = 10         #: integral of thrust over the phase, N s
LS_TMIN = 11
LS_TMAX = 12
LS_SAT = 13           #: saturated time in the phase, s
LS_NPC_MAXRES = 14
LS_FORCE_REC = 15     #: 1: record the next step whatever rec_every says
LS_DONE = 16          #: 1 once the descent has ended
N_LS = 17


@njit
def descent_buffers():
    """The caller's buffers of :func:`descent_step`: ``(ls, y, yn, est, off, cmd, applied,
    scratch)`` (``N_LS``, 7, 7, 7, 7, 4, 6, ``N_SCRATCH``)."""
    return (np.zeros(N_LS), np.empty(7), np.empty(7), np.empty(7), np.empty(7), np.empty(4), np.zeros(6),
            np.zeros(N_SCRATCH))


@njit
def descent_begin(t0, x0, gp, gs, cand_c, cand_f, nav_err, ev, ls, y, est):
    """Start a descent from ``x0`` at ``t0``: fill the loop state ``ls`` (``LS_*``) and the
    truth ``y``, begin the braking phase on the estimate ``est`` (see :func:`run_descent`)."""
    for i in range(7):
        y[i] = x0[i]
    for i in range(ev.shape[0]):
        for j in range(ev.shape[1]):
            ev[i, j] = 0.0
    for i in range(N_LS):
        ls[i] = 0.0
    ls[LS_T0] = t0
    ls[LS_T] = t0
    ls[LS_PHASE] = PH_BRAKING
    ls[LS_STATUS] = ST_OK
    ls[LS_FAIL_PHASE] = -1.0
    ls[LS_TMIN] = 1e300
    ls[LS_FORCE_REC] = 1.0
    for i in range(7):
        est[i] = y[i] + nav_err[0, i]
    phase_begin(PH_BRAKING, t0, est, gp, gs, cand_c, cand_f)
    ev[PH_BRAKING, E_T0] = t0
    ls[LS_M_PHASE] = y[6]


@njit
def descent_step(fa, work, gp, tp, gs, cand_c, cand_f, nav_err, thr_noise, rec, rec_every, ev,
                 ls, y, yn, est, off, cmd, applied, scratch, gt=None):
    """One guidance cycle of a descent begun with :func:`descent_begin`: guidance on the
    estimate, engine, one integration step (with event location), the failure checks and the
    phase change. Returns True once the descent has ended (touchdown or failure); then call
    :func:`descent_end`. ``y``, ``yn``, ``est``, ``off`` (7), ``cmd`` (4), ``applied`` (6) and
    ``scratch`` (N_SCRATCH) are the caller's buffers, kept between calls; ``gt`` as in
    :func:`truth_rk4`."""
    if ls[LS_DONE] != 0.0:
        return True
    t0 = ls[LS_T0]
    t = ls[LS_T]
    tel = ls[LS_TEL]
    phase = int(ls[LS_PHASE])
    status = int(ls[LS_STATUS])
    fail_phase = int(ls[LS_FAIL_PHASE])
    krow = int(ls[LS_KROW])
    nstep = int(ls[LS_NSTEP])
    kcyc = int(ls[LS_KCYC])
    m_phase = ls[LS_M_PHASE]
    t_sum = ls[LS_T_SUM]
    tmin_p = ls[LS_TMIN]
    tmax_p = ls[LS_TMAX]
    sat_p = ls[LS_SAT]
    npc_maxres = ls[LS_NPC_MAXRES]
    force_rec = ls[LS_FORCE_REC] != 0.0
    nerr = nav_err.shape[0]
    nthr = thr_noise.shape[0]
    mdry = gp[G_MDRY]
    done = True
    while True:  # one pass: `break` ends the descent
        row_err = kcyc % nerr
        for i in range(7):
            off[i] = nav_err[row_err, i]
            est[i] = y[i] + off[i]
        dt, kind, gst = guidance_step(phase, t, est, gp, gs, cmd, scratch)
        if phase == PH_BRAKING and gs[GS_NPC_RES] > npc_maxres and gs[GS_NPC_MODE] != 3.0:
            npc_maxres = gs[GS_NPC_RES]
        if gst != ST_OK and status == ST_OK:
            status = gst
            fail_phase = phase
            if gst == ST_GUIDANCE:
                break
        if not (dt > 0.0):
            dt = 1e-3
        noise = thr_noise[kcyc % nthr]
        mdot = engine_apply(cmd, dt, gp, tp, gs, noise, applied)
        kcyc += 1
        if force_rec or nstep % rec_every == 0:
            _record(rec, krow, t, tel, y, applied, phase, mdot)
            krow += 1
            force_rec = False
        dtt, hit = advance(phase, kind, t, y, dt, applied, mdot, off, fa, work, gp, gs, yn, gt)
        nstep += 1
        t_sum += applied[3] * dtt
        if dtt > 0.0:
            if applied[3] < tmin_p:
                tmin_p = applied[3]
            if applied[3] > tmax_p:
                tmax_p = applied[3]
        if applied[5] > 0.0:
            sat_p += dtt
        tel += dtt
        t = t0 + tel
        for i in range(7):
            y[i] = yn[i]
        if not math.isfinite(y[0] + y[3] + y[6]):
            status = ST_NUMERICAL
            fail_phase = phase
            break
        if y[6] <= mdry:
            status = ST_FUEL
            fail_phase = phase
            break
        if t - t0 > gp[G_TIMEOUT]:
            status = ST_TIMEOUT
            fail_phase = phase
            break
        # ground contact before the free fall
        if phase < PH_FREEFALL:
            rs = gp[G_RSITE] if phase <= PH_ADJUST else gs[GS_RSURF]
            if _norm3(y[0], y[1], y[2]) < rs:
                status = ST_CRASH
                fail_phase = phase
                break
        if hit:
            ok = phase_end(phase, t, y, m_phase, gp, gs, ev)
            dur = t - ev[phase, E_T0]
            ev[phase, E_TMEAN] = t_sum / dur if dur > 0.0 else applied[3]
            ev[phase, E_TMIN] = tmin_p if tmin_p < 1e299 else 0.0
            ev[phase, E_TMAX] = tmax_p
            ev[phase, E_SAT] = sat_p
            if not ok and status == ST_OK:
                status = ST_CRASH if phase == PH_FREEFALL else ST_CONSTRAINT
                fail_phase = phase
            force_rec = True
            if phase == PH_FREEFALL:
                break
            phase += 1
            for i in range(7):
                est[i] = y[i] + off[i]
            phase_begin(phase, t, est, gp, gs, cand_c, cand_f)
            ev[phase, E_T0] = t
            m_phase = y[6]
            t_sum = 0.0
            tmin_p = 1e300
            tmax_p = 0.0
            sat_p = 0.0
        done = False
        break
    ls[LS_T] = t
    ls[LS_TEL] = tel
    ls[LS_PHASE] = phase
    ls[LS_STATUS] = status
    ls[LS_FAIL_PHASE] = fail_phase
    ls[LS_KROW] = krow
    ls[LS_NSTEP] = nstep
    ls[LS_KCYC] = kcyc
    ls[LS_M_PHASE] = m_phase
    ls[LS_T_SUM] = t_sum
    ls[LS_TMIN] = tmin_p
    ls[LS_TMAX] = tmax_p
    ls[LS_SAT] = sat_p
    ls[LS_NPC_MAXRES] = npc_maxres
    ls[LS_FORCE_REC] = 1.0 if force_rec else 0.0
    ls[LS_DONE] = 1.0 if done else 0.0
    return done


@njit
def descent_end(rec, info, ls, y, applied):
    """Write the final trajectory row (engine off) and ``info`` of an ended descent."""
    krow = int(ls[LS_KROW])
    if krow < rec.shape[0]:
        for i in range(6):
            applied[i] = 0.0
        _record(rec, krow, ls[LS_T], ls[LS_TEL], y, applied, int(ls[LS_PHASE]), 0.0)
        krow += 1
        ls[LS_KROW] = krow
    info[I_STATUS] = ls[LS_STATUS]
    info[I_FAIL_PHASE] = ls[LS_FAIL_PHASE]
    info[I_NROWS] = min(krow, rec.shape[0])
    info[I_T_END] = ls[LS_T]
    info[I_PHASE] = ls[LS_PHASE]
    info[I_NPC_MAXRES] = ls[LS_NPC_MAXRES]
    info[I_STEPS] = ls[LS_NSTEP]
    info[I_TEL] = ls[LS_TEL]


@njit
def run_descent(t0, x0, fa, work, gp, tp, gs, cand_c, cand_f, nav_err, thr_noise, rec,
                rec_every, ev, info, gt=None):
    """Fly the whole closed-loop descent from ``x0`` at ``t0`` (one call, no Python objects):
    :func:`descent_begin`, :func:`descent_step` until it reports the end, :func:`descent_end`.

    Parameters
    ----------
    t0 : float
        Ignition time, TDB s.
    x0 : float64[7]
        Truth state at ignition (MCI m, m/s; kg).
    fa, work : ForceArrays and its scratch buffer
        Truth force model (:func:`lunarmc.core.forces.accel_mci`).
    gp, tp : float64[N_GP], float64[N_TP]
        Guidance/onboard parameters and truth engine errors.
    gs : float64[N_GS]
        Guidance state; ``gs[GS_P:GS_P+5]`` holds the initial braking parameters and
        ``gs[GS_TGO]`` their predicted time to go (from the start geometry).
    cand_c, cand_f : float64[K, N_CAND]
        Coarse and fine site candidates (see :func:`phase_begin`).
    nav_err : float64[K, 7]
        Navigation error added to the truth to form the estimate, row ``k % K`` at guidance
        cycle ``k`` (zeros for perfect navigation).
    thr_noise : float64[L]
        Standard normal draws for the thrust noise, ``k % L`` at cycle ``k``.
    rec : float64[N, N_REC]
        Trajectory rows: the state at the start of a step and the thrust held over it,
        for every ``rec_every``-th step, the first step of each phase, and the final state
        (thrust 0). Rows beyond ``N`` are dropped (``info[I_NROWS]`` tells how many).
    ev : float64[N_PHASES, N_EV]
        Per-phase summary (see ``E_*``).
    info : float64[N_INFO]
        ``I_STATUS`` (``ST_*``), ``I_FAIL_PHASE``, ``I_NROWS``, ``I_T_END``, ...
    gt : GravityTable, optional
        Tabulated truth SH field along the corridor (:mod:`lunarmc.core.gravity_table`);
        None (default): the exact sum.
    """
    ls, y, yn, est, off, cmd, applied, scratch = descent_buffers()
    descent_begin(t0, x0, gp, gs, cand_c, cand_f, nav_err, ev, ls, y, est)
    while not descent_step(fa, work, gp, tp, gs, cand_c, cand_f, nav_err, thr_noise, rec, rec_every, ev,
                           ls, y, yn, est, off, cmd, applied, scratch, gt):
        pass
    descent_end(rec, info, ls, y, applied)


# ================================================================ optimal reference
@njit
def _seg_deriv(gm, ve, s, x, y, z, vx, vy, vz, m, u0x, u0y, u0z, u1x, u1y, u1z):
    tx = u0x + s * (u1x - u0x)
    ty = u0y + s * (u1y - u0y)
    tz = u0z + s * (u1z - u0z)
    gx, gy, gz = _pm_accel(gm, x, y, z)
    im = 1.0 / m
    return gx + tx * im, gy + ty * im, gz + tz * im, -_norm3(tx, ty, tz) / ve


@njit
def opt_segment(x0, u0, u1, dt, nsub, gm, ve, out):
    """Propagate one multiple-shooting segment of the optimal reference.

    Point-mass gravity ``gm`` in an inertial frame, thrust vector linear in time from
    ``u0`` to ``u1`` (N) over the segment of length ``dt`` (s), ``dm/dt = -|T| / ve``;
    ``nsub`` RK4 sub-steps. ``out`` (float64[7]) receives the end state.
    """
    x, y, z, vx, vy, vz, m = x0[0], x0[1], x0[2], x0[3], x0[4], x0[5], x0[6]
    h = dt / nsub
    h2 = 0.5 * h
    for k in range(nsub):
        s0 = k / nsub
        sm = (k + 0.5) / nsub
        s1 = (k + 1.0) / nsub
        a1x, a1y, a1z, m1 = _seg_deriv(gm, ve, s0, x, y, z, vx, vy, vz, m, u0[0], u0[1],
                                       u0[2], u1[0], u1[1], u1[2])
        b2x, b2y, b2z = vx + h2 * a1x, vy + h2 * a1y, vz + h2 * a1z
        a2x, a2y, a2z, m2 = _seg_deriv(gm, ve, sm, x + h2 * vx, y + h2 * vy, z + h2 * vz,
                                       b2x, b2y, b2z, m + h2 * m1, u0[0], u0[1], u0[2],
                                       u1[0], u1[1], u1[2])
        b3x, b3y, b3z = vx + h2 * a2x, vy + h2 * a2y, vz + h2 * a2z
        a3x, a3y, a3z, m3 = _seg_deriv(gm, ve, sm, x + h2 * b2x, y + h2 * b2y, z + h2 * b2z,
                                       b3x, b3y, b3z, m + h2 * m2, u0[0], u0[1], u0[2],
                                       u1[0], u1[1], u1[2])
        b4x, b4y, b4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
        a4x, a4y, a4z, m4 = _seg_deriv(gm, ve, s1, x + h * b3x, y + h * b3y, z + h * b3z,
                                       b4x, b4y, b4z, m + h * m3, u0[0], u0[1], u0[2],
                                       u1[0], u1[1], u1[2])
        h6 = h / 6.0
        x += h6 * (vx + 2.0 * (b2x + b3x) + b4x)
        y += h6 * (vy + 2.0 * (b2y + b3y) + b4y)
        z += h6 * (vz + 2.0 * (b2z + b3z) + b4z)
        vx += h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
        vy += h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
        vz += h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
        m += h6 * (m1 + 2.0 * (m2 + m3) + m4)
    out[0] = x
    out[1] = y
    out[2] = z
    out[3] = vx
    out[4] = vy
    out[5] = vz
    out[6] = m


@njit
def opt_segments_jac(X0, U0, U1, DT, nsub, gm, ve, xs, ys, out, jac):
    """End states and finite-difference Jacobians of many segments.

    Parameters
    ----------
    X0 : float64[S, 7]
        Segment start states; ``U0, U1`` float64[S, 3] node thrusts; ``DT`` float64[S].
    xs, ys : float64[7], float64[3]
        Finite-difference steps of the state components and of the thrust (N).
    out : float64[S, 7]
        End states.
    jac : float64[S, 7, 14]
        d(end) / d(x0 (7), u0 (3), u1 (3), dt (1)), forward differences.
    """
    xp = np.empty(7)
    u0 = np.empty(3)
    u1 = np.empty(3)
    e = np.empty(7)
    for s in range(X0.shape[0]):
        for i in range(7):
            xp[i] = X0[s, i]
        for i in range(3):
            u0[i] = U0[s, i]
            u1[i] = U1[s, i]
        opt_segment(xp, u0, u1, DT[s], nsub, gm, ve, e)
        for i in range(7):
            out[s, i] = e[i]
        for j in range(14):
            if j < 7:
                d = xs[j]
                xp[j] += d
                opt_segment(xp, u0, u1, DT[s], nsub, gm, ve, e)
                xp[j] -= d
            elif j < 10:
                d = ys[j - 7]
                u0[j - 7] += d
                opt_segment(xp, u0, u1, DT[s], nsub, gm, ve, e)
                u0[j - 7] -= d
            elif j < 13:
                d = ys[j - 10]
                u1[j - 10] += d
                opt_segment(xp, u0, u1, DT[s], nsub, gm, ve, e)
                u1[j - 10] -= d
            else:
                d = 1e-4 * max(DT[s], 1.0)
                opt_segment(xp, u0, u1, DT[s] + d, nsub, gm, ve, e)
            for i in range(7):
                jac[s, i, j] = (e[i] - out[s, i]) / d


@njit
def opt_arc(x0, U, tau, K, nsub, gm, ve, xs, ys, states, jx, ju, jt):
    """Propagate one arc of ``K`` equal segments (total duration ``tau``) and chain the
    forward-difference segment Jacobians.

    Parameters
    ----------
    x0 : float64[7]
        Arc start state.
    U : float64[K + 1, 3]
        Thrust nodes (N), linear in time between nodes.
    states : float64[K + 1, 7]
        Output: the states at the segment boundaries (``states[K]`` is the arc end).
    jx : float64[7, 7]
        d(end) / d(x0).
    ju : float64[7, 3 (K + 1)]
        d(end) / d(U) (node-major).
    jt : float64[7]
        d(end) / d(tau).
    """
    J = np.empty((1, 7, 14))
    X0 = np.empty((1, 7))
    U0 = np.empty((1, 3))
    U1 = np.empty((1, 3))
    DT = np.empty(1)
    E = np.empty((1, 7))
    dt = tau / K
    for i in range(7):
        states[0, i] = x0[i]
    for i in range(7):
        for j in range(7):
            jx[i, j] = 1.0 if i == j else 0.0
        jt[i] = 0.0
        for j in range(ju.shape[1]):
            ju[i, j] = 0.0
    tmp = np.empty((7, ju.shape[1]))
    tx = np.empty((7, 7))
    tt = np.empty(7)
    for k in range(K):
        for i in range(7):
            X0[0, i] = states[k, i]
        for i in range(3):
            U0[0, i] = U[k, i]
            U1[0, i] = U[k + 1, i]
        DT[0] = dt
        opt_segments_jac(X0, U0, U1, DT, nsub, gm, ve, xs, ys, E, J)
        for i in range(7):
            states[k + 1, i] = E[0, i]
        # chain: new = Jseg_x @ old (+ direct terms)
        for i in range(7):
            for j in range(7):
                s = 0.0
                for l in range(7):
                    s += J[0, i, l] * jx[l, j]
                tx[i, j] = s
            for j in range(ju.shape[1]):
                s = 0.0
                for l in range(7):
                    s += J[0, i, l] * ju[l, j]
                tmp[i, j] = s
            s = 0.0
            for l in range(7):
                s += J[0, i, l] * jt[l]
            tt[i] = s + J[0, i, 13] / K
        for i in range(7):
            for j in range(7):
                jx[i, j] = tx[i, j]
            for j in range(ju.shape[1]):
                ju[i, j] = tmp[i, j]
            for c in range(3):
                ju[i, 3 * k + c] += J[0, i, 7 + c]
                ju[i, 3 * (k + 1) + c] += J[0, i, 10 + c]
            jt[i] = tt[i]

"""Monte Carlo adapter of Mission B (rendezvous phasing) with re-planning and ground OD.

Interface of :mod:`lunarmc.mc.runner` (``METRICS``, ``STATISTICS``, ``sources``,
``prepare``, ``run_one``). One run:

1. **Insertion**: the true insertion state is the design one with the sampled errors of
   apolune / perilune height, argument of latitude, inclination and node
   (``insertion_heights``, ``insertion_angles``); the mass is the design mass plus
   ``ascender_mass``.
2. **Maneuver 1** is flown as planned: the nominal plan (computed once per chunk in
   :func:`prepare` in the onboard/planning model, impulsive, at the configured ``u``'s)
   commands its time and inertial delta-v.
3. Before **maneuvers 2, 3, 4**: orbit determination up to a data cutoff
   (``cutoff_before_maneuver_s`` = 30 min before the predicted impulse): ``filter`` =
   the filterpy EKF of :mod:`lunarmc.navigation.orbit_determination` on simulated two-way
   range / range-rate (:mod:`lunarmc.navigation.tracking`) since insertion (it carries
   the maneuvers with their execution covariance, so the solution before maneuver k is
   set by the arcs since maneuver k-1); ``perfect`` = the true state. The remaining
   maneuvers are then re-planned from the navigated state to the same aim point by a
   Newton / Broyden iteration (:func:`replan`) in the onboard model, warm-started from the
   current plan with the nominal Jacobian, and maneuver k is executed in the **truth**
   model with its execution errors (magnitude scale and bias, pointing rotation in RTN).
   Re-planned design variables and targets (a re-plan has fewer maneuvers left than the
   six aim elements need, so each keeps what it can reach):

   ====  =====================================================  ==============================
   from  design variables                                       targets at the aim time
   ====  =====================================================  ==============================
   m2    dv2T, dv2N, u2, dv3T, dv4R, dv4T                       all six aim elements
   m3    dv3R, dv3T, dv4R, dv4T                                 a, ex, ey, u (in plane)
   m4    dv4R, dv4T                                             radial and along-track position
   ====  =====================================================  ==============================

   (dv2T is added to the fixed-u strategy's maneuver 2 because dv1T, which does the
   phasing, is gone; m4 targets the position because (a, u) from (dv4R, dv4T) is
   ill-conditioned three revolutions before the aim: condition number 1e4 against 1.6e2.)
4. **Aim point**: the truth state at the aim time against the aim state: along / radial /
   cross-track miss (RTN of the aim state), time miss ``-du / u_dot`` (as in ``plan.json``),
   element misses; total delta-v; the tracking-window check of every burn (slew + burn
   inside the window with the configured AOS/LOS margins, burn durations from the executed
   delta-v and the true mass, or the flown burns with finite burns; windows from
   ``rendezvous.windows``).

Models: the truth model is ``gravity.truth`` / ``forces.truth`` after the model-mismatch
switches of the run (:func:`lunarmc.mc.dispersions.apply_mismatches`), propagated once per
run by DOP853 (``rtol 1e-11``); the onboard model (OD prediction and re-planning) is
``gravity.onboard`` / ``forces.onboard`` (default degree 8 with the Earth). With
``forces.truth.mascons`` / ``gravity_uncertainty`` each run's truth adds its gravity anomaly
(:mod:`lunarmc.gravity.anomaly`: the dispersion of the basin point mascons fitted to the truth
field, and a perturbation of its coefficients drawn from the ``gravity_coefficients``
source's stream) as a separate term of the truth force arrays; the ground (OD, re-planning)
keeps the onboard model and the process-noise PSD of the nominal truth. A run with zero
mascon draws and the coefficient source off flies the nominal truth arrays (bit for bit).

Finite burns (``rendezvous.finite.monte_carlo``, default true): the truth flies maneuver k
as the plan's finite-burn timeline (:class:`lunarmc.rendezvous.finite.FiniteBurnModel`:
main engines, then the trim engines for the last ``trim_dv_mps``), timed so that its
delta-v centroid (:meth:`~lunarmc.rendezvous.finite.FiniteBurnModel.impulse_centroid`) falls
on the impulse time t_k - ignition advanced as operations time a burn planned as an
impulse; centring the burn in time instead (the spec's timeline convention, which the plan's
finite-burn re-convergence uses) would be, to first order, the impulse ~5 s early, a 6.7 km
along-track miss of the nominal at the aim - with thrust fixed in MCI along the *executed*
delta-v (commanded with the run's scale, bias and pointing errors), delivering its
magnitude as ideal delta-v ``ve ln(m0/m1)``, the mass falling at ``|T| / ve`` from the run's
true mass (:meth:`_Run.finite_burn`): the truth coast stops at the burn start, the thrust
arc is integrated by RK4 (steps <= ``rendezvous.finite.step_s``, default 1 s; agreement with
DOP853 rtol 1e-11 better than 1e-9 m) on the run's truth force arrays, the coast goes on
from the burn end. The series epochs inside a burn are recorded from the thrust arc (the
series keeps the impulsive run's epochs; with the filter, their navigation records are
the filter's impulsive prediction); the tracking data inside a burn are not processed
(edited out, as operations do). The ground keeps an *impulsive* model of every burn: the
filter applies the commanded impulse at t_k (``maneuver`` with its execution covariance)
and the re-planning flies impulses; what remains is the second-order finite-burn effect
(thrust fixed in inertial space while the local frame turns, gravity over the burn): the
nominal run, all errors off, misses the aim by ~22 m along-track (maneuver 4's effect,
which no later re-plan corrects). ``false`` flies impulses at
t_k (the truth of the earlier releases, bit for bit).

Outputs per run: ``metrics`` (:data:`METRICS`; OD metrics at the data cutoff before each
maneuver: ``od_pos_err_m_before_mk`` = |estimate - truth| of the position,
``od_pos_3sigma_m_before_mk`` = 3 sqrt(trace P_rr), NEES of position and velocity;
``od_nis_mean`` = sum NIS / sum dof; NaN / 0 with perfect navigation), ``series`` every
300 s (``t_s`` s after insertion; ``x/y/z_mci_m``; ``radial_m``, ``along_m``, ``cross_m`` of
the ascender in the orbiter's LVLH; ``err_<k>`` / ``sigma_<k>`` (1-sigma) of the OD in the
vehicle's RTN and ``nees``, NaN with perfect navigation) and ``events`` (``maneuver_k`` at
the impulse time with the executed ``dv_mps`` and commanded ``dv_cmd_mps``, and with finite
burns ``t_start_s`` / ``t_end_s`` (mission time), ``burn_s`` and the true
``mass_start_kg`` / ``mass_end_kg``; ``aim_point``). With ``keep_details``, finite runs also
return ``details["burns"]`` (per burn: start / end times, states and masses, the
thrust-free state at t_k, the thrust direction, the phase durations).

Throughput (one core, default config: truth degree 50 + Sun, Jupiter, SRP, relativity,
tide, drag; onboard degree 8 + Earth; 60 s tracking): ~8 runs/s with perfect navigation,
~3.5 runs/s with the filter (truth 0.1 s, OD 0.15 s, re-planning 0.03 s per run), impulsive
truth; finite burns add the thrust arcs (~145 RK4 steps per run).

Watching a run while it flies: :func:`simulate_run` (and :func:`run_one`) take an optional
``observer`` (:class:`lunarmc.rendezvous.live.RendezvousObserver`) told of every truth
segment's samples, re-plan, burn and the end of the run; without one nothing changes.

A run fails (a row with ``status = failed``, never an exception) with reason
``crash`` (osculating perilune below the surface after a maneuver), ``numerical_failure``
(propagation or re-planning failure, non-convergence) or ``constraint_missed`` (escape
orbit, a re-planned maneuver (or, finite, its burn start) before its data cutoff, an
absurd re-planned delta-v).
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from lunarmc.errors import ConfigError
from lunarmc.rendezvous.elements import TWO_PI, elements_to_state, wrap_pi

__all__ = [
    "METRICS",
    "STATISTICS",
    "AIM_ALONG_TOL_M",
    "AIM_TIME_WINDOW_S",
    "REPLAN",
    "sources",
    "prepare",
    "prepare_context",
    "run_one",
    "run_many",
    "simulate_run",
    "lvlh_relative",
    "navigation_rtn",
    "nominal_plan",
    "insertion_state",
    "replan",
    "run_truth",
    "RendezvousContext",
    "NominalPlan",
    "ReplanFailed",
]

#: Outcome metrics -> SI unit.
METRICS = {
    "aim_along_m": "m", "aim_radial_m": "m", "aim_cross_m": "m", "aim_miss_m": "m", "aim_time_s": "s",
    "aim_da_m": "m", "aim_dex": "1", "aim_dey": "1", "aim_di_rad": "rad", "aim_draan_rad": "rad",
    "aim_du_rad": "rad",
    "total_dv_mps": "m/s", "dv1_mps": "m/s", "dv2_mps": "m/s", "dv3_mps": "m/s", "dv4_mps": "m/s",
    "extra_dv_mps": "m/s",
    "window_ok": "1", "aim_ok": "1", "window_min_margin_s": "s",
    "replan_iterations": "1",
    "od_pos_err_m_before_m2": "m", "od_pos_err_m_before_m3": "m", "od_pos_err_m_before_m4": "m",
    "od_pos_3sigma_m_before_m2": "m", "od_pos_3sigma_m_before_m3": "m", "od_pos_3sigma_m_before_m4": "m",
    "od_vel_err_mps_before_m2": "m/s", "od_vel_err_mps_before_m3": "m/s", "od_vel_err_mps_before_m4": "m/s",
    "od_nees_before_m2": "1", "od_nees_before_m3": "1", "od_nees_before_m4": "1",
    "od_nis_mean": "1",
}

#: Success flags and 2-D dispersions for :func:`lunarmc.mc.runner.scenario_stats`.
STATISTICS = {"success": ["window_ok", "aim_ok"], "ellipses": {"aim_miss": ("aim_along_m", "aim_radial_m")}}

#: Along-track tolerance of the aim point, m (rendezvous.md: error shooting +/- 6.4 km).
AIM_ALONG_TOL_M = 6.4e3
#: Aim time window relative to the nominal aim time, s, when the station geometry gives no
#: pass at the aim: [T + 64, T + 83] min around T + 74 min. With a pass (the default), the
#: window is [AOS + 64, AOS + 83] min of the nominal aim's tracking pass
#: (:attr:`RendezvousContext.aim_time_window_s`, :func:`lunarmc.rendezvous.windows.aim_pass`).
AIM_TIME_WINDOW_S = (-600.0, 540.0)

#: Re-planning before maneuver k (0-based index 1, 2, 3 = m2, m3, m4): design variables
#: (maneuver index, component 0 R / 1 T / 2 N / 3 u) and targets.
REPLAN = {
    1: {"vars": ((1, 1), (1, 2), (1, 3), (2, 1), (3, 0), (3, 1)), "target": "elements", "rows": (0, 1, 2, 3, 4, 5)},
    2: {"vars": ((2, 0), (2, 1), (3, 0), (3, 1)), "target": "elements", "rows": (0, 1, 2, 5)},
    3: {"vars": ((3, 0), (3, 1)), "target": "position", "rows": (0, 1)},
}

#: Truth propagation tolerances (DOP853; 0.1 m over 10 h at 15 km perilune, degree 50).
TRUTH_RTOL = 1e-11
TRUTH_ATOL = 1e-5
#: Re-planning propagation tolerances (DOP853, onboard model: 2 mm over 10 h).
PLAN_RTOL = 1e-10
PLAN_ATOL = 1e-6
#: Series decimation, s.
SERIES_DT_S = 300.0
#: Re-planning: convergence (max |weighted residual|, m), iterations, pinv cut-off.
REPLAN_TOL_M = 1.0
REPLAN_MAX_ITER = 10
#: A re-planned total delta-v above NOMINAL * factor + offset counts as diverged.
REPLAN_DV_FACTOR = 3.0
REPLAN_DV_OFFSET_MPS = 30.0

_MAN = ("m1", "m2", "m3", "m4")


class ReplanFailed(RuntimeError):
    """The re-planning did not converge (or gave an absurd plan); ``reason`` is the tag."""

    def __init__(self, reason: str, message: str):
        self.reason = reason
        super().__init__(message)


# =======================================================================================
# sources / config
# =======================================================================================
def sources(cfg: Mapping):
    """The rendezvous error sources of a study config (defaults and overrides applied)."""
    from lunarmc.mc.dispersions import mission_error_sources

    return mission_error_sources(cfg, "rendezvous")


def _planning_cfg(cfg: Mapping) -> dict:
    """Config whose ``rendezvous`` section plans in the onboard model at the configured u's."""
    c = copy.deepcopy(dict(cfg))
    r = dict(c.get("rendezvous") or {})
    r.update({"model": "onboard", "gravity_degree": None, "optimize": False, "compare_classical": False})
    c["rendezvous"] = r
    return c


def _find(srcs, name):
    for s in srcs:
        if s.name == name:
            return s
    return None


def _std(srcs, name, k=None):
    s = _find(srcs, name)
    if s is None or not s.enabled or s.kind != "bias":
        return 0.0 if k is not None else None
    sd = s.std()
    return float(sd[k]) if k is not None else sd


# =======================================================================================
# nominal plan and sensitivities
# =======================================================================================
@dataclass
class NominalPlan:
    """The impulsive nominal plan in the planning model and its sensitivities.

    Attributes
    ----------
    scenario : lunarmc.rendezvous.simulate.Scenario
    solution : lunarmc.rendezvous.correct.Solution
        Converged plan (its flight carries the coast STMs).
    u_rad : ndarray (4,)
    dv_rtn : ndarray (4, 3)
    t_imp : ndarray (4,)
        Impulse times, TDB s.
    dv_mci : ndarray (4, 3)
    sens_elements : ndarray (6, 4, 4)
        ``d(W E_f)/d C`` per maneuver (axis 1) and component (axis 2: R, T, N, u), W the
        metre scaling of :func:`lunarmc.rendezvous.correct.weights`.
    sens_position : ndarray (3, 4, 4)
        ``d(RTN_aim (r_f - r_aim))/d C``.
    """

    scenario: object
    solution: object
    u_rad: np.ndarray
    dv_rtn: np.ndarray
    t_imp: np.ndarray
    dv_mci: np.ndarray
    sens_elements: np.ndarray
    sens_position: np.ndarray
    build_s: float = 0.0

    @property
    def total_dv_mps(self) -> float:
        return float(np.sum(np.linalg.norm(self.dv_rtn, axis=1)))


def _sensitivities(flight, mu, G):
    """``G d X_f / d C_(k, comp)`` for every maneuver k and component (R, T, N, u)."""
    from lunarmc.rendezvous.jacobian import burn_partials

    parts = [burn_partials(flight.x_pre[k], flight.dv_rtn[k], flight.accel_pre[k], mu, True) for k in range(4)]
    S = [None] * 4
    S[3] = G @ flight.stm[4]
    for k in (2, 1, 0):
        S[k] = S[k + 1] @ parts[k + 1][0] @ flight.stm[k + 1]
    out = np.zeros((G.shape[0], 4, 4))
    for k in range(4):
        out[:, k, :3] = S[k] @ parts[k][1]
        out[:, k, 3] = S[k] @ parts[k][2]
    return out


def nominal_plan(cfg: Mapping, u_deg: Sequence[float] | None = None) -> NominalPlan:
    """Solve the impulsive nominal plan in the onboard model (configured or given u's).

    Parameters
    ----------
    cfg : mapping
        Validated study config (mismatch switches already applied for the onboard model).
    u_deg : sequence of 4 floats, optional
        Arguments of latitude of the maneuvers (e.g. an optimised plan's); u2 is a design
        variable (starting value).

    Raises
    ------
    RuntimeError
        If the plan does not converge.
    """
    from lunarmc.rendezvous.correct import correct, weights
    from lunarmc.rendezvous.jacobian import aim_jacobian
    from lunarmc.rendezvous.simulate import _correct_kw, build_scenario
    from lunarmc.rendezvous.trajectory import rtn_rows

    t_start = time.perf_counter()
    sc = build_scenario(_planning_cfg(cfg))
    prob = sc.problem
    if u_deg is not None:
        prob = prob.with_u(np.radians(np.asarray(u_deg, float)))
        sc.problem = prob
    sol = correct(prob, sc.backend, **_correct_kw(sc.r))
    if not sol.converged:
        raise RuntimeError(f"rendezvous Monte Carlo: the nominal plan did not converge (aim miss "
                           f"{sol.pos_miss_m:.1f} m after {sol.iterations} iterations)")
    fl = sol.flight
    mu = prob.mu_m3ps2
    Gw = weights(prob.E_aim)[:, None] * aim_jacobian(fl.x_f, mu)
    Gp = np.hstack([rtn_rows(prob.x_aim_mci), np.zeros((3, 3))])
    return NominalPlan(scenario=sc, solution=sol, u_rad=np.array(sol.u_rad, float), dv_rtn=np.array(sol.dv_rtn, float),
                       t_imp=np.array(fl.t_imp, float), dv_mci=np.array(fl.dv_mci, float),
                       sens_elements=_sensitivities(fl, mu, Gw), sens_position=_sensitivities(fl, mu, Gp),
                       build_s=time.perf_counter() - t_start)


# =======================================================================================
# context
# =======================================================================================
@dataclass
class RendezvousContext:
    """Everything the runs of a chunk share (built by :func:`prepare_context`)."""

    cfg: dict
    navigation: str
    nominal: NominalPlan
    plan_backend: object
    fa_onboard: object
    table: object
    t0: float
    t_f: float
    mu: float
    r_moon_m: float
    vehicle: dict
    grid: object
    st_r_e: np.ndarray
    st_v_e: np.ndarray
    tracking: object
    od: object
    orbiter_r: np.ndarray
    orbiter_v: np.ndarray
    series_every: int
    insertion_jac: np.ndarray
    windows: dict
    aim_time_window_s: tuple = AIM_TIME_WINDOW_S
    aim_pass: dict | None = None
    truth_cache: dict = field(default_factory=dict)
    prepare_s: float = 0.0
    anomaly: object = None  # lunarmc.gravity.anomaly.TruthAnomaly (per-run truth gravity anomaly)
    #: largest DOP853 step of the truth coasts, s (0: unbounded, as configured); the omission
    #: ranking's 10x finer truth (:mod:`lunarmc.rendezvous.omission`)
    truth_h_max_s: float = 0.0
    #: RK4 step bound of the truth's finite burns, s (None: ``rendezvous.finite.step_s``)
    truth_burn_step_s: float | None = None

    @property
    def scenario(self):
        return self.nominal.scenario


def insertion_state(sc, d_apolune_m=0.0, d_perilune_m=0.0, d_u_rad=0.0, d_i_rad=0.0, d_raan_rad=0.0):
    """True insertion state (MCI) of the scenario with insertion errors.

    The design insertion (``build_scenario``) is rebuilt from its elements with the
    perilune and apolune radii, argument of latitude (argument of perilune kept),
    inclination and node shifted by the errors.
    """
    E = sc.insertion["elements_mce"]
    a = float(E["a_m"])
    e = math.hypot(float(E["ex"]), float(E["ey"]))
    om = math.atan2(float(E["ey"]), float(E["ex"]))
    rp = a * (1.0 - e) + float(d_perilune_m)
    ra = a * (1.0 + e) + float(d_apolune_m)
    a1 = 0.5 * (rp + ra)
    e1 = (ra - rp) / (ra + rp)
    u0 = float(sc.problem.U0_rad) + float(d_u_rad)
    inc = math.radians(float(E["i_deg"])) + float(d_i_rad)
    raan = math.radians(float(E["raan_deg"])) + float(d_raan_rad)
    from lunarmc.rendezvous.trajectory import to_mci

    r, v = elements_to_state(np.array([a1, e1 * math.cos(om), e1 * math.sin(om), inc, raan, u0]), sc.problem.mu_m3ps2)
    return to_mci(np.concatenate([r, v]))


def _insertion_jacobian(sc):
    """d x0 / d (apolune, perilune, u, i, raan) by central differences (6 x 5)."""
    steps = (10.0, 10.0, 1e-7, 1e-7, 1e-7)
    J = np.zeros((6, 5))
    for j, h in enumerate(steps):
        d = np.zeros(5)
        d[j] = h
        J[:, j] = (insertion_state(sc, *d) - insertion_state(sc, *(-d))) / (2 * h)
    return J


def _od_params(srcs):
    s = _find(srcs, "orbit_determination")
    return dict(s.params) if s is not None else {}


def prepare_context(cfg: Mapping, navigation: str = "perfect", srcs=None, u_deg=None) -> RendezvousContext:
    """Build the shared context: nominal plan, models, tracking grid, orbiter, caches.

    Parameters
    ----------
    cfg : mapping
        Validated study config.
    navigation : {'perfect', 'filter'}
    srcs : list of ErrorSource, optional
        Default :func:`sources` of ``cfg``.
    u_deg : sequence of 4 floats, optional
        Maneuver positions of the nominal plan (default: configured).
    """
    from lunarmc.integrate import propagate
    from lunarmc.mc.dispersions import apply_mismatches
    from lunarmc.navigation.orbit_determination import ODSettings
    from lunarmc.navigation.tracking import TrackingSettings, tracking_grid
    from lunarmc.rendezvous.trajectory import ProjectBackend

    t_start = time.perf_counter()
    if navigation not in ("perfect", "filter"):
        raise ConfigError("montecarlo.scenarios.navigation", f"expected 'perfect' or 'filter', got {navigation!r}")
    from lunarmc.gravity.anomaly import truth_anomaly

    srcs = list(sources(cfg) if srcs is None else srcs)
    anomaly = truth_anomaly(cfg, srcs, "rendezvous")
    base = apply_mismatches(cfg, srcs)  # onboard values of the mismatches applied
    nom = nominal_plan(base, u_deg)
    sc = nom.scenario
    be = sc.backend
    plan_backend = ProjectBackend(be.fa, be.mu, PLAN_RTOL, PLAN_ATOL, be.describe())
    r = sc.r
    R = float(cfg.get("constants", {}).get("r_moon_sphere_m", 1737.4e3))
    p = _od_params(srcs)
    tr = TrackingSettings.from_params(p, r["windows"], r_moon_m=R)
    od = ODSettings.from_params(p)
    t0, t_f = float(sc.problem.t0_tdb_s), float(sc.problem.t_f_tdb_s)
    grid = tracking_grid(tr, t0, t_f, sc.table)
    every = max(1, int(round(SERIES_DT_S / tr.sample_interval_s)))
    # orbiter on the decimated grid (planning model)
    x_o0 = np.array(sc.orbiter["state_mci_at_insertion"], float)
    n_dec = (grid.n - 1) // every + 1
    t_dec = grid.t_tdb_s[::every]
    tro = propagate(t0, x_o0[:3], x_o0[3:], float(t_dec[-1] - t0), be.fa, method="dop853", rtol=PLAN_RTOL,
                    atol=PLAN_ATOL, n_out=n_dec) if n_dec >= 2 else None
    orb_r = tro.r_mci_m if tro is not None else x_o0[None, :3]
    orb_v = tro.v_mci_mps if tro is not None else x_o0[None, 3:]
    ctx = RendezvousContext(
        cfg=dict(cfg), navigation=navigation, nominal=nom, plan_backend=plan_backend, fa_onboard=be.fa,
        table=sc.table, t0=t0, t_f=t_f, mu=float(sc.problem.mu_m3ps2), r_moon_m=R, vehicle=dict(r["vehicle"]),
        grid=grid, st_r_e=np.ascontiguousarray(grid.st_r_mci_m.transpose(1, 0, 2)),
        st_v_e=np.ascontiguousarray(grid.st_v_mci_mps.transpose(1, 0, 2)), tracking=tr, od=od,
        orbiter_r=orb_r, orbiter_v=orb_v, series_every=every, insertion_jac=_insertion_jacobian(sc),
        windows=dict(r["windows"]), anomaly=anomaly)
    ctx.aim_pass, ctx.aim_time_window_s = _aim_time_window(ctx)
    ctx.prepare_s = time.perf_counter() - t_start
    return ctx


def _aim_time_window(ctx):
    """The nominal aim's tracking pass and the aim-time window it gives, s after ``t_f``:
    ``[AOS + 64 min, AOS + 83 min] - t_f`` (rendezvous.md); :data:`AIM_TIME_WINDOW_S` if no
    station sees the nominal aim point."""
    from lunarmc.rendezvous import windows as win

    fl = ctx.nominal.solution.flight
    w = ctx.windows
    ap = win.aim_pass(float(fl.t_f), fl.x_f, ctx.mu, w["stations"], ctx.table, float(w["elevation_mask_deg"]),
                      ctx.r_moon_m)
    if not ap["visible"]:
        return ap, AIM_TIME_WINDOW_S
    lo, hi = win.AIM_AFTER_AOS_MIN
    return ap, (ap["t_aos"] + 60.0 * lo - float(fl.t_f), ap["t_aos"] + 60.0 * hi - float(fl.t_f))


_CONTEXTS: dict = {}
_CONTEXTS_MAX = 4


def prepare(cfg: Mapping, scenario=None) -> RendezvousContext:
    """Runner hook: the shared context of a scenario's chunk.

    Cached per process by the config's content and the navigation mode (chunks of the
    same scenario, and the perfect / filter scenarios of a study, share the nominal plan).
    """
    import dataclasses

    nav = getattr(scenario, "navigation", "perfect") if scenario is not None else "perfect"
    if nav not in ("perfect", "filter"):
        raise ConfigError("montecarlo.scenarios.navigation", f"expected 'perfect' or 'filter', got {nav!r}")
    key = json.dumps(cfg, sort_keys=True, default=str)
    ctx = _CONTEXTS.get(key)
    if ctx is None:
        ctx = prepare_context(copy.deepcopy(dict(cfg)), nav)
        if len(_CONTEXTS) >= _CONTEXTS_MAX:
            _CONTEXTS.pop(next(iter(_CONTEXTS)))
        _CONTEXTS[key] = ctx
    # same heavy objects (plan, grid, truth-model cache), this scenario's navigation mode
    return ctx if ctx.navigation == nav else dataclasses.replace(ctx, navigation=nav)


def _truth_model(ctx: RendezvousContext, srcs, inp: Mapping):
    """(force arrays, per-arc SNC PSD) of the truth model for the run's mismatch switches."""
    from lunarmc import models as mdl
    from lunarmc.mc.dispersions import apply_mismatches
    from lunarmc.navigation.orbit_determination import snc_psd_from_models

    active = {s.name: bool(inp.get(s.name, s.enabled)) for s in srcs if s.kind == "mismatch"}
    key = tuple(sorted(active.items()))
    if key in ctx.truth_cache:
        return ctx.truth_cache[key]
    c = apply_mismatches(ctx.cfg, srcs, active)
    veh = ctx.vehicle
    sc_par = {"area_m2": float(veh["area_m2"]), "cr": float(veh["cr"]), "cd": float(ctx.cfg.get("spacecraft", {}).get("cd", 2.2))}
    built = mdl.build_model(c, "truth", ctx.t0 - 3600.0, ctx.t_f, spacecraft=sc_par, ephemeris_table=ctx.table)
    fa = built.force_arrays
    # SNC PSD per nominal arc (insertion -> m1 -> ... -> aim) from the nominal trajectory
    od = ctx.od
    nom = ctx.nominal
    q = []
    if od.process_noise_psd_m2ps3 is not None:
        q = [float(od.process_noise_psd_m2ps3)] * 5
    else:
        fl = nom.solution.flight
        starts = [(ctx.t0, fl.x0)] + [(float(fl.t_imp[k]), fl.x_post[k]) for k in range(4)]
        ends = list(nom.t_imp) + [ctx.t_f]
        from lunarmc.integrate import propagate

        for (ta, xa), tb in zip(starts, ends):
            n = max(8, int((tb - ta) / 60.0))
            tr = propagate(ta, xa[:3], xa[3:], tb - ta, ctx.fa_onboard, method="dop853", rtol=PLAN_RTOL,
                           atol=PLAN_ATOL, n_out=n)
            psd = snc_psd_from_models(tr.t_tdb_s, tr.r_mci_m, tr.v_mci_mps, fa, ctx.fa_onboard,
                                      float(veh["mass_kg"]))
            q.append(od.process_noise_scale * psd)
    out = (fa, np.maximum(np.array(q), od.process_noise_floor_m2ps3), built.description)
    ctx.truth_cache[key] = out
    return out


def run_truth(ctx: RendezvousContext, srcs, inputs: Mapping, run_ss: np.random.SeedSequence | None):
    """(force arrays, per-arc SNC PSD, description) of one run's truth: the truth model of its
    mismatch switches (:func:`_truth_model`) plus its gravity anomaly (``ctx.anomaly``: mascon
    draws of ``inputs``, coefficient draw from ``run_ss``); the SNC PSD of the ground's filter
    is the nominal truth's (the ground does not know the run's anomaly)."""
    fa, q, desc = _truth_model(ctx, srcs, inputs)
    if ctx.anomaly is not None:
        fa = ctx.anomaly.apply(fa, _inputs(inputs, srcs), run_ss, srcs)
    return fa, q, desc


# =======================================================================================
# forward model and re-planning (onboard model)
# =======================================================================================
def _fly_from(backend, t, x, U, mass, k0, revs, u_rad, dv_rtn, t_f, ve_mps):
    """Fly maneuvers k0..3 (impulsive, at fixed u) from ``(t, x, U)`` to ``t_f``."""
    from lunarmc.rendezvous._kepler import lambda_to_u, mean_motion, u_to_lambda
    from lunarmc.rendezvous.trajectory import elements_mce, rtn_rows

    mu = backend.mu
    out = {"t": [], "x_pre": [], "x_post": [], "dv_mci": [], "U_pre": [], "U_post": [], "m_pre": []}
    for k in range(k0, 4):
        U_t = TWO_PI * (int(revs[k]) - 1) + float(u_rad[k])
        if not U_t > U:
            raise ValueError(f"maneuver {k + 1} (rev {revs[k]}, u {math.degrees(u_rad[k]):.2f} deg) is not ahead "
                             "of the current state")
        t, x_pre, _ = backend.coast_to_u(t, x, U, U_t, mass)
        dv_mci = rtn_rows(x_pre).T @ dv_rtn[k]
        x = x_pre.copy()
        x[3:] += dv_mci
        U = U_t + float(wrap_pi(elements_mce(x, mu)[5] - u_rad[k]))
        for key, val in (("t", t), ("x_pre", x_pre), ("x_post", x.copy()), ("dv_mci", dv_mci), ("U_pre", U_t),
                         ("U_post", U), ("m_pre", mass)):
            out[key].append(val)
        mass = mass * math.exp(-float(np.linalg.norm(dv_rtn[k])) / ve_mps)
    if not t_f > t:
        raise ValueError("the aim time is not after maneuver 4")
    x_f, _ = backend.coast(t, x, t_f, mass)
    E4 = elements_mce(x, mu)
    E4[5] = U
    lam = u_to_lambda(E4) + mean_motion(E4[0], mu) * (t_f - t)
    U_pred = float(lambda_to_u(E4[0], E4[1], E4[2], lam))
    E_f = elements_mce(x_f, mu)
    E_f[5] = U_pred + float(wrap_pi(E_f[5] - U_pred))
    out = {k: np.array(v) for k, v in out.items()}
    out.update({"x_f": x_f, "E_f": E_f})
    return out


def _residual(prob, fl, spec, W, rows_aim):
    from lunarmc.rendezvous.correct import aim_residual

    if spec["target"] == "elements":
        d = W * aim_residual(prob.E_aim, fl["E_f"])
    else:
        d = rows_aim @ (prob.x_aim_mci[:3] - fl["x_f"][:3])
    return d[list(spec["rows"])]


def replan(ctx: RendezvousContext, k: int, t_tdb_s: float, x_mci, U_rad: float, mass_kg: float, u_rad, dv_rtn,
           tol_m: float = REPLAN_TOL_M, max_iter: int = REPLAN_MAX_ITER):
    """Re-plan maneuvers ``k..3`` (0-based; k = 1, 2, 3) from a navigated state.

    Quasi-Newton iteration on the targets of :data:`REPLAN`: the first Jacobian is the
    nominal plan's analytic one (:class:`NominalPlan` sensitivities, no STM is
    propagated per run), then Broyden rank-one updates; a step that does not reduce the
    residual is halved (at most 5 times). The out-of-plane pair of maneuver 2 is iterated
    in Cartesian form ``(p, q) = dv2N (cos u2, sin u2)``, in which the plane change is
    almost linear (in polar form a correction of a few tenths of m/s turns u2 by tens of
    degrees and the chord Jacobian fails); ``u2`` stays on the node it started on.

    Parameters
    ----------
    ctx : RendezvousContext
    k : int
        First maneuver still to fly (1 = m2).
    t_tdb_s, x_mci, U_rad : float, (6,), float
        Navigated epoch, state (MCI) and unwrapped argument of latitude.
    mass_kg : float
        Mass the planner assumes, kg.
    u_rad, dv_rtn : (4,), (4, 3)
        Current plan (warm start): positions and RTN impulses.
    tol_m : float
        Convergence: every (metre-scaled) target residual below this, m.

    Returns
    -------
    dict
        ``u_rad``, ``dv_rtn`` (the new plan, earlier maneuvers unchanged), ``flight``
        (predicted: ``t``, ``x_pre``, ``dv_mci`` of maneuvers k..3), ``residual``,
        ``iterations`` (propagated flights after the first).

    Raises
    ------
    ReplanFailed
        ``numerical_failure`` (no convergence, propagation failure) or
        ``constraint_missed`` (absurd delta-v).
    """
    from lunarmc.rendezvous.correct import weights
    from lunarmc.rendezvous.trajectory import rtn_rows

    nom = ctx.nominal
    prob = nom.scenario.problem
    spec = REPLAN[k]
    rows = list(spec["rows"])
    W = weights(prob.E_aim)
    rows_aim = rtn_rows(prob.x_aim_mci)
    sens = nom.sens_elements if spec["target"] == "elements" else nom.sens_position
    V = math.sqrt(ctx.mu / float(prob.E_aim[0]))
    u = np.array(u_rad, float).copy()
    dv = np.array(dv_rtn, float).copy()
    cart = (1, 2) in spec["vars"] and (1, 3) in spec["vars"]
    names = [("pq", 0) if v == (1, 2) and cart else ("pq", 1) if v == (1, 3) and cart else ("C", v)
             for v in spec["vars"]]
    # Jacobian of the achieved targets in the internal variables
    cols = []
    u2n, n2n = float(nom.u_rad[1]), float(nom.dv_rtn[1, 2])
    n_ref = n2n if abs(n2n) > 1e-6 else 1e-6
    for kind, v in names:
        if kind == "C":
            kk, comp = v
            cols.append(sens[rows, kk, comp] * (1.0 / V if comp == 3 else 1.0))  # u scaled by V
        else:
            dN, dU = sens[rows, 1, 2], sens[rows, 1, 3] / n_ref
            c, s_ = math.cos(u2n), math.sin(u2n)
            cols.append(c * dN - s_ * dU if v == 0 else s_ * dN + c * dU)
    Js = np.array(cols).T
    scale = np.array([V if kind == "C" and v[1] == 3 else 1.0 for kind, v in names])

    def pack():
        z = []
        for kind, v in names:
            if kind == "C":
                kk, comp = v
                z.append((u[kk] if comp == 3 else dv[kk, comp]) * (V if comp == 3 else 1.0))
            else:
                z.append(dv[1, 2] * (math.cos(u[1]) if v == 0 else math.sin(u[1])))
        return np.array(z)

    def unpack(z):
        pq = [0.0, 0.0]
        for j, (kind, v) in enumerate(names):
            if kind == "C":
                kk, comp = v
                if comp == 3:
                    u[kk] = float(np.mod(z[j] / V, TWO_PI))
                else:
                    dv[kk, comp] = z[j]
            else:
                pq[v] = z[j]
        if cart:
            mag = math.hypot(pq[0], pq[1])
            if mag > 1e-9:
                u_new = math.atan2(pq[1], pq[0]) % TWO_PI
                if abs(float(wrap_pi(u_new - u[1]))) > 0.5 * math.pi:  # stay on the node in use
                    u[1], dv[1, 2] = (u_new + math.pi) % TWO_PI, -mag
                else:
                    u[1], dv[1, 2] = u_new, mag
            else:
                dv[1, 2] = 0.0

    ve = float(prob.ve_mps)

    def fly(z):
        unpack(z)
        return _fly_from(ctx.plan_backend, float(t_tdb_s), np.asarray(x_mci, float), float(U_rad), float(mass_kg),
                         k, prob.revs, u, dv, prob.t_f_tdb_s, ve)

    z = pack()
    try:
        fl = fly(z)
    except (ValueError, RuntimeError) as exc:
        raise ReplanFailed("numerical_failure", f"re-planning before maneuver {k + 1}: {exc}") from None
    d = _residual(prob, fl, spec, W, rows_aim)
    it = 0
    dv_cap = REPLAN_DV_FACTOR * nom.total_dv_mps + REPLAN_DV_OFFSET_MPS
    while np.max(np.abs(d)) > tol_m:
        it += 1
        if it > max_iter:
            raise ReplanFailed("numerical_failure", f"re-planning before maneuver {k + 1} did not converge in "
                                                    f"{max_iter} iterations (residual {np.max(np.abs(d)):.1f} m)")
        s = np.linalg.pinv(Js, rcond=1e-10) @ d
        step = 1.0
        for _ in range(6):
            z_try = z + step * s
            try:
                fl_try = fly(z_try)
                d_try = _residual(prob, fl_try, spec, W, rows_aim)
                ok = np.linalg.norm(d_try) < np.linalg.norm(d)
            except (ValueError, RuntimeError):
                ok = False
            if ok:
                break
            step *= 0.5
        else:
            unpack(z)
            raise ReplanFailed("numerical_failure", f"re-planning before maneuver {k + 1}: no step reduces the "
                                                    f"miss (residual {np.max(np.abs(d)):.1f} m)")
        ds = step * s
        if not float(ds @ ds) > 0.0:
            raise ReplanFailed("numerical_failure", f"re-planning before maneuver {k + 1}: singular Jacobian")
        y = -(d_try - d)  # change of the achieved targets
        Js = Js + np.outer(y - Js @ ds, ds) / float(ds @ ds)  # Broyden ("good") update
        z, fl, d = z_try, fl_try, d_try
        unpack(z)
        total = float(np.sum(np.linalg.norm(dv, axis=1)))
        if total > dv_cap:
            raise ReplanFailed("constraint_missed", f"re-planning before maneuver {k + 1}: total delta-v "
                                                    f"{total:.1f} m/s exceeds {dv_cap:.1f} m/s")
    unpack(z)
    return {"u_rad": u.copy(), "dv_rtn": dv.copy(), "flight": fl, "residual": d, "iterations": it}


# =======================================================================================
# one run
# =======================================================================================
def _rodrigues(theta):
    a = float(np.linalg.norm(theta))
    if a == 0.0:
        return np.eye(3)
    kx, ky, kz = np.asarray(theta) / a
    K = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + math.sin(a) * K + (1.0 - math.cos(a)) * (K @ K)


def _executed(dv_cmd, rows_cmd, scale, bias, theta_rtn):
    """Executed delta-v (MCI) of a command: magnitude scale/bias and RTN pointing rotation."""
    mag = float(np.linalg.norm(dv_cmd))
    if mag == 0.0:
        return np.zeros(3)
    e = dv_cmd / mag
    th = np.asarray(rows_cmd).T @ np.asarray(theta_rtn, float)
    return _rodrigues(th) @ (dv_cmd * (1.0 + scale) + bias * e)


def _inputs(inp: Mapping, srcs):
    """``{source name: value}`` of a run's inputs; a missing column takes the nominal value."""
    out = {}
    for s in srcs:
        cols = s.columns
        if not cols:
            continue
        if s.kind == "mismatch":
            out[s.name] = bool(inp.get(s.name, s.enabled))
            continue
        nomv = s.nominal()
        vals = np.array([float(inp[c]) if c in inp else float(nomv[j]) for j, c in enumerate(cols)])
        out[s.name] = vals if s.dims else float(vals[0])
    return out


class _Run:
    """Mutable state of one run (truth, filter, records)."""

    def __init__(self, ctx, fa_t, q_arcs, mass, x0, nav_filter, errors):
        from lunarmc.forces import make_work

        self.ctx = ctx
        self.fa = fa_t
        self.work = make_work(fa_t)
        self.q_arcs = q_arcs
        self.mass = float(mass)
        self.t = ctx.t0
        self.x = np.array(x0, float)
        self.od = nav_filter
        self.err = errors
        self.arc = 0
        self.rec_t, self.rec_x, self.rec_v = [], [], []
        self.nav_rec = []  # (t, estimate - truth (6,), 1-sigma (6,), P_rv (6, 6)) every series epoch
        self.obs = None  # guarded observer (lunarmc.rendezvous.live), or None

    def segment(self, t_b: float):
        """Propagate the truth (and the filter through the tracking data) to ``t_b``."""
        from lunarmc.core import integrators as ci
        from lunarmc.integrate import IntegrationError
        from lunarmc.navigation.tracking import measure, visible

        ctx = self.ctx
        g = ctx.grid
        if t_b <= self.t:
            return
        n_nav0 = len(self.nav_rec)
        i0, i1 = g.index_range(self.t, t_b)
        idx = np.arange(i0, i1)
        K = ctx.series_every
        if self.od is None:
            idx = idx[idx % K == 0]
        t_out = np.ascontiguousarray(g.t_tdb_s[idx])
        out = np.empty((idx.size, 7))
        t, y, _, status = ci.dop853_propagate(self.t, np.ascontiguousarray(self.x), float(t_b), TRUTH_RTOL, TRUTH_ATOL,
                                              0.0, 10_000_000, self.mass, self.fa, self.work, t_out, out,
                                              ctx.truth_h_max_s)
        if status < 0:
            raise IntegrationError(f"truth propagation failed at t = {t:.3f} (status {status})")
        r, v = out[:, 1:4], out[:, 4:7]
        keep = idx % K == 0
        self.rec_t.append(t_out[keep])
        self.rec_x.append(r[keep])
        self.rec_v.append(v[keep])
        if self.od is not None and idx.size:
            tr = ctx.tracking
            vis = visible(r, g.st_r_mci_m[:, idx], g.st_up_mci[:, idx], tr.elevation_mask_deg, tr.r_moon_m)
            rho, rr = measure(r, v, g.st_r_mci_m[:, idx], g.st_v_mci_mps[:, idx], vis, self.err["bias_range_m"],
                              self.err["bias_range_rate_mps"], self.err["noise"][idx])
            q = self.q_arcs[self.arc]
            od = self.od
            any_vis = vis.any(axis=0)
            for j in range(idx.size):
                i = idx[j]
                if not any_vis[j] and not keep[j]:
                    continue
                od.predict(float(t_out[j]), q)
                if any_vis[j]:
                    st = np.nonzero(vis[:, j])[0]
                    z = np.empty(2 * st.size)
                    z[0::2] = rho[st, j]
                    z[1::2] = rr[st, j]
                    od.update(z, st, ctx.st_r_e[i], ctx.st_v_e[i])
                if keep[j]:
                    P = od.P_rv
                    self.nav_rec.append((float(t_out[j]), od.x_mci - out[j, 1:7], np.sqrt(np.diag(P)), P))
        if self.od is not None:
            self.od.predict(float(t_b), self.q_arcs[self.arc])
        self.t, self.x = float(t_b), np.array(y, float)
        if self.obs is not None and keep.any():
            self._notify(n_nav0)

    def _notify(self, n_nav0: int):
        """Tell the observer of the samples (and navigation records) of the last segment."""
        from lunarmc.rendezvous.live import _read_only

        t0 = self.ctx.t0
        nav = [(a[0] - t0, _read_only(a[1]), _read_only(a[2]), _read_only(a[3])) for a in self.nav_rec[n_nav0:]]
        self.obs.segment(_read_only(self.rec_t[-1] - t0), _read_only(self.rec_x[-1]), _read_only(self.rec_v[-1]),
                         nav)

    def burn(self, dv_exec_mci):
        self.x[3:] += dv_exec_mci
        self.arc += 1

    def _coast(self, t_a, x_a, t_b, mass_kg):
        """Thrust-free truth state at ``t_b`` from ``(t_a, x_a)`` (DOP853, truth tolerances)."""
        from lunarmc.core import integrators as ci
        from lunarmc.integrate import IntegrationError

        if t_b == t_a:
            return np.array(x_a, float)
        t, y, _, status = ci.dop853_propagate(float(t_a), np.ascontiguousarray(x_a, dtype=np.float64), float(t_b),
                                              TRUTH_RTOL, TRUTH_ATOL, 0.0, 10_000_000, float(mass_kg), self.fa,
                                              self.work, np.zeros(0), np.zeros((0, 7)), self.ctx.truth_h_max_s)
        if status < 0:
            raise IntegrationError(f"truth propagation failed at t = {t:.3f} (status {status})")
        return np.array(y, float)

    def _record_burn_samples(self, t_out, Y):
        """Series samples (and navigation records, observer segment) at in-burn epochs."""
        if not t_out.size:
            return
        n_nav0 = len(self.nav_rec)
        self.rec_t.append(t_out)
        self.rec_x.append(Y[:, :3].copy())
        self.rec_v.append(Y[:, 3:6].copy())
        od = self.od
        if od is not None:
            q = self.q_arcs[self.arc]
            for j in range(t_out.size):
                od.predict(float(t_out[j]), q)  # no tracking data inside a burn
                P = od.P_rv
                self.nav_rec.append((float(t_out[j]), od.x_mci - Y[j, :6], np.sqrt(np.diag(P)), P))
        if self.obs is not None:
            self._notify(n_nav0)

    def finite_burn(self, t_k: float, dv_exec_mci, model, at_impulse=None) -> dict:
        """Fly a maneuver as a finite burn whose delta-v centroid is the impulse time ``t_k``.

        The truth coasts (:meth:`segment`) to the burn start ``t_k - c`` (``c`` =
        :meth:`FiniteBurnModel.impulse_centroid` of ``|dv_exec_mci|`` from the current true
        mass: the delta-v centroid of the burn falls on ``t_k``),
        then :func:`lunarmc.rendezvous.finite.thrust_arc_sampled` integrates the thrust arc on
        the run's truth force arrays (RK4, steps <= ``model.step_s``), thrust fixed in MCI
        along ``dv_exec_mci``, delivering ``|dv_exec_mci|`` of ideal delta-v; the true mass
        at the end is the burn's. The series epochs inside the burn (decimated grid epochs
        in ``(t_start, t_end]``) are recorded from the thrust arc and told to the observer
        as a segment (those before ``t_k`` before ``at_impulse``, the others after). The
        filter keeps its impulsive model: no tracking data is processed inside the burn;
        it is predicted to the in-burn series epochs before ``t_k`` (navigation records),
        to ``t_k``, then ``at_impulse(x_pre)`` is called (the caller applies the commanded
        impulse to the filter and tells the observer of the maneuver), then the filter is
        predicted to the in-burn epochs after ``t_k``. The caller checks that the burn
        starts after the current time.

        Returns
        -------
        dict
            ``t_start``, ``t_end`` (TDB s), ``burn_s``, ``main_s``, ``trim_s`` (durations of
            the burn and its phases, s), ``mass_start_kg``, ``mass_end_kg``, ``x_start``,
            ``x_end`` (MCI states at the burn start / end), ``x_pre`` (thrust-free truth
            state at ``t_k``: the impulse point of the pre-burn coast), ``dir_mci`` (unit
            thrust direction).
        """
        from lunarmc.rendezvous.finite import thrust_arc_sampled

        ctx = self.ctx
        dv = np.asarray(dv_exec_mci, dtype=np.float64)
        mag = float(np.linalg.norm(dv))
        if mag == 0.0:  # nothing to fly: the impulsive bookkeeping
            self.segment(t_k)
            if at_impulse is not None:
                at_impulse(self.x.copy())
            self.arc += 1
            x = self.x.copy()
            return {"t_start": float(t_k), "t_end": float(t_k), "burn_s": 0.0, "main_s": 0.0, "trim_s": 0.0,
                    "mass_start_kg": self.mass, "mass_end_kg": self.mass,
                    "x_start": x, "x_end": x.copy(), "x_pre": x.copy(), "dir_mci": np.zeros(3)}
        t_main, t_trim = model.phases(mag, self.mass)
        t_s = float(t_k) - model.impulse_centroid(mag, self.mass)  # delta-v centroid on t_k
        self.segment(t_s)
        x_s, m_s = self.x.copy(), self.mass
        x_pre = self._coast(t_s, x_s, float(t_k), m_s)
        t_e_nom = t_s + (t_main + t_trim)  # as thrust_arc_sampled
        g = ctx.grid
        i0, i1 = g.index_range(t_s, t_e_nom)
        idx = np.arange(i0, i1)
        idx = idx[idx % ctx.series_every == 0]
        t_out = np.ascontiguousarray(g.t_tdb_s[idx])
        d = dv / mag
        t_e, x_e, m_e, Y = thrust_arc_sampled(self.fa, self.work, t_s, x_s, m_s, d, model, mag, t_out)
        pre = t_out < float(t_k)
        self._record_burn_samples(t_out[pre], Y[pre])
        if self.od is not None:
            self.od.predict(float(t_k), self.q_arcs[self.arc])
        if at_impulse is not None:
            at_impulse(x_pre)
        self.arc += 1
        self._record_burn_samples(t_out[~pre], Y[~pre])
        self.t, self.x, self.mass = float(t_e), np.array(x_e, float), float(m_e)
        return {"t_start": t_s, "t_end": float(t_e), "burn_s": t_main + t_trim, "main_s": t_main, "trim_s": t_trim,
                "mass_start_kg": m_s, "mass_end_kg": float(m_e), "x_start": x_s, "x_end": self.x.copy(),
                "x_pre": x_pre, "dir_mci": d}


def _finite_truth(ctx) -> bool:
    """``rendezvous.finite.monte_carlo`` (default true): the truth flies finite burns."""
    fin = ctx.scenario.r.get("finite") or {}
    return bool(fin.get("monte_carlo", True))


def _perilune_radius(x, mu):
    r = x[:3]
    v = x[3:]
    rn = float(np.linalg.norm(r))
    en = 0.5 * float(v @ v) - mu / rn
    h = np.cross(r, v)
    if en >= 0.0:
        return math.inf  # not bound
    a = -mu / (2.0 * en)
    e = math.sqrt(max(0.0, 1.0 + 2.0 * en * float(h @ h) / mu ** 2))
    return a * (1.0 - e)


def _u_unwrapped(x, mu, U_ref):
    from lunarmc.rendezvous.trajectory import elements_mce

    return U_ref + float(wrap_pi(elements_mce(x, mu)[5] - U_ref))


def _aim_metrics(prob, x_f, E_f, mu):
    from lunarmc.rendezvous.correct import aim_residual
    from lunarmc.rendezvous.trajectory import rtn_rows

    d = -aim_residual(prob.E_aim, E_f)  # achieved - aim
    dr = rtn_rows(prob.x_aim_mci) @ (x_f[:3] - prob.x_aim_mci[:3])
    h = np.cross(x_f[:3], x_f[3:])
    u_dot = float(np.linalg.norm(h)) / float(x_f[:3] @ x_f[:3])
    return {"aim_along_m": float(dr[1]), "aim_radial_m": float(dr[0]), "aim_cross_m": float(dr[2]),
            "aim_miss_m": float(np.linalg.norm(dr)), "aim_time_s": float(-d[5] / u_dot), "aim_da_m": float(d[0]),
            "aim_dex": float(d[1]), "aim_dey": float(d[2]), "aim_di_rad": float(d[3]), "aim_draan_rad": float(d[4]),
            "aim_du_rad": float(d[5])}


def _failed(reason, msg, metrics=None, events=None, series=None):
    return {"status": "failed", "reason": f"{reason}: {msg}", "metrics": metrics or {}, "series": series,
            "events": events or []}


def simulate_run(ctx: RendezvousContext, inputs: Mapping, run_ss: np.random.SeedSequence, srcs,
                 navigation: str | None = None, keep_details: bool = False, observer=None,
                 series: bool = True) -> dict:
    """Fly one run (see the module docstring); returns the runner's result mapping.

    Parameters
    ----------
    ctx : RendezvousContext
    inputs : mapping
        The run's row of sampled inputs (``<source>.<dim>`` columns; missing = nominal).
    run_ss : numpy.random.SeedSequence
        The run's root seed sequence (tracking noise from the ``orbit_determination``
        source's stream).
    srcs : list of ErrorSource
        The run's sources (their sigmas set the filter's a-priori and execution
        covariances; a disabled ``orbit_determination`` source means perfect navigation).
    navigation : {'perfect', 'filter'}, optional
        Default ``ctx.navigation``.
    keep_details : bool
        Also return ``details`` (navigation table, OD solutions, plans) for reports.
    observer : lunarmc.rendezvous.live.RendezvousObserver, optional
        Told of the run as it flies (``begin``, ``segment`` after every truth segment with
        samples, ``replan``, ``maneuver``, and ``finish`` exactly once with the result, also
        for failed runs and, before the exception propagates, if the run raises). The
        results are the same with or without it. An exception of the observer propagates as
        :class:`lunarmc.rendezvous.live.ObserverError`.
    series : bool
        False: ``series`` is None in the result of an ok run (failed runs always have it).
    """
    if observer is None:
        return _simulate(ctx, inputs, run_ss, srcs, navigation, keep_details, None, series)
    from lunarmc.rendezvous.live import _Guarded

    obs = _Guarded(observer)
    try:
        obs.begin(ctx)
        res = _simulate(ctx, inputs, run_ss, srcs, navigation, keep_details, obs, series)
    except BaseException as exc:
        try:
            observer.finish(_failed("exception", f"{type(exc).__name__}: {exc}"))
        except Exception:  # noqa: BLE001 - the run's own exception is the one to report
            pass
        raise
    obs.finish(res)
    return res


def _simulate(ctx, inputs, run_ss, srcs, navigation, keep_details, obs, want_series=True):
    """Body of :func:`simulate_run` (``obs``: guarded observer or None)."""
    from lunarmc.mc.seeding import source_generator
    from lunarmc.navigation.orbit_determination import OrbitDeterminationFilter, execution_covariance, nees
    from lunarmc.navigation.tracking import draw_tracking_errors
    from lunarmc.rendezvous.trajectory import elements_mce, rtn_rows

    nav = navigation or ctx.navigation
    odsrc = _find(srcs, "orbit_determination")
    if odsrc is None or not odsrc.enabled:
        nav = "perfect"
    nom = ctx.nominal
    prob = nom.scenario.problem
    mu = ctx.mu
    val = _inputs(inputs, srcs)

    def comp(name, j, default=0.0):
        v = val.get(name)
        if v is None:
            return default
        return float(np.atleast_1d(v)[j])

    ins = [comp("insertion_heights", 0), comp("insertion_heights", 1), comp("insertion_angles", 0),
           comp("insertion_angles", 1), comp("insertion_angles", 2)]
    x0 = insertion_state(nom.scenario, *ins)
    mass0_nom = float(ctx.vehicle["mass_kg"])
    mass = mass0_nom + (float(val["ascender_mass"]) if "ascender_mass" in val else 0.0)
    fa_t, q_arcs, _desc = run_truth(ctx, srcs, inputs, run_ss)
    scale = [comp("maneuver_magnitude_scale", k) for k in range(4)]
    bias = [comp("maneuver_magnitude_bias", k) for k in range(4)]
    point = [np.array([comp("maneuver_pointing", 3 * k + a) for a in range(3)]) for k in range(4)]
    s_scale = [_std(srcs, "maneuver_magnitude_scale", k) for k in range(4)]
    s_bias = [_std(srcs, "maneuver_magnitude_bias", k) for k in range(4)]
    s_point = [np.array([_std(srcs, "maneuver_pointing", 3 * k + a) for a in range(3)]) for k in range(4)]
    od = None
    errors = None
    if nav == "filter":
        tr = ctx.tracking
        errors = draw_tracking_errors(source_generator(run_ss, "orbit_determination"), tr, ctx.grid.n)
        sig = np.array([_std(srcs, "insertion_heights", 0), _std(srcs, "insertion_heights", 1),
                        _std(srcs, "insertion_angles", 0), _std(srcs, "insertion_angles", 1),
                        _std(srcs, "insertion_angles", 2)])
        J = ctx.insertion_jac
        P0 = J @ np.diag(sig ** 2) @ J.T
        P0 += np.diag([ctx.od.apriori_floor_m ** 2] * 3 + [ctx.od.apriori_floor_mps ** 2] * 3)
        od = OrbitDeterminationFilter(ctx.fa_onboard, ctx.t0, prob.x0_mci, P0, tr.n_stations, tr.range_sigma_m,
                                      tr.range_rate_sigma_mps, tr.range_bias_sigma_m, tr.range_rate_bias_sigma_mps,
                                      settings=ctx.od, mass_kg=mass0_nom)
    run = _Run(ctx, fa_t, q_arcs, mass, x0, od, errors)
    run.obs = obs
    fin_mc = _finite_truth(ctx)
    fin_model = nom.scenario.finite
    if ctx.truth_burn_step_s is not None:
        fin_model = dataclasses.replace(fin_model, step_s=float(ctx.truth_burn_step_s))
    t_post = np.zeros(4)  # epoch of x_post_t: impulse time (impulsive) or burn end (finite)
    t_burn = np.zeros((4, 2))
    burns: list = []
    metrics: dict = {}
    events: list = []
    u_plan = nom.u_rad.copy()
    dv_plan = nom.dv_rtn.copy()
    t_plan = nom.t_imp.copy()
    t_exec = np.zeros(4)
    x_pre_t = np.zeros((4, 6))
    x_post_t = np.zeros((4, 6))
    dv_exec = np.zeros((4, 3))
    m_pre = np.zeros(4)
    U_pre_t = np.zeros(4)
    U_post_t = np.zeros(4)
    iters = 0
    nis_all = []
    od_sol = {}
    plans = [{"after": "nominal", "u_rad": u_plan.tolist(), "dv_rtn": dv_plan.tolist(), "t_tdb_s": t_plan.tolist()}]
    est_mass = mass0_nom

    def series():
        return _series(ctx, run)

    try:
        # maneuver 1 as planned
        for k in range(4):
            if k == 0:
                if not fin_mc:
                    run.segment(float(t_plan[0]))
                dv_cmd = nom.dv_mci[0].copy()
                rows_cmd = rtn_rows(nom.solution.flight.x_pre[0])
                t_k = float(t_plan[0])
            else:
                t_cut = float(t_plan[k]) - ctx.od.cutoff_before_maneuver_s
                t_cut = max(t_cut, run.t)
                run.segment(t_cut)
                if od is not None:
                    x_nav = od.x_mci
                    P = od.P_rv
                    e = x_nav - run.x
                    name = _MAN[k]
                    metrics[f"od_pos_err_m_before_{name}"] = float(np.linalg.norm(e[:3]))
                    metrics[f"od_vel_err_mps_before_{name}"] = float(np.linalg.norm(e[3:]))
                    metrics[f"od_pos_3sigma_m_before_{name}"] = 3.0 * math.sqrt(float(np.trace(P[:3, :3])))
                    metrics[f"od_nees_before_{name}"] = nees(e, P)
                    od_sol[name] = {"t_tdb_s": run.t, "err": e.tolist(), "P": P.tolist()}
                else:
                    x_nav = run.x.copy()
                    metrics[f"od_pos_err_m_before_{_MAN[k]}"] = 0.0
                    metrics[f"od_vel_err_mps_before_{_MAN[k]}"] = 0.0
                # unwrapped u of the navigated state, from the previous maneuver's predicted orbit
                from lunarmc.rendezvous.windows import u_at_time

                U_ref = u_at_time(t_post[k - 1], x_post_t[k - 1], U_post_t[k - 1], run.t, mu)
                U_nav = _u_unwrapped(x_nav, mu, U_ref)
                try:
                    rp = replan(ctx, k, run.t, x_nav, U_nav, est_mass, u_plan, dv_plan)
                except ReplanFailed as exc:
                    return _failed(exc.reason, str(exc), metrics, events, series())
                iters += rp["iterations"]
                u_plan, dv_plan = rp["u_rad"], rp["dv_rtn"]
                fl = rp["flight"]
                t_plan[k:] = fl["t"]
                plans.append({"after": f"od_before_{_MAN[k]}", "u_rad": u_plan.tolist(), "dv_rtn": dv_plan.tolist(),
                              "t_tdb_s": t_plan.tolist(), "iterations": rp["iterations"]})
                if obs is not None:
                    obs.replan(k, run.t - ctx.t0, {"iterations": int(rp["iterations"]), "u_rad": u_plan.copy(),
                                                   "dv_rtn_mps": dv_plan.copy(), "t_impulse_s": t_plan - ctx.t0,
                                                   "residual": np.array(rp["residual"], float)})
                t_k = float(fl["t"][0])
                if t_k <= run.t:
                    return _failed("constraint_missed", f"maneuver {k + 1} re-planned at or before its data cutoff",
                                   metrics, events, series())
                dv_cmd = fl["dv_mci"][0].copy()
                rows_cmd = rtn_rows(fl["x_pre"][0])
                if not fin_mc:
                    run.segment(t_k)
            # execute maneuver k in the truth
            dv_e = _executed(dv_cmd, rows_cmd, scale[k], bias[k], point[k])
            t_exec[k] = t_k
            U_ref = TWO_PI * (int(prob.revs[k]) - 1) + float(u_plan[k])
            if fin_mc:
                mag_e = float(np.linalg.norm(dv_e))
                if mag_e > 0.0 and t_k - fin_model.impulse_centroid(mag_e, run.mass) <= run.t:
                    return _failed("constraint_missed", f"burn {k + 1} would start at or before its data cutoff",
                                   metrics, events, series())
                Q_exec = (execution_covariance(dv_cmd, rows_cmd, s_scale[k], s_bias[k], s_point[k])
                          if od is not None else None)

                def at_impulse(x_pre, k=k, t_k=t_k, dv_e=dv_e, dv_cmd=dv_cmd, Q_exec=Q_exec):
                    if od is not None:  # the ground's impulsive model of the burn
                        od.maneuver(dv_cmd, Q_exec)
                    if obs is not None:
                        obs.maneuver(k, t_k - ctx.t0, np.array(dv_e, float), np.array(dv_cmd, float),
                                     np.array(x_pre, float))

                b = run.finite_burn(t_k, dv_e, fin_model, at_impulse)
                burns.append(b)
                x_pre_t[k] = b["x_pre"]
                m_pre[k] = b["mass_start_kg"]
                U_pre_t[k] = _u_unwrapped(b["x_pre"], mu, U_ref)
                t_post[k] = b["t_end"]
                t_burn[k] = (b["t_start"], b["t_end"])
                dv_exec[k] = dv_e
                events.append({"t_s": t_k - ctx.t0, "event": f"maneuver_{k + 1}", "dv_mps": mag_e,
                               "dv_cmd_mps": float(np.linalg.norm(dv_cmd)), "t_start_s": b["t_start"] - ctx.t0,
                               "t_end_s": b["t_end"] - ctx.t0, "burn_s": b["burn_s"],
                               "mass_start_kg": b["mass_start_kg"], "mass_end_kg": b["mass_end_kg"]})
            else:
                x_pre = run.x.copy()
                x_pre_t[k] = x_pre
                m_pre[k] = run.mass
                U_pre_t[k] = _u_unwrapped(x_pre, mu, U_ref)
                t_post[k] = t_k
                run.burn(dv_e)
                dv_exec[k] = dv_e
                events.append({"t_s": t_k - ctx.t0, "event": f"maneuver_{k + 1}",
                               "dv_mps": float(np.linalg.norm(dv_e)), "dv_cmd_mps": float(np.linalg.norm(dv_cmd))})
                if obs is not None:
                    obs.maneuver(k, t_k - ctx.t0, np.array(dv_e, float), np.array(dv_cmd, float), x_pre.copy())
            rp_ = _perilune_radius(run.x, mu)
            if not math.isfinite(rp_):
                return _failed("constraint_missed", f"escape (hyperbolic) orbit after maneuver {k + 1}", metrics,
                               events, series())
            if rp_ < ctx.r_moon_m:
                return _failed("crash", f"osculating perilune {(rp_ - ctx.r_moon_m) / 1e3:.1f} km below the surface "
                                        f"after maneuver {k + 1}", metrics, events, series())
            x_post_t[k] = run.x.copy()
            U_post_t[k] = _u_unwrapped(run.x, mu, U_pre_t[k])
            if not fin_mc:  # (finite: the burn's mass; the filter got the impulse at t_k)
                run.mass *= math.exp(-float(np.linalg.norm(dv_e)) / float(prob.ve_mps))
            est_mass *= math.exp(-float(np.linalg.norm(dv_cmd)) / float(prob.ve_mps))
            if od is not None and not fin_mc:
                od.maneuver(dv_cmd, execution_covariance(dv_cmd, rows_cmd, s_scale[k], s_bias[k], s_point[k]))
        run.segment(ctx.t_f)
    except (ValueError, RuntimeError, FloatingPointError) as exc:
        return _failed("numerical_failure", f"{type(exc).__name__}: {exc}", metrics, events, series())
    # --- outcome
    x_f = run.x
    from lunarmc.rendezvous._kepler import lambda_to_u, mean_motion, u_to_lambda

    E4 = elements_mce(x_post_t[3], mu)
    E4[5] = U_post_t[3]
    lam = u_to_lambda(E4) + mean_motion(E4[0], mu) * (ctx.t_f - t_post[3])
    U_pred = float(lambda_to_u(E4[0], E4[1], E4[2], lam))
    E_f = elements_mce(x_f, mu)
    E_f[5] = U_pred + float(wrap_pi(E_f[5] - U_pred))
    metrics.update(_aim_metrics(prob, x_f, E_f, mu))
    mags = np.linalg.norm(dv_exec, axis=1)
    for k in range(4):
        metrics[f"dv{k + 1}_mps"] = float(mags[k])
    metrics["total_dv_mps"] = float(mags.sum())
    metrics["extra_dv_mps"] = float(mags.sum() - nom.total_dv_mps)
    metrics["replan_iterations"] = float(iters)
    ok_w, min_margin, viol = _window_check(ctx, t_exec, x_pre_t, x_post_t, dv_exec, U_pre_t, U_post_t, m_pre, x_f, E_f,
                                           t_burn if fin_mc else None)
    metrics["window_ok"] = bool(ok_w)
    metrics["window_min_margin_s"] = float(min_margin)
    lo, hi = ctx.aim_time_window_s
    metrics["aim_ok"] = bool(abs(metrics["aim_along_m"]) <= AIM_ALONG_TOL_M and lo <= metrics["aim_time_s"] <= hi)
    if od is not None:
        nis = np.array([(v, dof) for _, v, dof in od.nis])
        metrics["od_nis_mean"] = float(nis[:, 0].sum() / nis[:, 1].sum()) if nis.size else math.nan
    events.append({"t_s": ctx.t_f - ctx.t0, "event": "aim_point"})
    res = {"status": "ok", "reason": "", "metrics": metrics, "series": series() if want_series else None,
           "events": events}
    if not ok_w:
        res["window_violations"] = viol
    if keep_details:
        res["details"] = {"od": od_sol, "plans": plans, "nav_records": run.nav_rec,
                          "t_exec": t_exec.tolist(), "dv_exec_mci": dv_exec.tolist(), "window_violations": viol,
                          "nis": list(od.nis) if od is not None else []}
        if fin_mc:
            res["details"]["burns"] = burns
    return res


def _window_check(ctx, t_exec, x_pre, x_post, dv_exec, U_pre, U_post, m_pre, x_f, E_f, t_burn=None):
    """Tracking-window check of the executed burns.

    Impulsive truth (``t_burn`` None): ``x_post`` at ``t_exec``, burn durations from the
    executed delta-v and ``m_pre``. Finite truth: ``t_burn`` (4, 2) the flown burn start /
    end, ``x_post`` at the burn end, ``x_pre`` the pre-burn coast state at ``t_exec``.
    """
    from lunarmc.rendezvous import windows as win
    from lunarmc.rendezvous.trajectory import Flight, rtn_rows

    sc = ctx.scenario
    w = ctx.windows
    dv_rtn = np.array([rtn_rows(x_pre[k]) @ dv_exec[k] for k in range(4)])
    if t_burn is None:
        t_start, t_end, fin = np.array(t_exec), np.array(t_exec), False
    else:
        t_start, t_end, fin = np.array(t_burn[:, 0]), np.array(t_burn[:, 1]), True
    fl = Flight(t0=ctx.t0, x0=x_pre[0], t_imp=np.array(t_exec), x_pre=np.array(x_pre), x_post=np.array(x_post),
                dv_mci=np.array(dv_exec), dv_rtn=dv_rtn, U_pre=np.array(U_pre), U_post=np.array(U_post),
                mass_pre=np.array(m_pre), mass_post=np.array(m_pre), t_start=t_start,
                t_end=t_end, t_f=ctx.t_f, x_f=x_f, E_f=E_f, finite=fin)
    if not w["enabled"]:
        return True, math.inf, []
    if w["source"] == "geometry":
        gw = {k: win.geometry_window(fl, k, ctx.mu, w["stations"], ctx.table, float(w["elevation_mask_deg"]),
                                     ctx.r_moon_m) for k in range(4)}
        tls = win.timelines(fl, sc.problem.revs, ctx.mu, sc.finite, source="geometry", geometry_windows=gw)
    else:
        tls = win.timelines(fl, sc.problem.revs, ctx.mu, sc.finite, windows=sc.vis_ranges, source="config")
    viol = win.check_timelines(tls, float(w["aos_margin_min"]), float(w["los_margin_min"]))
    margin = min(min(tl.aos_margin_min - float(w["aos_margin_min"]), tl.los_margin_min - float(w["los_margin_min"]))
                 for tl in tls) * 60.0
    return not viol, margin, viol


def _series(ctx: RendezvousContext, run: _Run) -> pd.DataFrame:
    """Decimated trajectory, LVLH relative motion and navigation error of a run."""
    t = np.concatenate(run.rec_t) if run.rec_t else np.zeros(0)
    r = np.concatenate(run.rec_x) if run.rec_x else np.zeros((0, 3))
    n = t.size
    t_s = t - ctx.t0
    radial, along, cross = lvlh_relative(ctx, t_s, r)
    v = np.concatenate(run.rec_v) if run.rec_v else np.zeros((0, 3))
    df = pd.DataFrame({"t_s": t_s, "x_mci_m": r[:, 0], "y_mci_m": r[:, 1], "z_mci_m": r[:, 2],
                       "vx_mci_mps": v[:, 0], "vy_mci_mps": v[:, 1], "vz_mci_mps": v[:, 2],
                       "radial_m": radial, "along_m": along, "cross_m": cross})
    nav_cols = ("err_r_m", "err_t_m", "err_n_m", "sigma_r_m", "sigma_t_m", "sigma_n_m",
                "err_vr_mps", "err_vt_mps", "err_vn_mps", "sigma_vr_mps", "sigma_vt_mps", "sigma_vn_mps", "nees")
    for c in nav_cols:
        df[c] = np.nan
    if run.nav_rec and n:
        nav = _nav_table(run, ctx.t0)
        j = np.searchsorted(df["t_s"].to_numpy(), nav["t_s"].to_numpy())
        j = np.clip(j, 0, n - 1)
        hit = np.isclose(df["t_s"].to_numpy()[j], nav["t_s"].to_numpy(), atol=1e-3)
        for c in nav_cols:
            col = df[c].to_numpy().copy()
            col[j[hit]] = nav[c].to_numpy()[hit]
            df[c] = col
    units = {"t_s": "s", "x_mci_m": "m", "y_mci_m": "m", "z_mci_m": "m", "vx_mci_mps": "m/s", "vy_mci_mps": "m/s",
             "vz_mci_mps": "m/s", "radial_m": "m", "along_m": "m",
             "cross_m": "m", "nees": "1"}
    for c in nav_cols[:-1]:
        units[c] = "m" if c.endswith("_m") else "m/s"
    df.attrs["units"] = units
    return df


def lvlh_relative(ctx: RendezvousContext, t_s, r_mci_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position of the ascender relative to the orbiter in the orbiter's LVLH frame.

    The orbiter state is taken at the nearest decimated-grid epoch (``ctx.orbiter_r`` /
    ``ctx.orbiter_v``, spacing ``ctx.tracking.sample_interval_s * ctx.series_every``); the
    axes are radial ``r_o / |r_o|``, cross-track ``h_o / |h_o|`` and along-track
    ``cross x radial``. The series' ``radial_m`` / ``along_m`` / ``cross_m`` columns are this
    function of the series' ``t_s`` and positions (row by row, bit for bit).

    Parameters
    ----------
    ctx : RendezvousContext
    t_s : array_like (n,)
        Mission time (TDB s since ``ctx.t0``) of the samples, on the decimated grid.
    r_mci_m : array_like (n, 3)
        Ascender positions, MCI, m.

    Returns
    -------
    radial_m, along_m, cross_m : ndarray (n,)
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    r = np.asarray(r_mci_m, dtype=np.float64).reshape(-1, 3)
    k = np.rint(t_s / (ctx.tracking.sample_interval_s * ctx.series_every)).astype(int)
    k = np.clip(k, 0, ctx.orbiter_r.shape[0] - 1)
    ro, vo = ctx.orbiter_r[k], ctx.orbiter_v[k]
    er = ro / np.linalg.norm(ro, axis=1)[:, None]
    hn = np.cross(ro, vo)
    en = hn / np.linalg.norm(hn, axis=1)[:, None]
    et = np.cross(en, er)
    d = r - ro
    return np.sum(d * er, axis=1), np.sum(d * et, axis=1), np.sum(d * en, axis=1)


def navigation_rtn(err, P, r_mci_m, v_mci_mps) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Navigation error and 1-sigma in the vehicle's RTN frame, and NEES.

    Parameters
    ----------
    err : array_like (n, 6)
        Estimate - truth ``[r (m), v (m/s)]``, MCI.
    P : array_like (n, 6, 6)
        Position/velocity covariance of the estimate, MCI (m^2, m^2/s, m^2/s^2).
    r_mci_m, v_mci_mps : array_like (n, 3)
        True state defining the RTN axes (rows R, T, N).

    Returns
    -------
    err_rtn : ndarray (n, 6)
        ``[r_R, r_T, r_N (m), v_R, v_T, v_N (m/s)]``.
    sigma_rtn : ndarray (n, 6)
        Square roots of the diagonal of the rotated covariance.
    nees : ndarray (n,)
        ``err^T P^-1 err`` (frame independent).
    """
    e = np.asarray(err, dtype=np.float64).reshape(-1, 6)
    P = np.asarray(P, dtype=np.float64).reshape(-1, 6, 6)
    Rm = _rtn_stack(np.asarray(r_mci_m, dtype=np.float64).reshape(-1, 3),
                    np.asarray(v_mci_mps, dtype=np.float64).reshape(-1, 3))
    B = np.zeros((e.shape[0], 6, 6))
    B[:, :3, :3] = Rm
    B[:, 3:, 3:] = Rm
    er = np.einsum("nij,nj->ni", B, e)
    Pr = np.einsum("nij,njk,nlk->nil", B, P, B)
    sd = np.sqrt(np.maximum(np.diagonal(Pr, axis1=1, axis2=2), 0.0))
    ne = np.einsum("ni,ni->n", e, np.linalg.solve(P, e[..., None])[..., 0])
    return er, sd, ne


def _rtn_stack(r, v):
    """RTN unit vectors (N, 3, 3) (rows R, T, N) of states."""
    er = r / np.linalg.norm(r, axis=1)[:, None]
    h = np.cross(r, v)
    en = h / np.linalg.norm(h, axis=1)[:, None]
    return np.stack([er, np.cross(en, er), en], axis=1)


def _nav_table(run: _Run, t0: float) -> pd.DataFrame:
    """Navigation error (estimate - truth) and 1-sigma in the vehicle's RTN, and NEES."""
    cols = ("err_r_m", "err_t_m", "err_n_m", "err_vr_mps", "err_vt_mps", "err_vn_mps")
    sig = ("sigma_r_m", "sigma_t_m", "sigma_n_m", "sigma_vr_mps", "sigma_vt_mps", "sigma_vn_mps")
    if not run.nav_rec:
        return pd.DataFrame({c: [] for c in ("t_s",) + cols + sig + ("nees",)})
    t = np.array([a[0] for a in run.nav_rec])
    e = np.array([a[1] for a in run.nav_rec])
    P = np.array([a[3] for a in run.nav_rec])
    tt = np.concatenate(run.rec_t)
    xx = np.concatenate(run.rec_x)
    vv = np.concatenate(run.rec_v)
    j = np.clip(np.searchsorted(tt, t), 0, tt.size - 1)
    er, sd, ne = navigation_rtn(e, P, xx[j], vv[j])
    out = {"t_s": t - t0}
    for i, c in enumerate(cols):
        out[c] = er[:, i]
    for i, c in enumerate(sig):
        out[c] = sd[:, i]
    out["nees"] = ne
    return pd.DataFrame(out)


def run_one(context: RendezvousContext, run_id: int, inputs: Mapping, run_ss: np.random.SeedSequence,
            srcs=None, observer=None) -> dict:
    """Runner hook: one Monte Carlo run (see :func:`simulate_run`; ``observer`` as there)."""
    if srcs is None:
        srcs = sources(context.cfg)
    return simulate_run(context, inputs, run_ss, srcs, observer=observer)


def run_many(context: RendezvousContext, items, progress=None, series_runs: int | None = None) -> list[dict]:
    """Runner hook: the runs of a chunk in order (``items``: ``(run_id, inputs, run_ss, sources)``),
    each as :func:`run_one`; the series of an ok run with id ``>= series_runs`` is not built
    (the chunk does not keep it, :func:`lunarmc.mc.runner.run_chunk`). A run that raises is a
    failed row with the exception in its reason, as the runner makes it."""
    import traceback
    from pathlib import Path

    out = []
    for rid, inputs, rss, srcs in items:
        keep = series_runs is None or int(rid) < int(series_runs)
        try:
            res = simulate_run(context, inputs, rss, sources(context.cfg) if srcs is None else srcs, series=keep)
        except Exception as exc:  # recorded, the chunk goes on
            tb = traceback.extract_tb(exc.__traceback__)[-1]
            res = {"status": "failed", "metrics": {}, "series": None, "events": [],
                   "reason": f"exception: {type(exc).__name__}: {exc} ({Path(tb.filename).name}:{tb.lineno})"}
        out.append(res)
        if progress is not None:
            progress.update(1)
    return out

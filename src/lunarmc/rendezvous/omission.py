"""Force-model ranking by omission for Mission B (rendezvous phasing).

See :mod:`lunarmc.analysis.omission` for the two methods and the table. Here:

Reference flight (:func:`reference_flight`)
    The Monte Carlo run with perfect navigation (maneuvers 2-4 re-planned from the true
    state), every error source at its nominal value (or a sampled inputs row), flown by the
    Monte Carlo itself (:func:`lunarmc.rendezvous.montecarlo.simulate_run`): its burns as
    the truth flew them (finite: main then trim engines, thrust fixed in MCI along the
    executed delta-v, starting so that the delta-v centroid falls on the impulse time;
    impulsive truth: the executed impulses), from insertion to the aim time.

Open loop (:func:`open_loop`)
    The burns replayed (:func:`lunarmc.core.replay.replay_pair`: RK4, coasts in equal steps
    of at most ``omission.rendezvous_step_s`` (5 s), burns of at most
    ``rendezvous.finite.step_s``) in the run's truth model and, as a difference integrated
    alongside, in the truth without the perturbation; no re-planning. Metrics at the aim
    time: ``aim_miss_m`` = |position difference|, ``aim_along_m`` = |its along-track
    component| (RTN of the aim state, as the Monte Carlo's aim metrics). The fixed-step
    replay integrates the *difference* of the two models; its own integration error (cm
    over 51 h against the Monte Carlo's DOP853) changes that difference only to second
    order.

    ``integrator_step``: the Monte Carlo's truth integrators at their configured steps
    (DOP853, rtol 1e-11, adaptive, on the coasts; RK4 of at most ``finite.step_s`` on the
    burns) against the same with every step ``refinement`` times shorter (DOP853 capped at
    1/``refinement`` of the coast's mean configured step). ``noise_floor``: the same
    refinement against ``2 refinement``. ``guidance_cycle``: not applicable - the
    rendezvous has no guidance cycle (each burn is commanded once, fixed in inertial space,
    and re-planning happens at fixed epochs).

Closed loop (:func:`closed_loop`)
    The Monte Carlo run with orbit determination (the EKF on two-way range / range-rate)
    and re-planning of maneuvers 2-4, every error source at its nominal value, the tracking
    noise of run 0 of the stream ``rendezvous/omission`` (common random numbers: the same
    draws in every run of the comparison, the noise indexed by the tracking epochs, not by
    the integration). ``effect = metric(onboard as configured) - metric(onboard plus the
    term)`` (a context re-planned in that onboard model: nominal plan, orbit
    determination, re-planning) on ``aim_miss_m``, ``aim_along_m`` and ``total_dv_mps``.
    ``integrator_step``: the truth at its configured steps against 10x finer (same DOP853
    cap and burn steps as the open loop). ``noise_floor``: the change of the metrics when
    the insertion argument of latitude moves by 1e-15 rad (2 nm along the orbit, a few units
    in the last place of the state).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from lunarmc.analysis import omission as om
from lunarmc.core import replay as kr

__all__ = ["OPEN_LOOP_METRICS", "CLOSED_LOOP_METRICS", "RvFlight", "reference_flight", "without_model", "replay",
           "open_loop", "closed_loop", "omission_rows"]

MISSION = "rendezvous"
OPEN_LOOP_METRICS = {"aim_miss_m": "m", "aim_along_m": "m"}
CLOSED_LOOP_METRICS = {"aim_miss_m": "m", "aim_along_m": "m", "total_dv_mps": "m/s"}
_NA = "the rendezvous has no guidance cycle: each burn is commanded once (fixed in MCI) and re-planned at fixed epochs"
#: insertion argument-of-latitude change of the closed-loop noise floor, rad (2 nm along the orbit)
_FLOOR_NUDGE_RAD = 1e-15


@dataclass
class RvFlight:
    """A flown rendezvous as segments (coast steps and burn phases).

    Attributes
    ----------
    t0, t_f : float
        Insertion and aim epochs, TDB s.
    tau : ndarray (n + 1,)
        Segment edges, s after ``t0``.
    thrust : ndarray (n, 3)
        Thrust held over each segment, N, MCI (zero on coasts).
    mdot : ndarray (n,)
        Mass flow, kg/s.
    nsub : ndarray (n,) int
        RK4 steps per segment.
    dv : ndarray (n, 3)
        Impulse at the start of each segment (impulsive truth), m/s.
    coast : ndarray (n,) bool
        Coast segments.
    y0 : ndarray (7,)
        Insertion state and mass.
    fa, work
        The run's truth model.
    x_aim : ndarray (6,)
        The aim state (MCI).
    burns : list of dict
        The flown burns (``t_start``, ``main_s``, ``trim_s``, ``dir_mci``, ...).
    result : dict
        The Monte Carlo run's result.
    """

    t0: float
    t_f: float
    tau: np.ndarray
    thrust: np.ndarray
    mdot: np.ndarray
    nsub: np.ndarray
    dv: np.ndarray
    coast: np.ndarray
    y0: np.ndarray
    fa: Any
    work: np.ndarray
    x_aim: np.ndarray
    burns: list
    result: dict


def _insertion(ctx, inputs: Mapping, srcs) -> tuple[np.ndarray, float]:
    """The run's true insertion state and mass (as :func:`lunarmc.rendezvous.montecarlo.simulate_run`)."""
    from lunarmc.rendezvous import montecarlo as rmc

    val = rmc._inputs(inputs, srcs)

    def comp(name, j):
        v = val.get(name)
        return 0.0 if v is None else float(np.atleast_1d(v)[j])

    ins = [comp("insertion_heights", 0), comp("insertion_heights", 1), comp("insertion_angles", 0),
           comp("insertion_angles", 1), comp("insertion_angles", 2)]
    mass = float(ctx.vehicle["mass_kg"]) + (float(val["ascender_mass"]) if "ascender_mass" in val else 0.0)
    return rmc.insertion_state(ctx.scenario, *ins), mass


def reference_flight(ctx, inputs: Mapping | None = None, srcs=None, run_ss=None, step_s: float = 5.0) -> RvFlight:
    """Fly the reference rendezvous (perfect navigation) and cut it into replay segments.

    Parameters
    ----------
    ctx : RendezvousContext
    inputs : mapping, optional
        A full inputs row (default the nominal, :func:`lunarmc.analysis.omission.nominal_inputs`).
    srcs : list of ErrorSource, optional
        Default :func:`lunarmc.rendezvous.montecarlo.sources` of ``ctx.cfg``.
    run_ss : SeedSequence, optional
        Unused with perfect navigation (default a fixed one).
    step_s : float
        Largest RK4 step of the coasts, s.

    Raises
    ------
    RuntimeError
        If the reference run fails.
    """
    from lunarmc.rendezvous import montecarlo as rmc

    srcs = rmc.sources(ctx.cfg) if srcs is None else list(srcs)
    inp = om.nominal_inputs(srcs) if inputs is None else dict(inputs)
    ss = np.random.SeedSequence(0) if run_ss is None else run_ss
    res = rmc.simulate_run(ctx, inp, ss, srcs, navigation="perfect", keep_details=True)
    if res["status"] != "ok":
        raise RuntimeError(f"rendezvous omission: the reference run failed ({res['reason']})")
    x0, mass = _insertion(ctx, inp, srcs)
    fa, _q, _d = rmc._truth_model(ctx, srcs, inp)
    from lunarmc.forces import make_work

    det = res["details"]
    fin = ctx.scenario.finite
    t0, t_f = float(ctx.t0), float(ctx.t_f)
    edges = [0.0]
    thrust, mdot, nsub, dv, coast = [], [], [], [], []

    def add_coast(t_end, impulse=None):
        L = t_end - edges[-1]
        n = max(1, int(math.ceil(L / step_s))) if L > 0 else 1
        a = edges[-1]
        for j in range(n):
            edges.append(a + L * (j + 1) / n if j < n - 1 else t_end)
            thrust.append(np.zeros(3))
            mdot.append(0.0)
            nsub.append(1)
            dv.append(np.zeros(3) if (impulse is None or j > 0) else impulse)
            coast.append(True)

    burns = list(det.get("burns") or [])
    if burns:
        for b in burns:
            if b["burn_s"] <= 0.0:
                continue
            add_coast(float(b["t_start"]) - t0)
            for dur, F in ((float(b["main_s"]), fin.main_thrust_n), (float(b["trim_s"]), fin.trim_thrust_n)):
                if dur <= 0.0:
                    continue
                edges.append(edges[-1] + dur)
                thrust.append(F * np.asarray(b["dir_mci"], float))
                mdot.append(F / fin.ve_mps)
                nsub.append(max(1, int(math.ceil(dur / fin.step_s))))
                dv.append(np.zeros(3))
                coast.append(False)
        add_coast(t_f - t0)
    else:  # impulsive truth: coasts with the executed impulses at the maneuver epochs
        t_exec = [float(t) for t in det["t_exec"]]
        dvs = [np.asarray(v, float) for v in det["dv_exec_mci"]]
        pending = None
        for tk, dvk in zip(t_exec, dvs):
            add_coast(tk - t0, pending)
            pending = dvk
        add_coast(t_f - t0, pending)
    y0 = np.concatenate([x0, [mass]])
    return RvFlight(t0, t_f, np.array(edges), np.ascontiguousarray(thrust), np.array(mdot), np.array(nsub, np.int64),
                    np.ascontiguousarray(dv), np.array(coast), y0, fa, make_work(fa),
                    np.asarray(ctx.scenario.problem.x_aim_mci, float), burns, res)


def without_model(ctx, source: str, base_cfg: Mapping | None = None, srcs=None):
    """(force arrays, work) of the run's truth without ``source``."""
    from lunarmc import models as mdl
    from lunarmc.forces import make_work
    from lunarmc.mc.dispersions import apply_mismatches
    from lunarmc.rendezvous import montecarlo as rmc

    srcs = rmc.sources(ctx.cfg) if srcs is None else list(srcs)
    cfg = apply_mismatches(ctx.cfg, srcs) if base_cfg is None else base_cfg
    c = om.truth_without(cfg, source)
    veh = ctx.vehicle
    sc_par = {"area_m2": float(veh["area_m2"]), "cr": float(veh["cr"]),
              "cd": float(ctx.cfg.get("spacecraft", {}).get("cd", 2.2))}
    built = mdl.build_model(c, "truth", ctx.t0 - 3600.0, ctx.t_f, spacecraft=sc_par, ephemeris_table=ctx.table)
    return built.force_arrays, make_work(built.force_arrays)


def replay(flight: RvFlight, fa_b=None, work_b=None, refine: int = 1):
    """(states at the edges, difference of model B at the edges); steps ``refine`` times shorter."""
    n = flight.thrust.shape[0]
    fb, wb = (flight.fa, np.empty_like(flight.work)) if fa_b is None else (fa_b, work_b)
    y = np.empty((n + 1, 7))
    d = np.empty((n + 1, 6))
    kr.replay_pair(flight.t0, flight.tau, flight.thrust, flight.mdot, flight.nsub * int(refine), flight.dv,
                   flight.y0, np.zeros(6), flight.fa, flight.work, fb, wb, y, d)
    return y, d


def _aim(flight: RvFlight, dr) -> dict:
    from lunarmc.rendezvous.trajectory import rtn_rows

    v = rtn_rows(flight.x_aim) @ np.asarray(dr, float)
    return {"aim_miss_m": float(np.linalg.norm(v)), "aim_along_m": float(abs(v[1]))}


def integrated(flight: RvFlight, refine: int = 1, h_max_s: float = 0.0, burn_step_s: float | None = None):
    """The flight with the Monte Carlo's truth integrators: DOP853 (its tolerances, steps capped at
    ``h_max_s``) on the coasts, RK4 on the burns (``ceil(L / burn_step_s)`` steps, default the
    configured ``finite.step_s`` divided by ``refine``). Returns (final 7-state, coast DOP853 steps,
    coast duration, s)."""
    from lunarmc.core import integrators as ci
    from lunarmc.rendezvous.montecarlo import TRUTH_ATOL, TRUTH_RTOL

    y = flight.y0.copy()
    n = flight.thrust.shape[0]
    k = 0
    steps = 0
    coast_s = 0.0
    tmp_e = np.empty((2, 7))
    tmp_d = np.empty((2, 6))
    while k < n:
        y[3:6] += flight.dv[k]
        if flight.coast[k]:
            j = k
            while j + 1 < n and flight.coast[j + 1] and not np.any(flight.dv[j + 1]):
                j += 1
            ta, tb = flight.t0 + flight.tau[k], flight.t0 + flight.tau[j + 1]
            t, yy, ns, status = ci.dop853_propagate(ta, np.ascontiguousarray(y[:6]), tb, TRUTH_RTOL, TRUTH_ATOL, 0.0,
                                                    10_000_000, float(y[6]), flight.fa, flight.work, np.zeros(0),
                                                    np.zeros((0, 7)), float(h_max_s))
            if status < 0:
                raise RuntimeError(f"rendezvous omission: truth propagation failed at t = {t:.3f} (status {status})")
            y[:6] = yy
            steps += int(ns)
            coast_s += tb - ta
            k = j + 1
        else:
            L = float(flight.tau[k + 1] - flight.tau[k])
            ns = (int(flight.nsub[k]) * int(refine) if burn_step_s is None
                  else max(1, int(math.ceil(L / burn_step_s))))
            kr.replay_pair(flight.t0, flight.tau[k:k + 2].copy(), flight.thrust[k:k + 1].copy(),
                           flight.mdot[k:k + 1].copy(), np.array([ns], np.int64), np.zeros((1, 3)), y.copy(),
                           np.zeros(6), flight.fa, flight.work, flight.fa, np.empty_like(flight.work), tmp_e, tmp_d)
            y = tmp_e[1].copy()
            k += 1
    return y, steps, coast_s


def open_loop(ctx, flight: RvFlight, refinement: int = 10, sources=om.PERTURBATIONS, models=None,
              peaks: Mapping | None = None) -> tuple[list[dict], dict]:
    """Open-loop omission rows of the rendezvous (see the module docstring); also returns the
    DOP853 cap of the 10x finer truth (``h_max_s``) for the closed loop."""
    rows = []
    base_cfg = None
    for src in sources:
        peak = (peaks or {}).get(src, math.nan)
        if models is None or src not in models:
            if base_cfg is None:
                from lunarmc.mc.dispersions import apply_mismatches
                from lunarmc.rendezvous import montecarlo as rmc

                base_cfg = apply_mismatches(ctx.cfg, rmc.sources(ctx.cfg))
            if not om.in_model(base_cfg, "truth", src):
                rows += om.absent_rows(MISSION, src, "omission_open_loop", OPEN_LOOP_METRICS)
                continue
            fb, wb = without_model(ctx, src)
        else:
            fb, wb = models[src]
        _, d = replay(flight, fb, wb)
        eff = _aim(flight, d[-1, :3])
        rows += [om.make_row(MISSION, src, m, "omission_open_loop", eff[m], u, peak_accel_mps2=peak)
                 for m, u in OPEN_LOOP_METRICS.items()]
    R = int(refinement)
    y_a, n_a, coast_s = integrated(flight)
    h = coast_s / max(n_a, 1)
    y_b, _, _ = integrated(flight, R, h / R)
    y_c, _, _ = integrated(flight, 2 * R, h / (2 * R))
    eff = _aim(flight, y_b[:3] - y_a[:3])
    floor = _aim(flight, y_c[:3] - y_b[:3])
    rows += [om.make_row(MISSION, "integrator_step", m, "omission_open_loop", eff[m], u, noise_floor=floor[m],
                         note=f"DOP853 rtol 1e-11 (mean coast step {h:.1f} s) and RK4 burns vs steps 1/{R}")
             for m, u in OPEN_LOOP_METRICS.items()]
    rows += [om.make_row(MISSION, "guidance_cycle", m, "omission_open_loop", math.nan, u, status="not_applicable",
                         note=_NA) for m, u in OPEN_LOOP_METRICS.items()]
    return rows, {"mean_coast_step_s": h, "h_max_s": h / R, "coast_steps": n_a}


def peak_accelerations(flight: RvFlight, models: Mapping) -> dict:
    """Largest |a_truth - a_truth without the source| at the replay's steps, m/s^2."""
    y, _ = replay(flight)
    return {src: float(kr.peak_difference(flight.t0, flight.tau, y, flight.fa, flight.work, fb, wb))
            for src, (fb, wb) in models.items()}


# =========================================================================== closed loop
def _metrics(res) -> dict:
    m = res.get("metrics") or {}
    return {"metrics": {k: float(m.get(k, math.nan)) for k in CLOSED_LOOP_METRICS}, "status": res["status"],
            "reason": res.get("reason", "")}


def closed_loop(cfg: Mapping, ctx, refinement: int = 10, h_max_s: float = 0.0, sources=om.PERTURBATIONS,
                reuse_identical: bool = True, peaks: Mapping | None = None, srcs=None) -> tuple[list[dict], dict]:
    """Closed-loop omission rows of the rendezvous (see the module docstring).

    Parameters
    ----------
    cfg : mapping
        The validated study config (``ctx`` was prepared from it).
    ctx : RendezvousContext
        Filter-navigation context of ``cfg``.
    refinement : int
        Factor of the finer truth.
    h_max_s : float
        DOP853 step cap of the finer truth (from :func:`open_loop`).
    reuse_identical : bool
        See :func:`lunarmc.descent.omission.closed_loop`.
    """
    from lunarmc.mc.dispersions import apply_mismatches
    from lunarmc.rendezvous import montecarlo as rmc

    srcs = rmc.sources(cfg) if srcs is None else list(srcs)
    inp, run_ss = om.nominal_inputs(srcs), om.sampled_inputs(srcs, int(cfg["study"]["seed"]), MISSION)[1]
    fly = lambda c, i=inp: _metrics(rmc.simulate_run(c, i, run_ss, srcs, navigation="filter"))  # noqa: E731
    base = fly(ctx)
    nudged = dict(inp)
    col = next(c for s in srcs if s.name == "insertion_angles" for c in s.columns)
    nudged[col] = float(nudged[col]) + _FLOOR_NUDGE_RAD
    nb = fly(ctx, nudged)
    floor = {m: abs(base["metrics"][m] - nb["metrics"][m]) for m in CLOSED_LOOP_METRICS}
    truth_cfg = apply_mismatches(cfg, srcs)
    rows = []

    def rows_of(src, a, b, note="", peak=math.nan):
        out = []
        if a["status"] != "ok" or b["status"] != "ok":
            bad = a if a["status"] != "ok" else b
            note = (note + "; " if note else "") + f"a run failed: {bad['reason']}"
        for m, u in CLOSED_LOOP_METRICS.items():
            out.append(om.make_row(MISSION, src, m, "omission_closed_loop", a["metrics"][m] - b["metrics"][m], u,
                                   peak_accel_mps2=peak, noise_floor=floor[m], note=note))
        return out

    for src in sources:
        peak = (peaks or {}).get(src, math.nan)
        if not om.in_model(truth_cfg, "truth", src):
            rows += om.absent_rows(MISSION, src, "omission_closed_loop", CLOSED_LOOP_METRICS)
            continue
        c = om.onboard_with(cfg, src)
        same = om.same_onboard(c, cfg)
        if same and reuse_identical:
            other = base
        else:
            other = fly(ctx if same else rmc.prepare_context(c, "filter", srcs))
        rows += rows_of(src, base, other, "the onboard model has this term: identical runs" if same else "", peak)
    R = int(refinement)
    fine = dataclasses.replace(ctx, truth_h_max_s=float(h_max_s),
                               truth_burn_step_s=float(ctx.scenario.finite.step_s) / R)
    rows += rows_of("integrator_step", base, fly(fine), f"truth DOP853 capped at {h_max_s:.2f} s, burns RK4 1/{R}")
    rows += [om.make_row(MISSION, "guidance_cycle", m, "omission_closed_loop", math.nan, u, status="not_applicable",
                         note=_NA) for m, u in CLOSED_LOOP_METRICS.items()]
    return rows, {"baseline": base, "noise_floor": floor}


# =============================================================================== entry
def omission_rows(cfg: Mapping) -> tuple[list[dict], dict]:
    """Every omission row of the rendezvous for a validated study config (nominal reference)."""
    from lunarmc.mc.dispersions import apply_mismatches
    from lunarmc.rendezvous import montecarlo as rmc

    st = om.settings(cfg)
    srcs = rmc.sources(cfg)
    ctx = rmc.prepare_context(cfg, "filter", srcs)
    flight = reference_flight(ctx, srcs=srcs, step_s=st["rendezvous_step_s"])
    truth_cfg = apply_mismatches(cfg, srcs)
    models = {s: without_model(ctx, s, truth_cfg) for s in om.PERTURBATIONS if om.in_model(truth_cfg, "truth", s)}
    peaks = peak_accelerations(flight, models)
    rows, ol = open_loop(ctx, flight, st["refinement"], models=models, peaks=peaks)
    info = {"reference": "nominal rendezvous, perfect navigation, finite burns as flown" if flight.burns
            else "nominal rendezvous, perfect navigation, impulsive truth",
            "segments": int(flight.thrust.shape[0]), "peak_accel_mps2": peaks, **ol}
    if st["closed_loop"]:
        cl, ci = closed_loop(cfg, ctx, st["refinement"], ol["h_max_s"], peaks=peaks, srcs=srcs)
        rows += cl
        info["closed_loop"] = {"navigation": "orbit determination (EKF), tracking noise of run 0 of "
                                             "'rendezvous/omission' in every run", **ci}
    return rows, info

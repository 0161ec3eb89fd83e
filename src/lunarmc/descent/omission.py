"""Force-model ranking by omission for Mission A (powered descent).

See :mod:`lunarmc.analysis.omission` for the two methods and the table. Here:

Reference flight (:func:`reference_flight`)
    The nominal closed-loop descent with perfect navigation (``inputs`` empty: every error
    source at its nominal value), or any Monte Carlo run (a sampled ``inputs`` row), flown
    by the Monte Carlo's own kernel and recorded at every guidance step: the true thrust
    vector and mass flow held over each step, the step lengths, the phase.

Open loop (:func:`open_loop`)
    The steps are replayed (:func:`lunarmc.core.replay.replay_pair`, one RK4 step per
    guidance step as flown) in the reference's truth model and, as a difference integrated
    alongside, in the truth without the perturbation (:func:`lunarmc.analysis.omission.truth_without`).
    Metrics: ``touchdown_shift_m``, the horizontal distance (Moon-fixed) between the
    touchdown points, each the first point where the trajectory's radius meets the radius
    of the touchdown surface (the trajectory is continued engine-off past the reference's
    touchdown when it is still above); ``braking_end_position_m`` / ``braking_end_velocity_mps``,
    the state difference at the reference's end of main braking (same time).

    ``integrator_step``: the replay at one RK4 step per guidance step against
    ``refinement`` (10) steps, same commands. ``guidance_cycle``: every guidance step split in
    ``refinement`` sub-steps, the command held (zero-order hold at the configured cycle)
    against the command interpolated linearly between consecutive guidance steps of the
    same phase (a guidance cycle ``refinement`` times shorter, open loop; phase changes
    stay steps). Both are differences of separately integrated trajectories: their
    ``noise_floor`` is the difference between replays at ``refinement`` and
    ``2 refinement`` steps (the truncation error of those differs by < 1e-4 of the first,
    so it measures the rounding noise of such a difference).

Closed loop (:func:`closed_loop`)
    The descent guidance predicts with a point mass (``G_GM``), so the onboard force model
    reaches the flight through the navigation filter, which propagates with it
    (:func:`lunarmc.navigation.descent.simulate_filtered`). Each run is the nominal with the
    EKF in the loop, every error source at its nominal value and the sensors noise-free
    (biases, noise and hazard-fix noise zero; the filter keeps its configured noise model):
    the runs of a comparison then differ only by the model (no draws to align when the
    guidance cycle changes). ``noise_floor``: the change of the metrics when the true
    ignition position moves by 1 nm (a few units in the last place).
    ``effect = metric(onboard as configured) - metric(onboard plus the term)`` on
    ``landing_error_m``, ``touchdown_vertical_speed_mps``, ``touchdown_horizontal_speed_mps``
    and ``fuel_kg`` (the Monte Carlo's definitions, :mod:`lunarmc.descent.montecarlo`). ``integrator_step``: truth at one RK4 step per
    guidance step against ``refinement`` sub-steps (same guidance); ``guidance_cycle``: the
    three guidance cycles divided by ``refinement`` with the truth at the same fine steps
    on both sides (truth ``refinement`` sub-steps at the configured cycle against one step
    at the fine cycle), so the two rows add up to the whole numerical effect.

The per-run gravity anomaly (``forces.truth.mascons``, ``forces.truth.gravity_uncertainty``:
zero-mean dispersions about the field) is off here (:func:`lunarmc.analysis.omission.nominal_truth`):
the basins' mean signal is part of the truth field, so ``gravity_field_truncation`` (the field
above the onboard degree) covers it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from lunarmc.analysis import omission as om
from lunarmc.core import descent as kd
from lunarmc.core import replay as kr
from lunarmc.errors import ConfigError

__all__ = ["OPEN_LOOP_METRICS", "CLOSED_LOOP_METRICS", "Flight", "reference_flight", "without_model",
           "replay", "open_loop", "closed_loop", "peak_accelerations", "omission_rows"]

MISSION = "descent"
#: Open-loop metrics -> unit.
OPEN_LOOP_METRICS = {"touchdown_shift_m": "m", "braking_end_position_m": "m", "braking_end_velocity_mps": "m/s"}
#: Closed-loop metrics (:data:`lunarmc.descent.montecarlo.METRICS`) -> unit.
CLOSED_LOOP_METRICS = {"landing_error_m": "m", "touchdown_vertical_speed_mps": "m/s",
                       "touchdown_horizontal_speed_mps": "m/s", "fuel_kg": "kg"}
#: Engine-off continuation past the reference touchdown: step (s) and longest time (s).
_EXTEND_STEP_S = 0.1
_EXTEND_MAX_S = 600.0
#: Sensor errors of the closed-loop runs: noise-free sensors (biases 0 by default).
#: Ignition position change of the closed-loop noise floor, m (a few units in the last place).
_FLOOR_NUDGE_M = 1e-9
_QUIET_SENSORS = {"accel_noise_sigma_mps2": 0.0, "alt_noise_sigma_m": 0.0, "vel_noise_sigma_mps": 0.0,
                  "fix_noise_scale": 0.0}


# ============================================================================ the flight
@dataclass
class Flight:
    """A flown descent as held-thrust segments (one per guidance step).

    Attributes
    ----------
    t0 : float
        Ignition, TDB s (segment edges are seconds after it).
    tau : ndarray (n + 1,)
        Segment edges, s after ``t0``.
    thrust : ndarray (n, 3)
        True thrust held over each step, N, MCI.
    mdot : ndarray (n,)
        True mass flow, kg/s.
    phase : ndarray (n,)
        Phase of each step (``lunarmc.core.descent.PH_*``).
    states : ndarray (n + 1, 7)
        The flown states at the edges (MCI m, m/s; kg).
    fa, work
        The flight's truth force model.
    ve_mps : float
        True exhaust velocity (thrust / mass flow), m/s.
    r_surf_m : float
        Radius of the touchdown surface point, m.
    i_braking_end : int
        Edge index of the end of main braking.
    gp : ndarray
        Guidance parameters of the flight (Moon-fixed frame of the site).
    result : DescentResult
    """

    t0: float
    tau: np.ndarray
    thrust: np.ndarray
    mdot: np.ndarray
    phase: np.ndarray
    states: np.ndarray
    fa: Any
    work: np.ndarray
    ve_mps: float
    r_surf_m: float
    i_braking_end: int
    gp: np.ndarray
    result: Any

    @property
    def n(self) -> int:
        return int(self.thrust.shape[0])


def reference_flight(ctx, inputs: Mapping | None = None, srcs=None) -> Flight:
    """Fly the reference descent (perfect navigation) and record it at every guidance step.

    Parameters
    ----------
    ctx : lunarmc.descent.montecarlo.DescentContext
    inputs : mapping, optional
        A Monte Carlo inputs row (every ``<source>.<dim>`` column); None: the nominal
        (:func:`lunarmc.analysis.omission.nominal_inputs`).
    srcs : list of ErrorSource, optional
        The row's sources (default ``ctx.sources``).

    Raises
    ------
    RuntimeError
        If the flight does not land (the omission ranking needs a touchdown) or its rows
        were truncated.
    """
    from lunarmc.descent import montecarlo as dmc
    from lunarmc.descent.simulate import simulate

    srcs = ctx.sources if srcs is None else list(srcs)
    spec = dmc._run_spec(ctx, 0, om.nominal_inputs(srcs) if inputs is None else dict(inputs), srcs)
    setup = ctx.setup
    cycle = min(float(setup.gcfg.braking_cycle_s), float(setup.gcfg.coast_cycle_s), float(setup.gcfg.terminal_cycle_s))
    setup_rows = dataclasses.replace(setup, dcfg={**setup.dcfg, "output": {**setup.dcfg["output"],
                                     "max_rows": int(setup.gcfg.timeout_s / cycle + 1000)}})
    res = simulate(setup_rows, x0=spec.x0, t0_tdb_s=spec.t0, engine_errors=spec.engine, record=True,
                   record_every=1, gp=spec.gp, force_arrays=spec.fa)
    if res.status != "ok" or res.ev[kd.PH_FREEFALL, kd.E_DONE] != 1.0:
        raise RuntimeError(f"descent omission: the reference flight did not land ({res.status}, "
                           f"{res.fail_phase})")
    rows = res.rows
    if rows.shape[0] != int(res.info[kd.I_STEPS]) + 1:
        raise RuntimeError(f"descent omission: {rows.shape[0]} rows for {int(res.info[kd.I_STEPS])} steps "
                           "(the recording must hold every step)")
    tau = np.ascontiguousarray(rows[:, kd.R_TEL])
    thrust = np.ascontiguousarray(rows[:-1, kd.R_THRUST, None] * rows[:-1, kd.R_DIR:kd.R_DIR + 3])
    mdot = np.ascontiguousarray(rows[:-1, kd.R_MDOT])
    on = rows[:-1, kd.R_THRUST] > 0.0
    ve = float(np.median(rows[:-1, kd.R_THRUST][on] / mdot[on])) if on.any() else float(spec.tp[kd.T_VE])
    phase = rows[:-1, kd.R_PHASE].astype(np.int64)
    ib = int(np.argmax(phase == kd.PH_ADJUST))
    if not phase[ib] == kd.PH_ADJUST:
        raise RuntimeError("descent omission: the reference flight has no fast-adjustment step")
    return Flight(float(res.t0_tdb_s), tau, thrust, mdot, phase, np.ascontiguousarray(rows[:, kd.R_X:kd.R_X + 7]),
                  spec.fa, spec.work, ve, float(res.gs[kd.GS_RSURF]), ib, spec.gp, res)


# ============================================================================== models
def without_model(ctx, source: str, base_cfg: Mapping | None = None):
    """(force arrays, work) of the truth without ``source`` (the setup's truth otherwise)."""
    from lunarmc.descent.simulate import _gm_override
    from lunarmc.forces import make_work
    from lunarmc.models import build_model

    cfg = ctx.entry.cfg if base_cfg is None else base_cfg
    c = om.truth_without(cfg, source)
    over = {}
    gm = _gm_override(c, "truth")
    if gm is not None:
        over["gm_moon_m3ps2"] = gm
    t0 = ctx.setup.t0_tdb_s
    built = build_model(c, "truth", t0 - 7200.0, t0 + float(ctx.setup.gcfg.timeout_s) + 600.0,
                        ephemeris_table=ctx.entry.ephemeris_table, **over)
    return built.force_arrays, make_work(built.force_arrays)


# ============================================================================== replays
def replay(flight: Flight, fa_b=None, work_b=None, nsub=1, tau=None, thrust=None, mdot=None):
    """Replay the flight's segments: (states at the edges in the flight's model, difference
    of model B from it at the edges). Defaults: the flight's own segments, model B = A."""
    tau = flight.tau if tau is None else tau
    thrust = flight.thrust if thrust is None else thrust
    mdot = flight.mdot if mdot is None else mdot
    n = thrust.shape[0]
    ns = np.full(n, int(nsub), dtype=np.int64) if np.ndim(nsub) == 0 else np.asarray(nsub, dtype=np.int64)
    fb, wb = (flight.fa, np.empty_like(flight.work)) if fa_b is None else (fa_b, work_b)
    y_e = np.empty((n + 1, 7))
    d_e = np.empty((n + 1, 6))
    kr.replay_pair(flight.t0, np.ascontiguousarray(tau, dtype=np.float64), np.ascontiguousarray(thrust),
                   np.ascontiguousarray(mdot), ns, np.zeros((n, 3)), np.ascontiguousarray(flight.states[0]),
                   np.zeros(6), flight.fa, flight.work, fb, wb, y_e, d_e)
    return y_e, d_e


def _touchdown(flight: Flight, tau, thrust, mdot, nsub, y_e, d_e, fa_b, work_b):
    """(t_tdb_s, y, d) where the trajectory ``y + d`` first meets the touchdown radius."""
    r_s = flight.r_surf_m
    fb, wb = (flight.fa, np.empty_like(flight.work)) if fa_b is None else (fa_b, work_b)
    h = np.linalg.norm(y_e[:, :3] + d_e[:, :3], axis=1) - r_s
    below = np.nonzero(h[1:] <= 0.0)[0]
    y_out = np.empty(7)
    d_out = np.empty(6)
    if below.size:
        k = int(below[0])
        if not h[k] > 0.0:
            raise RuntimeError("descent omission: the trajectory starts below the touchdown surface")
        ns = int(nsub) if np.ndim(nsub) == 0 else int(nsub[k])
        s = kr.radius_crossing(flight.t0, float(tau[k]), y_e[k], d_e[k], float(tau[k + 1] - tau[k]), ns,
                               float(thrust[k, 0]), float(thrust[k, 1]), float(thrust[k, 2]), float(mdot[k]), r_s,
                               flight.fa, flight.work, fb, wb, y_out, d_out)
        return flight.t0 + float(tau[k]) + s, y_out, d_out
    # still above at the end: continue engine-off (both trajectories) until it meets the surface
    ya, da = y_e[-1].copy(), d_e[-1].copy()
    yb, db = np.empty(7), np.empty(6)
    tau_a = float(tau[-1])
    step = _EXTEND_STEP_S
    while tau_a - float(tau[-1]) < _EXTEND_MAX_S:
        kr.pair_rk4(flight.t0 + tau_a, ya, da, step, 0.0, 0.0, 0.0, 0.0, flight.fa, flight.work, fb, wb, yb, db)
        if np.linalg.norm(yb[:3] + db[:3]) - r_s <= 0.0:
            s = kr.radius_crossing(flight.t0, tau_a, ya, da, step, 1, 0.0, 0.0, 0.0, 0.0, r_s, flight.fa,
                                   flight.work, fb, wb, y_out, d_out)
            return flight.t0 + tau_a + s, y_out, d_out
        ya, da = yb.copy(), db.copy()
        tau_a += step
    return math.nan, ya, da


def _pa(flight: Flight, t, v):
    return np.array(kd.mci_to_pa_pos(float(t), flight.gp, float(v[0]), float(v[1]), float(v[2])))


def _shift(flight: Flight, td, td_ref) -> float:
    """Horizontal distance (Moon-fixed) between two touchdowns ``(t, y, d)``: the difference
    taken as ``R(t) d - R(t_ref) d_ref + (R(t) y - R(t_ref) y_ref)`` so that a small ``d``
    keeps its digits; horizontal at the reference touchdown point."""
    t, y, d = td
    tr, yr, dr = td_ref
    if not (math.isfinite(t) and math.isfinite(tr)):
        return math.nan
    diff = (_pa(flight, t, d[:3]) - _pa(flight, tr, dr[:3])) + (_pa(flight, t, y[:3]) - _pa(flight, tr, yr[:3]))
    up = _pa(flight, tr, yr[:3] + dr[:3])
    up /= np.linalg.norm(up)
    return float(np.linalg.norm(diff - (diff @ up) * up))


def _refined(flight: Flight, m: int, interpolate: bool):
    """Segments split into ``m`` sub-steps: the command held (zero-order hold) or, with
    ``interpolate``, interpolated linearly towards the next guidance step's command of the
    same phase (the mass flow following ``|T| / ve``)."""
    n = flight.n
    j = np.arange(m, dtype=np.float64) / m
    L = np.diff(flight.tau)
    tau = (flight.tau[:-1, None] + L[:, None] * j[None, :]).reshape(-1)
    tau = np.append(tau, flight.tau[-1])
    thrust = np.repeat(flight.thrust, m, axis=0)
    mdot = np.repeat(flight.mdot, m)
    if interpolate:
        nxt = np.vstack([flight.thrust[1:], flight.thrust[-1:]])
        same = np.append(flight.phase[1:] == flight.phase[:-1], False)
        dT = np.where(same[:, None], nxt - flight.thrust, 0.0)
        thrust = (flight.thrust[:, None, :] + dT[:, None, :] * j[None, :, None]).reshape(-1, 3)
        mdot = np.where(np.repeat(same, m), np.linalg.norm(thrust, axis=1) / flight.ve_mps, mdot)
    return tau, np.ascontiguousarray(thrust), np.ascontiguousarray(mdot)


def _numerical_rows(flight: Flight, refinement: int) -> list[dict]:
    """Open-loop rows of ``integrator_step`` and ``guidance_cycle`` (plain differences)."""
    R = int(refinement)
    out = []
    ib = flight.i_braking_end
    runs = {}
    for name, nsub in (("coarse", 1), ("fine", R), ("finer", 2 * R)):
        y, d = replay(flight, nsub=nsub)
        runs[name] = (y, d, _touchdown(flight, flight.tau, flight.thrust, flight.mdot, nsub, y, d, None, None))

    def metrics(a, b):
        (ya, _, ta), (yb, _, tb) = a, b
        return {"touchdown_shift_m": _shift(flight, tb, ta),
                "braking_end_position_m": float(np.linalg.norm(yb[ib, :3] - ya[ib, :3])),
                "braking_end_velocity_mps": float(np.linalg.norm(yb[ib, 3:6] - ya[ib, 3:6]))}

    floor = metrics(runs["fine"], runs["finer"])
    eff = metrics(runs["coarse"], runs["fine"])
    for m, u in OPEN_LOOP_METRICS.items():
        out.append(om.make_row(MISSION, "integrator_step", m, "omission_open_loop", eff[m], u, noise_floor=floor[m],
                               note=f"RK4, 1 step per guidance step vs {R}"))
    zoh = _refined(flight, R, False)
    lin = _refined(flight, R, True)
    ib_r = ib * R
    res = {}
    for name, (tau, thrust, mdot) in (("zoh", zoh), ("lin", lin)):
        y, d = replay(flight, tau=tau, thrust=thrust, mdot=mdot)
        res[name] = (y, _touchdown(flight, tau, thrust, mdot, 1, y, d, None, None))
    (yz, tz), (yl, tl) = res["zoh"], res["lin"]
    eff = {"touchdown_shift_m": _shift(flight, tl, tz),
           "braking_end_position_m": float(np.linalg.norm(yl[ib_r, :3] - yz[ib_r, :3])),
           "braking_end_velocity_mps": float(np.linalg.norm(yl[ib_r, 3:6] - yz[ib_r, 3:6]))}
    for m, u in OPEN_LOOP_METRICS.items():
        out.append(om.make_row(MISSION, "guidance_cycle", m, "omission_open_loop", eff[m], u, noise_floor=floor[m],
                               note=f"command held over the configured cycle vs interpolated at 1/{R} of it"))
    return out


def open_loop(ctx, flight: Flight, refinement: int = 10, sources=om.PERTURBATIONS, models=None,
              peaks: Mapping | None = None) -> list[dict]:
    """Open-loop omission rows of the descent (see the module docstring).

    Parameters
    ----------
    ctx : DescentContext
    flight : Flight
        From :func:`reference_flight`.
    refinement : int
        Factor of the finer references (``integrator_step``, ``guidance_cycle``).
    sources : iterable of str
        Perturbations to rank (default all; the numerical rows always come too).
    models : mapping source -> (force arrays, work), optional
        Truth models without each source (default :func:`without_model`).
    peaks : mapping source -> float, optional
        ``peak_accel_mps2`` of each source.
    """
    rows = []
    ref = replay(flight)
    td_ref = _touchdown(flight, flight.tau, flight.thrust, flight.mdot, 1, *ref, None, None)
    ib = flight.i_braking_end
    for src in sources:
        peak = (peaks or {}).get(src, math.nan)
        if not om.in_model(ctx.entry.cfg, "truth", src):
            rows += om.absent_rows(MISSION, src, "omission_open_loop", OPEN_LOOP_METRICS)
            continue
        fb, wb = (models or {}).get(src) or without_model(ctx, src)
        y, d = replay(flight, fb, wb)
        td = _touchdown(flight, flight.tau, flight.thrust, flight.mdot, 1, y, d, fb, wb)
        eff = {"touchdown_shift_m": _shift(flight, td, td_ref),
               "braking_end_position_m": float(np.linalg.norm(d[ib, :3])),
               "braking_end_velocity_mps": float(np.linalg.norm(d[ib, 3:6]))}
        for m, u in OPEN_LOOP_METRICS.items():
            rows.append(om.make_row(MISSION, src, m, "omission_open_loop", eff[m], u, peak_accel_mps2=peak))
    rows += _numerical_rows(flight, refinement)
    return rows


def peak_accelerations(flight: Flight, models: Mapping) -> dict:
    """Largest |a_truth - a_truth without the source| along the flight's states, m/s^2."""
    Y = np.ascontiguousarray(flight.states)
    return {src: float(kr.peak_difference(flight.t0, flight.tau, Y, flight.fa, flight.work, fb, wb))
            for src, (fb, wb) in models.items()}


# =========================================================================== closed loop
def _onboard_setup(ctx, source: str):
    """The setup with the onboard model plus ``source`` (the same object if it has it)."""
    from lunarmc.descent.simulate import _gm_override
    from lunarmc.models import build_model

    cfg = ctx.entry.cfg
    c = om.onboard_with(cfg, source)
    if om.same_onboard(c, cfg):
        return ctx.setup, True
    over = {}
    gm = _gm_override(c, "onboard")
    if gm is not None:
        over["gm_moon_m3ps2"] = gm
    s = ctx.setup
    built = build_model(c, "onboard", s.t0_tdb_s - 7200.0, s.t0_tdb_s + float(s.gcfg.timeout_s) + 600.0,
                        ephemeris_table=s.truth.ephemeris_table, **over)
    return dataclasses.replace(s, onboard=built), False


def _fine_cycle_setup(setup, refinement: int):
    gp = setup.gp.copy()
    for i in (kd.G_DT_BRAKE, kd.G_DT_COAST, kd.G_DT_TERM):
        gp[i] /= refinement
    return dataclasses.replace(setup, gp=gp)


def _fly(ctx, setup, substeps: int = 1, nudge_m: float = 0.0) -> dict:
    """One closed-loop nominal with the filter: the Monte Carlo metrics and the status
    (``nudge_m``: the true ignition position moved by that much along MCI x)."""
    from lunarmc.descent import montecarlo as dmc
    from lunarmc.navigation.descent import simulate_filtered

    x0 = setup.x0.copy()
    x0[0] += nudge_m
    res, _ = simulate_filtered(setup, x0=x0, sensor_errors=dict(_QUIET_SENSORS), rng=np.random.default_rng(0),
                               record=False, truth_substeps=substeps)
    m = dmc._metrics(dataclasses.replace(ctx, setup=setup), res)
    return {"metrics": {k: float(m[k]) for k in CLOSED_LOOP_METRICS}, "status": res.status,
            "fail_phase": res.fail_phase}


def _cl_rows(src, a, b, floor, note="", peak=math.nan) -> list[dict]:
    if a["status"] != "ok" or b["status"] != "ok":
        bad = a if a["status"] != "ok" else b
        note = (note + "; " if note else "") + f"a run ended {bad['status']} in {bad['fail_phase']}"
    return [om.make_row(MISSION, src, m, "omission_closed_loop", a["metrics"][m] - b["metrics"][m], u,
                        peak_accel_mps2=peak, noise_floor=floor[m], note=note) for m, u in CLOSED_LOOP_METRICS.items()]


def closed_loop(ctx, refinement: int = 10, sources=om.PERTURBATIONS, reuse_identical: bool = True,
                peaks: Mapping | None = None) -> tuple[list[dict], dict]:
    """Closed-loop omission rows of the descent (see the module docstring).

    Parameters
    ----------
    ctx : DescentContext
    refinement : int
        Factor of the finer references.
    sources : iterable of str
        Perturbations to rank.
    reuse_identical : bool
        A perturbation the onboard model already has gives the configured setup again; with
        True its run is not repeated (the effect is exactly 0 either way: the runs are
        deterministic), with False it is flown again.
    peaks : mapping, optional
        ``peak_accel_mps2`` of each source.

    Returns
    -------
    (rows, info) : list of dict, dict
        ``info``: the baseline metrics and status.
    """
    base = _fly(ctx, ctx.setup)
    nudged = _fly(ctx, ctx.setup, nudge_m=_FLOOR_NUDGE_M)
    floor = {m: abs(base["metrics"][m] - nudged["metrics"][m]) for m in CLOSED_LOOP_METRICS}
    rows = []
    for src in sources:
        peak = (peaks or {}).get(src, math.nan)
        if not om.in_model(ctx.entry.cfg, "truth", src):
            rows += om.absent_rows(MISSION, src, "omission_closed_loop", CLOSED_LOOP_METRICS)
            continue
        setup, same = _onboard_setup(ctx, src)
        other = base if (same and reuse_identical) else _fly(ctx, setup)
        note = "the onboard model has this term: identical runs" if same else ""
        rows += _cl_rows(src, base, other, floor, note, peak)
    R = int(refinement)
    fine_truth = _fly(ctx, ctx.setup, substeps=R)
    rows += _cl_rows("integrator_step", base, fine_truth, floor, f"truth RK4 1 vs {R} steps per guidance step")
    fine_cycle = _fly(ctx, _fine_cycle_setup(ctx.setup, R))
    rows += _cl_rows("guidance_cycle", fine_truth, fine_cycle, floor,
                     f"guidance cycles 1/{R}, truth at 1/{R} of the configured cycle on both sides")
    return rows, {"baseline": base, "noise_floor": floor}


# =============================================================================== entry
def _context(cfg: Mapping, terrain="auto"):
    from lunarmc.descent import montecarlo as dmc

    if ((cfg.get("forces") or {}).get("onboard") or {}).get("mascons"):
        raise ConfigError("forces.onboard.mascons", "the descent's onboard model has no point mascons; switch them off")
    return dmc.prepare_context(cfg, "perfect", terrain=terrain)


def omission_rows(cfg: Mapping, terrain="auto", ctx=None) -> tuple[list[dict], dict]:
    """Every omission row of the descent for a validated study config (nominal reference)."""
    st = om.settings(cfg)
    ctx = _context(cfg, terrain) if ctx is None else ctx
    flight = reference_flight(ctx)
    models = {s: without_model(ctx, s) for s in om.PERTURBATIONS if om.in_model(ctx.entry.cfg, "truth", s)}
    peaks = peak_accelerations(flight, models)
    rows = open_loop(ctx, flight, st["refinement"], models=models, peaks=peaks)
    info = {"reference": "nominal descent, perfect navigation", "steps": flight.n,
            "duration_s": float(flight.tau[-1]), "peak_accel_mps2": peaks}
    if st["closed_loop"]:
        cl, ci = closed_loop(ctx, st["refinement"], peaks=peaks)
        rows += cl
        info["closed_loop"] = {"navigation": "filter, noise-free sensors", **ci}
    return rows, info

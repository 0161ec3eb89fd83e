"""Config -> rendezvous plan (``plan.json``) and delta-v map (``dv_map.parquet`` + figures).

Public entry points (called by the CLI, ``lunarmc rendezvous plan|map``):

* :func:`run_plan` ``(cfg, out_dir) -> dict``: solve the four-impulse plan (optionally
  optimising the fixed maneuver positions within the tracking windows), re-converge it
  with finite burns, check every burn timeline against its window, write ``plan.json``.
* :func:`run_map` ``(cfg, out_dir) -> dict``: map ``J`` over the whole ``(u1, u3, u4)``
  space (windows ignored), write ``dv_map.parquet``, ``dv_map_summary.json`` and two
  PNG figures.

Scenario choices (rendezvous.md, *assumptions*, all configurable under ``rendezvous``):

* Insertion: perilune/apolune heights over the 1737.4 km sphere, argument of perilune and
  true anomaly in MCE; epoch ``insertion.epoch_utc``.
* Orbit plane from the ascent site (``inclination_deg``/``raan_deg`` null): the site
  (Mons Ruemker, 43.1 N 51.9 W, DE421 mean-Earth frame) is placed in the plane at lift-off
  (``ascent_site.liftoff_utc``) at the argument of latitude ``u_site = u_insertion -
  downrange_deg``: the ascent flies ``downrange_deg`` (default 10 deg = 300 km, i.e.
  a 6-minute ascent at ~0.85 km/s mean ground speed) along the plane before insertion,
  prograde. With the site unit vector ``s`` (MCE): ``sin i = s_z / sin u_site`` and
  ``Omega = atan2(s_y, s_x) - atan2(sin u_site cos i, cos u_site)``.
* Orbiter: circular at ``orbiter.height_km`` in the insertion plane at the insertion
  epoch (plus optional plane offsets), phased so that at the aim time it is
  ``orbiter.ahead_km`` (along its orbit) behind the aim point; propagated in the planning
  model. Aim point: coplanar with the orbiter's osculating plane at the aim time,
  ``ahead_km`` ahead and ``aim.height_km - orbiter.height_km`` above it, with the local
  circular velocity.
* Revolutions: insertion is revolution 1; the number increases at each ascending node.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from lunarmc.errors import ConfigError
from lunarmc.rendezvous import windows as win
from lunarmc.rendezvous.checks import DEFAULTS, check_config, section  # noqa: F401 (re-exported)
from lunarmc.rendezvous.correct import Problem, Solution, aim_residual, correct, guess
from lunarmc.rendezvous.elements import TWO_PI, elements_to_state, wrap_2pi, wrap_pi
from lunarmc.rendezvous.finite import FiniteBurnModel, reconverge_finite
from lunarmc.rendezvous.trajectory import ProjectBackend, elements_mce, rtn_rows, to_mce, to_mci

log = logging.getLogger(__name__)

__all__ = ["DEFAULTS", "section", "check_config", "Scenario", "build_scenario", "plan_from_scenario",
           "solve_plan", "run_plan", "run_map"]

#: Pad (min) added to the AOS/LOS margins when deriving the optimiser bounds.
BOUND_PAD_MIN = 0.1

# ---------------------------------------------------------------------------------------
# Scenario
# ---------------------------------------------------------------------------------------
@dataclass
class Scenario:
    """A planning problem built from a config."""

    cfg: dict
    r: dict
    problem: Problem
    backend: object
    finite: FiniteBurnModel
    table: object
    models: dict
    insertion: dict
    orbiter: dict
    vis_ranges: dict
    whole_ranges: dict
    build_s: float


def _backend(cfg, r, t0, t1):
    from lunarmc import models as mdl

    which = r["model"]
    veh = r["vehicle"]
    sc = {"area_m2": float(veh["area_m2"]), "cr": float(veh["cr"]), "cd": float(cfg.get("spacecraft", {}).get("cd", 2.2))}
    it = r["integrator"]
    if which == "two_body":
        from lunarmc.ephemeris import build_ephemeris_table
        from lunarmc.forces import ForceModelConfig, force_model_describe, pack_force_model
        from lunarmc.gravity.io import builtin_low_degree_field

        gm = float(cfg.get("constants", {}).get("gm_moon_m3ps2", 4902.800066e9))
        field = builtin_low_degree_field().truncated(0).with_gm_r(gm_m3ps2=gm)
        fcfg = ForceModelConfig(nmax=0, earth=False, sun=False, jupiter=False, srp=False, earth_shadow=False,
                                rotation="none")
        fa = pack_force_model(fcfg, gravity_field=field, nmax=0)
        table = build_ephemeris_table(min(t0, t1) - 86400.0, max(t0, t1) + 86400.0)
        desc = dict(force_model_describe(fa, gravity_field=field))
        desc.update({"which": "two_body", "name": "two-body point mass", "two_body": True})
        return ProjectBackend(fa, gm, it["rtol"], it["atol"], desc), table, desc
    c2 = copy.deepcopy(cfg)
    if r["gravity_degree"] is not None:
        c2["gravity"][which]["degree"] = int(r["gravity_degree"])
    try:
        built = mdl.build_model(c2, which, t0, t1, spacecraft=sc)
    except ConfigError as exc:
        if exc.path == f"gravity.{which}.degree":
            raise ConfigError("rendezvous.gravity_degree", exc.detail) from None
        raise
    desc = dict(built.description)
    desc["name"] = f"{which} model, gravity degree {built.gravity_field.nmax}"
    mu = float(built.force_arrays.params[0])
    return ProjectBackend(built.force_arrays, mu, it["rtol"], it["atol"], desc), built.ephemeris_table, desc


def _plane_from_site(r, table, u_ins_rad):
    from lunarmc.frames import latlonh_to_fixed, me_to_mci
    from lunarmc.timescales import utc_to_tdb_s

    site = r["insertion"]["ascent_site"]
    t_lo = utc_to_tdb_s(site["liftoff_utc"])
    s_me = latlonh_to_fixed(math.radians(site["lat_deg"]), math.radians(site["lon_deg"]), 0.0, 1.0)
    s = to_mce(np.concatenate([me_to_mci(s_me, table, t_lo), np.zeros(3)]))[:3]
    s /= np.linalg.norm(s)
    u_site = u_ins_rad - math.radians(float(site["downrange_deg"]))
    su = math.sin(u_site)
    if abs(s[2]) > abs(su) or su == 0.0:
        raise ConfigError("rendezvous.insertion.ascent_site.downrange_deg",
                          f"no orbit plane puts the site (MCE latitude {math.degrees(math.asin(s[2])):.2f} deg) at "
                          f"argument of latitude {math.degrees(u_site):.2f} deg")
    inc = math.asin(s[2] / su)
    if inc < 0:  # keep the orbit prograde
        inc = -inc
    ci = math.cos(inc)
    raan = math.atan2(s[1], s[0]) - math.atan2(su * ci, math.cos(u_site))
    return inc, float(wrap_2pi(raan)), {"site_mce_unit": s.tolist(), "site_u_deg": math.degrees(u_site) % 360.0,
                                        "liftoff_tdb_s": t_lo}


def orbiter_and_aim(backend, t0, t_f, inc, raan, r, mu, R):
    """Propagate the orbiter and build the aim state (see the module docstring)."""
    o = r["orbiter"]
    a_o = R + float(o["height_km"]) * 1e3
    inc_o = inc + math.radians(float(o["delta_inclination_deg"]))
    raan_o = raan + math.radians(float(o["delta_raan_deg"]))
    ahead = float(o["ahead_km"]) * 1e3
    u_aim = math.radians(float(r["aim"]["u_deg"]))
    u_o_f = u_aim - ahead / a_o
    n_o = math.sqrt(mu / a_o ** 3)
    u_o0 = u_o_f - n_o * (t_f - t0)
    x_o = None
    for _ in range(6):
        ro, vo = elements_to_state(np.array([a_o, 0.0, 0.0, inc_o, raan_o, u_o0]), mu)
        x_o0 = to_mci(np.concatenate([ro, vo]))
        x_o, _ = backend.coast(t0, x_o0, t_f, 1000.0)
        err = float(wrap_pi(u_o_f - elements_mce(x_o, mu)[5]))
        u_o0 += err
        if abs(err) < 1e-11:
            break
    rows = rtn_rows(x_o)
    rn = float(np.linalg.norm(x_o[:3]))
    dtheta = ahead / rn
    e_a = math.cos(dtheta) * rows[0] + math.sin(dtheta) * rows[1]
    r_a = (rn + (float(r["aim"]["height_km"]) - float(o["height_km"])) * 1e3) * e_a
    v_a = math.sqrt(mu / np.linalg.norm(r_a)) * np.cross(rows[2], e_a)
    x_aim = np.concatenate([r_a, v_a])
    E_aim = elements_mce(x_aim, mu)
    E_aim[5] = TWO_PI * (int(r["aim"]["rev"]) - 1) + float(E_aim[5])
    return x_o0, x_o, x_aim, E_aim


def build_scenario(cfg: dict) -> Scenario:
    """Build the planning problem, the planning model and the windows from a config."""
    from lunarmc.timescales import utc_to_tdb_s

    t_start = time.perf_counter()
    r = check_config(cfg)
    R = float(cfg.get("constants", {}).get("r_moon_sphere_m", 1737.4e3))
    ins = r["insertion"]
    try:
        t0 = float(utc_to_tdb_s(ins["epoch_utc"]))
    except ValueError as exc:
        raise ConfigError("rendezvous.insertion.epoch_utc", str(exc)) from None
    t_f = t0 + float(r["aim"]["time_after_insertion_h"]) * 3600.0
    backend, table, desc = _backend(cfg, r, t0 - 3600.0, t_f)
    mu = backend.mu
    rp = R + float(ins["perilune_height_km"]) * 1e3
    ra = R + float(ins["apolune_height_km"]) * 1e3
    a0 = 0.5 * (rp + ra)
    e0 = (ra - rp) / (ra + rp)
    om = math.radians(float(ins["arg_perilune_deg"]))
    u0 = float(wrap_2pi(om + math.radians(float(ins["true_anomaly_deg"]))))
    plane_info = {}
    if ins["inclination_deg"] is None:
        inc, raan, plane_info = _plane_from_site(r, table, u0)
        plane_source = "ascent site"
    else:
        inc, raan = math.radians(float(ins["inclination_deg"])), math.radians(float(ins["raan_deg"]))
        plane_source = "config"
    E0 = np.array([a0, e0 * math.cos(om), e0 * math.sin(om), inc, raan, u0])
    r0, v0 = elements_to_state(E0, mu)
    x0 = to_mci(np.concatenate([r0, v0]))
    x_o0, x_of, x_aim, E_aim = orbiter_and_aim(backend, t0, t_f, inc, raan, r, mu, R)
    fin = r["finite"]
    veh = r["vehicle"]
    model = FiniteBurnModel(main_thrust_n=float(fin["main_thrust_n"]), trim_thrust_n=float(fin["trim_thrust_n"]),
                            trim_dv_mps=float(fin["trim_dv_mps"]), ve_mps=float(veh["ve_mps"]),
                            slew_s=float(fin["slew_min"]) * 60.0, step_s=float(fin["step_s"]))
    w = r["windows"]
    vis = win.parse_ranges(w["ranges_deg"], "rendezvous.windows.ranges_deg")
    whole = win.parse_ranges(w["maneuver_ranges_deg"], "rendezvous.windows.maneuver_ranges_deg")
    revs = tuple(int(m["rev"]) for m in r["maneuvers"])
    u = np.array([math.radians(float(m["u_deg"])) if m["u_deg"] is not None else np.nan for m in r["maneuvers"]])
    u2_range = vis[1] if w["enabled"] else None
    if np.isnan(u[1]):
        u[1] = math.pi  # replaced by the deviation-equation node below
    if np.isnan(u[3]):
        u[3] = 0.5 * (whole[3][0] + whole[3][1])
    prob = Problem(t0_tdb_s=t0, x0_mci=x0, U0_rad=u0, mass0_kg=float(veh["mass_kg"]), revs=revs, u_rad=u,
                   t_f_tdb_s=t_f, E_aim=E_aim, x_aim_mci=x_aim, mu_m3ps2=mu, strategy=r["strategy"],
                   ve_mps=float(veh["ve_mps"]), u2_range=u2_range, aim_rev=int(r["aim"]["rev"]))
    C0 = guess(prob)
    prob.u_rad[1] = C0[2]
    if r["strategy"] == "classical":
        prob.u_rad[3] = C0[5]
    insertion = {"epoch_utc": ins["epoch_utc"], "t_tdb_s": t0, "elements_mce": _el_dict(E0),
                 "plane_source": plane_source, "state_mci": x0.tolist(), **plane_info}
    orbiter = {"state_mci_at_insertion": x_o0.tolist(), "state_mci_at_aim": x_of.tolist(),
               "elements_mce_at_aim": _el_dict(elements_mce(x_of, mu)), "aim_state_mci": x_aim.tolist(),
               "aim_elements_mce": _el_dict(E_aim)}
    return Scenario(cfg=cfg, r=r, problem=prob, backend=backend, finite=model, table=table, models=desc,
                    insertion=insertion, orbiter=orbiter, vis_ranges=vis, whole_ranges=whole,
                    build_s=time.perf_counter() - t_start)


def _el_dict(E):
    return {"a_m": float(E[0]), "ex": float(E[1]), "ey": float(E[2]), "i_deg": math.degrees(E[3]),
            "raan_deg": math.degrees(E[4]) % 360.0, "u_deg": math.degrees(E[5]) % 360.0}


# ---------------------------------------------------------------------------------------
# Plan
# ---------------------------------------------------------------------------------------
def _correct_kw(r):
    c = r["correct"]
    if c["jacobian"] not in ("exact", "spec"):
        raise ConfigError("rendezvous.correct.jacobian", f"expected 'exact' or 'spec', got {c['jacobian']!r}")
    return {"max_iter": int(c["max_iter"]), "tol_dv_mps": float(c["tol_dv_mps"]), "tol_u_rad": float(c["tol_u_rad"]),
            "exact": c["jacobian"] == "exact"}


def _geometry_windows(sc: Scenario, flight):
    w = sc.r["windows"]
    R = float(sc.cfg.get("constants", {}).get("r_moon_sphere_m", 1737.4e3))
    return {k: win.geometry_window(flight, k, sc.problem.mu_m3ps2, w["stations"], sc.table,
                                   float(w["elevation_mask_deg"]), R) for k in range(4)}


def aim_tracking(sc: Scenario, flight) -> dict:
    """Where the achieved aim time falls in its tracking pass (stations of
    ``rendezvous.windows``; :func:`lunarmc.rendezvous.windows.aim_pass`), UTC strings added."""
    w = sc.r["windows"]
    R = float(sc.cfg.get("constants", {}).get("r_moon_sphere_m", 1737.4e3))
    ap = win.aim_pass(float(flight.t_f), flight.x_f, sc.problem.mu_m3ps2, w["stations"], sc.table,
                      float(w["elevation_mask_deg"]), R)
    ap["aos_utc"] = _utc(ap["t_aos"])
    ap["los_utc"] = _utc(ap["t_los"])
    return {k: (_f(v) if isinstance(v, float) else v) for k, v in ap.items()}


def _timelines(sc: Scenario, flight):
    w = sc.r["windows"]
    if not w["enabled"]:
        return win.timelines(flight, sc.problem.revs, sc.problem.mu_m3ps2, sc.finite, source="none"), None
    if w["source"] == "geometry":
        gw = _geometry_windows(sc, flight)
        return win.timelines(flight, sc.problem.revs, sc.problem.mu_m3ps2, sc.finite, source="geometry",
                             geometry_windows=gw), gw
    return win.timelines(flight, sc.problem.revs, sc.problem.mu_m3ps2, sc.finite, windows=sc.vis_ranges,
                         source="config"), None


def _bounds(sc: Scenario, sol: Solution, which):
    w = sc.r["windows"]
    if not w["enabled"]:
        return {k: (0.0, TWO_PI - 1e-9) for k in which}
    gw = _geometry_windows(sc, sol.flight) if w["source"] == "geometry" else None
    # The bounds use the impulsive plan's burn durations; the finite-burn plan differs by
    # a few tenths of a second, so the margins get a pad of BOUND_PAD_MIN.
    return win.optimizer_bounds(sol.flight, sc.problem.revs, sc.problem.mu_m3ps2, sc.finite, sc.whole_ranges,
                                float(w["aos_margin_min"]) + BOUND_PAD_MIN, float(w["los_margin_min"]) + BOUND_PAD_MIN,
                                windows=sc.vis_ranges, geometry_windows=gw, which=which)


def _aim_miss(prob: Problem, flight, mu):
    d = -aim_residual(prob.E_aim, flight.E_f)  # achieved - aim
    rows = rtn_rows(prob.x_aim_mci)
    dr = rows @ (flight.x_f[:3] - prob.x_aim_mci[:3])
    h = np.cross(flight.x_f[:3], flight.x_f[3:])
    u_dot = np.linalg.norm(h) / np.dot(flight.x_f[:3], flight.x_f[:3])
    return {"a_m": float(d[0]), "ex": float(d[1]), "ey": float(d[2]), "i_deg": math.degrees(d[3]),
            "raan_deg": math.degrees(d[4]), "u_deg": math.degrees(d[5]), "along_km": float(dr[1]) / 1e3,
            "radial_km": float(dr[0]) / 1e3, "cross_km": float(dr[2]) / 1e3, "time_s": float(-d[5] / u_dot),
            "position_m": float(np.linalg.norm(dr))}


def _utc(t):
    from lunarmc.timescales import tdb_s_to_utc

    return tdb_s_to_utc(t, 3) if math.isfinite(t) else None


def _maneuvers_json(sol: Solution, tls, finite_sol: Solution | None):
    out = []
    for k, tl in enumerate(tls):
        dv = sol.dv_rtn[k]
        m = {"index": k + 1, "rev": tl.rev, "u_deg": math.degrees(float(wrap_2pi(sol.u_rad[k]))),
             "time_utc": _utc(sol.flight.t_imp[k]), "t_tdb_s": float(sol.flight.t_imp[k]),
             "dv_rtn_mps": [float(x) for x in dv], "dv_mps": float(np.linalg.norm(dv)),
             "burn_start_u_deg": tl.burn_start_u_deg, "burn_end_u_deg": tl.burn_end_u_deg, "burn_s": tl.burn_s,
             "aos_margin_min": _f(tl.aos_margin_min), "los_margin_min": _f(tl.los_margin_min),
             "slew_start_utc": _utc(tl.t_slew_start), "burn_start_utc": _utc(tl.t_burn_start),
             "burn_end_utc": _utc(tl.t_burn_end), "aos_utc": _utc(tl.t_aos), "los_utc": _utc(tl.t_los),
             "mass_before_kg": float(sol.flight.mass_pre[k])}
        if finite_sol is not None:
            fd = finite_sol.dv_rtn[k]
            m["finite_dv_rtn_mps"] = [float(x) for x in fd]
            m["finite_dv_mps"] = float(np.linalg.norm(fd))
            m["finite_u_deg"] = math.degrees(float(wrap_2pi(finite_sol.u_rad[k])))
        out.append(m)
    return out


def _f(x):
    return float(x) if math.isfinite(x) else None


def plan_from_scenario(sc: Scenario) -> dict:
    """Solve, optimise, re-converge with finite burns and check windows; returns plan dict."""
    from lunarmc.rendezvous.optimize import optimize_positions

    timings = {"build_s": sc.build_s}
    r = sc.r
    prob = sc.problem
    kw = _correct_kw(r)
    t = time.perf_counter()
    sol = correct(prob, sc.backend, **kw)
    timings["solve_configured_s"] = time.perf_counter() - t
    if not sol.converged:
        raise RuntimeError(f"rendezvous plan did not converge from the configured positions "
                           f"(aim miss {sol.pos_miss_m:.1f} m after {sol.iterations} iterations)")
    configured = {"u_deg": [math.degrees(float(wrap_2pi(x))) for x in sol.u_rad], "J_mps": sol.J_mps,
                  "total_dv_mps": sol.total_dv_mps, "iterations": sol.iterations}
    opt_info = None
    which = (0, 2, 3) if r["strategy"] == "fixed_u" else (0, 2)
    if r["optimize"]:
        t = time.perf_counter()
        o = r["optimizer"]
        calib = sol
        for _ in range(3):  # bounds depend on the burn durations of the current plan
            bounds = _bounds(sc, sol, which)
            res = optimize_positions(prob, sc.backend, bounds, solution0=calib, grid_step_deg=float(o["grid_deg"]),
                                     polish_full=bool(o["polish_model"]), maxfev_full=int(o["maxfev_model"]),
                                     correct_kw=kw)
            sol = res["solution"]
            new_bounds = _bounds(sc, sol, which)
            inside = all(new_bounds[k][0] - 1e-9 <= sol.u_rad[k] <= new_bounds[k][1] + 1e-9 for k in which)
            if inside:
                break
            calib = sol
        prob = prob.with_u(sol.u_rad)
        opt_info = {"bounds_deg": {str(k + 1): [math.degrees(b[0]), math.degrees(b[1])] for k, b in bounds.items()},
                    "u_deg": [math.degrees(float(x)) for x in res["u_rad"]], "J_surrogate_mps": res["J_surrogate"],
                    "J_model_mps": res["J_model"], "evaluations_surrogate": res["evaluations_surrogate"],
                    "evaluations_model": res["evaluations_model"], "surrogate_bias": res["surrogate"].bias.tolist(),
                    "runtime_s": time.perf_counter() - t}
        timings["optimize_s"] = opt_info["runtime_s"]
    if not sol.converged:
        raise RuntimeError("rendezvous plan did not converge at the optimised positions")
    finite_info = None
    fsol = None
    if r["finite"]["enabled"]:
        t = time.perf_counter()
        fr = reconverge_finite(prob, sc.backend, sol, sc.finite, max_iter=kw["max_iter"], tol_dv_mps=kw["tol_dv_mps"],
                               tol_u_rad=kw["tol_u_rad"])
        fsol = fr["solution"]
        finite_info = {"converged": bool(fsol.converged), "iterations": fsol.iterations,
                       "total_dv_mps": fsol.total_dv_mps, "J_mps": fsol.J_mps,
                       "loss_total_dv_mps": fr["loss_total_dv_mps"], "loss_J_mps": fr["loss_J_mps"],
                       "per_maneuver_loss_mps": [float(x) for x in fr["per_maneuver_loss_mps"]],
                       "aim_miss": _aim_miss(prob, fsol.flight, prob.mu_m3ps2),
                       "model": {"main_thrust_n": sc.finite.main_thrust_n, "trim_thrust_n": sc.finite.trim_thrust_n,
                                 "trim_dv_mps": sc.finite.trim_dv_mps, "ve_mps": sc.finite.ve_mps,
                                 "slew_s": sc.finite.slew_s, "mass0_kg": prob.mass0_kg,
                                 "attitude": "inertially fixed along the impulse direction, centred on the impulse"}}
        timings["finite_s"] = time.perf_counter() - t
    tls, gw = _timelines(sc, fsol.flight if fsol is not None else sol.flight)
    w = r["windows"]
    violations = win.check_timelines(tls, float(w["aos_margin_min"]), float(w["los_margin_min"])) if w["enabled"] else []
    comparison = None
    if r["compare_classical"] and r["strategy"] == "fixed_u":
        t = time.perf_counter()
        try:
            pc = prob.with_u(sol.u_rad)
            pc = Problem(**{**pc.__dict__, "strategy": "classical"})
            csol = correct(pc, sc.backend, **kw)
            comparison = {"strategy": "classical", "converged": bool(csol.converged), "J_mps": csol.J_mps,
                          "total_dv_mps": csol.total_dv_mps, "u4_deg": math.degrees(float(wrap_2pi(csol.u_rad[3]))),
                          "dv_rtn_mps": csol.dv_rtn.tolist(), "iterations": csol.iterations}
        except (ValueError, RuntimeError) as exc:
            comparison = {"strategy": "classical", "converged": False, "error": str(exc)}
        timings["classical_s"] = time.perf_counter() - t
    plan = {
        "strategy": r["strategy"],
        "maneuvers": _maneuvers_json(sol, tls, fsol),
        "total_dv_mps": sol.total_dv_mps,
        "J_mps": sol.J_mps,
        "aim_miss": _aim_miss(prob, sol.flight, prob.mu_m3ps2),
        "converged": bool(sol.converged),
        "converged_by": sol.converged_by,
        "iterations": int(sol.iterations),
        "models": {"planning": sc.models, "jacobian": r["correct"]["jacobian"]},
        "aim_time_utc": _utc(prob.t_f_tdb_s),
        "aim_tracking": aim_tracking(sc, fsol.flight if fsol is not None else sol.flight),
        "insertion": sc.insertion,
        "orbiter": sc.orbiter,
        "configured_positions": configured,
        "optimization": opt_info,
        "finite_burns": finite_info,
        "windows": {"enabled": bool(w["enabled"]), "source": w["source"], "ok": not violations,
                    "violations": violations,
                    "aos_margin_min_required": float(w["aos_margin_min"]),
                    "los_margin_min_required": float(w["los_margin_min"]),
                    "geometry_passes_utc": ({str(k + 1): [_utc(a), _utc(b)] for k, (a, b) in gw.items()}
                                            if gw else None)},
        "comparison": comparison,
        "newton_history_m": sol.history,
        "timings_s": timings,
    }
    return plan


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _window_violations(plan: dict) -> None:
    """A plan whose burns violate enabled tracking windows is an error naming the maneuver."""
    w = plan["windows"]
    if not w["enabled"] or not w["violations"]:
        return
    first = w["violations"][0]
    k = int(first.split(":")[0].split()[-1]) if first.startswith("maneuver ") else 1
    raise ConfigError(f"rendezvous.maneuvers.{k - 1}.u_deg",
                      f"the plan violates the tracking windows (rendezvous.windows, source {w['source']}): "
                      + "; ".join(w["violations"])
                      + "; move the maneuvers into their windows (rendezvous.maneuvers, or optimize: true), widen "
                        "the windows, or set rendezvous.windows.enabled: false")


def solve_plan(cfg: dict) -> dict:
    """The rendezvous plan of a validated config (JSON types), without writing it.

    ``status`` is ``"ok"``; a plan that does not converge raises RuntimeError, and with
    ``rendezvous.windows.enabled`` a plan whose burn timelines violate the tracking windows
    raises :class:`ConfigError` naming the first violating maneuver and every violation.
    """
    t = time.perf_counter()
    sc = build_scenario(cfg)
    plan = plan_from_scenario(sc)
    plan["timings_s"]["total_s"] = time.perf_counter() - t
    _window_violations(plan)
    plan = {"status": "ok", "reason": "", **plan}
    return _jsonable(plan)


def run_plan(cfg: dict, out_dir) -> dict:
    """Solve the rendezvous plan of a validated config (:func:`solve_plan`) and write
    ``out_dir/plan.json`` (standard JSON).

    Parameters
    ----------
    cfg : dict
        Validated study config; the ``rendezvous`` section may be partial (defaults of
        :data:`DEFAULTS` fill it).
    out_dir : path-like
        Output folder (created).

    Returns
    -------
    dict
        The plan as written (JSON types).

    Raises
    ------
    ConfigError
        For an invalid ``rendezvous`` section (dotted path in the message).
    ConfigError
        A plan violating the enabled tracking windows (nothing is written).
    RuntimeError
        When the differential correction does not converge.
    """
    from lunarmc.io import begin_outputs, write_json

    plan = solve_plan(cfg)
    out = begin_outputs(out_dir, [], marker="plan.json",
                        optional=["navigation.parquet", "navigation_consistency.png"])
    write_json(out / "plan.json", plan)
    return plan


def run_map(cfg: dict, out_dir) -> dict:
    """Map ``J`` over ``(u1, u3, u4)`` (windows ignored); write the table and figures.

    Writes ``dv_map.parquet`` (one row per grid point, see
    :func:`lunarmc.rendezvous.optimize.dv_map`), ``dv_map_summary.json``,
    ``dv_map_J_vs_u1.png`` and ``dv_map_J_u3_u4.png``.

    The grid is solved on the biased two-body surrogate (calibrated at the configured
    positions); its ``map.refine_top`` best distinct local minima are then polished and
    re-converged in the planning model (:func:`lunarmc.rendezvous.optimize.polish_candidate`),
    and the best of those is the reported unconstrained optimum.

    Returns
    -------
    dict
        The summary: grid optimum (surrogate), the refined candidates and the model
        optimum, the near-optimal set and the local minima, timings.
    """
    from lunarmc import tables
    from lunarmc.io import begin_outputs, write_json
    from lunarmc.rendezvous.optimize import dv_map, make_surrogate, map_figures

    t = time.perf_counter()
    sc = build_scenario(cfg)
    r = sc.r
    if r["strategy"] != "fixed_u":
        raise ConfigError("rendezvous.strategy", "the dv map needs the fixed_u strategy")
    kw = _correct_kw(r)
    sol = correct(sc.problem, sc.backend, **kw)
    if not sol.converged:
        raise RuntimeError("rendezvous map: the calibration plan did not converge")
    sur = make_surrogate(sc.problem, sol)
    m = r["map"]
    res = dv_map(sur, step_deg=float(m["step_deg"]), near_optimal_frac=float(m["near_optimal_frac"]))
    # Re-converge the best distinct local minima of the surrogate grid in the planning
    # model (each re-calibrated where it is), so that the reported unconstrained optimum
    # is a plan of the planning model.
    from lunarmc.rendezvous.optimize import _unpack_batch, cost_J, polish_candidate

    t_ref = time.perf_counter()
    df = res.table
    candidates = []
    for mm in res.local_minima[: int(m["refine_top"])]:
        u0 = sc.problem.u_rad.copy()
        u0[[0, 2, 3]] = np.radians([mm["u1_deg"], mm["u3_deg"], mm["u4_deg"]])
        row = df.iloc[mm["row"]]
        C0 = np.array([row.dv1T_mps, row.dv2N_mps, math.radians(row.u2_deg), row.dv3T_mps, row.dv4R_mps,
                       row.dv4T_mps])
        try:
            pol = polish_candidate(sc.problem, sc.backend, sur, u0, C0, "fixed_u", None, kw, rounds=2)
        except (ValueError, RuntimeError) as exc:
            candidates.append({"grid": mm, "converged": False, "error": str(exc)})
            continue
        s_c = pol["solution"]
        candidates.append({"grid": mm, "converged": bool(s_c.converged),
                           "u_deg": [math.degrees(float(wrap_2pi(x))) for x in s_c.u_rad],
                           "J_model_mps": s_c.J_mps, "J_surrogate_mps": pol["J_surrogate"],
                           "dv_rtn_mps": s_c.dv_rtn.tolist(), "rounds": pol["history"]})
    good = [c for c in candidates if c.get("converged")]
    model_opt = min(good, key=lambda c: c["J_model_mps"]) if good else {"converged": False}
    refine_s = time.perf_counter() - t_ref
    opt = res.optimum
    out = begin_outputs(out_dir, ["dv_map.parquet", "dv_map_J_vs_u1.png", "dv_map_J_u3_u4.png"],
                        marker="dv_map_summary.json")
    units = {"u1_deg": "deg", "u3_deg": "deg", "u4_deg": "deg", "J_mps": "m/s", "dv1T_mps": "m/s", "dv2N_mps": "m/s",
             "u2_deg": "deg", "dv3T_mps": "m/s", "dv4R_mps": "m/s", "dv4T_mps": "m/s", "converged": "1", "miss_m": "m"}
    tables.write_table(res.table, out / "dv_map.parquet", units=units,
                       metadata=tables.provenance(cfg, mission="rendezvous", scenario="dv_map",
                                                  model=sc.models.get("name"), surrogate_bias=sur.bias.tolist()))
    wd = {k + 1: tuple(math.degrees(x) for x in sc.whole_ranges[k]) for k in (0, 2, 3)}
    figs = map_figures(res, out, u1_slice_deg=m["u1_slice_deg"], windows_deg=wd)
    summary = _jsonable({
        "step_deg": res.step_deg, "grid_points": int(len(res.table)),
        "converged_share": float(res.table.converged.mean()),
        "unconstrained_optimum_surrogate": opt, "unconstrained_optimum_model": model_opt,
        "refined_candidates": candidates, "refine_runtime_s": refine_s,
        "near_optimal": res.near_optimal, "local_minima": res.local_minima,
        "calibration": {"u_deg": [math.degrees(float(wrap_2pi(x))) for x in sol.u_rad], "J_mps": sol.J_mps},
        "surrogate": "two-body closed-form chain biased by the planning model at the calibration plan",
        "surrogate_bias": sur.bias.tolist(), "models": {"planning": sc.models},
        "figures": [p.name for p in figs], "runtime_s": time.perf_counter() - t, "map_runtime_s": res.runtime_s,
    })
    write_json(out / "dv_map_summary.json", summary)  # last: the marker of a complete output
    return summary

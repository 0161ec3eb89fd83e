"""Monte Carlo adapter of the rendezvous (lunarmc.rendezvous.montecarlo): insertion
errors, re-planning, closed loop with navigation, failures, reproducibility.

References: insertion errors against the osculating two-body elements of the resulting
state; the re-planned maneuvers re-flown by an independent time-tagged propagation
(DOP853 at tight tolerance, no argument-of-latitude events); the aim-point geometry
(50 km ahead of and 10 km above the orbiter, rendezvous.md) in the orbiter's LVLH frame;
the spec's error-shooting figures (+/- 6.4 km along-track, +/- 9 min) as an upper bound."""

import math

import numpy as np
import pytest

from lunarmc.config import load_config
from lunarmc.mc import runner
from lunarmc.mc.seeding import seed_sequence_from_seed
from lunarmc.rendezvous import montecarlo as M
from lunarmc.tables import FAILURE_REASONS

MISMATCHES_OFF = {m: False for m in ("gravity_field_truncation", "third_body_earth", "third_body_sun",
                                     "third_body_jupiter", "srp", "relativity", "solid_tide", "exosphere_drag")}
EXEC = ("maneuver_magnitude_scale", "maneuver_magnitude_bias", "maneuver_pointing")


class _Sc:
    navigation = "filter"


@pytest.fixture(scope="module")
def setup():
    cfg = load_config("config/default.yaml")
    cfg["rendezvous"]["finite"]["monte_carlo"] = False  # these tests pin the impulsive truth
    return cfg, M.prepare(cfg, _Sc()), M.sources(cfg)


def _no_exec(srcs, maneuvers=("m1", "m2", "m3", "m4")):
    """Input overrides zeroing the execution errors of the given maneuvers."""
    out = {}
    for s in srcs:
        if s.name in EXEC:
            for c in s.columns:
                if any(c.split(".")[1].startswith(m) for m in maneuvers):
                    out[c] = 0.0
    return out


def test_interface(setup):
    cfg, ctx, srcs = setup
    assert runner.mission_adapter("rendezvous").impl is M
    for m in M.STATISTICS["success"]:
        assert m in M.METRICS
    for x, y in M.STATISTICS["ellipses"].values():
        assert x in M.METRICS and y in M.METRICS
    for m in ("m2", "m3", "m4"):
        assert M.METRICS[f"od_pos_err_m_before_{m}"] == "m"
    names = {s.name for s in srcs}
    assert {"insertion_heights", "insertion_angles", "maneuver_pointing", "orbit_determination"} <= names
    # the nominal plan of the context reaches its aim in the planning model
    assert ctx.nominal.solution.converged and ctx.nominal.solution.pos_miss_m < 10.0


def test_insertion_state_errors(setup):
    """Zero errors give the scenario's insertion state; an apolune error of +1 km raises
    the osculating apolune radius by 1 km and leaves the perilune (two-body elements of
    the state, GM of the field: exact, tolerance 1e-6 m round-off); a u error shifts the
    argument of latitude by itself."""
    from lunarmc.rendezvous.trajectory import elements_mce

    _, ctx, _ = setup
    sc = ctx.scenario
    mu = ctx.mu
    x0 = M.insertion_state(sc)
    assert np.allclose(x0, sc.problem.x0_mci, rtol=0, atol=1e-6)

    def apsides(x):
        r, v = x[:3], x[3:]
        a = 1.0 / (2.0 / np.linalg.norm(r) - v @ v / mu)
        e = np.linalg.norm(np.cross(v, np.cross(r, v)) / mu - r / np.linalg.norm(r))
        return a * (1 + e), a * (1 - e)

    ra0, rp0 = apsides(x0)
    ra1, rp1 = apsides(M.insertion_state(sc, d_apolune_m=1000.0))
    assert ra1 - ra0 == pytest.approx(1000.0, abs=1e-4)
    assert rp1 - rp0 == pytest.approx(0.0, abs=1e-4)
    du = 1e-3
    e0 = elements_mce(x0, mu)
    e1 = elements_mce(M.insertion_state(sc, d_u_rad=du, d_i_rad=2e-4), mu)
    assert float(e1[5] - e0[5]) == pytest.approx(du, abs=1e-12)
    assert float(e1[3] - e0[3]) == pytest.approx(2e-4, abs=1e-12)


def test_replan_hits_its_targets_in_an_independent_propagation(setup):
    """Re-plan from a state 300 m / 0.2 m/s off the nominal before maneuver 2; re-fly the
    returned maneuvers (times and MCI delta-v) with plain DOP853 at rtol 1e-13: the six
    aim elements (metre-scaled) within 5 m (replan tolerance 1 m + propagator differences,
    rtol 1e-10 vs 1e-13, measured < 0.5 m), and each impulse at its planned argument of
    latitude (within 1e-7 rad) on its revolution."""
    from lunarmc.integrate import propagate
    from lunarmc.rendezvous.correct import aim_residual, weights
    from lunarmc.rendezvous.trajectory import elements_mce
    from lunarmc.rendezvous.windows import u_at_time

    _, ctx, _ = setup
    nom = ctx.nominal
    fl = nom.solution.flight
    prob = nom.scenario.problem
    fa = ctx.fa_onboard
    t_cut = nom.t_imp[1] - 1800.0
    tr = propagate(fl.t_imp[0], fl.x_post[0][:3], fl.x_post[0][3:], t_cut - fl.t_imp[0], fa, method="dop853",
                   rtol=1e-13, atol=1e-8)
    x = tr.state[-1].copy()
    x[:3] += 300.0 * x[3:] / np.linalg.norm(x[3:])
    x[3:] += 0.2 * x[3:] / np.linalg.norm(x[3:])
    U = M._u_unwrapped(x, ctx.mu, u_at_time(fl.t_imp[0], fl.x_post[0], fl.U_post[0], t_cut, ctx.mu))
    rp = M.replan(ctx, 1, t_cut, x, U, 700.0, nom.u_rad, nom.dv_rtn)
    assert rp["iterations"] >= 2  # the perturbation needs real work
    f = rp["flight"]
    t, y = t_cut, x.copy()
    for j in range(3):
        s = propagate(t, y[:3], y[3:], f["t"][j] - t, fa, method="dop853", rtol=1e-13, atol=1e-8).state[-1].copy()
        u = float(elements_mce(s, ctx.mu)[5])
        assert abs(math.remainder(u - rp["u_rad"][j + 1], 2 * math.pi)) < 1e-7
        s[3:] += f["dv_mci"][j]
        t, y = f["t"][j], s
    xf = propagate(t, y[:3], y[3:], prob.t_f_tdb_s - t, fa, method="dop853", rtol=1e-13, atol=1e-8).state[-1]
    E = elements_mce(xf, ctx.mu)
    E[5] = prob.E_aim[5] + math.remainder(float(E[5] - prob.E_aim[5]), 2 * math.pi)
    d = weights(prob.E_aim) * aim_residual(prob.E_aim, E)
    assert np.max(np.abs(d)) < 5.0, d
    # the correction is real: dv2T is used and the plan changed
    assert abs(rp["dv_rtn"][1, 1]) > 1e-3


def test_perfect_navigation_without_errors_reaches_the_aim(setup):
    """Truth model = onboard model, perfect navigation, nominal insertion and exact
    execution: the re-planned sequence ends at the aim point to the re-planning
    tolerance (1 m per target) plus propagator differences (< 1 m): miss < 10 m,
    time miss < 0.01 s. The relative position to the orbiter at the aim time is the
    aim geometry: 50 km ahead along the orbit (angle 50 km / r_o) and 10 km above,
    i.e. in the orbiter's rectilinear LVLH ((r_o + 10 km) cos(th) - r_o,
    (r_o + 10 km) sin(th)); within 50 m. (The gravity-coefficient uncertainty, a ``field``
    source, is switched off: truth = onboard.)"""
    import dataclasses

    _, ctx, srcs = setup
    srcs = [dataclasses.replace(s, enabled=False) if s.kind == "field" else s for s in srcs]
    res = M.simulate_run(ctx, dict(MISMATCHES_OFF), seed_sequence_from_seed(1), srcs, navigation="perfect")
    assert res["status"] == "ok", res["reason"]
    m = res["metrics"]
    assert m["aim_miss_m"] < 10.0 and abs(m["aim_time_s"]) < 0.01
    assert m["window_ok"] and m["aim_ok"]
    assert m["total_dv_mps"] == pytest.approx(ctx.nominal.total_dv_mps, abs=0.05)
    s = res["series"]
    last = s.iloc[-1]
    assert last["t_s"] == pytest.approx(ctx.t_f - ctx.t0)
    r_o = np.linalg.norm(ctx.orbiter_r[-1])
    th = 50e3 / r_o
    assert last["radial_m"] == pytest.approx((r_o + 10e3) * math.cos(th) - r_o, abs=50.0)
    assert last["along_m"] == pytest.approx((r_o + 10e3) * math.sin(th), abs=50.0)
    assert abs(last["cross_m"]) < 50.0
    ev = [e["event"] for e in res["events"]]
    assert ev == ["maneuver_1", "maneuver_2", "maneuver_3", "maneuver_4", "aim_point"]
    for c in ("t_s", "x_mci_m", "y_mci_m", "z_mci_m", "radial_m", "along_m", "cross_m"):
        assert c in s.columns and s.attrs["units"][c] in ("s", "m")
    assert np.all(np.diff(s["t_s"].to_numpy()) > 0)


def test_filter_replanning_reaches_the_aim_window(setup):
    """Default truth/onboard mismatch, dispersed insertion, execution errors on maneuvers
    1-3 (absorbed by the re-planning), filter navigation: the aim-point miss stays well
    inside the spec's error-shooting figures (+/- 6.4 km along-track, +/- 9 min): below
    1.5 km and 60 s in every run. (Execution errors of maneuver 4 itself, a ~24 m/s mostly
    radial burn, would add ~13 km rms along-track: 0.5 deg pointing -> 0.2 m/s
    tangential, drifting 3 dv t over three revolutions; that is a Monte Carlo result,
    not a re-planning property.)"""
    from lunarmc.mc.samplers import sample_inputs

    _, ctx, srcs = setup
    rows = sample_inputs(srcs, [0, 1, 2, 3], 99, "rendezvous/replan-test").to_dict("records")
    for row in rows:
        row.update(_no_exec(srcs, ("m4",)))
        res = M.simulate_run(ctx, row, seed_sequence_from_seed(int(row["seed"])), srcs, navigation="filter")
        assert res["status"] == "ok", res["reason"]
        m = res["metrics"]
        assert abs(m["aim_along_m"]) < 1.5e3 and abs(m["aim_time_s"]) < 60.0, m
        assert m["aim_ok"] and m["window_ok"]
        assert 0 < m["od_pos_err_m_before_m2"] < m["od_pos_3sigma_m_before_m2"]


def test_absurd_execution_error_is_a_failed_run(setup):
    """Maneuver 1 executed 20 times too large (~730 m/s: escape) or reversed (-36 m/s:
    perilune below the surface): the run ends as a row with a failure reason (crash,
    numerical failure or missed constraint), not an exception."""
    _, ctx, srcs = setup
    for nav, scale in (("perfect", 19.0), ("filter", 19.0), ("perfect", -2.0)):
        res = M.simulate_run(ctx, {"maneuver_magnitude_scale.m1": scale}, seed_sequence_from_seed(7), srcs,
                             navigation=nav)
        assert res["status"] == "failed"
        assert res["reason"].split(":")[0] in FAILURE_REASONS, res["reason"]
        assert isinstance(res["events"], list) and res["events"][0]["event"] == "maneuver_1"


def test_same_run_same_metrics(setup):
    """Same run id and seed: identical metrics, with the filter's tracking noise (own
    stream) and through the runner whatever the other runs of the chunk."""
    cfg, ctx, srcs = setup
    from lunarmc.mc.samplers import sample_inputs

    row = sample_inputs(srcs, [5], 4242, "rendezvous/det").to_dict("records")[0]
    a = M.simulate_run(ctx, row, seed_sequence_from_seed(int(row["seed"])), srcs, navigation="filter")
    b = M.simulate_run(ctx, row, seed_sequence_from_seed(int(row["seed"])), srcs, navigation="filter")
    assert a["status"] == b["status"] == "ok"
    assert a["metrics"] == b["metrics"]
    c = dict(cfg)
    c["montecarlo"] = dict(cfg["montecarlo"])
    c["montecarlo"]["scenarios"] = [{"name": "det", "mission": "rendezvous", "runs": 3, "navigation": "perfect",
                                     "chunks": 1, "sampler": "random", "overrides": [], "saltelli_n_base": 64,
                                     "oat_k_sigma": 3.0, "series_runs": 20}]
    sc = runner.get_scenario(c, "det")
    t1, _, _ = runner.run_runs(c, sc, [2], progress=False)
    t2, _, _ = runner.run_runs(c, sc, [0, 2], progress=False)
    r1 = t1.iloc[0]
    r2 = t2[t2.run_id == 2].iloc[0]
    for col in M.METRICS:
        v1, v2 = r1[col], r2[col]
        assert (v1 == v2) or (isinstance(v1, float) and math.isnan(v1) and math.isnan(v2)), col
    assert r1["status"] == "ok"


def test_aim_time_window_from_the_tracking_pass(setup):
    """rendezvous.md: the aim time must fall in [T + 64, T + 83] min of its tracking pass. The
    window of `aim_ok` comes from the nominal aim's pass (station geometry): 19 min wide, its
    ends 64 and 83 min after that pass's AOS, the nominal aim inside it; checked against
    direct visibility 5 s either side of the AOS (the pass search of windows.aim_pass bisects
    to well below a second)."""
    from lunarmc.rendezvous import windows as win

    _cfg, ctx, _srcs = setup
    lo, hi = ctx.aim_time_window_s
    ap = ctx.aim_pass
    assert ap["visible"] and hi - lo == pytest.approx(19 * 60.0, abs=1e-6)
    assert lo < 0.0 < hi  # the nominal aim time is in its window
    fl = ctx.nominal.solution.flight
    assert (fl.t_f + lo - ap["t_aos"]) / 60.0 == pytest.approx(64.0, abs=1e-9)
    st = ctx.windows["stations"]
    for dt, expect in ((5.0, True), (-5.0, False)):
        x, _ = ctx.plan_backend.coast(fl.t_f, fl.x_f, ap["t_aos"] + dt)
        v, _ = win.visible(np.array([ap["t_aos"] + dt]), x[None, :3], st, ctx.table,
                           float(ctx.windows["elevation_mask_deg"]), ctx.r_moon_m)
        assert bool(v[0]) == expect


def test_gravity_anomaly_in_the_rendezvous_truth(setup):
    """The rendezvous truth carries the per-run anomaly (mascons on in the default truth).

    (a) Zero mascon draws and the coefficient source off: the run's truth arrays are the nominal
    truth's own (bit-identical runs); a 20 % Imbrium draw, or the coefficient source on, gives
    other arrays with the anomaly term and moves the aim point.
    (b) Size along the nominal phasing orbit (insertion to the aim, every 900 s over ~2 days, 15-230 km):
    the mascon anomaly's RMS over 600 sampler draws through the run path against the independent
    linearised estimate (:func:`anomaly_reference.linearised_mean_square`) within 6 % (several
    basins contribute; standard error ~1.5 %); the coefficient anomaly from the analytic degree
    variance at each radius. Measured (README): mascons 8.2 mGal RMS (linearised 8.1; 70 mGal at
    the closest basin pass), coefficients 5.9 mGal; held within a factor 2."""
    import dataclasses

    from anomaly_reference import linearised_mean_square, monte_carlo_mean_square
    from lunarmc.core import forces as cf

    cfg, ctx, srcs = setup
    an = ctx.anomaly
    assert an is not None and an.mascons is not None and an.coefficients.active
    off = [dataclasses.replace(s, enabled=False) if s.kind == "field" else s for s in srcs]
    zero = dict(MISMATCHES_OFF)
    fa_nom = M._truth_model(ctx, srcs, zero)[0]
    assert M.run_truth(ctx, off, zero, seed_sequence_from_seed(3))[0] is fa_nom
    imb = {**zero, **{f"mascon_mass_scale.{b}": (0.2 if b == "imbrium" else 0.0) for b in an.mascons.names}}
    fa_imb = M.run_truth(ctx, off, imb, seed_sequence_from_seed(3))[0]
    assert fa_imb is not fa_nom and fa_imb.flags[cf.F_MASCONS] == 1 and fa_imb.flags[cf.F_ANOM_NMAX] == 8
    fa_cu = M.run_truth(ctx, srcs, zero, seed_sequence_from_seed(3))[0]
    assert fa_cu.flags[cf.F_MASCONS] == 0 and fa_cu.flags[cf.F_ANOM_NMAX] == 30
    r0 = M.simulate_run(ctx, zero, seed_sequence_from_seed(1), off, navigation="perfect")
    r1 = M.simulate_run(ctx, imb, seed_sequence_from_seed(1), off, navigation="perfect")
    assert r0["status"] == r1["status"] == "ok"
    assert abs(r1["metrics"]["aim_along_m"] - r0["metrics"]["aim_along_m"]) > 1.0
    # (b) along the nominal orbit
    s = r0["series"]
    t = s["t_s"].to_numpy()[::3] + ctx.t0
    r = s[["x_mci_m", "y_mci_m", "z_mci_m"]].to_numpy()[::3]
    pa = np.array([np.array(cf.rotation_mci_to_pa(ti, ctx.fa_onboard)).reshape(3, 3) @ ri for ti, ri in zip(t, r)])
    mm = an.mascons
    ms_lin = linearised_mean_square(pa, mm.fit.mascons.r_pa_m, mm.fit.mascons.gm_m3ps2, mm.enu, mm.fit.base_degree)
    ms_mc = monte_carlo_mean_square(an, fa_nom, pa, srcs, 600, "rendezvous/anomaly-test")
    rms_lin, rms_mc = math.sqrt(ms_lin.mean()), math.sqrt(ms_mc.mean())
    from lunarmc.models import load_gravity

    f, _ = load_gravity(cfg, "truth")
    rn = np.linalg.norm(pa, axis=1)
    rms_coef = math.sqrt(np.mean([an.coefficients.accel_rms_mps2(f.gm_m3ps2, f.r_ref_m, x) ** 2 for x in rn]))
    h = rn - 1737.4e3
    print(f"phasing orbit ({h.min() / 1e3:.0f}-{h.max() / 1e3:.0f} km, {pa.shape[0]} epochs): mascon anomaly RMS "
          f"{rms_mc * 1e5:.2f} mGal (linearised {rms_lin * 1e5:.2f}, largest epoch {math.sqrt(ms_lin.max()) * 1e5:.1f}); "
          f"coefficient anomaly RMS {rms_coef * 1e5:.2f} mGal")
    assert rms_mc == pytest.approx(rms_lin, rel=0.06)
    assert 0.5 < rms_mc / 8.2e-5 < 2.0 and 0.5 < rms_coef / 5.9e-5 < 2.0

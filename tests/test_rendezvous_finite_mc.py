"""Finite burns in the rendezvous Monte Carlo truth (``rendezvous.finite.monte_carlo``,
lunarmc.rendezvous.montecarlo ``_Run.finite_burn``, lunarmc.rendezvous.finite.thrust_arc_sampled).

References: (a) switch off: an independent replay of the impulsive truth (plain DOP853 coasts
between the run's segment epochs, instantaneous delta-v, Tsiolkovsky mass), exact; (b) the
thrust arcs against scipy ``solve_ivp`` (DOP853, rtol 1e-11) of the same equations on the same
force model; (c) the rocket equation on the burn's masses; (d) the nominal run's aim miss
against maneuver 4 flown finite vs impulsive in the planning model from the run's own pre-burn
state (finite.py's ``thrust_arc`` with the ProjectBackend coasts: the machinery of the plan's
finite-burn loss); the burn's delta-v centroid against quadrature."""

import copy
import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from lunarmc.config import load_config
from lunarmc.core import integrators as ci
from lunarmc.forces import accel_mci
from lunarmc.mc.samplers import sample_inputs
from lunarmc.mc.seeding import seed_sequence_from_seed
from lunarmc.rendezvous import montecarlo as M
from lunarmc.rendezvous.live import RecordingObserver

MISMATCHES_OFF = {m: False for m in ("gravity_field_truncation", "third_body_earth", "third_body_sun",
                                     "third_body_jupiter", "srp", "relativity", "solid_tide", "exosphere_drag")}
XYZ = ["x_mci_m", "y_mci_m", "z_mci_m"]
VXYZ = ["vx_mci_mps", "vy_mci_mps", "vz_mci_mps"]


class _Sc:
    navigation = "filter"


@pytest.fixture(scope="module")
def setup():
    cfg = load_config("config/default.yaml")
    assert cfg["rendezvous"]["finite"]["monte_carlo"] is True  # schema default
    off = copy.deepcopy(cfg)
    off["rendezvous"]["finite"]["monte_carlo"] = False
    srcs = M.sources(cfg)
    # nominal runs: the gravity-coefficient uncertainty (a ``field`` source) off too
    srcs_nominal = [dataclasses.replace(s, enabled=False) if s.kind == "field" else s for s in srcs]
    return {"cfg": cfg, "on": M.prepare(cfg, _Sc()), "off": M.prepare(off, _Sc()), "srcs": srcs,
            "srcs_nominal": srcs_nominal,
            "rows": sample_inputs(srcs, [0, 1], 77, "rendezvous/finite-mc").to_dict("records")}


@pytest.fixture(scope="module")
def nominal(setup):
    """The nominal run (all errors off, truth = onboard model, perfect navigation), finite burns."""
    return M.simulate_run(setup["on"], dict(MISMATCHES_OFF), seed_sequence_from_seed(1), setup["srcs_nominal"],
                          navigation="perfect", keep_details=True)


def _burn_events(res):
    return [e for e in res["events"] if e["event"].startswith("maneuver_")]


# ---------------------------------------------------------------------------------------------
# (a) switch off: the impulsive truth, exactly
# ---------------------------------------------------------------------------------------------
def test_switch_off_is_the_impulsive_truth(setup, monkeypatch):
    """``monte_carlo: false``: the finite-burn path is never entered, the events carry no burn
    timeline, and the truth is the impulsive one bit for bit: replaying the run's coast arcs
    (DOP853 at the truth tolerances between the same segment epochs: insertion, data cutoffs,
    impulse times, aim time) with the executed delta-v added instantaneously and the mass
    reduced by exp(-|dv|/ve) gives the series' states exactly (default truth model with SRP
    and drag, so the mass matters). The comparison with the committed impulsive code was done
    once on nominal/perfect and dispersed/filter runs (bit-identical metrics, series, events);
    this replay keeps the property from regressing."""
    ctx, srcs = setup["off"], setup["srcs"]

    def boom(*a, **k):
        raise AssertionError("finite_burn called with rendezvous.finite.monte_carlo = false")

    monkeypatch.setattr(M._Run, "finite_burn", boom)
    row = dict(setup["rows"][0])
    res = M.simulate_run(ctx, row, seed_sequence_from_seed(int(row["seed"])), srcs, navigation="perfect",
                         keep_details=True)
    assert res["status"] == "ok", res["reason"]
    for e in _burn_events(res):
        assert set(e) == {"t_s", "event", "dv_mps", "dv_cmd_mps"}
    res_f = M.simulate_run(ctx, row, seed_sequence_from_seed(int(row["seed"])), srcs, navigation="filter")
    assert res_f["status"] == "ok" and not any("burn_s" in e for e in res_f["events"])
    # independent replay of the perfect-navigation run
    det = res["details"]
    fa = M.run_truth(ctx, srcs, row, seed_sequence_from_seed(int(row["seed"])))[0]  # with the run's anomaly
    from lunarmc.forces import make_work

    work = make_work(fa)
    prob = ctx.nominal.scenario.problem
    t_exec, dv = np.array(det["t_exec"]), np.array(det["dv_exec_mci"])
    cut = ctx.od.cutoff_before_maneuver_s
    stops = [(t_exec[0], 0)]
    for k in (1, 2, 3):
        stops += [(max(det["plans"][k - 1]["t_tdb_s"][k] - cut, t_exec[k - 1]), None), (t_exec[k], k)]
    stops.append((ctx.t_f, None))
    g, K = ctx.grid, ctx.series_every
    mass = float(ctx.vehicle["mass_kg"]) + float(row["ascender_mass"])
    ins = [row[c] for c in ("insertion_heights.apolune_m", "insertion_heights.perilune_m", "insertion_angles.u_rad",
                            "insertion_angles.i_rad", "insertion_angles.raan_rad")]
    t, x = ctx.t0, np.array(M.insertion_state(ctx.scenario, *ins))
    rec_t, rec_y = [], []
    for t_b, k in stops:
        i0, i1 = g.index_range(t, t_b)
        idx = np.arange(i0, i1)
        idx = idx[idx % K == 0]
        t_out = np.ascontiguousarray(g.t_tdb_s[idx])
        out = np.empty((idx.size, 7))
        if t_b > t:
            _, y, _, st = ci.dop853_propagate(t, np.ascontiguousarray(x), float(t_b), M.TRUTH_RTOL, M.TRUTH_ATOL,
                                              0.0, 10_000_000, mass, fa, work, t_out, out, 0.0)
            assert st >= 0
            t, x = float(t_b), np.array(y)
        rec_t.append(t_out)
        rec_y.append(out[:, 1:7])
        if k is not None:
            x[3:] += dv[k]
            mass *= math.exp(-float(np.linalg.norm(dv[k])) / float(prob.ve_mps))
    s = res["series"]
    assert np.array_equal(np.concatenate(rec_t) - ctx.t0, s["t_s"].to_numpy())
    y = np.concatenate(rec_y)
    assert np.array_equal(y[:, :3], s[XYZ].to_numpy()) and np.array_equal(y[:, 3:], s[VXYZ].to_numpy())


# ---------------------------------------------------------------------------------------------
# (b) thrust arcs against scipy
# ---------------------------------------------------------------------------------------------
def _scipy_arc(fa, t0, x0, m0, d, model, t_main, t_trim, t_eval=()):
    """The burn by solve_ivp DOP853 (rtol 1e-11, atol 1e-9 m / 1e-12 m/s / 1e-12 kg), one call
    per phase (the thrust step is an integration boundary), time counted from the burn start."""
    ve = model.ve_mps
    y = np.concatenate([x0, [m0]])
    t_eval = np.asarray(t_eval, float) - t0
    samples = {}
    tau0 = 0.0
    for dur, thrust in ((t_main, model.main_thrust_n), (t_trim, model.trim_thrust_n)):
        if dur <= 0.0:
            continue
        tv = thrust * np.asarray(d)

        def f(tau, yy, tv=tv, thrust=thrust):
            a = accel_mci(t0 + tau, yy[:3], yy[3:6], fa, mass_kg=yy[6]) + tv / yy[6]
            return np.concatenate([yy[3:6], a, [-thrust / ve]])

        ev = [te for te in t_eval if tau0 < te < tau0 + dur]
        sol = solve_ivp(f, (tau0, tau0 + dur), y, method="DOP853", rtol=1e-11,
                        atol=np.array([1e-9] * 3 + [1e-12] * 3 + [1e-12]), t_eval=ev + [tau0 + dur])
        assert sol.success
        for j, te in enumerate(ev):
            samples[te] = sol.y[:, j]
        y = sol.y[:, -1]
        for te in t_eval:
            if te == tau0 + dur:
                samples[te] = y
        tau0 += dur
    return y, samples


def test_finite_burn_against_solve_ivp(setup, nominal):
    """End states of all four burns of the nominal run, and the series sample inside burn 1,
    against solve_ivp of ``dr/dt = v, dv/dt = accel_mci + T/m, dm/dt = -|T|/ve`` on the run's
    truth force model. Tolerance 1e-4 m / 1e-7 m/s: the reference's own error control (rtol
    1e-11 on |r| ~ 1.8e6 m and |v| ~ 1.6e3 m/s per step, a few steps per burn); RK4 at 1 s
    steps is far below it (truncation ~ r (n h)^4 n T ~ 1e-7 m at n = 1e-3 rad/s over 70 s;
    halving the step changes the end state by < 3e-9 m). Measured: < 1e-9 m, < 1e-12 m/s.
    The truth coasts (0.1 m over 10 h) are far looser. The mass is linear in each phase:
    1e-9 kg (rounding)."""
    ctx, srcs = setup["on"], setup["srcs"]
    model = ctx.scenario.finite
    fa = M._truth_model(ctx, srcs, MISMATCHES_OFF)[0]
    s = nominal["series"]
    t_series = s["t_s"].to_numpy() + ctx.t0
    n_inside = 0
    for b in nominal["details"]["burns"]:
        inside = t_series[(t_series > b["t_start"]) & (t_series <= b["t_end"])]
        y, smp = _scipy_arc(fa, b["t_start"], b["x_start"], b["mass_start_kg"], b["dir_mci"], model, b["main_s"],
                            b["trim_s"], inside)
        assert np.max(np.abs(y[:3] - b["x_end"][:3])) < 1e-4
        assert np.max(np.abs(y[3:6] - b["x_end"][3:])) < 1e-7
        assert abs(y[6] - b["mass_end_kg"]) < 1e-9
        for te, ys in smp.items():
            i = int(np.argmin(np.abs(t_series - (b["t_start"] + te))))
            assert np.max(np.abs(ys[:3] - s[XYZ].to_numpy()[i])) < 1e-4
            assert np.max(np.abs(ys[3:6] - s[VXYZ].to_numpy()[i])) < 1e-7
            n_inside += 1
    assert n_inside >= 1  # the series epoch inside burn 1 (~58 s after its start) was recorded from the arc


def test_burn_with_a_sample_before_the_impulse_time(setup):
    """A burn flown directly on a run's truth (``_Run.finite_burn``, perfect navigation) with a
    series epoch between the burn start and the impulse time: the epoch is recorded from the
    thrust arc (solve_ivp, tolerances as above), told to the observer before the impulse
    callback, the burn's delta-v centroid is t_k, and the coast continues from the burn end."""
    ctx, srcs = setup["on"], setup["srcs"]
    model = ctx.scenario.finite
    fa, q, _ = M._truth_model(ctx, srcs, MISMATCHES_OFF)
    x0 = ctx.scenario.problem.x0_mci
    run = M._Run(ctx, fa, q, 750.0, x0, None, None)
    obs = RecordingObserver()
    run.obs = obs
    t_epoch = ctx.t0 + 3000.0  # a series epoch (300 s spacing from the insertion)
    t_k = t_epoch + 15.0
    run.segment(t_epoch - 600.0)
    dv = 30.0 * run.x[3:] / np.linalg.norm(run.x[3:])
    b = run.finite_burn(t_k, dv, model, lambda x_pre: obs.calls.append(("impulse", (run.t,))))
    assert b["t_start"] < t_epoch < t_k
    assert t_k - b["t_start"] == pytest.approx(model.impulse_centroid(30.0, 750.0), abs=1e-6)
    assert b["t_end"] - b["t_start"] == pytest.approx(model.duration(30.0, 750.0), abs=1e-6)
    names = [m for m, _ in obs.calls]
    assert names[-2:] == ["segment", "impulse"] and "impulse" not in names[:-1]
    seg = obs.of("segment")[-1]
    assert np.array_equal(seg[0], [t_epoch - ctx.t0])
    _, smp = _scipy_arc(fa, b["t_start"], b["x_start"], 750.0, b["dir_mci"], model, b["main_s"], b["trim_s"],
                        [t_epoch])
    (ys,) = smp.values()
    assert np.max(np.abs(ys[:3] - seg[1][0])) < 1e-4 and np.max(np.abs(ys[3:6] - seg[2][0])) < 1e-7
    assert run.t == b["t_end"] and run.mass == b["mass_end_kg"] and run.arc == 1
    run.segment(t_epoch + 300.0)  # the next coast starts at the burn end and samples the next epoch
    assert np.array_equal(obs.of("segment")[-1][0], [3300.0])


# ---------------------------------------------------------------------------------------------
# (c) rocket equation
# ---------------------------------------------------------------------------------------------
def test_delivered_ideal_delta_v_is_the_executed_magnitude(setup):
    """Dispersed runs (execution scale, bias and pointing errors; filter navigation): every burn
    delivers ve ln(m0/m1) = |dv executed| to 1e-9 relative (RK4 integrates the constant mass
    flow exactly; measured ~1e-12), has its delta-v centroid on the impulse time (1e-6 s: the epochs are
    TDB seconds ~7e8, spaced 1.2e-7 s), thrusts along the executed (not the commanded)
    delta-v, and the next burn starts from the previous burn's end mass (the true mass is
    carried)."""
    ctx, srcs = setup["on"], setup["srcs"]
    ve = ctx.scenario.finite.ve_mps
    for row in setup["rows"]:
        res = M.simulate_run(ctx, row, seed_sequence_from_seed(int(row["seed"])), srcs, navigation="filter",
                             keep_details=True)
        assert res["status"] == "ok", res["reason"]
        ev = _burn_events(res)
        assert len(ev) == 4
        for j, e in enumerate(ev):
            dv = np.array(res["details"]["dv_exec_mci"][j])
            assert np.allclose(res["details"]["burns"][j]["dir_mci"], dv / np.linalg.norm(dv), rtol=0, atol=1e-15)
            assert abs(e["dv_mps"] - e["dv_cmd_mps"]) > 1e-6  # execution errors are on
            ideal = ve * math.log(e["mass_start_kg"] / e["mass_end_kg"])
            assert abs(ideal - e["dv_mps"]) <= 1e-9 * e["dv_mps"]
            c = ctx.scenario.finite.impulse_centroid(e["dv_mps"], e["mass_start_kg"])
            assert e["t_s"] - e["t_start_s"] == pytest.approx(c, abs=1e-6)
            assert e["t_end_s"] - e["t_start_s"] == pytest.approx(e["burn_s"], abs=1e-6)
            if j:
                assert e["mass_start_kg"] == ev[j - 1]["mass_end_kg"]
        assert ev[0]["mass_start_kg"] == float(ctx.vehicle["mass_kg"]) + float(row["ascender_mass"])


# ---------------------------------------------------------------------------------------------
# (d) the nominal run misses the aim by the finite-burn effect of maneuver 4
# ---------------------------------------------------------------------------------------------
def test_nominal_aim_miss_is_the_finite_burn_effect_of_maneuver_4(setup, nominal):
    """All errors off, perfect navigation: maneuvers 2-4 are re-planned (impulsively) from the
    true state, so the finite-burn errors of maneuvers 1-3 are absorbed and the radial and
    along-track miss (the targets of the maneuver-4 re-plan) is maneuver 4 flown finite
    (delta-v centroid on the impulse time) instead of impulsive. Reference: that difference in
    the planning model (truth = onboard model here) from the run's pre-burn state, coasts by
    the ProjectBackend and the burn by finite.py's ``thrust_arc`` (the plan's finite-burn
    machinery). Tolerance 3 m: the re-plan's target tolerance (1 m per target) plus the
    propagator differences of the truth and planning coasts (rtol 1e-11 vs 1e-10 over three
    revolutions, < 1 m). Placing the centroid (not the middle of the burn, the spec's
    timeline convention) on the impulse time removes the first-order effect: the miss must be
    at least 30 times smaller than the same burn centred in time (measured ~22 m vs 6.7 km)."""
    from lunarmc.rendezvous.finite import thrust_arc
    from lunarmc.rendezvous.trajectory import rtn_rows

    ctx = setup["on"]
    res = nominal
    assert res["status"] == "ok", res["reason"]
    m = res["metrics"]
    nom = ctx.nominal
    prob = nom.scenario.problem
    model = nom.scenario.finite
    be = ctx.plan_backend
    b = res["details"]["burns"][3]
    t_k = ctx.t0 + _burn_events(res)[3]["t_s"]
    dv = np.array(res["details"]["dv_exec_mci"][3])
    mag = float(np.linalg.norm(dv))
    m0 = b["mass_start_kg"]
    xi = b["x_pre"].copy()
    xi[3:] += dv
    xf_imp, _ = be.coast(t_k, xi, prob.t_f_tdb_s, m0 * math.exp(-mag / model.ve_mps))

    def finite_miss(t_s):
        x_s, _ = be.coast(t_k, b["x_pre"], t_s, m0)
        t_e, x_e, m_e = thrust_arc(be, t_s, x_s, m0, dv / mag, model, mag)
        xf_fin, _ = be.coast(t_e, x_e, prob.t_f_tdb_s, m_e)
        return rtn_rows(prob.x_aim_mci) @ (xf_fin[:3] - xf_imp[:3])

    pred = finite_miss(t_k - model.impulse_centroid(mag, m0))
    centred = finite_miss(t_k - 0.5 * model.duration(mag, m0))
    print(f"nominal finite-burn aim miss: radial {m['aim_radial_m']:.2f} m, along {m['aim_along_m']:.2f} m, "
          f"cross {m['aim_cross_m']:.2f} m, time {m['aim_time_s']:.3f} s; maneuver-4 prediction "
          f"radial {pred[0]:.2f} m, along {pred[1]:.2f} m; burn centred in time: along {centred[1]:.1f} m")
    assert abs(m["aim_radial_m"] - pred[0]) < 3.0 and abs(m["aim_along_m"] - pred[1]) < 3.0
    assert 30.0 * np.hypot(*pred[:2]) < np.hypot(*centred[:2])


def test_impulse_centroid_against_quadrature():
    """The closed-form delta-v centroid of the two-phase burn against a trapezoid quadrature of
    t a(t) over 4e5 points (a = F / m(t), mass linear per phase); the integrand jumps at the
    phase switch, so the quadrature is good to ~T / 4e5 ~ 1e-4 s: tolerance 1e-3 s."""
    from lunarmc.rendezvous.finite import FiniteBurnModel

    m = FiniteBurnModel()
    for dv, mass in ((36.1, 750.0), (16.0, 700.0), (0.83, 690.0), (0.2, 690.0)):
        tm, tt = m.phases(dv, mass)
        ts = np.linspace(0.0, tm + tt, 400_001)
        m1 = mass * math.exp(-(dv - min(dv, m.trim_dv_mps)) / m.ve_mps)
        F = np.where(ts < tm, m.main_thrust_n, m.trim_thrust_n)
        mt = np.where(ts < tm, mass - m.main_thrust_n / m.ve_mps * ts, m1 - m.trim_thrust_n / m.ve_mps * (ts - tm))
        a = F / mt
        ref = np.trapezoid(ts * a, ts) / np.trapezoid(a, ts)
        assert m.impulse_centroid(dv, mass) == pytest.approx(ref, abs=1e-3)
    assert m.impulse_centroid(0.0, 700.0) == 0.0


# ---------------------------------------------------------------------------------------------
# series / observer consistency
# ---------------------------------------------------------------------------------------------
def test_series_and_observer_with_finite_burns(setup):
    """Filter run with finite burns: the same series epochs as the impulsive run (in-burn
    epochs recorded from the thrust arcs), the observer's samples are the series, one
    navigation record per sample, one maneuver call per burn at its impulse time (after the
    samples before it), and the run is the same with and without the observer."""
    ctx_on, ctx_off, srcs = setup["on"], setup["off"], setup["srcs"]
    row = setup["rows"][1]
    ss = lambda: seed_sequence_from_seed(int(row["seed"]))  # noqa: E731
    obs = RecordingObserver()
    res = M.simulate_run(ctx_on, row, ss(), srcs, navigation="filter", observer=obs)
    ref = M.simulate_run(ctx_on, row, ss(), srcs, navigation="filter")
    imp = M.simulate_run(ctx_off, row, ss(), srcs, navigation="filter")
    assert res["status"] == ref["status"] == imp["status"] == "ok"
    assert res["metrics"] == ref["metrics"] and res["series"].equals(ref["series"])
    s = res["series"]
    assert np.array_equal(s["t_s"].to_numpy(), imp["series"]["t_s"].to_numpy())
    t, r, v = obs.samples()
    assert np.array_equal(t, s["t_s"].to_numpy()) and np.array_equal(r, s[XYZ].to_numpy())
    assert not s["err_r_m"].isna().any() and not s["nees"].isna().any()
    nav = [n for a in obs.of("segment") for n in a[3]]
    assert len(nav) == len(s)
    ev = _burn_events(res)
    man = obs.of("maneuver")
    assert [a[0] for a in man] == [0, 1, 2, 3] and [a[1] for a in man] == [e["t_s"] for e in ev]
    seen = []  # maneuver k comes after every sample before t_k and before every sample after it
    for name, a in obs.calls:
        if name == "segment":
            seen.append(("s", float(a[0][0]), float(a[0][-1])) if len(a[0]) else None)
        elif name == "maneuver":
            seen.append(("m", a[1], a[1]))
    seen = [x for x in seen if x is not None]
    for i, (kind, t_a, _) in enumerate(seen):
        if kind == "m":
            assert all(x[2] < t_a for x in seen[:i] if x[0] == "s")
            assert all(x[1] >= t_a for x in seen[i + 1:] if x[0] == "s")

"""Closed-loop six-phase descent: terminal conditions, fuel bookkeeping, bounds, robustness.

Configs: ``config/reference_problem.yaml`` (point mass, non-rotating: fast) and
``config/default.yaml`` (degree-50 field, third bodies, SRP, minor effects, DE421
rotation). Terminal tolerances are those of issue #3 (``lunarmc.descent.phases.Tolerances``):
main braking 3 km within 10 m at 57 m/s within 0.5 m/s; horizontal speed < 0.1 m/s at
2.4 km; hover at 100 m and 30 m < 0.1 m/s; at rest at 4 m < 0.05 m/s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lunarmc.core import descent as kd
from lunarmc.descent import simulate as sim
from lunarmc.descent.engine import EngineErrors
from lunarmc.descent.guidance import guidance_step, new_guidance_state
from lunarmc.errors import ConfigError, InputError

from conftest import load_cfg  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]








@pytest.fixture(scope="module")
def ref_nominal(ref_setup):
    return sim.simulate(ref_setup)


@pytest.fixture(scope="module")
def def_nominal(def_setup):
    return sim.simulate(def_setup)


def _assert_terminal(setup, res):
    """Every phase ended, met its condition (checked against the issue's tolerances)."""
    assert res.status == "ok", (res.status, res.fail_phase, sim.phases_summary(setup, res))
    ev = res.ev
    assert np.all(ev[:, kd.E_DONE] == 1.0)
    # main braking: 3 km within 10 m, 57 m/s within 0.5 m/s
    assert abs(ev[kd.PH_BRAKING, kd.E_H] - 3000.0) <= 10.0
    assert abs(ev[kd.PH_BRAKING, kd.E_SPEED] - 57.0) <= 0.5
    # fast adjustment: 2.4 km, horizontal speed < 0.1 m/s, thrust vertical within 1 deg
    assert abs(ev[kd.PH_ADJUST, kd.E_H] - 2400.0) <= 1e-3   # located by root finding (1e-6 m)
    assert ev[kd.PH_ADJUST, kd.E_VH] < 0.1
    assert ev[kd.PH_ADJUST, kd.E_TILT] < 1.0
    # hovers (velocity 0) at 100 m and 30 m, at rest at 4 m
    for ph, h, v in ((kd.PH_COARSE, 100.0, 0.1), (kd.PH_FINE, 30.0, 0.1), (kd.PH_SLOW, 4.0, 0.05)):
        assert ev[ph, kd.E_SPEED] < v, (ph, ev[ph, kd.E_SPEED])
        assert abs(ev[ph, kd.E_H] - h) < 0.5, (ph, ev[ph, kd.E_H])
        assert ev[ph, kd.E_C3] < 1.0          # horizontal miss of the hover point, m
    assert ev[kd.PH_FREEFALL, kd.E_H] == pytest.approx(0.0, abs=1e-5)


def test_terminal_conditions_reference(ref_setup, ref_nominal):
    _assert_terminal(ref_setup, ref_nominal)


def test_terminal_conditions_default(def_setup, def_nominal):
    _assert_terminal(def_setup, def_nominal)


def test_fuel_is_integral_of_mass_flow(ref_nominal, def_nominal):
    # The thrust and mass flow are held constant over each step, so dm/dt = -mdot is
    # integrated exactly by RK4: the mass drop must equal sum(mdot * dt) to round-off
    # (1e-9 relative allows ~700 steps of float64 accumulation).
    for res in (ref_nominal, def_nominal):
        r = res.rows
        dt = np.diff(r[:, kd.R_TEL])
        integral = float(np.sum(r[:-1, kd.R_MDOT] * dt))
        assert integral == pytest.approx(res.fuel_kg, rel=1e-9)
        # and mass flow = thrust / 2940 m/s in every powered step
        on = r[:-1, kd.R_THRUST] > 0
        assert np.allclose(r[:-1, kd.R_MDOT][on], r[:-1, kd.R_THRUST][on] / 2940.0, rtol=1e-12)
        # per-phase fuel adds up to the total
        assert float(np.sum(res.ev[:, kd.E_FUEL])) == pytest.approx(res.fuel_kg, rel=1e-12)


def test_touchdown_speed_is_a_4m_free_fall(ref_setup, ref_nominal):
    # Reference config: point mass, non-rotating, engine off below 4 m, so energy is
    # conserved exactly: v_td^2 = v_4^2 + 2 GM (1/r_td - 1/r_4). RK4 at 0.1 s over the
    # 2.2 s fall is accurate to ~1e-9 m/s; 1e-6 m/s is the tolerance.
    gm = ref_setup.gm_onboard_m3ps2
    e5 = ref_nominal.ev[kd.PH_SLOW]
    e6 = ref_nominal.ev[kd.PH_FREEFALL]
    r4 = np.linalg.norm(e5[kd.E_R:kd.E_R + 3])
    rt = np.linalg.norm(e6[kd.E_R:kd.E_R + 3])
    # touchdown on the surface the heights refer to (event located to 1e-6 m)
    assert rt - (r4 - e5[kd.E_H]) == pytest.approx(0.0, abs=1e-5)
    v_expected = math.sqrt(e5[kd.E_SPEED] ** 2 + 2.0 * gm * (1.0 / rt - 1.0 / r4))
    assert e6[kd.E_SPEED] == pytest.approx(v_expected, abs=1e-6)
    # about sqrt(2 g h) = 3.6 m/s: within the 4 m/s touchdown limit
    g = gm / rt ** 2
    assert e6[kd.E_SPEED] == pytest.approx(math.sqrt(2 * g * 4.0), abs=0.05)


def test_touchdown_default_rotating_moon(def_setup, def_nominal):
    # With the rotating Moon and the degree-50 field the fall is not exactly ballistic in
    # the surface frame (Coriolis ~2 w v ~ 2e-5 m/s^2, field anomalies ~1e-4 g): the
    # touchdown speed still equals sqrt(v4^2 + 2 g h) to 1e-3 m/s.
    e5 = def_nominal.ev[kd.PH_SLOW]
    e6 = def_nominal.ev[kd.PH_FREEFALL]
    r = np.linalg.norm(e6[kd.E_R:kd.E_R + 3])
    g = def_setup.gm_onboard_m3ps2 / r ** 2
    assert e6[kd.E_SPEED] == pytest.approx(math.sqrt(e5[kd.E_SPEED] ** 2 + 2 * g * 4.0), abs=1e-2)
    assert e6[kd.E_VH] < 0.05


def test_thrust_within_bounds_and_rate_limit(ref_setup, def_nominal, ref_nominal):
    for res in (ref_nominal, def_nominal):
        r = res.rows[:-1]
        ph = r[:, kd.R_PHASE]
        powered = ph < kd.PH_FREEFALL
        T = r[:, kd.R_THRUST]
        # no engine errors: true thrust = commanded = clipped to [1500, 7500] N
        assert np.all(T[powered] >= 1500.0 - 1e-9) and np.all(T[powered] <= 7500.0 + 1e-9)
        assert np.all(T[~powered] == 0.0)
        # direction rate limit 10 deg/s between successive steps
        u = r[:, kd.R_DIR:kd.R_DIR + 3]
        t = r[:, kd.R_T]
        k = np.nonzero(powered[1:] & powered[:-1])[0]
        ang = np.degrees(np.arccos(np.clip(np.sum(u[k] * u[k + 1], axis=1), -1, 1)))
        dt = t[k + 1] - t[k]
        # the direction of step k+1 was limited over step k+1's own length; bound with
        # the longer of the two neighbouring steps
        dt_next = np.diff(np.r_[t, res.info[kd.I_T_END]])[k + 1]
        assert np.all(ang <= 10.0 * np.maximum(dt, dt_next) + 1e-6)


def test_phase_boundaries_are_located_exactly(ref_nominal):
    # Height events end within 1e-6 m of the boundary (Illinois root finding on re-stepped
    # RK4 states); time events (hover arcs) end exactly at the planned time.
    ev = ref_nominal.ev
    assert ev[kd.PH_BRAKING, kd.E_H] == pytest.approx(3000.0, abs=1e-5)
    assert ev[kd.PH_ADJUST, kd.E_H] == pytest.approx(2400.0, abs=1e-5)
    assert ev[kd.PH_FREEFALL, kd.E_H] == pytest.approx(0.0, abs=1e-5)
    # consecutive phases share their boundary time
    assert np.all(ev[1:, kd.E_T0] == ev[:-1, kd.E_T1])


def _dispersed(setup, rng, k=3.0, engine=False):
    """Initial state at k sigma (random signs) of the montecarlo.md descent dispersions:
    RTN position 100/300/100 m, velocity 0.1/0.3/0.1 m/s, ignition time 0.1 s, mass 5 kg;
    with ``engine``: thrust scale and bias 0.3 %, exhaust velocity 0.3 %, misalignment
    0.1 deg per axis."""
    from lunarmc.frames import rtn_matrix

    x0 = setup.x0
    s = rng.choice([-1.0, 1.0], size=14) * k
    R = rtn_matrix(x0[:3], x0[3:6])
    r = x0[:3] + R.T @ (np.array([100.0, 300.0, 100.0]) * s[:3])
    v = x0[3:6] + R.T @ (np.array([0.1, 0.3, 0.1]) * s[3:6])
    dt = 0.1 * s[6]
    a = -setup.gm_onboard_m3ps2 * r / np.linalg.norm(r) ** 3
    x = np.r_[r + v * dt + 0.5 * a * dt * dt, v + a * dt, x0[6] + 5.0 * s[7]]
    ee = None
    if engine:
        ee = EngineErrors(scale=0.003 * s[8], bias_n=0.003 * 7500.0 * s[9],
                          exhaust_velocity_scale=0.003 * s[10],
                          misalignment_rad=tuple(np.radians(0.1) * s[11:14]))
    return x, setup.t0_tdb_s + dt, ee


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_robust_to_3sigma_initial_dispersions(ref_setup, seed):
    x, t0, _ = _dispersed(ref_setup, np.random.default_rng(seed))
    res = sim.simulate(ref_setup, x0=x, t0_tdb_s=t0)
    _assert_terminal(ref_setup, res)


@pytest.mark.parametrize("seed", [11, 12])
def test_robust_to_3sigma_initial_and_engine_errors(ref_setup, seed):
    x, t0, ee = _dispersed(ref_setup, np.random.default_rng(seed), engine=True)
    res = sim.simulate(ref_setup, x0=x, t0_tdb_s=t0, engine_errors=ee)
    _assert_terminal(ref_setup, res)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [21, 22])
def test_robust_default_config(def_setup, seed):
    x, t0, ee = _dispersed(def_setup, np.random.default_rng(seed), engine=seed % 2 == 0)
    res = sim.simulate(def_setup, x0=x, t0_tdb_s=t0, engine_errors=ee)
    _assert_terminal(def_setup, res)


def test_python_loop_reproduces_kernel(ref_setup, ref_nominal):
    # The building blocks a filter loop uses (guidance_step from an estimate array,
    # engine_apply, advance with event location, phase_end) reproduce run_descent: an
    # independent composition of the same kernels, equal to round-off.
    s = ref_setup
    gp, tp = s.gp, s.tp
    gs = new_guidance_state(s.start.braking_params, s.start.braking_tgo_s, s.x0, s.t0_tdb_s)
    y = s.x0.copy()
    t = s.t0_tdb_s
    tel = 0.0          # elapsed time kept separately, as the kernel does (float64 at 4e8 s)
    yn = np.empty(7)
    off = np.zeros(7)
    app = np.zeros(6)
    ev = np.zeros((kd.N_PHASES, kd.N_EV))
    phase = kd.PH_BRAKING
    kd.phase_begin(phase, t, y, gp, gs, s.cand_c, s.cand_f)
    m_phase = y[6]
    scratch = np.zeros(kd.N_SCRATCH)
    for _ in range(100000):
        est = y.copy()       # perfect navigation: the filter estimate would go here
        cmd, dt, kind, st = guidance_step(phase, t, est, gp, gs, scratch)
        assert st == kd.ST_OK
        mdot = kd.engine_apply(cmd, dt, gp, tp, gs, 0.0, app)
        dtt, hit = kd.advance(phase, kind, t, y, dt, app, mdot, off, s.truth.force_arrays,
                              s.work, gp, gs, yn)
        tel += dtt
        t = s.t0_tdb_s + tel
        y[:] = yn
        if hit:
            assert kd.phase_end(phase, t, y, m_phase, gp, gs, ev)
            if phase == kd.PH_FREEFALL:
                break
            phase += 1
            kd.phase_begin(phase, t, y, gp, gs, s.cand_c, s.cand_f)
            m_phase = y[6]
    assert phase == kd.PH_FREEFALL
    assert s.vehicle.mass_kg - y[6] == pytest.approx(ref_nominal.fuel_kg, rel=1e-12)
    assert t == pytest.approx(ref_nominal.info[kd.I_T_END], abs=1e-9)
    np.testing.assert_allclose(ev[:, kd.E_T1], ref_nominal.ev[:, kd.E_T1], rtol=0, atol=1e-9)


def test_navigation_error_enters_through_the_estimate(ref_setup, ref_nominal):
    # A constant 20 m radial navigation error: the guidance flies the *estimated* state,
    # so the true braking end height is off by ~20 m (the estimate crosses 3 km).
    x0 = ref_setup.x0
    up = x0[:3] / np.linalg.norm(x0[:3])
    nav = np.zeros((1, 7))
    nav[0, :3] = 20.0 * up       # estimate 20 m higher than the truth at ignition
    res = sim.simulate(ref_setup, nav_err=nav)
    e = res.ev[kd.PH_BRAKING]
    # the MCI offset stays 20 m but rotates against the local vertical by the braking's
    # ~13 deg of travel: radial part 20 cos(13 deg) = 19.5 m
    assert 3000.0 - e[kd.E_H] == pytest.approx(20.0 * math.cos(math.radians(13.07)), abs=0.5)


def test_fuel_exhausted_is_a_status_not_a_crash(ref_setup):
    # 1000 kg of propellant cannot cover ~1160 kg: the run stops with status
    # fuel_exhausted in the phase where it ran dry.
    g = ref_setup.gp.copy()
    g[kd.G_MDRY] = ref_setup.vehicle.mass_kg - 1000.0
    res = sim.simulate(ref_setup, gp=g, record=False)
    assert res.status == "fuel_exhausted"
    assert res.fail_phase == "main_braking"
    assert res.final_state[6] <= g[kd.G_MDRY] + 1e-9


def test_impossible_thrust_is_a_clear_error():
    """An impossible vehicle, phase table or orbit is rejected at validation
    (lunarmc.descent.checks, before any job), and again by build_setup for a config changed
    after it was validated."""
    import copy

    from lunarmc.config import apply_overrides

    good = load_cfg("reference_problem.yaml")
    for override, exc, match in (("descent.vehicle.thrust_max_n=3000.0", ConfigError, "thrust_max_n.*lunar weight"),
                                 ("descent.vehicle.thrust_min_n=2500.0", ConfigError, "thrust_min_n"),
                                 ("descent.vehicle.propellant_kg=2400.0", ConfigError, "propellant_kg"),
                                 ("descent.phases.coarse_hover_height_m=3000.0", ConfigError, "descent.phases")):
        with pytest.raises(exc, match=match):
            load_cfg("reference_problem.yaml", [override])
        cfg = apply_overrides(copy.deepcopy(good), [override])
        with pytest.raises(exc, match=match):
            sim.build_setup(cfg, terrain=None)
    # a periapsis 1 km above the sphere (3.6 km above the site) is not impossible on its face:
    # the braking from it cannot reach its end conditions, found before flying
    cfg = load_cfg("reference_problem.yaml", ["descent.orbit.periapsis_height_m=1000.0"])
    with pytest.raises(InputError, match="descent.orbit"):
        sim.build_setup(cfg, terrain=None)


def test_nav_err_shape_is_checked(ref_setup):
    with pytest.raises(InputError, match="nav_err"):
        sim.simulate(ref_setup, nav_err=np.zeros((3, 6)))


def _small_terrain(seed=7):
    from lunarmc.terrain import generate_coarse_dem, generate_fine_dem, select_sites

    c = generate_coarse_dem(seed, n_px=400, pixel_m=1.0).dem
    cs = select_sites(c, n_candidates=8, nadir_xy_m=(0.0, 0.0))
    best = cs.candidates[0]
    f = generate_fine_dem(c, (best.x_m, best.y_m), seed + 1, n_px=300, pixel_m=0.1).dem
    fs = select_sites(f, n_candidates=8, nadir_xy_m=(best.x_m, best.y_m))
    return sim.DescentTerrain(c, f, cs, fs, {"test": True})


def test_dem_not_covering_the_site_is_a_clear_error():
    import dataclasses

    from lunarmc.terrain import DemError, make_local_dem

    cfg = load_cfg("reference_problem.yaml")
    terr = _small_terrain()
    # the same 400 m image placed 5 km east of the site
    far = make_local_dem(terr.coarse.heights, terr.coarse.pixel_m, (5000.0, 0.0))
    with pytest.raises(DemError, match="not inside the DEM bounds"):
        sim.build_setup(cfg, terrain=dataclasses.replace(terr, coarse=far))
    # and a fine image that does not contain the chosen coarse site
    far_f = make_local_dem(terr.fine.heights, terr.fine.pixel_m, (300.0, 300.0))
    with pytest.raises(DemError, match="not inside the DEM bounds"):
        sim.build_setup(cfg, terrain=dataclasses.replace(terr, fine=far_f))


def test_lands_on_the_selected_sites(ref_setup):
    # With DEMs: the hover points are above the selected coarse / fine candidates and the
    # touchdown is on the fine site (within 0.1 m: the 4 m fall from rest drifts < 1 cm).
    cfg = load_cfg("reference_problem.yaml")
    terr = _small_terrain()
    setup = sim.build_setup(cfg, terrain=terr)
    res = sim.simulate(setup)
    _assert_terminal(setup, res)
    c = terr.coarse_selection.candidates[int(res.gs[kd.GS_COARSE_I])]
    f = terr.fine_selection.candidates[int(res.gs[kd.GS_FINE_I])]
    assert int(res.gs[kd.GS_COARSE_I]) == 0 and int(res.gs[kd.GS_FINE_I]) == 0
    x3, y3 = setup.site.pa_to_map(res.ev[kd.PH_COARSE, kd.E_R:kd.E_R + 3])
    assert math.hypot(x3 - c.x_m, y3 - c.y_m) < 0.1
    td = sim._touchdown(setup, res)
    assert math.hypot(td["x_m"] - f.x_m, td["y_m"] - f.y_m) < 0.1
    assert td["safe"] and td["slope_deg"] <= 8.0 and td["roughness_m"] <= 0.2


@pytest.mark.parametrize("divert_m", [20.0, 30.0, 45.0])
def test_large_fine_diversions_reach_the_hover_at_rest(ref_setup, divert_m):
    """A fine site 20-45 m from the coarse hover (perfect navigation): the lander diverts,
    arrives over it at rest (the fine-hover speed check, 0.1 m/s) and lands on it. The
    coast-arc divert once drifted past such targets and floated above them (the tilted
    minimum thrust holding it up, the vertical plan degenerate, the horizontal gains tiny),
    ending the phase at 0.5-1 m/s; reference: the site's own map point (landing within 0.5 m:
    the slow descent's position tolerance)."""
    import dataclasses

    s = ref_setup
    group = float(s.cand_c.shape[0] and 0 or -1)  # no coarse candidates: the fine rows of group -1
    xy = np.array([divert_m, 0.0])
    p = s.site.map_to_pa(xy[0], xy[1], 0.0)
    row = np.array([[p[0], p[1], p[2], xy[0], xy[1], 1.0, 0.0, group]])
    assert row.shape[1] == kd.N_CAND
    res = sim.simulate(dataclasses.replace(s, cand_f=row))
    assert res.status == "ok", (res.status, res.fail_phase)
    assert res.ev[kd.PH_FINE, kd.E_SPEED] <= 0.1
    r_pa = s.site.mci_to_pa(res.info[kd.I_T_END], res.final_state[:3])
    x, y = s.site.pa_to_map(r_pa)
    assert math.hypot(x - xy[0], y - xy[1]) < 0.5

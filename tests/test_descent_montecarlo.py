"""Monte Carlo adapter of the descent (``lunarmc.descent.montecarlo``).

Config: ``config/default.yaml`` (degree-50 truth field, third bodies, SRP, minor effects,
DE421 rotation) with small synthetic DEMs (400 px coarse, 300 px fine) so that the setup
builds in well under a second; the setup is registered in the adapter's cache once per
module and the cache is cleared afterwards (other test modules must not see these DEMs).
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lunarmc import tables
from lunarmc.config import load_config, validate_config
from lunarmc.descent import montecarlo as mc
from lunarmc.descent import simulate as sim
from lunarmc.mc import runner
from lunarmc.mc.dispersions import apply_mismatches
from lunarmc.mc.samplers import sample_inputs
from lunarmc.mc.seeding import seed_sequence_from_seed

from anomaly_reference import high_pass_point_mass, linearised_mean_square, monte_carlo_mean_square

ROOT = Path(__file__).resolve().parents[1]


def _small_terrain(seed=3):
    from lunarmc.terrain import generate_coarse_dem, generate_fine_dem, select_sites

    c = generate_coarse_dem(seed, n_px=400, pixel_m=1.0).dem
    cs = select_sites(c, n_candidates=8, nadir_xy_m=(0.0, 0.0))
    best = cs.candidates[0]
    f = generate_fine_dem(c, (best.x_m, best.y_m), seed + 1, n_px=300, pixel_m=0.1).dem
    fs = select_sites(f, n_candidates=8, nadir_xy_m=(best.x_m, best.y_m))
    return sim.DescentTerrain(c, f, cs, fs, {"test": "small synthetic DEMs"})


@pytest.fixture(scope="module")
def terrain():
    return _small_terrain()


@pytest.fixture(scope="module")
def base_cfg(terrain):
    cfg = load_config(ROOT / "config" / "default.yaml")
    yield cfg
    mc.clear_cache()


def _with_overrides(cfg, overrides: dict, scenarios=None) -> dict:
    c = copy.deepcopy(cfg)
    c["montecarlo"]["descent"]["error_source_overrides"] = overrides
    if scenarios is not None:
        c["montecarlo"]["scenarios"] = scenarios
    return validate_config(c)


def _ctx(cfg, terrain, navigation="perfect"):
    return mc.prepare_context(cfg, navigation, terrain=terrain)


def _items(cfg, run_ids, key="descent/test"):
    srcs = mc.sources(cfg)
    inp = sample_inputs(srcs, run_ids, int(cfg["study"]["seed"]), key)
    return [(int(r["run_id"]), r, seed_sequence_from_seed(int(r["seed"])), srcs) for r in inp.to_dict("records")]


def _disable(cfg, kinds=("bias", "process", "navigation", "field", "mismatch")):
    return {s.name: {"enabled": False} for s in mc.sources(cfg) if s.kind in kinds}


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        (isinstance(a[k], float) and isinstance(b[k], float) and math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k]
        for k in a)


# ------------------------------------------------------------------------ nominal equality
@pytest.mark.parametrize("which", ["dispersions_off", "all_off"])
def test_zero_dispersion_run_equals_nominal_summary(base_cfg, terrain, which):
    # dispersions_off: every bias/process source disabled, model mismatches at their
    # defaults (truth = the full config truth); all_off: mismatches off too (truth = onboard).
    kinds = ("bias", "process", "navigation", "field")
    if which == "all_off":
        kinds += ("mismatch",)
    cfg = _with_overrides(base_cfg, _disable(base_cfg, kinds))
    ctx = _ctx(cfg, terrain)
    (rid, row, rss, srcs), = _items(cfg, [0])
    assert all(row[c] == 0.0 for c in row if c not in ("run_id", "seed") and not isinstance(row[c], (bool, np.bool_)))
    res = mc.run_one(ctx, rid, row, rss, srcs)
    # reference: an independently built setup flown by descent.simulate and summarised by
    # the nominal-descent code (its own touchdown/terrain evaluation). Same kernel, same
    # inputs: agreement to round-off (1e-9 relative) is expected; any input difference
    # (state, time, models, aim) would show as metres / kilograms.
    ref_setup = sim.build_setup(apply_mismatches(cfg, mc.sources(cfg)), terrain=terrain)
    summ = sim.nominal_summary(ref_setup, sim.simulate(ref_setup))
    m = res["metrics"]
    assert res["status"] == summ["status"] == "ok"
    td = summ["touchdown"]
    pairs = [("fuel_kg", summ["fuel_kg"]), ("duration_s", summ["duration_s"]),
             ("fuel_margin_kg", summ["fuel_margin_kg"]),
             ("touchdown_vertical_speed_mps", td["vertical_speed_mps"]),
             ("touchdown_horizontal_speed_mps", td["horizontal_speed_mps"]),
             ("landing_east_m", td["x_m"]), ("landing_north_m", td["y_m"]),
             ("landing_error_m", td["distance_to_site_m"]), ("touchdown_slope_deg", td["slope_deg"]),
             ("touchdown_roughness_m", td["roughness_m"])]
    for name, ref in pairs:
        assert m[name] == pytest.approx(ref, rel=1e-9, abs=1e-9), name
    assert m["safe_landing"] is td["safe"] is True
    assert m["terminal_conditions_met"] is True
    # phase-end errors against the summary's phases
    ph = {p["name"]: p for p in summ["phases"]}
    assert m["braking_end_speed_error_mps"] == pytest.approx(ph["main_braking"]["speed_mps"] - 57.0, abs=1e-9)
    assert m["hover_position_error_m"] == pytest.approx(ph["fine_avoidance"]["checks"]["position_miss_m"], abs=1e-9)


# --------------------------------------------------------------------------- determinism
def test_same_seed_same_result_and_batch_equals_single(base_cfg, terrain):
    ctx = _ctx(base_cfg, terrain)
    items = _items(base_cfg, [0, 1, 2])
    singles = [mc.run_one(ctx, *it) for it in items]
    again = mc.run_one(ctx, *items[1])
    assert _same(again["metrics"], singles[1]["metrics"])
    pd.testing.assert_frame_equal(again["series"], singles[1]["series"])
    batch = mc.run_many(ctx, items[::-1])[::-1]          # other order, shared buffers
    for a, b in zip(batch, singles):
        assert _same(a["metrics"], b["metrics"]) and a["events"] == b["events"]
        pd.testing.assert_frame_equal(a["series"], b["series"])
    # different runs are different (the dispersions act)
    assert singles[0]["metrics"]["fuel_kg"] != singles[1]["metrics"]["fuel_kg"]
    # series layout and units, events
    s = singles[0]["series"]
    assert set(mc.SERIES_UNITS) <= set(s.columns) and s.attrs["units"]["thrust_n"] == "N"
    # one row per 1 s bin that holds a step (and each phase start): gaps <= 1 s plus one
    # step (the 1 s braking cycle); about one row per second of flight
    gaps = np.diff(s["t_s"].to_numpy())
    assert np.all(gaps > 0) and gaps.max() <= 2.0
    assert len(s) >= 0.95 * singles[0]["metrics"]["duration_s"]
    # thrust ENU vector has the thrust magnitude (rotation preserves length; 1e-9 relative)
    mag = np.linalg.norm(s[["thrust_east_n", "thrust_north_n", "thrust_up_n"]].to_numpy(), axis=1)
    assert np.allclose(mag, s["thrust_n"].to_numpy(), rtol=1e-9, atol=1e-9)
    names = [e["event"] for e in singles[0]["events"]]
    assert names.count("site_selected:coarse") == 1 and "phase_end:free_fall" in names


def test_chunking_does_not_change_the_runs_table(base_cfg, terrain, tmp_path):
    sc = {"name": "small", "mission": "descent", "runs": 6, "series_runs": 2}
    hashes = {}
    for n in (1, 3):
        cfg = _with_overrides(base_cfg, {}, [dict(sc, chunks=n)])
        mc.cached_setup(cfg, terrain=terrain)
        out = tmp_path / f"c{n}"
        for k in range(n):
            runner.run_chunk(cfg, "small", k, out / "chunks", series_root=out / "series", progress=False)
        runs = runner.gather(cfg, "small", out / "chunks", out)
        assert (runs.status == "ok").all() and len(runs) == 6
        hashes[n] = tables.content_hash(runs, sort_by="run_id")
        series = pd.read_parquet(out / "series")
        assert sorted(series["run_id"].unique()) == [0, 1]          # series_runs = 2
    assert hashes[1] == hashes[3]


def test_injected_zero_thrust_run_is_a_failed_row(base_cfg, terrain, tmp_path):
    cfg = _with_overrides(base_cfg, {}, [{"name": "inj", "mission": "descent", "runs": 3, "chunks": 1}])
    cfg["descent"][mc.INJECT_KEY] = 1          # until the schema has the key: set after validation
    mc.cached_setup(cfg, terrain=terrain)
    runner.run_chunk(cfg, "inj", 0, tmp_path / "chunks", progress=False)
    runs = runner.gather(cfg, "inj", tmp_path / "chunks", tmp_path).set_index("run_id")
    assert list(runs.status) == ["ok", "failed", "ok"]
    row = runs.loc[1]
    assert row.reason.startswith("constraint_missed: timeout in main_braking") and "injected zero thrust" in row.reason
    # no thrust, no mass flow: exactly zero propellant used; the run lasted the timeout
    assert row.fuel_kg == 0.0
    assert row.duration_s == pytest.approx(3000.0, abs=1.5)   # timeout checked after each 1 s cycle
    assert math.isnan(row.landing_east_m) and not bool(row.safe_landing)


# ------------------------------------------------------------------ dispersions and physics
def test_three_sigma_one_at_a_time_cases_are_ok_and_physical(base_cfg, terrain):
    cfg = _with_overrides(base_cfg, {}, [{"name": "oat", "mission": "descent", "sampler": "oat", "oat_k_sigma": 3.0}])
    mc.cached_setup(cfg, terrain=terrain)
    sc = runner.get_scenario(cfg, "oat")
    n = runner.total_runs(cfg, sc)
    table, _res, _u = runner.run_runs(cfg, sc, list(range(n)), progress=False)
    ok = table.status == "ok"
    assert ok.mean() >= 0.95, table.loc[~ok, ["case", "reason"]]
    assert table.loc[ok, "safe_landing"].astype(bool).mean() >= 0.95
    by = table.set_index("case")
    f0 = by.loc["nominal", "fuel_kg"]
    m0 = 2400.0
    # rocket equation at fixed delta-v: d fuel / d m0 = fuel / m0; the closed loop flies
    # nearly the same delta-v (the heavier lander's gravity losses differ slightly): 10 %
    dm = by.loc["initial_mass:+3sigma", "fuel_kg"] - by.loc["initial_mass:-3sigma", "fuel_kg"]
    assert dm / 30.0 == pytest.approx(f0 / m0, rel=0.10)
    # d fuel / d ln(ve) = -(m0 - fuel) ln(m0 / (m0 - fuel)) at fixed delta-v: 5 %
    dve = by.loc["exhaust_velocity_scale:+3sigma", "fuel_kg"] - by.loc["exhaust_velocity_scale:-3sigma", "fuel_kg"]
    assert dve / (2 * 3 * 0.003) == pytest.approx(-(m0 - f0) * math.log(m0 / (m0 - f0)), rel=0.05)
    # every mismatch case got its own truth model (nominal: all off, plus one per mismatch)
    ctx = mc.prepare(cfg, sc)
    assert len(ctx.entry.truth) >= 1 + sum(s.kind == "mismatch" for s in mc.sources(cfg))


def test_dem_height_error_raises_the_free_fall(base_cfg, terrain):
    # onboard DEM 0.5 m above the truth: engine cut-off 4.5 m above the true ground, so
    # v_td^2 - v_td0^2 = 2 g 0.5 m (energy; g = GM/r^2 at the site; the 4 m/s cut-off
    # speeds are < 0.05 m/s, third bodies and rotation change g by < 1e-4): 1 %.
    off = _disable(base_cfg, ("bias", "process", "navigation", "field"))
    cfg0 = _with_overrides(base_cfg, off)
    cfg1 = _with_overrides(base_cfg, {**off, "dem_height_error": {"enabled": True, "distribution": "fixed",
                                                                   "params": {"value": 0.5}}})
    r0 = mc.run_one(_ctx(cfg0, terrain), *_items(cfg0, [0])[0])
    it = _items(cfg1, [0])[0]
    assert it[1]["dem_height_error"] == 0.5
    ctx1 = _ctx(cfg1, terrain)
    r1 = mc.run_one(ctx1, *it)
    g = ctx1.setup.gm_onboard_m3ps2 / ctx1.setup.site.r_site_m ** 2
    v0, v1 = r0["metrics"]["touchdown_vertical_speed_mps"], r1["metrics"]["touchdown_vertical_speed_mps"]
    assert v1 ** 2 - v0 ** 2 == pytest.approx(2.0 * g * 0.5, rel=0.01)
    slow = [e for e in r1["events"] if e["event"] == "phase_end:slow_descent"][0]
    assert slow["height_m"] == pytest.approx(4.5, abs=0.2)          # slow-descent height tolerance


def test_dispersed_start_rtn_and_ignition_delay(base_cfg, terrain):
    from lunarmc.integrate import propagate

    ctx = _ctx(base_cfg, terrain)
    x_nom = ctx.setup.x0
    t, x = mc.dispersed_start(ctx, (10.0, -20.0, 30.0), (0.1, -0.2, 0.3), 0.0, 5.0)
    assert t == ctx.setup.t0_tdb_s
    r, v = x_nom[:3], x_nom[3:6]
    R = r / np.linalg.norm(r)
    N = np.cross(r, v) / np.linalg.norm(np.cross(r, v))
    T = np.cross(N, R)
    basis = np.vstack([R, T, N])
    assert np.allclose(basis @ basis.T, np.eye(3), atol=1e-15)
    # projections recover the inputs (1e-6 m: round-off of 1.7e6 m coordinates)
    assert np.allclose(basis @ (x[:3] - r), [10.0, -20.0, 30.0], atol=1e-6)
    assert np.allclose(basis @ (x[3:6] - v), [0.1, -0.2, 0.3], atol=1e-9)
    assert x[6] == x_nom[6] + 5.0
    # ignition 2.5 s late: the coasting orbit propagated by DOP853 (rtol 1e-12), a second
    # integrator; RK4 with 1 s steps over 2.5 s is good to ~1e-6 m here: 1e-4 m / 1e-7 m/s
    t2, x2 = mc.dispersed_start(ctx, dt_ignition_s=2.5)
    assert t2 == pytest.approx(ctx.setup.t0_tdb_s + 2.5, abs=1e-6)
    ref = propagate(ctx.setup.t0_tdb_s, r, v, 2.5, ctx.setup.truth.force_arrays, method="dop853", rtol=1e-12,
                    atol=1e-9, mass_kg=float(x_nom[6]))
    assert np.allclose(x2[:3], ref.r_mci_m[-1], atol=1e-4)
    assert np.allclose(x2[3:6], ref.v_mci_mps[-1], atol=1e-7)


def test_safe_landing_false_on_a_hazard(base_cfg, terrain):
    from lunarmc.terrain import evaluate_point

    off = _disable(base_cfg, ("bias", "process", "navigation", "field"))
    cfg = _with_overrides(base_cfg, off)
    it = _items(cfg, [0])[0]
    clean = mc.run_one(_ctx(cfg, terrain), *it)
    x, y = clean["metrics"]["landing_east_m"], clean["metrics"]["landing_north_m"]
    assert clean["metrics"]["safe_landing"]
    # the true fine DEM gets a 1 m boulder (radius 1 m) at the touchdown point, which the
    # site selection (done on the original DEM) did not see
    fine = terrain.fine
    xc, yc = fine.x_centres(), fine.y_centres()
    h = fine.heights.copy()
    h[np.hypot(xc[None, :] - x, yc[:, None] - y) < 1.0] += 1.0
    rock = sim.DescentTerrain(terrain.coarse, fine.with_heights(h), terrain.coarse_selection,
                              terrain.fine_selection, {"test": "boulder at the touchdown point"})
    cfg_rock = copy.deepcopy(cfg)
    cfg_rock["terrain"]["seed"] = 999_999            # another cache key for the boulder setup
    res = mc.run_one(_ctx(cfg_rock, rock), *it)
    m = res["metrics"]
    assert res["status"] == "ok" and m["terminal_conditions_met"]
    assert m["landing_east_m"] == pytest.approx(x, abs=1e-9)      # same flight
    assert not m["safe_landing"]
    # the adapter's footprint evaluation equals the terrain module's (same fit; 1e-12)
    ps = evaluate_point(rock.fine, x, y)
    assert not ps.safe and ps.roughness_m > 0.2
    assert m["touchdown_roughness_m"] == pytest.approx(ps.roughness_m, abs=1e-12)
    assert m["touchdown_slope_deg"] == pytest.approx(ps.slope_deg, abs=1e-12)


def test_mascon_dispersions(base_cfg, terrain):
    from lunarmc.core.forces import accel_mci

    off = _disable(base_cfg, ("bias", "process", "navigation", "field"))
    scale = {"enabled": True, "distribution": "fixed", "params": {"value": [0.2, 0, 0, 0, 0, 0]}}
    cfg = _with_overrides(base_cfg, {**off, "mascon_mass_scale": scale})
    cfg["forces"]["truth"]["mascons"] = True
    ctx = _ctx(cfg, terrain)
    mm = ctx.anomaly.mascons
    assert ctx.mascons_on and mm.names[0] == "imbrium"
    it = _items(cfg, [0])[0]
    spec = mc._run_spec(ctx, 0, it[1], it[3], it[2])
    # the run's extra truth acceleration is +20 % of the nominal Imbrium point mass above the
    # base degree (the other basins have zero draws and add nothing), against an independent
    # evaluation of that high-passed point mass; 1e-8 relative: the difference of two full
    # accelerations (1.6 m/s^2) carries ~1e-16 * 1.6 m/s^2 of rounding on a ~1e-5 m/s^2 term
    fa0 = ctx.setup.truth.force_arrays
    t = ctx.setup.t0_tdb_s + 500.0
    p_pa = ctx.setup.site.site_pa_m * 1.001
    p = ctx.setup.site.pa_to_mci(t, p_pa)
    a_m = np.array(accel_mci(t, *p, 0.0, 0.0, 0.0, 2400.0, spec.fa, spec.work))
    a_0 = np.array(accel_mci(t, *p, 0.0, 0.0, 0.0, 2400.0, fa0, ctx.setup.work))
    gm = mm.fit.mascons.gm_m3ps2[0]
    ref_pa = 0.2 * gm * high_pass_point_mass(p_pa, mm.fit.mascons.r_pa_m[0], mm.fit.base_degree)
    ref = ctx.setup.site.pa_to_mci(t, ref_pa)   # a rotation (both frames are Moon-centred)
    assert np.linalg.norm(a_m - a_0 - ref) < 1e-8 * np.linalg.norm(ref)
    # the high pass matters: the raw point mass (0.2 GM / d^2) differs by more than 10 %
    d = np.linalg.norm(mm.fit.mascons.r_pa_m[0] - p_pa)
    assert abs(np.linalg.norm(a_m - a_0) / (0.2 * gm / d ** 2) - 1.0) > 0.1
    res = mc.run_one(ctx, *it)
    assert res["status"] == "ok"
    # zero mascon dispersion: the plain truth field, bit-identical to mascons off
    cfg0 = _with_overrides(base_cfg, off)
    cfg0["forces"]["truth"]["mascons"] = False
    cfg0m = copy.deepcopy(cfg0)
    cfg0m["forces"]["truth"]["mascons"] = True
    ctx0m = _ctx(cfg0m, terrain)
    assert ctx0m.mascons_on
    spec0 = mc._run_spec(ctx0m, 0, *_items(cfg0m, [0])[0][1:2], _items(cfg0m, [0])[0][3], _items(cfg0m, [0])[0][2])
    assert spec0.fa is ctx0m.setup.truth.force_arrays         # the nominal arrays themselves
    a = mc.run_one(_ctx(cfg0, terrain), *_items(cfg0, [0])[0])
    b = mc.run_one(ctx0m, *_items(cfg0m, [0])[0])
    assert _same(a["metrics"], b["metrics"])
    assert res["metrics"]["fuel_kg"] != a["metrics"]["fuel_kg"]


def test_anomaly_size_along_the_nominal_descent(base_cfg, terrain):
    """The default study's per-run truth anomaly along the nominal descent (ignition to
    touchdown, 60 epochs of the flown trajectory), and what the spec's 20 % / 20 km mascon
    dispersion implies there.

    Mascons: the mean square over 800 draws of the sampler (the run path: run_terms ->
    with_anomaly -> anomaly_pa) against the independent linearised estimate
    ``sum_k GM_k^2 [0.2^2 |u_k|^2 + (20 km)^2 (1 + 0.2^2) sum_axes |du_k/dr_k|^2]`` of
    :func:`anomaly_reference.linearised_mean_square` (high-passed unit fields from the Legendre
    series, not lunarmc's kernels): RMS over the trajectory within 6 % (sampling: the nearest
    basin dominates, ~4 effective degrees of freedom, relative standard error ~1.3 % of the RMS
    at 800 draws; the neglected (sigma_d / distance)^2 terms < 0.3 %). Coefficients: the analytic
    degree-variance RMS at each point's radius (its agreement with draws through the kernel is
    in tests/test_gravity_uncertainty.py). Measured (README, Monte Carlo section): mascon
    anomaly RMS 76 mGal (linearised 75 mGal; 59 at ignition, 74 at touchdown), coefficient
    anomaly 30 mGal; the test holds them within a factor 2, so a change of the fit or of the
    dispersion that moves them is seen. For scale: the actual LP165P error along the same path
    (LP165P - GRAIL GL0660B, both to degree 50), far smaller over this well-tracked nearside site
    (measured 3.1 mGal, held within a factor 2)."""
    ctx = _ctx(base_cfg, terrain)
    an = ctx.anomaly
    mm = an.mascons
    assert mm is not None and an.coefficients is not None and an.coefficients.active
    res = sim.simulate(ctx.setup)
    rows = res.rows
    idx = np.linspace(0, rows.shape[0] - 1, 60).astype(int)
    t = rows[idx, 0]                       # core.descent R_T; R_X = 1..6: r, v (MCI)
    r_pa, _ = ctx.setup.site.mci_to_pa_state(t, rows[idx, 1:4], rows[idx, 4:7])
    ms_lin = linearised_mean_square(r_pa, mm.fit.mascons.r_pa_m, mm.fit.mascons.gm_m3ps2, mm.enu, mm.fit.base_degree)
    ms_mc = monte_carlo_mean_square(an, ctx.setup.truth.force_arrays, r_pa, ctx.sources, 800, "descent/anomaly-test")
    rms_lin, rms_mc = math.sqrt(ms_lin.mean()), math.sqrt(ms_mc.mean())
    f = ctx.setup.truth.gravity_field
    rn = np.linalg.norm(r_pa, axis=1)
    rms_coef = math.sqrt(np.mean([an.coefficients.accel_rms_mps2(f.gm_m3ps2, f.r_ref_m, r) ** 2 for r in rn]))
    h = rn - 1737.4e3
    print(f"descent ({h.min() / 1e3:.1f}-{h.max() / 1e3:.1f} km): mascon anomaly RMS {rms_mc * 1e5:.2f} mGal "
          f"(linearised {rms_lin * 1e5:.2f} mGal; at ignition {math.sqrt(ms_lin[0]) * 1e5:.2f}, at touchdown "
          f"{math.sqrt(ms_lin[-1]) * 1e5:.2f}); coefficient anomaly RMS {rms_coef * 1e5:.2f} mGal")
    assert rms_mc == pytest.approx(rms_lin, rel=0.06)
    assert 0.5 < rms_mc / 7.6e-4 < 2.0 and 0.5 < rms_coef / 3.0e-4 < 2.0
    gl_path = Path(os.environ.get("LUNARMC_DATA_DIR", ROOT.parent / "shared" / "data")) / "GL0660B_80x80_noheader.grv"
    if gl_path.is_file() and f.nmax >= 50:
        from lunarmc.gravity import read_gravity_field

        gl = read_gravity_field(gl_path, gm_m3ps2=4.90280030555540e12, r_ref_m=1738.0e3, nmax=50)
        d = f.truncated(50).accel(r_pa) - gl.accel(r_pa)
        rms_real = math.sqrt(np.mean(np.sum(d * d, axis=1)))
        print(f"  LP165P - GL0660B along the same path: RMS {rms_real * 1e5:.2f} mGal")
        assert 0.5 < rms_real / 3.1e-5 < 2.0          # measured 3.06 mGal (README)


# ---------------------------------------------------------------------------- navigation
def test_filter_runs_without_and_with_a_filter_module(base_cfg, terrain, monkeypatch):
    monkeypatch.setitem(sys.modules, "lunarmc.navigation.descent", None)   # import fails
    ctx = _ctx(base_cfg, terrain, "filter")
    it = _items(base_cfg, [4])[0]
    res = mc.run_one(ctx, *it)
    assert res["status"] == "failed" and res["reason"] == "navigation filter not available"

    calls = []

    def fake(setup, x0, t0_tdb_s, engine_errors, sensor_errors, rng, record, record_every, force_arrays):
        calls.append((sensor_errors, rng.standard_normal(3)))
        r = sim.simulate(setup, x0=x0, t0_tdb_s=t0_tdb_s, engine_errors=engine_errors, force_arrays=force_arrays)
        n = 5
        t = np.linspace(0.0, r.duration_s, n)
        nav = pd.DataFrame({"t_s": t, "err_east_m": np.full(n, 3.0), "err_north_m": np.full(n, 4.0),
                            "err_up_m": np.zeros(n), "sigma_east_m": np.full(n, 1.0),
                            "sigma_north_m": np.full(n, 2.0), "sigma_up_m": np.full(n, 2.0)})
        return r, nav

    monkeypatch.setitem(sys.modules, "lunarmc.navigation.descent", types.SimpleNamespace(simulate_filtered=fake))
    ctx = _ctx(base_cfg, terrain, "filter")
    res = mc.run_one(ctx, *it)
    res2 = mc.run_one(ctx, *it)
    assert res["status"] == "ok"
    sens, draw = calls[0]
    row = it[1]
    assert sens["alt_bias_m"] == row["altimeter_bias"] and sens["dem_height_error_m"] == row["dem_height_error"]
    assert np.array_equal(sens["accel_bias_mps2"], [row[f"accelerometer_bias.{a}_mps2"] for a in "xyz"])
    assert sens["accel_noise_sigma_mps2"] == pytest.approx(1e-4) and sens["vel_noise_sigma_mps"] == pytest.approx(0.05)
    assert np.array_equal(draw, calls[1][1])                 # the navigation stream is the run's
    assert res["metrics"]["nav_pos_err_m_touchdown"] == pytest.approx(5.0, abs=1e-12)
    assert res["metrics"]["nav_3sigma_m"] == pytest.approx(9.0, abs=1e-12)
    assert {"err_east_m", "sigma_up_m"} <= set(res["series"].columns)
    assert _same(res["metrics"], res2["metrics"])
    # the filter run flies the same truth as a perfect run with the same inputs, except for
    # the DEM offset, which the filter handles itself (hover heights are not shifted); the
    # fake filter (no gravity_table argument) flies the exact SH sum, so the perfect run does too
    import dataclasses

    pctx = _ctx(base_cfg, terrain)
    pctx.table_settings = dataclasses.replace(pctx.table_settings, enabled=False)
    perfect = mc.run_one(pctx, *it)
    assert res["metrics"]["braking_end_speed_error_mps"] == perfect["metrics"]["braking_end_speed_error_mps"]


def test_real_filter_module_if_present(base_cfg, terrain):
    fn, why = mc._filter_function()
    if fn is None:
        pytest.skip(why)
    ctx = _ctx(base_cfg, terrain, "filter")
    res = mc.run_one(ctx, *_items(base_cfg, [0])[0])
    assert res["status"] in ("ok", "failed")
    if res["status"] == "ok":
        assert math.isfinite(res["metrics"]["nav_pos_err_m_touchdown"])


# ----------------------------------------------------------------------------- benchmark
def test_bench_quick_writes_the_json_layout(tmp_path):
    """bench/montecarlo.py runs (without the baseline checkout, which compiles a second tree)
    and writes its layout; its gates pass (the table runs match the exact ones)."""
    out = tmp_path / "mc.json"
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "montecarlo.py"), "--quick", "--no-baseline",
                        "--descent-runs", "4", "--filter-runs", "2", "--rendezvous-runs", "1", "--json", str(out)],
                       capture_output=True, text=True, cwd=ROOT, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    data = json.loads(out.read_text())
    assert data["benchmark"] == "montecarlo" and data["quick"] is True and data["gates_ok"] is True
    for case, n in (("descent_perfect", 4), ("descent_filter", 2), ("rendezvous_replan", 1)):
        c = data["cases"][case]
        assert c["runs"] == n and c["ok"]["default"] == n, c["statuses"]
        assert c["ok_runs_per_second"]["default"] > 0 and c["target_ok_runs_per_second"] > 0
        assert "baseline" not in c["ok_runs_per_second"]
    assert data["cases"]["descent_perfect"]["gates"]["approximation"]["ok"]


def test_bench_gates_fail_on_a_changed_run():
    """The gates of bench/montecarlo.py reject a run table that differs from the baseline, a
    lost successful run and a table run outside its tolerance."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_mc", ROOT / "bench" / "montecarlo.py")
    bm = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bm)
    rows = [[0, "ok", "", {"fuel_kg": (1000.0).hex(), "landing_east_m": (1.0).hex()}],
            [1, "ok", "", {"fuel_kg": (1004.0).hex(), "landing_east_m": (1.5).hex()}]]
    base = bm._result(rows, 1.0)
    same = bm.gates("descent_perfect", {"baseline": base, "exact": bm._result(rows, 1.0), "default": base})
    assert all(g["ok"] for g in same.values())
    moved = [[0, "ok", "", {"fuel_kg": (1000.0).hex(), "landing_east_m": (1.0 + 1e-12).hex()}], rows[1]]
    g = bm.gates("descent_perfect", {"baseline": base, "exact": bm._result(moved, 1.0), "default": base})
    assert not g["identical"]["ok"]                      # one bit of one metric
    far = [[0, "ok", "", {"fuel_kg": (1000.0).hex(), "landing_east_m": (1.01).hex()}], rows[1]]
    g = bm.gates("descent_perfect", {"baseline": base, "exact": base, "default": bm._result(far, 1.0)})
    assert not g["approximation"]["ok"] and g["identical"]["ok"]
    lost = [rows[0], [1, "failed", "crash: x", {}]]
    g = bm.gates("descent_perfect", {"baseline": base, "exact": base, "default": bm._result(lost, 1.0)})
    assert not g["ok_count"]["ok"] and not g["approximation"]["ok"]

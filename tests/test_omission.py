"""Force-model ranking by omission (lunarmc.analysis.omission, lunarmc.descent.omission,
lunarmc.rendezvous.omission, lunarmc.core.replay).

References: the flown trajectory itself (a replay in the flight's own model), the analytic
tidal estimate 0.5 a_tidal t^2 on short arcs (third bodies, direct minus indirect term
evaluated here in numpy from DE421 positions, not by the kernels), determinism (a term the
onboard model already has gives two identical closed-loop runs) and the stability of the
open-loop order over two dispersed reference flights.

Configs: ``config/default.yaml``; the descent on small synthetic DEMs (400 px coarse, 300 px
fine: the setup builds in about a second, see test_descent_montecarlo.py); the rendezvous
with the truth field at degree 20 (the omission effects keep their order; a replay costs a
third of degree 50's).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from lunarmc.analysis import omission as om
from lunarmc.config import load_config

ROOT = Path(__file__).resolve().parents[1]
#: the real data files beside the project (as tests/test_gravity_io.py finds them)
DATA = Path(os.environ.get("LUNARMC_DATA_DIR", ROOT.parent / "shared" / "data"))


def _cfg(*overrides):
    """``config/default.yaml`` reading its gravity files from :data:`DATA`, with overrides, and its
    nominal truth (no per-run gravity anomaly: what ``lunarmc omission`` ranks,
    :func:`lunarmc.analysis.omission.nominal_truth`)."""
    return om.nominal_truth(load_config(ROOT / "config" / "default.yaml", [f"paths.data_dir={DATA}", *overrides]))


BODIES = {"third_body_earth": ("earth", "gm_earth_m3ps2"), "third_body_sun": ("sun", "gm_sun_m3ps2"),
          "third_body_jupiter": ("jupiter", "gm_jupiter_m3ps2")}


def _tidal_numpy(cfg, t_tdb_s, r_mci_m, body):
    """Direct minus indirect acceleration of a third body (numpy, DE421 through jplephem's sets)."""
    from lunarmc.ephemeris import jplephem_positions

    name, gm_key = BODIES[body]
    gm = float(cfg["constants"][gm_key])
    rb = jplephem_positions(np.array([t_tdb_s]), name)[0]
    d = rb - r_mci_m
    return gm * (d / np.linalg.norm(d) ** 3 - rb / np.linalg.norm(rb) ** 3)


def _small_terrain(seed=3):
    from lunarmc.descent import simulate as sim
    from lunarmc.terrain import generate_coarse_dem, generate_fine_dem, select_sites

    c = generate_coarse_dem(seed, n_px=400, pixel_m=1.0).dem
    cs = select_sites(c, n_candidates=8, nadir_xy_m=(0.0, 0.0))
    best = cs.candidates[0]
    f = generate_fine_dem(c, (best.x_m, best.y_m), seed + 1, n_px=300, pixel_m=0.1).dem
    fs = select_sites(f, n_candidates=8, nadir_xy_m=(best.x_m, best.y_m))
    return sim.DescentTerrain(c, f, cs, fs, {"test": "small synthetic DEMs"})


# ============================================================================ descent
@pytest.fixture(scope="module")
def descent():
    from lunarmc.descent import montecarlo as dmc
    from lunarmc.descent import omission as dom

    cfg = _cfg()
    assert (DATA / "LP165P.cof").is_file(), f"the tests need the real gravity field LP165P.cof in {DATA}"
    ctx = dmc.prepare_context(cfg, "perfect", terrain=_small_terrain())
    flight = dom.reference_flight(ctx)
    yield {"cfg": cfg, "ctx": ctx, "flight": flight}
    dmc.clear_cache()


def test_descent_replay_reproduces_the_flight(descent):
    """The flight's own steps replayed in its own truth give the flown states; the
    difference state of an identical model B stays exactly zero. Tolerance 1e-6 m, 1e-8 m/s:
    the step lengths are recovered from the elapsed-time column, each within 1e-13 s of the
    flown one (the spacing of doubles near 500 s), i.e. < 2e-10 m per step at 1.7 km/s over
    ~850 steps; measured 5e-10 m."""
    from lunarmc.descent import omission as dom

    fl = descent["flight"]
    y, d = dom.replay(fl)
    assert np.max(np.abs(y[:, :3] - fl.states[:, :3])) < 1e-6
    assert np.max(np.abs(y[:, 3:6] - fl.states[:, 3:6])) < 1e-8
    assert np.max(np.abs(y[:, 6] - fl.states[:, 6])) < 1e-9
    assert np.all(d == 0.0)
    # the recorded thrust history is the flown one: main braking ends where the flight says
    ev = fl.result.ev
    from lunarmc.core import descent as kd

    assert fl.t0 + fl.tau[fl.i_braking_end] == pytest.approx(ev[kd.PH_BRAKING, kd.E_T1], abs=1e-6)


def test_descent_advance_substeps_one_is_advance(descent):
    """core.replay.advance_substeps with one sub-step takes exactly the steps of
    core.descent.advance (bit for bit, with and without an event in the step)."""
    from lunarmc.core import descent as kd
    from lunarmc.core import replay as kr

    fl = descent["flight"]
    gp = fl.gp
    gs = fl.result.gs.copy()
    k = fl.i_braking_end - 1  # the step in which main braking ends (a height event)
    y = fl.states[k].copy()
    applied = np.zeros(6)
    applied[:3] = fl.thrust[k]
    applied[3] = np.linalg.norm(fl.thrust[k])
    off = np.zeros(7)
    for kind, dt in ((kd.EVK_HEIGHT, 1.0), (kd.EVK_NONE, 0.7)):
        a, b = np.empty(7), np.empty(7)
        ra = kd.advance(kd.PH_BRAKING, kind, fl.t0 + fl.tau[k], y, dt, applied, fl.mdot[k], off, fl.fa, fl.work, gp,
                        gs, a)
        rb = kr.advance_substeps(kd.PH_BRAKING, kind, fl.t0 + fl.tau[k], y, dt, applied, fl.mdot[k], off, fl.fa,
                                 fl.work, gp, gs, b, 1, np.empty(7))
        assert ra == rb and np.array_equal(a, b)


def _head(fl, duration_s):
    """The flight cut after ``duration_s`` (segments up to there, the last one shortened)."""
    import dataclasses

    k = int(np.searchsorted(fl.tau, duration_s))
    tau = np.append(fl.tau[:k], duration_s)
    return dataclasses.replace(fl, tau=tau, thrust=fl.thrust[:k].copy(), mdot=fl.mdot[:k].copy(),
                               phase=fl.phase[:k].copy(), states=fl.states[:k + 1].copy())


@pytest.mark.parametrize("body", list(BODIES))
def test_descent_third_body_omission_is_the_tidal_estimate(descent, body):
    """Over the first 60 s of powered descent (thrust replayed, the same in both models) the
    omission of a third body moves the trajectory by -0.5 a_tidal t^2: within 10 % in size and
    direction. Over 60 s the vehicle moves 100 km (3 deg of arc), so the tidal term changes by
    a few per cent (its mean over the arc enters the double integral); the gravity-gradient
    feedback on the difference is ~ G t^2 / 12 = 6e-4 of it."""
    from lunarmc.descent import omission as dom

    fl = _head(descent["flight"], 60.0)
    fb, wb = dom.without_model(descent["ctx"], body)
    y, d = dom.replay(fl, fb, wb)
    a = _tidal_numpy(descent["cfg"], fl.t0, fl.states[0, :3], body)
    est = -0.5 * a * 60.0 ** 2
    assert np.linalg.norm(d[-1, :3] - est) <= 0.10 * np.linalg.norm(est), (d[-1, :3], est)


def test_descent_open_loop_rows(descent):
    """Every source has its three open-loop rows; the physical terms are ranked, the order by
    touchdown shift follows the size of the terms (gravity above the onboard degree, Earth,
    solid tide, Sun, SRP lead; relativity, drag and Jupiter are sub-millimetre); the numerical
    rows carry their noise floor."""
    from lunarmc.descent import omission as dom

    rows = dom.open_loop(descent["ctx"], descent["flight"], 10)
    df = om.omission_table(rows)
    assert set(df["source"]) == set(om.SOURCES)
    assert set(df["metric"]) == set(dom.OPEN_LOOP_METRICS)
    assert (df["status"] == "computed").all()
    td = df[df["metric"] == "touchdown_shift_m"].set_index("source")
    phys = td.loc[list(om.PERTURBATIONS)].sort_values("rank")
    assert list(phys.index[:5]) == ["gravity_field_truncation", "third_body_earth", "solid_tide", "third_body_sun",
                                    "srp"]
    assert (td.loc[["relativity", "exosphere_drag", "third_body_jupiter"], "effect"] < 1e-3).all()
    assert np.isfinite(td.loc[["integrator_step", "guidance_cycle"], "noise_floor"]).all()


def test_descent_open_loop_order_is_stable_across_two_seeds(descent):
    """The open-loop order of the perturbations is a property of the force model, not of one
    trajectory: two dispersed reference flights (run 0 of two seeds, perfect navigation)
    rank them the same on every open-loop metric."""
    from lunarmc.descent import omission as dom

    ctx = descent["ctx"]
    models = {s: dom.without_model(ctx, s) for s in om.PERTURBATIONS}
    orders = []
    for seed in (11, 12):
        inputs, _ = om.sampled_inputs(ctx.sources, seed, "descent")
        fl = dom.reference_flight(ctx, inputs)
        assert not np.allclose(fl.states[0], descent["flight"].states[0])  # a dispersed start
        df = om.omission_table(dom.open_loop(ctx, fl, 10, models=models))
        df = df[df["source"].isin(list(om.PERTURBATIONS))]
        orders.append({m: list(g.sort_values("effect", ascending=False)["source"]) for m, g in df.groupby("metric")})
    assert orders[0] == orders[1]


def test_descent_closed_loop_is_zero_for_terms_the_onboard_model_has(descent):
    """With the Sun added to the onboard model (the Earth is there by default) the closed-loop
    rows of both are exactly 0 - both runs flown, not reused - while a term the onboard model
    lacks (solid tide) moves the landing; the 1 nm noise floor is far below it."""
    from lunarmc.descent import montecarlo as dmc
    from lunarmc.descent import omission as dom

    cfg = _cfg("forces.onboard.sun=true")
    ctx = dmc.prepare_context(cfg, "perfect", terrain=descent["ctx"].setup.terrain)
    rows, info = dom.closed_loop(ctx, 10, sources=("third_body_earth", "third_body_sun", "solid_tide"),
                                 reuse_identical=False)
    df = om.omission_table(rows).set_index(["source", "metric"])
    for src in ("third_body_earth", "third_body_sun"):
        assert (df.loc[src, "effect"] == 0.0).all(), df.loc[src]
    tide = df.loc[("solid_tide", "fuel_kg")]
    assert tide["effect"] != 0.0 and abs(tide["effect"]) > 10 * tide["noise_floor"]
    assert info["baseline"]["status"] == "ok"
    assert set(df.index.get_level_values(0)) == {"third_body_earth", "third_body_sun", "solid_tide",
                                                "integrator_step", "guidance_cycle"}


# ========================================================================= rendezvous
@pytest.fixture(scope="module")
def rendezvous():
    from lunarmc.rendezvous import montecarlo as rmc
    from lunarmc.rendezvous import omission as rom

    cfg = _cfg("gravity.truth.degree=20", "omission.rendezvous_step_s=10")
    srcs = rmc.sources(cfg)
    ctx = rmc.prepare_context(cfg, "filter", srcs)
    flight = rom.reference_flight(ctx, srcs=srcs, step_s=10.0)
    return {"cfg": cfg, "ctx": ctx, "srcs": srcs, "flight": flight}


def test_rendezvous_replay_reproduces_the_monte_carlo_run(rendezvous):
    """The burns as flown, replayed (RK4, 10 s coasts) in the run's truth, reach the aim time
    where the Monte Carlo's DOP853 truth put the run: within 2 m of its aim miss (the
    Monte Carlo's adaptive DOP853 is itself ~0.5 m off a 10x finer one over 51 h - it steps
    across the SRP penumbra, ~1 cm per crossing - and restarts at every data cutoff)."""
    from lunarmc.rendezvous import omission as rom
    from lunarmc.rendezvous.trajectory import rtn_rows

    fl = rendezvous["flight"]
    y, d = rom.replay(fl)
    assert np.all(d == 0.0)
    miss = rtn_rows(fl.x_aim) @ (y[-1, :3] - fl.x_aim[:3])
    m = fl.result["metrics"]
    assert abs(miss[1] - m["aim_along_m"]) < 2.0 and abs(miss[0] - m["aim_radial_m"]) < 2.0
    assert abs(np.linalg.norm(miss) - m["aim_miss_m"]) < 2.0
    # the replayed burns deliver the flown mass
    assert y[-1, 6] == pytest.approx(fl.burns[-1]["mass_end_kg"], abs=1e-6)


def test_rendezvous_impulsive_truth_replay(rendezvous):
    """With impulsive truth burns (rendezvous.finite.monte_carlo false) the reference is cut at
    the executed impulses; the replay reaches the Monte Carlo run's aim point (within 2 m, as
    above) and the open-loop rows come out for every source."""
    from lunarmc.rendezvous import montecarlo as rmc
    from lunarmc.rendezvous import omission as rom
    from lunarmc.rendezvous.trajectory import rtn_rows

    cfg = _cfg("gravity.truth.degree=20", "rendezvous.finite.monte_carlo=false")
    srcs = rmc.sources(cfg)
    ctx = rmc.prepare_context(cfg, "perfect", srcs)
    fl = rom.reference_flight(ctx, srcs=srcs, step_s=10.0)
    assert not fl.burns and np.count_nonzero(np.any(fl.dv != 0.0, axis=1)) == 4 and not np.any(fl.thrust)
    y, _ = rom.replay(fl)
    miss = rtn_rows(fl.x_aim) @ (y[-1, :3] - fl.x_aim[:3])
    assert abs(np.linalg.norm(miss) - fl.result["metrics"]["aim_miss_m"]) < 2.0
    rows, _ = rom.open_loop(ctx, fl, 10, sources=("third_body_sun",))
    assert {r["source"] for r in rows} == {"third_body_sun", "integrator_step", "guidance_cycle"}


@pytest.mark.parametrize("body", list(BODIES))
def test_rendezvous_third_body_omission_is_the_tidal_estimate(rendezvous, body):
    """A 120 s coast after insertion: the omission of a third body moves the ascender by
    -0.5 a_tidal t^2 within 10 % (the orbit turns by 2 deg in 120 s at 15 km perilune)."""
    import dataclasses

    from lunarmc.rendezvous import omission as rom

    fl = rendezvous["flight"]
    k = int(np.searchsorted(fl.tau, 120.0))
    head = dataclasses.replace(fl, tau=np.append(fl.tau[:k], 120.0), thrust=fl.thrust[:k].copy(),
                               mdot=fl.mdot[:k].copy(), nsub=fl.nsub[:k].copy(), dv=fl.dv[:k].copy(),
                               coast=fl.coast[:k].copy())
    assert head.coast.all()
    fb, wb = rom.without_model(rendezvous["ctx"], body)
    _, d = rom.replay(head, fb, wb)
    a = _tidal_numpy(rendezvous["cfg"], fl.t0, fl.y0[:3], body)
    est = -0.5 * a * 120.0 ** 2
    assert np.linalg.norm(d[-1, :3] - est) <= 0.10 * np.linalg.norm(est), (d[-1, :3], est)


def test_rendezvous_open_loop_order_is_stable_across_two_seeds(rendezvous):
    """Two dispersed reference runs (insertion and execution errors of run 0 of two seeds):
    the same open-loop order of the perturbations on the aim miss and its along-track part."""
    from lunarmc.rendezvous import omission as rom

    ctx, srcs = rendezvous["ctx"], rendezvous["srcs"]
    models = {s: rom.without_model(ctx, s) for s in om.PERTURBATIONS}
    orders = []
    for seed in (11, 12):
        inputs, ss = om.sampled_inputs(srcs, seed, "rendezvous")
        fl = rom.reference_flight(ctx, inputs, srcs, ss, step_s=10.0)
        rows, _ = rom.open_loop(ctx, fl, 10, models=models)
        df = om.omission_table(rows)
        df = df[df["source"].isin(list(om.PERTURBATIONS))]
        orders.append({m: list(g.sort_values("effect", ascending=False)["source"]) for m, g in df.groupby("metric")})
    assert orders[0] == orders[1]
    assert orders[0]["aim_miss_m"][:2] == ["gravity_field_truncation", "third_body_earth"]


def test_rendezvous_closed_loop_is_zero_for_terms_the_onboard_model_has(rendezvous):
    """Sun added to the onboard model: the closed-loop rows of the Earth and the Sun are
    exactly 0 with both runs flown (orbit determination and re-planning included), the solid
    tide's are not; guidance_cycle is not applicable to the rendezvous."""
    from lunarmc.rendezvous import omission as rom

    from lunarmc.rendezvous import montecarlo as rmc

    cfg = _cfg("gravity.truth.degree=20", "forces.onboard.sun=true")
    ctx = rmc.prepare_context(cfg, "filter", rendezvous["srcs"])
    rows, info = rom.closed_loop(cfg, ctx, 10, h_max_s=30.0, sources=("third_body_earth", "third_body_sun",
                                                                      "solid_tide"), reuse_identical=False)
    df = om.omission_table(rows).set_index(["source", "metric"])
    for src in ("third_body_earth", "third_body_sun"):
        assert (df.loc[src, "effect"] == 0.0).all(), df.loc[src]
    assert abs(df.loc[("solid_tide", "aim_miss_m"), "effect"]) > 1e-3
    assert (df.loc["guidance_cycle", "status"] == "not_applicable").all()
    assert info["baseline"]["status"] == "ok"


# ============================================================================== table
def test_config_transforms():
    cfg = _cfg()
    assert om.in_model(cfg, "truth", "solid_tide") and not om.in_model(cfg, "onboard", "solid_tide")
    assert om.in_model(cfg, "onboard", "third_body_earth")
    assert om.in_model(cfg, "truth", "gravity_field_truncation")
    assert not om.in_model(cfg, "onboard", "gravity_field_truncation")
    c = om.truth_without(cfg, "srp")
    assert not c["forces"]["truth"]["srp"] and not c["forces"]["truth"]["earth_shadow"]
    c = om.truth_without(cfg, "gravity_field_truncation")
    assert c["gravity"]["truth"]["degree"] == cfg["gravity"]["onboard"]["degree"]
    assert not om.in_model(c, "truth", "gravity_field_truncation")
    c = om.onboard_with(cfg, "gravity_field_truncation")
    assert c["gravity"]["onboard"] == cfg["gravity"]["truth"] and om.in_model(c, "onboard", "gravity_field_truncation")
    c = om.onboard_with(cfg, "srp")
    assert c["forces"]["onboard"]["srp"] and c["forces"]["onboard"]["earth_shadow"] == cfg["forces"]["truth"][
        "earth_shadow"]
    assert om.same_onboard(om.onboard_with(cfg, "third_body_earth"), cfg)
    assert om.nominal_inputs([]) == {}


def test_omission_table_ranks_and_round_trips(tmp_path):
    """Ranks of |effect| within (mission, method, metric), NaN last; the Parquet round trip
    keeps the columns; lunarmc.analysis.study.force_model_rows concatenates tables."""
    from lunarmc.analysis.study import force_model_rows

    rows = [om.make_row("descent", s, "x_m", "omission_open_loop", e, "m")
            for s, e in (("srp", 1e-3), ("third_body_earth", -2.0), ("relativity", 1e-6))]
    rows.append(om.make_row("descent", "guidance_cycle", "x_m", "omission_open_loop", math.nan, "m",
                            status="not_applicable"))
    rows.append(om.make_row("rendezvous", "srp", "x_m", "omission_open_loop", 5.0, "m"))
    df = om.omission_table(rows)
    assert list(df.columns) == om.COLUMNS
    d = df[df["mission"] == "descent"].set_index("source")["rank"]
    assert d.to_dict() == {"third_body_earth": 1, "srp": 2, "relativity": 3, "guidance_cycle": 4}
    assert int(df[df["mission"] == "rendezvous"]["rank"].iloc[0]) == 1
    p = om.write_omission(df, tmp_path / "omission_descent.parquet")
    back = om.read_omission(p)
    assert list(back.columns) == om.COLUMNS and len(back) == len(df)
    both = force_model_rows([p, p])
    assert len(both) == 2 * len(df)
    assert force_model_rows([]).empty
    with pytest.raises(ValueError, match="unknown source"):
        om.make_row("descent", "moon_quakes", "x_m", "omission_open_loop", 1.0, "m")

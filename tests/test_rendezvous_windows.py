"""Tracking windows, burn timelines and config checks (lunarmc.rendezvous.windows,
lunarmc.rendezvous.simulate.check_config).

References: AOS/LOS times recomputed by numerical event location (DOP853 on the
argument of latitude) instead of the Kepler formulas; station positions against ERFA's
full celestial-to-terrestrial matrix (erfa.c2t06a); occultation by simple geometry."""

import copy
import math

import erfa
import numpy as np
import pytest

from lunarmc.config import validate_config
from lunarmc.errors import ConfigError
from lunarmc.rendezvous import windows as win
from lunarmc.rendezvous.simulate import DEFAULTS, build_scenario, check_config, run_plan


def _cfg(**rv):
    cfg = validate_config({})
    cfg["rendezvous"] = copy.deepcopy(rv)
    return cfg


@pytest.mark.parametrize("rv, path", [
    ({"windows": {"ranges_deg": {**DEFAULTS["windows"]["ranges_deg"], "2": [100.0, 110.0]}}},
     "rendezvous.windows.ranges_deg.2"),
    ({"windows": {"ranges_deg": {**DEFAULTS["windows"]["ranges_deg"], "2": [200.0, 100.0]}}},
     "rendezvous.windows.ranges_deg.2"),
    ({"maneuvers": [{"rev": 4, "u_deg": 200.0}, {"rev": 9, "u_deg": None}, {"rev": 8, "u_deg": 150.0},
                    {"rev": 22, "u_deg": 260.0}]}, "rendezvous.maneuvers.2.rev"),
    ({"maneuvers": [{"rev": 4, "u_deg": None}, {"rev": 9, "u_deg": None}, {"rev": 15, "u_deg": 150.0},
                    {"rev": 22, "u_deg": 260.0}]}, "rendezvous.maneuvers.0.u_deg"),
    ({"aim": {"time_after_insertion_h": 30.0}}, "rendezvous.aim.time_after_insertion_h"),
    ({"aim": {"time_after_insertion_h": 80.0}}, "rendezvous.aim.time_after_insertion_h"),
    ({"aim": {"rev": 21}}, "rendezvous.aim.rev"),
    ({"strategy": "lambert"}, "rendezvous.strategy"),
])
def test_bad_configs_name_the_field(rv, path):
    with pytest.raises(ConfigError) as exc:
        check_config(_cfg(**rv))
    assert exc.value.path == path
    assert f"'{path}'" in str(exc.value)


def test_parse_ranges_errors():
    with pytest.raises(ConfigError) as exc:
        win.parse_ranges({"1": [59, 279], "2": [52, 285], "3": [57, 290]}, "rendezvous.windows.ranges_deg")
    assert exc.value.path == "rendezvous.windows.ranges_deg.4"
    with pytest.raises(ConfigError) as exc:
        win.parse_ranges({1: [59, 279], 2: [52, 285], 3: [57, 290], 4: [64, 297], 5: [0, 1]}, "w")
    assert exc.value.path == "w.5"
    assert win.parse_ranges({1: [0, 90], 2: [0, 90], 3: [0, 90], 4: [0, 360]}, "w")[3] == (0.0, 2 * math.pi)


def test_window_too_narrow_for_the_actual_burn(tmp_path):
    """A window that holds the slew and margins but not the whole maneuver inside the
    whole-maneuver range is rejected by the optimiser bounds, naming the window."""
    rv = {"model": "two_body", "optimizer": {"grid_deg": 20.0},
          "windows": {"maneuver_ranges_deg": {**DEFAULTS["windows"]["maneuver_ranges_deg"], "3": [100.0, 101.0]}}}
    with pytest.raises(ConfigError) as exc:
        run_plan(_cfg(**rv), tmp_path)
    assert exc.value.path == "rendezvous.windows.ranges_deg.3"
    assert "too narrow" in str(exc.value)


def test_default_config_passes_checks():
    r = check_config(_cfg())
    assert r["strategy"] == "fixed_u" and r["windows"]["enabled"]


def _finite_flight(plan, sc):
    from lunarmc.rendezvous.correct import flight_of

    mm = plan["maneuvers"]
    prob = sc.problem.with_u(np.radians([m["u_deg"] for m in mm]))
    C = np.array([mm[0]["finite_dv_rtn_mps"][1], mm[1]["finite_dv_rtn_mps"][2], math.radians(mm[1]["u_deg"]),
                  mm[2]["finite_dv_rtn_mps"][1], mm[3]["finite_dv_rtn_mps"][0], mm[3]["finite_dv_rtn_mps"][1]])
    return prob, flight_of(C, prob, sc.backend, finite=sc.finite)


@pytest.fixture(scope="module")
def optimized_plan(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    cfg = _cfg(model="two_body", optimizer={"grid_deg": 15.0})
    plan = run_plan(cfg, out)
    return cfg, plan


def test_feasibility_with_windows_on(optimized_plan):
    """Every burn inside its window with >= 1 min margins; u's inside the bounds. The
    AOS/LOS times are recomputed here by DOP853 event location on the flown trajectory."""
    cfg, plan = optimized_plan
    assert plan["converged"] and plan["windows"]["ok"] and plan["windows"]["violations"] == []
    sc = build_scenario(cfg)
    opt = plan["optimization"]
    for k in ("1", "3", "4"):
        lo, hi = opt["bounds_deg"][k]
        u = plan["maneuvers"][int(k) - 1]["u_deg"]
        assert lo - 1e-9 <= u <= hi + 1e-9
        mlo, mhi = DEFAULTS["windows"]["maneuver_ranges_deg"][k]
        assert mlo - 1e-9 <= lo and hi <= mhi + 1e-9
    # fly the finite-burn plan and locate AOS (u = lo) / LOS (u = hi) numerically
    prob, fl = _finite_flight(plan, sc)
    ranges = win.parse_ranges(DEFAULTS["windows"]["ranges_deg"], "x")
    for k in range(4):
        base = 2 * math.pi * (prob.revs[k] - 1)
        if k == 0:
            t_p, x_p, U_p = prob.t0_tdb_s, prob.x0_mci, prob.U0_rad
        else:
            t_p, x_p, U_p = fl.t_end[k - 1], fl.x_post[k - 1], fl.U_post[k - 1]
        t_aos, _, _ = sc.backend.coast_to_u(t_p, x_p, U_p, base + ranges[k][0])
        t_los, _, _ = sc.backend.coast_to_u(fl.t_end[k], fl.x_post[k], fl.U_post[k], base + ranges[k][1])
        aos_margin = (fl.t_start[k] - sc.finite.slew_s - t_aos) / 60.0
        los_margin = (t_los - fl.t_end[k]) / 60.0
        m = plan["maneuvers"][k]
        # reported margins agree with the numerical ones (Kepler arcs vs DOP853: < 0.1 s)
        assert m["aos_margin_min"] == pytest.approx(aos_margin, abs=0.1 / 60)
        assert m["los_margin_min"] == pytest.approx(los_margin, abs=0.1 / 60)
        if np.linalg.norm(m["finite_dv_rtn_mps"]) > 1e-3:
            assert aos_margin >= 1.0 and los_margin >= 1.0


def test_plan_json_fields(optimized_plan):
    _, plan = optimized_plan
    for key in ("strategy", "maneuvers", "total_dv_mps", "aim_miss", "converged", "iterations", "models"):
        assert key in plan
    for m in plan["maneuvers"]:
        for key in ("index", "rev", "u_deg", "time_utc", "dv_rtn_mps", "dv_mps", "burn_start_u_deg",
                    "burn_end_u_deg", "burn_s", "aos_margin_min", "los_margin_min"):
            assert key in m
        assert m["dv_mps"] == pytest.approx(np.linalg.norm(m["dv_rtn_mps"]), rel=1e-12)
    assert plan["total_dv_mps"] == pytest.approx(sum(m["dv_mps"] for m in plan["maneuvers"]), rel=1e-12)
    for key in ("a_m", "ex", "ey", "i_deg", "raan_deg", "u_deg", "along_km", "radial_km", "cross_km", "time_s"):
        assert key in plan["aim_miss"]
    assert [m["rev"] for m in plan["maneuvers"]] == [4, 9, 15, 22]


def test_station_positions_against_erfa_c2t06a():
    from lunarmc.ephemeris import BODY_EARTH, build_ephemeris_table

    t0 = 660280629.0
    t = t0 + np.linspace(0.0, 3 * 3600.0, 7)
    table = build_ephemeris_table(t0 - 86400, t0 + 86400)
    r, up = win.station_positions_mci(win.DEFAULT_STATIONS, t, table)
    earth = table.position(BODY_EARTH, t)
    tt1, tt2, u1, u2 = win._utc_jd_from_tdb(t)
    for j, st in enumerate(win.DEFAULT_STATIONS):
        xyz = erfa.gd2gc(1, math.radians(st["lon_deg"]), math.radians(st["lat_deg"]), 0.0)
        for n in range(t.size):
            c2t = erfa.c2t06a(tt1[n], tt2[n], u1[n], u2[n], 0.0, 0.0)
            gcrs = c2t.T @ xyz
            # c2i frozen at mid-window: < 1e-7 rad over hours -> < 1 m on 6.4e6 m
            assert np.linalg.norm(r[j, n] - earth[n] - gcrs) < 1.0


def test_occultation_geometry():
    from lunarmc.ephemeris import BODY_EARTH, build_ephemeris_table

    t0 = 660280629.0
    table = build_ephemeris_table(t0 - 86400, t0 + 86400)
    e = table.position(BODY_EARTH, np.array([t0]))[0]
    e_hat = e / np.linalg.norm(e)
    R = 1737.4e3
    near = (R + 200e3) * e_hat
    far = -(R + 200e3) * e_hat
    stations = [{"name": "pole-free", "lat_deg": 0.0, "lon_deg": 0.0, "height_m": 0.0}]
    # with a -90 deg mask only the Moon can hide the vehicle
    vis_near, _ = win.visible(np.array([t0]), near[None], stations, table, -90.0, R)
    vis_far, _ = win.visible(np.array([t0]), far[None], stations, table, -90.0, R)
    assert vis_near[0] and not vis_far[0]


def test_geometry_windows_plan(tmp_path):
    cfg = _cfg(model="two_body", optimize=False, windows={"source": "geometry"})
    plan = run_plan(cfg, tmp_path)
    assert plan["windows"]["source"] == "geometry" and plan["windows"]["ok"]
    sc = build_scenario(cfg)
    from lunarmc.timescales import utc_to_tdb_s

    # just inside each pass the vehicle is visible, just outside it is not
    _, fl = _finite_flight(plan, sc)
    for k, (a, b) in plan["windows"]["geometry_passes_utc"].items():
        ta, tb = utc_to_tdb_s(a), utc_to_tdb_s(b)
        kk = int(k) - 1
        for t, expect in ((ta + 5.0, True), (ta - 5.0, False), (tb - 5.0, True), (tb + 5.0, False)):
            pre = t < fl.t_imp[kk]
            x, _ = sc.backend.coast(fl.t_imp[kk] if pre else fl.t_end[kk], fl.x_pre[kk] if pre else fl.x_post[kk], t)
            v, _ = win.visible(np.array([t]), x[None, :3], DEFAULTS["windows"]["stations"], sc.table,
                               DEFAULTS["windows"]["elevation_mask_deg"], 1737.4e3)
            assert bool(v[0]) == expect, (k, t - ta, t - tb)


def test_aim_time_falls_in_its_tracking_pass(optimized_plan):
    """rendezvous.md: the aim time must fall in [T + 64, T + 83] min of its tracking pass (T =
    AOS). The pass edges of plan.json's `aim_tracking` are checked against direct visibility
    of the flown final coast (the backend's propagation from the aim state, not the Kepler
    orbit the search uses): visible 5 s inside each edge, hidden 5 s outside (the vehicle
    moves ~8 km in 5 s; two-body planning model, so Kepler and backend agree to metres)."""
    from lunarmc.timescales import utc_to_tdb_s

    cfg, plan = optimized_plan
    at = plan["aim_tracking"]
    sc = build_scenario(cfg)
    _, fl = _finite_flight(plan, sc)
    t_aim = float(fl.t_f)
    ta, tb = at["t_aos"], at["t_los"]
    assert abs(utc_to_tdb_s(at["aos_utc"]) - ta) < 1e-3
    assert ta < t_aim < tb and at["visible"]
    assert at["minutes_after_aos"] == pytest.approx((t_aim - ta) / 60.0, abs=1e-9)
    assert at["in_window"] == (64.0 <= at["minutes_after_aos"] <= 83.0)
    for t, expect in ((ta + 5.0, True), (ta - 5.0, False), (tb - 5.0, True), (tb + 5.0, False)):
        x, _ = sc.backend.coast(t_aim, fl.x_f, t)
        v, _ = win.visible(np.array([t]), x[None, :3], DEFAULTS["windows"]["stations"], sc.table,
                           DEFAULTS["windows"]["elevation_mask_deg"], 1737.4e3)
        assert bool(v[0]) == expect, (t - ta, t - tb)

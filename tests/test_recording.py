"""Rerun review recordings: verified by ``rerun rrd verify``, read back headlessly, reproducible.

Float tolerances: positions, vectors, quaternions and mesh vertices are stored as float32 by
Rerun, so read-back values are compared with the float32 rounding of the input exactly, and
derived checks (rotations, covariances) at float32 relative precision (~1e-6 after a few
operations, tolerances 1e-5 relative). Scalars are float64 and must round-trip exactly;
durations are integer nanoseconds (|error| <= 0.5 ns).
"""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pandas as pd
import pytest
import rerun as rr
from scipy.spatial.transform import Rotation

from lunarmc import recording as R
from lunarmc.constants import R_MOON_SPHERE_M
from lunarmc.recording import columns as C
from lunarmc.recording import geometry as G
from lunarmc.recording.stream import duration_index, send
from lunarmc.terrain import make_local_dem

DATUM_M = -2641.0
SITE = (44.12, -19.51)


# ------------------------------------------------------------------------ synthetic inputs
def _bumpy(n, pixel_m, centre=(0.0, 0.0)):
    yy, xx = np.mgrid[0:n, 0:n].astype(float)
    h = DATUM_M + 3.0 * np.sin(xx / 9.0) * np.cos(yy / 7.0) + 0.01 * xx
    return make_local_dem(h, pixel_m, centre, SITE[0], SITE[1], meta={"site_elevation_m": DATUM_M})


@pytest.fixture(scope="module")
def terrain():
    coarse = _bumpy(121, 20.0)
    fine = _bumpy(81, 1.0, centre=(30.0, -20.0))
    safe_c = np.ones(coarse.shape, bool)
    safe_c[60, 60] = False  # one unsafe pixel
    slope_f = np.abs(np.gradient(fine.heights)[0])
    return dict(coarse=coarse, fine=fine, hazard_coarse=safe_c,
                hazard_fine={"safe": slope_f < 2.0, "slope_deg": slope_f},
                sites={"coarse site": {"x_m": 0.0, "y_m": 0.0, "score": 0.9},
                       "fine site": {"x_m": 30.0, "y_m": -20.0}})


def _traj(n=401, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 400.0, n)
    s = t / t[-1]
    east = -3000.0 * (1 - s) ** 2 * scale + rng.normal(0, 1e-3, n)
    up = 2500.0 * (1 - s) ** 1.5
    th = np.column_stack([600 * (1 - s), 50 * np.sin(t / 30), 3000 + 2000 * s])
    th[-20:] = 0.0  # free fall: no thrust
    return pd.DataFrame({
        "t_s": t, "east_m": east, "north_m": 10.0 * np.sin(t / 50), "up_m": up, "height_m": up + 1.0,
        "speed_mps": np.abs(np.gradient(up, t)) + 1, "horizontal_speed_mps": np.abs(np.gradient(east, t)),
        "vertical_speed_mps": np.gradient(up, t), "mass_kg": 3780.0 - 2.0 * t, "thrust_n": np.linalg.norm(th, axis=1),
        "throttle": np.linalg.norm(th, axis=1) / 7500.0, "thrust_east_n": th[:, 0], "thrust_north_n": th[:, 1],
        "thrust_up_n": th[:, 2], "phase": np.where(t < 150, "main_braking", np.where(t < 300, "approach", "hover")),
    })


def _nav(traj, every=5):
    t = traj["t_s"].to_numpy()[::every]
    return pd.DataFrame({"t_s": t, "err_east_m": np.sin(t / 20), "err_north_m": 0.4 * np.cos(t / 9),
                         "err_up_m": 0.2 + 0 * t, "sigma_east_m": 2.0 + t / 400, "sigma_north_m": 1.0 + 0 * t,
                         "sigma_up_m": 0.5 + 0 * t, "cov_en_m2": 0.6 + 0 * t, "cov_eu_m2": -0.2 + 0 * t,
                         "err_ve_mps": 0.01 * np.sin(t), "sigma_ve_mps": 0.02 + 0 * t})


EVENTS = [{"t_s": 0.0, "name": "main_braking"}, {"t_s": 150.0, "name": "approach", "height_m": 1200.0},
          {"t_s": 300.0, "name": "hover", "level": "warn"}]


@pytest.fixture(scope="module")
def descent_file(tmp_path_factory, terrain):
    from lunarmc.tables import read_table, write_table

    tmp = tmp_path_factory.mktemp("rec")
    # the series go through Parquet as the descent writes them (units in field metadata)
    units = {c: ("s" if c == "t_s" else "1" if c in ("throttle", "phase") else c.rsplit("_", 1)[-1]) for c in _traj().columns}
    write_table(_traj(), tmp / "trajectory.parquet", units=units)
    traj, meta = read_table(tmp / "trajectory.parquet")
    assert meta["units"]["east_m"] == "m"
    nav = _nav(traj)
    path = tmp / "descent.rrd"
    t0 = time.perf_counter()
    counts = R.write_descent(path, traj, EVENTS, terrain, nav, recording_name="nominal", run_id=7,
                             max_triangles=8000)
    elapsed = time.perf_counter() - t0
    return dict(path=path, traj=traj, nav=nav, counts=counts, rec=R.read_rrd(path), elapsed=elapsed)


# ------------------------------------------------------------------------------- descent
def test_descent_verifies_and_has_the_entities(descent_file):
    res = R.verify_rrd(descent_file["path"])
    assert res.returncode == 0, res.stderr[-2000:]
    rec, n = descent_file["rec"], len(descent_file["traj"])
    for ent in ["descent/local", "descent/local/terrain/coarse", "descent/local/terrain/fine",
                "descent/local/sites", "descent/local/trajectory", "descent/local/lander/body",
                "descent/local/event_markers", "descent/moon/sphere", "descent/moon/site",
                "descent/moon/trajectory"]:
        assert rec.entity(ent).static, ent
    for ent in ["descent/local/lander", "descent/local/thrust", "descent/moon/lander", "descent/series/height_m",
                "descent/series/velocity/speed_mps", "descent/series/velocity/horizontal_speed_mps",
                "descent/series/velocity/vertical_speed_mps",
                "descent/series/mass_kg", "descent/series/thrust_n", "descent/series/throttle"]:
        assert rec.entity(ent).n_rows == n, ent
    n_nav = len(descent_file["nav"])
    for k in ("east_m", "north_m", "up_m", "ve_mps"):
        for s in ("error", "plus_sigma", "minus_sigma"):
            assert rec.entity(f"descent/nav/{k}/{s}").n_rows == n_nav
    assert rec.entity("descent/local/nav_covariance").n_rows == n_nav
    assert rec.entity("descent/events").n_rows == len(EVENTS)
    assert rec.application_id == R.APP_DESCENT
    assert rec.recording_id == R.recording_id(R.APP_DESCENT, "nominal", 7)
    # no wall-clock timelines anywhere
    assert all(set(e.times) <= {R.TIMELINE} for e in rec.values())
    # default blueprint stored in the file
    from rerun.chunk import RrdReader

    assert RrdReader(str(descent_file["path"])).blueprints()


def test_descent_values_round_trip(descent_file):
    rec, traj = descent_file["rec"], descent_file["traj"]
    lander = rec.entity("descent/local/lander")
    t_ns = np.round(traj["t_s"].to_numpy() * 1e9)
    assert np.max(np.abs(lander.times[R.TIMELINE] - t_ns)) <= 0.5
    p = traj[list(C.ENU_COLUMNS)].to_numpy()
    np.testing.assert_array_equal(lander.array("Transform3D:translation"), p.astype(np.float32))
    for col, (sub, _, _) in C.DESCENT_SERIES.items():
        np.testing.assert_array_equal(rec.entity(f"descent/series/{sub}").array("Scalars:scalars"), traj[col].to_numpy())
    th = traj[list(C.THRUST_COLUMNS)].to_numpy()
    thr = rec.entity("descent/local/thrust")
    np.testing.assert_array_equal(thr.array("Arrows3D:vectors"), (th * 0.01).astype(np.float32))
    np.testing.assert_array_equal(thr.array("Arrows3D:origins"), p.astype(np.float32))
    # attitude: body +z along the thrust (held through the free fall); reference: scipy rotation
    q = lander.array("Transform3D:quaternion")
    z_body = Rotation.from_quat(q).apply([0.0, 0.0, 1.0])
    held = th.copy()
    held[-20:] = th[-21]
    ref = held / np.linalg.norm(held, axis=1, keepdims=True)
    assert np.max(np.abs(z_body - ref)) < 1e-5  # float32 quaternion -> ~1e-7 per component
    # trajectory: one strip per phase, consecutive strips share their end points
    strips = rec.entity("descent/local/trajectory").static["LineStrips3D:strips"]
    assert len(strips) == 3
    joined = np.vstack([np.asarray(strips[0])] + [np.asarray(s)[1:] for s in strips[1:]])
    np.testing.assert_array_equal(joined, p.astype(np.float32))
    assert rec.entity("descent/local/trajectory").static["LineStrips3D:labels"] == ["main_braking", "approach", "hover"]
    texts = rec.entity("descent/events").columns["TextLog:text"]
    assert texts[1] == ["approach | height_m=1200"]
    assert rec.entity("descent/events").columns["TextLog:level"][2] == ["WARN"]


def test_descent_table_columns_aliases_and_derived_thrust(tmp_path):
    """The descent's own table (MCI thrust direction, no throttle, no ENU thrust) is accepted:
    ENU thrust = E(lat, lon) M_iau(t) u * thrust_n, throttle = thrust_n / thrust_max_n."""
    from lunarmc import frames

    traj = _traj(n=50).rename(columns={"horizontal_speed_mps": "vh_mps", "vertical_speed_mps": "vz_mps"})
    t_tdb = 4.4e8 + traj["t_s"].to_numpy()
    th_enu = traj[list(C.THRUST_COLUMNS)].to_numpy()
    mag = np.linalg.norm(th_enu, axis=1)
    u_enu = np.divide(th_enu, mag[:, None], out=np.zeros_like(th_enu), where=mag[:, None] > 0)
    m = np.matmul(frames.enu_matrix(math.radians(SITE[0]), math.radians(SITE[1])), frames.iau_mci_to_fixed_matrix(t_tdb))
    u_mci = np.einsum("nji,nj->ni", m, u_enu)  # M^T u: back to MCI
    tab = traj.drop(columns=list(C.THRUST_COLUMNS) + ["throttle"]).assign(
        t_tdb_s=t_tdb, ux_mci=u_mci[:, 0], uy_mci=u_mci[:, 1], uz_mci=u_mci[:, 2], thrust_n=mag)
    path = tmp_path / "tab.rrd"
    R.write_descent(path, tab, site_lat_deg=SITE[0], site_lon_deg=SITE[1], thrust_max_n=7500.0)
    rec = R.read_rrd(path)
    vec = rec.entity("descent/local/thrust").array("Arrows3D:vectors")
    np.testing.assert_allclose(vec, th_enu * 0.01, atol=1e-4)  # float32 of <= 60 m arrows
    np.testing.assert_array_equal(rec.entity("descent/series/throttle").array("Scalars:scalars"), mag / 7500.0)
    np.testing.assert_array_equal(rec.entity("descent/series/velocity/horizontal_speed_mps").array("Scalars:scalars"),
                                  traj["vh_mps"].to_numpy())
    assert rec.entity("descent/events").n_rows == 3  # phase transitions (no events given)


def test_terrain_mesh_vertices_are_dem_samples(descent_file, terrain):
    rec = descent_file["rec"]
    for key in ("coarse", "fine"):
        dem = terrain[key]
        m = rec.entity(f"descent/local/terrain/{key}").static
        v = np.asarray(m["Mesh3D:vertex_positions"], float)
        tri = np.asarray(m["Mesh3D:triangle_indices"], np.int64)
        assert tri.shape[0] <= 8000 and tri.max() < len(v) and tri.min() >= 0
        # reference: the DEM's own bilinear interpolator at the vertex (pixel-centre) positions
        zref = dem.height_at(v[:, 0], v[:, 1]) - DATUM_M - (v[:, 0] ** 2 + v[:, 1] ** 2) / (2 * R_MOON_SPHERE_M)
        assert np.max(np.abs(v[:, 2] - zref)) < 1e-5 * max(1.0, np.max(np.abs(zref)))
        # every triangle faces up (counter-clockwise seen from above)
        a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
        assert np.all(np.cross(b - a, c - a)[:, 2] > 0)
        assert np.all(np.asarray(m["Mesh3D:vertex_normals"])[:, 2] > 0)
    # the single unsafe coarse pixel (row 60, col 60) turns its vertex red, the rest stays green
    mesh = G.terrain_mesh(terrain["coarse"], terrain["hazard_coarse"], 8000, DATUM_M)
    col = mesh.colors.reshape(len(mesh.rows), len(mesh.cols), 3)
    i = np.argmin(np.abs(mesh.rows - 60))
    j = np.argmin(np.abs(mesh.cols - 60))
    assert tuple(col[i, j]) == G.COLOR_UNSAFE
    assert (np.all(col == G.COLOR_SAFE, axis=2).sum() + np.all(col == G.COLOR_UNSAFE, axis=2).sum()) == col.shape[0] * col.shape[1]
    assert np.all(col == G.COLOR_UNSAFE, axis=2).sum() <= 4


def test_decimation_budget_for_the_reference_dems():
    for shape in [(2300, 2300), (1000, 1000)]:
        s = G.decimation_stride(shape, G.MAX_TRIANGLES)
        ntri = lambda st: 2 * (len(G._grid_index(shape[0], st)) - 1) * (len(G._grid_index(shape[1], st)) - 1)
        assert ntri(s) <= G.MAX_TRIANGLES and (s == 1 or ntri(s - 1) > G.MAX_TRIANGLES)


def test_covariance_ellipsoids_reproduce_the_covariance(descent_file):
    """Independent check: R diag(half^2) R^T / 9 from the stored values equals the input covariance."""
    nav = descent_file["nav"]
    ell = descent_file["rec"].entity("descent/local/nav_covariance")
    half = ell.array("Ellipsoids3D:half_sizes")
    rot = Rotation.from_quat(ell.array("Ellipsoids3D:quaternions")).as_matrix()
    cov = np.einsum("nij,nj,nkj->nik", rot, half ** 2, rot) / 9.0
    s = nav[list(C.NAV_POS_SIGMA)].to_numpy()
    ref = np.zeros_like(cov)
    ref[:, [0, 1, 2], [0, 1, 2]] = s ** 2
    ref[:, 0, 1] = ref[:, 1, 0] = nav["cov_en_m2"]
    ref[:, 0, 2] = ref[:, 2, 0] = nav["cov_eu_m2"]
    assert np.max(np.abs(cov - ref)) < 1e-5 * np.max(np.abs(ref))
    # centre = truth at the nav times + error
    traj = descent_file["traj"].set_index("t_s")
    truth = traj.loc[nav["t_s"], list(C.ENU_COLUMNS)].to_numpy()
    est = truth + nav[list(C.NAV_POS_ERR)].to_numpy()
    np.testing.assert_allclose(ell.array("Ellipsoids3D:centers"), est, rtol=1e-6, atol=1e-3)
    up = descent_file["rec"].entity("descent/nav/east_m/plus_sigma").array("Scalars:scalars")
    np.testing.assert_array_equal(up, 3.0 * nav["sigma_east_m"].to_numpy())


def test_moon_view_site_on_the_sphere(descent_file):
    """The touchdown point (ENU origin, up = 0) lies at R + datum from the Moon's centre."""
    pf = descent_file["rec"].entity("descent/moon/lander").array("Points3D:positions")
    traj = descent_file["traj"]
    r = np.linalg.norm(pf, axis=1)
    h_ref = R_MOON_SPHERE_M + DATUM_M + traj["up_m"].to_numpy()
    # straight-line ENU vs sphere: a point at horizontal distance d is d^2 / 2R higher
    d2 = traj["east_m"].to_numpy() ** 2 + traj["north_m"].to_numpy() ** 2
    assert np.max(np.abs(r - (h_ref + d2 / (2 * R_MOON_SPHERE_M)))) < 0.5  # float32 at 1.7e6 m: 0.06 m, + d^4 terms
    site = np.asarray(descent_file["rec"].entity("descent/moon/site").static["Points3D:positions"])[0]
    lat, lon = np.degrees(np.arcsin(site[2] / np.linalg.norm(site))), np.degrees(np.arctan2(site[1], site[0]))
    # float32 spacing at 1.7e6 m is 0.125 m = 4e-6 deg of arc
    assert abs(lat - SITE[0]) < 1e-5 and abs(lon - SITE[1]) < 1e-5


def test_same_input_recorded_twice_compares_equal(tmp_path, terrain):
    traj, nav = _traj(n=101), _nav(_traj(n=101))
    a, b, c = tmp_path / "a.rrd", tmp_path / "b.rrd", tmp_path / "c.rrd"
    for p in (a, b):
        R.write_descent(p, traj, EVENTS, terrain, nav, recording_name="rep", run_id=3, max_triangles=2000)
    res = R.compare_rrd(a, b)
    assert res.returncode == 0, res.stderr[-2000:]
    traj2 = traj.copy()
    traj2.loc[50, "mass_kg"] += 1e-3  # compare has a small relative float tolerance (1e-9 kg passes)
    R.write_descent(c, traj2, EVENTS, terrain, nav, recording_name="rep", run_id=3, max_triangles=2000)
    assert R.compare_rrd(a, c).returncode != 0  # the comparison can fail


def test_strict_mode_and_input_errors(tmp_path):
    s = R.open_stream(R.APP_DESCENT, "strict", 0, path=tmp_path / "s.rrd")
    try:
        assert rr.strict_mode()
        with pytest.raises(ValueError):
            rr.Points3D(positions=[[1.0, 2.0]])  # 2-D points for a 3-D archetype
        with pytest.raises(ValueError):  # 2 times, 3 values
            send(s, "x", duration_index([0.0, 1.0]), rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]))
        with pytest.raises(ValueError, match="up_m"):
            R.record_descent(s, _traj().drop(columns="up_m"))
        bad = _traj()
        bad.loc[3, "east_m"] = np.nan
        with pytest.raises(ValueError, match="east_m"):
            R.record_descent(s, bad)
        with pytest.raises(ValueError, match="err_"):
            R.record_descent(s, _traj(), nav_df=pd.DataFrame({"t_s": [0.0], "x": [1.0]}))
        with pytest.raises(ValueError, match="unknown key"):
            R.record_descent(s, _traj(), terrain={"dem": None})
        with pytest.raises(ValueError, match="shape"):
            G.terrain_mesh(_bumpy(10, 1.0), np.ones((3, 3), bool))
    finally:
        R.close(s)


# ---------------------------------------------------------------------------- rendezvous
def _circular(r_m, t, phase=0.0, incl=0.0):
    n = math.sqrt(4.9028e12 / r_m ** 3)
    th = n * t + phase
    x, y = r_m * np.cos(th), r_m * np.sin(th)
    v = r_m * n
    return pd.DataFrame({"t_tdb_s": t, "x_mci_m": x, "y_mci_m": y * math.cos(incl), "z_mci_m": y * math.sin(incl),
                         "vx_mci_mps": -v * np.sin(th), "vy_mci_mps": v * np.cos(th) * math.cos(incl),
                         "vz_mci_mps": v * np.cos(th) * math.sin(incl)})


def test_rendezvous_recording(tmp_path):
    from lunarmc.timescales import tdb_s_to_utc

    t = 8.0e8 + np.arange(0.0, 20000.0, 20.0)
    asc = _circular(1.80e6, t - t[0])
    asc["t_tdb_s"] = t
    orb = _circular(1.9374e6, t - t[0], phase=0.3)
    orb["t_tdb_s"] = t
    man = [{"index": 1, "t_tdb_s": t[100], "dv_rtn_mps": [0.0, 10.0, 0.0], "rev": 1, "u_deg": 30.0},
           {"index": 2, "t_tdb_s": t[400] + 7.0, "dv_rtn_mps": [1.0, 2.0, -3.0]},
           {"index": 3, "time_utc": tdb_s_to_utc(float(t[700]), 6), "dv_r_mps": 0.0, "dv_t_mps": 0.0, "dv_n_mps": 1.0}]
    arcs = [{"t_aos": t[50] + 3.0, "t_los": t[150], "station": "Kashi"}, {"t_aos": t[380], "t_los": t[420], "station": "Jiamusi"}]
    rel = pd.DataFrame({"t_tdb_s": t, "radial_m": -1e4 + 0 * t, "along_m": 5e4 * (1 - (t - t[0]) / 2e4),
                        "cross_m": 10 * np.sin(t / 1e3)})
    el = pd.DataFrame({"t_tdb_s": t, "a_m": 1.8e6 + 0 * t, "u_deg": np.mod(np.degrees((t - t[0]) * 1e-3), 360)})
    plan = {"strategy": "fixed_u", "total_dv_mps": 13.9, "converged": True,
            "maneuvers": [{"index": 1, "rev": 1, "u_deg": 30.0, "dv_rtn_mps": [0, 10, 0], "dv_mps": 10.0}],
            "aim_miss": {"along_km": 0.001}}
    path = tmp_path / "rdv.rrd"
    R.write_rendezvous(path, plan, {"ascender": asc, "orbiter": orb}, man, arcs, rel,
                       {"ascender": el, "orbiter": el}, recording_name="plan", run_id=0)
    assert R.verify_rrd(path).returncode == 0
    rec = R.read_rrd(path)
    for name, df in (("ascender", asc), ("orbiter", orb)):
        v = rec.entity(f"rendezvous/mci/vehicles/{name}")
        assert v.n_rows == len(df)
        np.testing.assert_array_equal(v.array("Points3D:positions"), df[list(C.MCI_COLUMNS)].to_numpy().astype(np.float32))
        assert np.max(np.abs(v.seconds() - (t - t[0]))) < 1e-9
    # delta-v of M1 (pure along-track on a circular orbit) is along the velocity: independent of frames.rtn_matrix
    dv = np.asarray(rec.entity("rendezvous/mci/maneuver_dv").static["Arrows3D:vectors"], float) / 2000.0
    vdir = asc.loc[100, ["vx_mci_mps", "vy_mci_mps", "vz_mci_mps"]].to_numpy(float)
    np.testing.assert_allclose(dv[0], 10.0 * vdir / np.linalg.norm(vdir), atol=1e-5)
    assert abs(np.linalg.norm(dv[1]) - math.sqrt(14.0)) < 1e-5  # rotation keeps |dv|
    # M3 given in UTC: converted to TDB s, placed on the orbit at t[700] (UTC rounded to 1 us: < 2 mm)
    pos = np.asarray(rec.entity("rendezvous/mci/maneuvers").static["Points3D:positions"], float)
    np.testing.assert_allclose(pos[2], asc.loc[700, list(C.MCI_COLUMNS)].to_numpy(float), atol=0.2)  # float32 at 1.8e6 m
    np.testing.assert_allclose(dv[2], [0.0, 0.0, 1.0], atol=1e-6)  # orbit normal of an equatorial orbit
    strips = rec.entity("rendezvous/mci/tracking").static["LineStrips3D:strips"]
    assert len(strips) == 2
    rr_ = np.linalg.norm(np.asarray(strips[0]), axis=1)
    assert np.all(np.abs(rr_ - 1.80e6) < 1.80e6 * (1 - math.cos(0.5 * 20 * math.sqrt(4.9028e12 / 1.8e6 ** 3))) + 0.5)
    ev = rec.entity("rendezvous/events")
    assert ev.n_rows == 3 + 4  # maneuvers + AOS/LOS
    lv = rec.entity("rendezvous/lvlh/ascender")
    np.testing.assert_array_equal(lv.array("Points3D:positions"), rel[list(C.LVLH_COLUMNS)].to_numpy().astype(np.float32))
    for c in ("a_m", "u_deg"):
        for veh in ("ascender", "orbiter"):
            np.testing.assert_array_equal(rec.entity(f"rendezvous/elements/{c}/{veh}").array("Scalars:scalars"), el[c].to_numpy())
    assert "fixed_u" in rec.entity("rendezvous/plan").static["TextDocument:text"][0]
    with pytest.raises(ValueError, match="outside"):
        R.write_rendezvous(tmp_path / "bad.rrd", None, {"ascender": asc}, [{"t_tdb_s": 0.0, "dv_rtn_mps": [0, 1, 0]}])


# ---------------------------------------------------------------------------- Monte Carlo
def test_montecarlo_recording(tmp_path, terrain):
    from lunarmc.analysis.statistics import covariance_ellipse

    rng = np.random.default_rng(5)
    n = 40
    x, y = rng.normal(30, 4, n), rng.normal(-20, 2, n) + 0.5 * rng.normal(0, 4, n)
    status = np.where(np.arange(n) % 13 == 5, "crash", "ok")
    runs = pd.DataFrame({"run_id": np.arange(n)[::-1], "seed": 1000 + np.arange(n), "fuel_kg": rng.normal(1500, 20, n),
                         "safe": status == "ok", "status": status, "east_m": x, "north_m": y})
    lp = runs[["run_id", "east_m", "north_m", "status"]]
    ell = covariance_ellipse(x, y, 3.0)
    samples = {int(i): _traj(n=301, seed=int(i), scale=1 + 0.01 * i) for i in (0, 1, 2)}
    worst = {"fuel": {"traj_df": _traj(n=201, seed=9), "events": EVENTS, "run_id": 17, "metric": "fuel_kg"},
             "touchdown dispersion": {"traj_df": _traj(n=151, seed=4), "nav_df": _nav(_traj(n=151, seed=4), 3)}}
    path = tmp_path / "mc.rrd"
    R.write_montecarlo(path, runs, lp, {"3sigma": ell}, samples, worst, terrain=terrain, max_triangles=4000,
                       recording_name="study", run_id="s1")
    assert R.verify_rrd(path).returncode == 0
    rec = R.read_rrd(path)
    tab = rec.entity("montecarlo/runs")
    assert tab.n_rows == n and set(tab.times) == {R.RUN_TIMELINE}
    np.testing.assert_array_equal(tab.times[R.RUN_TIMELINE], np.arange(n))
    order = np.argsort(runs["run_id"].to_numpy())
    np.testing.assert_array_equal(tab.array("fuel_kg"), runs["fuel_kg"].to_numpy()[order])
    assert [v[0] for v in tab.columns["status"]] == list(runs["status"].to_numpy()[order])
    assert [v[0] for v in tab.columns["safe"]] == list(runs["safe"].to_numpy()[order])
    assert rec.entity("montecarlo/metrics/fuel_kg").n_rows == n
    pts = rec.entity("montecarlo/local/landing/points").static_array("Points3D:positions")
    assert pts.shape == (n, 3)
    np.testing.assert_array_equal(pts[:, :2], np.column_stack([x, y]).astype(np.float32))
    zref = terrain["fine"].height_at(x, y) - DATUM_M - (x ** 2 + y ** 2) / (2 * R_MOON_SPHERE_M)
    np.testing.assert_allclose(pts[:, 2], zref, atol=1e-4)
    cur = rec.entity("montecarlo/local/landing/current")
    np.testing.assert_array_equal(cur.array("Points3D:positions")[:, :2], np.column_stack([x, y])[order].astype(np.float32))
    # ellipse boundary: Mahalanobis radius 3 for every point (reference: the sample covariance)
    b = np.asarray(rec.entity("montecarlo/local/landing/ellipse/3sigma").static["LineStrips3D:strips"][0], float)
    d = b[:, :2] - np.asarray(ell.centre)
    m = np.sqrt(np.einsum("ij,ij->i", d, np.linalg.solve(ell.cov, d.T).T))
    assert np.max(np.abs(m - 3.0)) < 1e-5
    assert len(rec.entity("montecarlo/local/trajectories").static["LineStrips3D:strips"]) == 3
    assert rec.entity("montecarlo/worst/fuel/local/lander").n_rows == 201
    assert rec.entity("montecarlo/worst/fuel/events").n_rows == len(EVENTS)
    assert rec.entity("montecarlo/worst/touchdown_dispersion/local/nav_covariance").n_rows == 51
    assert "worst case **fuel**" in rec.entity("montecarlo/summary").static["TextDocument:text"][0]
    with pytest.raises(ValueError, match="duplicate"):
        R.write_montecarlo(tmp_path / "dup.rrd", pd.DataFrame({"run_id": [1, 1]}), lp)


# ------------------------------------------------------------------------------ live / io
def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the --save server writes none
def test_live_stream_reaches_a_viewer_server(rerun_server):
    """A headless ``rerun --save`` server stands in for the viewer; the streamed run arrives."""
    url, stop = rerun_server
    s = R.open_stream(R.APP_DESCENT, "live", 0, connect_url=url)
    live = R.DescentLive(s)
    traj = _traj(n=60)
    for row in traj.to_dict("records"):
        live.sample(row)
    live.event(150.0, "approach")
    live.finish()
    R.close(s)
    out = stop()
    rec = R.read_rrd(out)
    lander = rec.entity("descent/local/lander")
    assert lander.n_rows == 60
    np.testing.assert_array_equal(lander.array("Transform3D:translation"),
                                  traj[list(C.ENU_COLUMNS)].to_numpy().astype(np.float32))
    assert rec.entity("descent/series/height_m").n_rows == 60
    assert rec.entity("descent/events").n_rows == 1


def test_load_hazard_geotiff_round_trip(tmp_path):
    from lunarmc.terrain import write_hazard_geotiff

    dem = _bumpy(40, 2.0)
    rng = np.random.default_rng(1)
    slope = rng.uniform(0, 15, dem.shape)
    slope[:2] = np.nan
    maps = {"slope_deg": slope, "roughness_m": rng.uniform(0, 0.3, dem.shape), "clearance_m": rng.uniform(0, 9, dem.shape),
            "safe": np.isfinite(slope) & (slope < 8)}
    p = write_hazard_geotiff(tmp_path / "haz.tif", dem, maps)
    got = R.load_hazard_geotiff(p)
    np.testing.assert_array_equal(got["safe"], maps["safe"])
    np.testing.assert_array_equal(got["evaluable"], np.isfinite(slope))
    np.testing.assert_allclose(got["slope_deg"], slope.astype(np.float32), equal_nan=True)
    mesh = G.terrain_mesh(dem, got, 1000, DATUM_M)
    assert mesh.colors.shape == (mesh.vertices.shape[0], 3)


def test_no_viewer_gives_a_clear_error_and_a_complete_file(tmp_path):
    """--connect without a viewer: ConnectionError naming the fix; the file sink still gets its footer."""
    port = _free_port()  # nothing listens there
    path = tmp_path / "nv.rrd"
    with pytest.raises(ConnectionError, match="start one with `rerun`"):
        R.write_descent(path, _traj(n=30), connect_url=f"rerun+http://127.0.0.1:{port}/proxy")
    assert R.verify_rrd(path).returncode == 0
    assert R.read_rrd(path).entity("descent/local/lander").n_rows == 30

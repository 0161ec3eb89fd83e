"""One fine DEM per coarse candidate (``terrain.fine_per_coarse_site``).

:mod:`lunarmc.descent.simulate` (``DescentTerrain.fine_dems``, ``fine_candidates_array``,
``fine_dem_for_candidate``), the fine selection by group in
:func:`lunarmc.core.descent.phase_begin`, the touchdown safety of
:mod:`lunarmc.descent.montecarlo` and the altimeter terrain of
:mod:`lunarmc.navigation.descent`.

Config ``config/reference_problem.yaml`` (point mass: fast) with small synthetic DEMs: a
400 px coarse DEM at 1 m (8 candidates, 40 m apart) and a 300 px fine DEM at 0.1 m (30 m
wide) around each candidate, so the fine DEMs do not overlap. References: the single-DEM
terrain of before the change (bit-identical nominal), an independent numpy least-squares
footprint fit (touchdown slope/roughness), the DEM read back from GeoTIFF (same fine DEMs
from file), ``Dem.height_at`` with an exact root find (altimeter range on the switched DEM).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from lunarmc.core import descent as kd
from lunarmc.core import navigation as kn
from lunarmc.descent import montecarlo as mc
from lunarmc.descent import simulate as sim
from lunarmc.errors import ConfigError

from conftest import load_cfg  # noqa: E402

SEED = 7
N_CAND = 8


def _terrains(seed=SEED):
    """(single-DEM terrain as before the change, the same with a fine DEM per candidate)."""
    from lunarmc.terrain import generate_coarse_dem, generate_fine_dem, select_sites

    c = generate_coarse_dem(seed, n_px=400, pixel_m=1.0).dem
    cs = select_sites(c, n_candidates=N_CAND, nadir_xy_m=(0.0, 0.0))
    best = cs.candidates[0]
    f = generate_fine_dem(c, (best.x_m, best.y_m), seed + 1, n_px=300, pixel_m=0.1).dem
    fs = select_sites(f, n_candidates=8, nadir_xy_m=(best.x_m, best.y_m))
    dems, sels = [f], [fs]
    for k, ck in enumerate(cs.candidates[1:], start=1):
        d = sim.fine_dem_for_candidate(c, (ck.x_m, ck.y_m), seed, k, like=f)
        dems.append(d)
        sels.append(select_sites(d, n_candidates=8, nadir_xy_m=(ck.x_m, ck.y_m)))
    single = sim.DescentTerrain(c, f, cs, fs, {"test": "one fine DEM"})
    multi = sim.DescentTerrain(c, f, cs, fs, {"test": "fine DEM per coarse candidate"}, dems, sels)
    return single, multi


@pytest.fixture(scope="module")
def setups():
    cfg = load_cfg("reference_problem.yaml")
    single, multi = _terrains()
    return cfg, single, multi, sim.build_setup(cfg, terrain=single), sim.build_setup(cfg, terrain=multi)


def _forced(setup, avoid=(0,)):
    """The setup with the coarse candidates ``avoid`` made unattractive (score - 1e6)."""
    cc = setup.cand_c.copy()
    for i in avoid:
        cc[i, kd.C_SCORE] -= 1e6
    return dataclasses.replace(setup, cand_c=cc)


def _lstsq_footprint(dem, x, y, radius_m=2.4):
    """Independent footprint fit: numpy lstsq plane over the pixel centres within the disk
    (same membership rule as the selector: centre distance <= radius + 1e-6 px^2)."""
    xc, yc = dem.x_centres(), dem.y_centres()
    X, Y = np.meshgrid(xc, yc)
    p = dem.pixel_m
    m = ((X - x) / p) ** 2 + ((Y - y) / p) ** 2 <= (radius_m / p) ** 2 + 1e-6
    A = np.column_stack([np.ones(m.sum()), X[m] - x, Y[m] - y])
    z = dem.heights[m]
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    slope = math.degrees(math.atan(math.hypot(coef[1], coef[2])))
    return slope, float(np.max(np.abs(z - A @ coef)))


def test_layout_and_nominal_bit_identical(setups):
    # Candidate 0's rows are the old candidate array (first 7 columns, group 0) and the
    # nominal (perfect navigation) flight is bit-identical to the single-DEM terrain:
    # the other groups are never considered when coarse candidate 0 is selected.
    cfg, single, multi, s1, s2 = setups
    assert kd.N_CAND == 8 and kd.C_GROUP == 7
    assert s2.cand_f.shape == (sum(len(sel.candidates) for sel in multi.fine_selections), kd.N_CAND)
    g = s2.cand_f[:, kd.C_GROUP]
    assert np.all(np.diff(g) >= 0) and set(g.astype(int)) == set(range(N_CAND))
    np.testing.assert_array_equal(s2.cand_f[g == 0], s1.cand_f)
    np.testing.assert_array_equal(s2.cand_c, s1.cand_c)
    np.testing.assert_array_equal(s2.gp, s1.gp)
    r1, r2 = sim.simulate(s1), sim.simulate(s2)
    assert r1.status == r2.status == "ok"
    np.testing.assert_array_equal(r1.rows, r2.rows)
    np.testing.assert_array_equal(r1.ev, r2.ev)
    assert r1.fuel_kg == r2.fuel_kg
    assert int(r2.gs[kd.GS_COARSE_I]) == 0 and int(r2.gs[kd.GS_FINE_I]) == int(r1.gs[kd.GS_FINE_I]) >= 0


@pytest.mark.parametrize("avoid", [(0,), (0, 1, 2)])
def test_forced_coarse_site_gets_fine_avoidance_on_its_dem(setups, avoid):
    # Candidate 0 (and more) unattractive: the coarse phase picks another site j; the fine
    # phase must select a fine site of j's own DEM (before the change: none, -1) and land
    # inside that DEM, where the touchdown slope/roughness are evaluated.
    cfg, single, multi, s1, s2 = setups
    s = _forced(s2, avoid)
    res = sim.simulate(s)
    assert res.status == "ok", sim.phases_summary(s, res)
    j = int(res.gs[kd.GS_COARSE_I])
    fi = int(res.gs[kd.GS_FINE_I])
    assert j not in avoid and j > 0 and fi >= 0
    dem, sel = multi.fine_for(j)
    f = sel.candidates[fi]
    fx, fy = s.site.pa_to_map(res.gs[kd.GS_FINE:kd.GS_FINE + 3])
    # the hover point is the fine candidate's map point (map_to_pa/pa_to_map round trip 1e-6 m)
    assert math.hypot(fx - f.x_m, fy - f.y_m) < 1e-6
    td = sim._touchdown(s, res)
    b = dem.bounds
    assert b[0] <= td["x_m"] <= b[2] and b[1] <= td["y_m"] <= b[3]
    # not inside candidate 0's fine DEM (old code fell back to the coarse DEM there)
    b0 = multi.fine.bounds
    assert not (b0[0] <= td["x_m"] <= b0[2] and b0[1] <= td["y_m"] <= b0[3])
    # on the fine site: the 4 m fall from rest drifts < 1 cm (as test_lands_on_the_selected_sites)
    assert math.hypot(td["x_m"] - f.x_m, td["y_m"] - f.y_m) < 0.1
    # touchdown terrain = independent lstsq fit on j's fine DEM; the kernel solves the same
    # 3x3 normal equations by Cramer's rule: agreement to rounding (1e-9 deg / m)
    slope, rough = _lstsq_footprint(dem, td["x_m"], td["y_m"])
    assert td["slope_deg"] == pytest.approx(slope, abs=1e-9)
    assert td["roughness_m"] == pytest.approx(rough, abs=1e-9)
    assert td["terrain_evaluable"] and td["safe"]
    # the nominal summary names the site of j's selection
    assert sim._sites(s, res)["fine"]["x_m"] == f.x_m


def test_montecarlo_metrics_use_the_runs_fine_dem(setups):
    # The adapter's touchdown safety (prepare_context -> _metrics) on the forced run: the
    # same numbers as the independent fit on the selected coarse site's fine DEM.
    cfg, single, multi, s1, s2 = setups
    try:
        ctx = mc.prepare_context(cfg, "perfect", terrain=multi)
        assert sorted(ctx.safety["fine_by_coarse"]) == list(range(N_CAND))
        s = _forced(ctx.setup)
        res = sim.simulate(s, record=False)
        m = mc._metrics(ctx, res)
    finally:
        mc.clear_cache()
    j = int(m["coarse_site_index"])
    assert j > 0 and m["fine_site_index"] >= 0
    slope, rough = _lstsq_footprint(multi.fine_dems[j], m["landing_east_m"], m["landing_north_m"])
    assert m["touchdown_slope_deg"] == pytest.approx(slope, abs=1e-9)
    assert m["touchdown_roughness_m"] == pytest.approx(rough, abs=1e-9)
    assert m["safe_landing"]


def test_filter_run_on_another_coarse_site(setups):
    # EKF in the loop, coarse candidate 0 unattractive: the run picks j > 0 and the fine
    # phase selects a site (fine_site_index >= 0); after the coarse selection the altimeter
    # terrain is j's fine DEM: a nadir ray from 40 m above its centre hits it at the range
    # an exact root find on the world geometry gives (Dem.height_at; 1e-4 m as in
    # test_navigation_descent).
    from lunarmc.navigation import descent as nd
    from lunarmc.navigation.sensors import SensorErrors

    cfg, single, multi, s1, s2 = setups
    s = _forced(s2)
    rng = np.random.default_rng(11)
    res, nav = nd.simulate_filtered(s, sensor_errors=SensorErrors.sample(rng), rng=rng, record=False)
    j = int(res.gs[kd.GS_COARSE_I])
    assert j > 0 and int(res.gs[kd.GS_FINE_I]) >= 0
    assert res.status == "ok", sim.phases_summary(s, res)
    terr = nd._context(s).terrain_for(j)
    dem = multi.fine_dems[j]
    assert terr.grid_f.shape == dem.shape and terr.grid_c is nd._context(s).terrain.grid_c
    np.testing.assert_array_equal(terr.grid_f, dem.heights)
    site = s.site
    t = s.t0_tdb_s + 100.0
    cx, cy = 0.5 * (dem.bounds[0] + dem.bounds[2]), 0.5 * (dem.bounds[1] + dem.bounds[3])
    h0 = float(dem.height_at(cx, cy)) - site.elevation_m
    p_pa = site.map_to_pa(cx + 0.37, cy - 0.21, h0 + 40.0)
    d_pa = -p_pa / np.linalg.norm(p_pa)
    rho, *_, kind, he, hn = kn.terrain_range(t, *site.pa_to_mci(t, p_pa), *site.pa_to_mci(t, d_pa), s.gp,
                                              terr.grid_f, terr.grid_c, terr.tpar, 0.0)

    def f(sv):
        q = p_pa + sv * d_pa
        mx, my = site.pa_to_map(q)
        return float(np.linalg.norm(q)) - (site.r_sphere_m + float(dem.height_at(mx, my)))

    assert kind == kn.HIT_FINE
    assert rho == pytest.approx(brentq(f, 20.0, 60.0, xtol=1e-10), abs=1e-4)


def test_fine_dems_from_files_equal_the_in_memory_ones(tmp_path):
    # A job reading the terrain stage's GeoTIFFs (float32) must build the same fine DEMs
    # for k >= 1 as the in-memory generation: bit-identical heights (the generator works on
    # the float32-rounded coarse heights in both cases). Candidate 0 is the file itself.
    from lunarmc.terrain import generate_coarse_dem, generate_fine_dem, read_dem, select_sites
    from lunarmc.terrain.dem import write_dem_geotiff

    cfg = load_cfg("reference_problem.yaml")
    site = cfg["descent"]["site"]
    c = generate_coarse_dem(SEED, n_px=400, pixel_m=1.0, site_lat_deg=site["lat_deg"],
                            site_lon_deg=site["lon_deg"]).dem
    cs = select_sites(c, nadir_xy_m=(0.0, 0.0))
    f = generate_fine_dem(c, (cs.candidates[0].x_m, cs.candidates[0].y_m), SEED + 1, n_px=300).dem
    write_dem_geotiff(tmp_path / "c.tif", c)
    write_dem_geotiff(tmp_path / "f.tif", f)
    cfg["terrain"].update(coarse_dem=str(tmp_path / "c.tif"), fine_dem=str(tmp_path / "f.tif"),
                          fine_per_coarse_site=3, seed=SEED)
    t = sim.terrain_for_descent(cfg, site["lat_deg"], site["lon_deg"])
    assert len(t.fine_dems) == 3 and t.fine_dems[0] is t.fine
    np.testing.assert_array_equal(t.fine.heights, read_dem(tmp_path / "f.tif").heights)
    assert t.fine_selections[1].maps is None and t.fine_selection.maps is not None
    cs_file = t.coarse_selection
    for k in (1, 2):
        ck = cs_file.candidates[k]
        mem = sim.fine_dem_for_candidate(c, (ck.x_m, ck.y_m), SEED, k, like=f)
        np.testing.assert_array_equal(t.fine_dems[k].heights, mem.heights)
        assert t.fine_dems[k].bounds == mem.bounds
        t.fine_dems[k].require_covers(ck.x_m, ck.y_m, 10.0)
        # and its selection was made with the candidate as nadir
        assert t.fine_selections[k].settings["nadir_xy_m"] == [ck.x_m, ck.y_m]
    # the hazard maps of a dropped selection are recomputed on demand (same candidates)
    sel = t.fine_selection_maps(1)
    assert sel.maps is not None and sel.table() == t.fine_selections[1].table()


def test_config_key_is_checked():
    from lunarmc.config import validate_config

    cfg = load_cfg("reference_problem.yaml", ["terrain.fine_per_coarse_site=3"])
    assert cfg["terrain"]["fine_per_coarse_site"] == 3
    assert load_cfg("reference_problem.yaml")["terrain"]["fine_per_coarse_site"] is None
    bad = load_cfg("reference_problem.yaml")
    bad["terrain"]["fine_per_coarse_site"] = 9
    with pytest.raises(ValueError, match="fine_per_coarse_site"):
        validate_config(bad)
    with pytest.raises(ConfigError, match="fine_per_coarse_site"):
        sim.terrain_for_descent({"terrain": {"fine_per_coarse_site": 0}}, 44.12, -19.51)


def test_live_view_shows_the_fine_dem_of_the_selected_coarse_site(setups, tmp_path):
    """`record --connect` of a run that diverts to coarse site j: the streamed fine mesh is
    replaced by site j's DEM when the run selects it (vertex positions read back: the mesh
    footprint covers j's DEM, not candidate 0's)."""
    from lunarmc import recording as R
    from lunarmc.recording.live import DescentLive, DescentViewObserver

    _cfg, _single, _multi, _s1, s_multi = setups
    forced = _forced(s_multi)
    out = tmp_path / "live.rrd"
    stream = R.open_stream(R.APP_DESCENT, "live fine", 0, path=out)
    live = DescentLive(stream, terrain={"coarse": forced.terrain.coarse, "fine": forced.terrain.fine})
    obs = DescentViewObserver(forced, live)
    res = sim.simulate(forced, observer=obs, record_every=1)
    live.finish()
    R.close(stream)
    j = int(res.gs[kd.GS_COARSE_I])
    assert res.status == "ok" and j > 0 and obs.coarse_index == j
    v = R.read_rrd(out).entity("descent/local/terrain/fine").static_array("Mesh3D:vertex_positions")
    dem_j, _ = forced.terrain.fine_for(j)
    x, y = dem_j.x_centres(), dem_j.y_centres()
    pad = 2 * dem_j.pixel_m
    assert x.min() - pad <= v[:, 0].min() and v[:, 0].max() <= x.max() + pad
    assert y.min() - pad <= v[:, 1].min() and v[:, 1].max() <= y.max() + pad


def test_sites_figure_shows_the_selected_coarse_sites_fine_dem(setups, tmp_path, monkeypatch):
    """`descent nominal`'s sites.png: the right panel is the fine DEM of the coarse site the
    run selected (image extent = that DEM's bounds), with its own hazard map."""
    import matplotlib.figure

    from lunarmc.descent.figures import plot_sites

    _cfg, _single, _multi, _s1, s_multi = setups
    forced = _forced(s_multi)
    res = sim.simulate(forced)
    j = int(res.gs[kd.GS_COARSE_I])
    assert j > 0
    seen = {}

    def grab(fig, path, *a, **k):
        seen["extents"] = [ax.images[0].get_extent() for ax in fig.axes if ax.images]
        Path(path).write_bytes(b"")  # the (atomic) writer renames what savefig wrote

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", grab)
    plot_sites(forced, res, sim.trajectory_table(forced, res), tmp_path / "sites.png")
    dem_j, _ = forced.terrain.fine_for(j)
    b = dem_j.bounds
    assert np.allclose(seen["extents"][1], (b[0], b[2], b[1], b[3]))

"""``lunarmc record``: fly (or re-fly) a run and write or stream its Rerun recording."""

from __future__ import annotations

import copy
import tempfile
from pathlib import Path
from typing import Mapping

from lunarmc.errors import InputError


def _url(connect):
    from lunarmc.recording import DEFAULT_URL

    if connect is None:
        return None
    return DEFAULT_URL if connect is True else str(connect)


def _descent_nominal_kwargs(cfg: Mapping, nominal_dir: Path | None) -> dict:
    from lunarmc.recording.inputs import load_descent_dir

    if nominal_dir is None:
        from lunarmc.descent.simulate import run_nominal

        c = copy.deepcopy(dict(cfg))
        c["descent"]["optimal"]["enabled"] = False  # the recording needs the flight, not the optimum
        c["descent"]["output"]["figures"] = False
        nominal_dir = Path(tempfile.mkdtemp(prefix="lunarmc-record-"))
        run_nominal(c, nominal_dir)
    d = Path(nominal_dir)
    dems = [d / "dem_2400m.tif", d / "dem_100m.tif"]
    kw = load_descent_dir(d, *(p if p.is_file() else None for p in dems))
    kw["thrust_max_n"] = float(cfg["descent"]["vehicle"]["thrust_max_n"])
    nav = d / "navigation.parquet"
    if nav.is_file():
        from lunarmc.tables import read_table

        kw["nav_df"], _ = read_table(nav)
    return kw


def record(cfg: Mapping, mission: str, run: int | None = None, scenario: str | None = None, out=None,
           connect=None, nominal_dir=None, pace: float = 0.0) -> dict:
    """Record the nominal (``run=None``) or Monte Carlo run ``run`` of ``mission``.

    With ``connect`` (a viewer URL, or True for the default local viewer address) the run is
    streamed to the viewer while it flies (:func:`lunarmc.recording.live.stream_descent`,
    :func:`lunarmc.recording.live_rendezvous.stream_rendezvous_run`), at most ``pace`` mission
    seconds per wall-clock second if ``pace`` > 0. With ``out`` the recording is (also)
    written to that ``.rrd`` file.
    """
    from lunarmc import recording as R

    if mission not in ("descent", "rendezvous"):
        raise InputError(f"record: unknown mission {mission!r} (expected descent or rendezvous)")
    url = _url(connect)
    info: dict = {}
    if url is not None:
        if mission == "descent":
            from lunarmc.recording.live import stream_descent

            info = stream_descent(cfg, run, scenario, url, pace)
        else:
            from lunarmc.recording.live_rendezvous import stream_rendezvous_run

            info = stream_rendezvous_run(cfg, run, scenario, url, pace)
        if out is None:
            return info
    what = "nominal" if run is None else f"run {run}"
    if mission == "descent":
        if run is None:
            kw = _descent_nominal_kwargs(cfg, Path(nominal_dir) if nominal_dir else None)
            R.write_descent(out, recording_name="descent nominal", run_id=0, **kw)
        else:
            kw = descent_run_kwargs(cfg, run, scenario)
            R.write_descent(out, recording_name=f"descent run {run}", run_id=run, **kw)
    else:
        kw = rendezvous_run_kwargs(cfg, run, scenario)
        R.write_rendezvous(out, recording_name=f"rendezvous {what}", run_id=run or 0, **kw)
    return {**info, "what": info.get("what", what), "url": url}


def _scenario(cfg: Mapping, mission: str, scenario: str | None, nominal: bool):
    """The scenario to re-fly; for the nominal, a one-at-a-time design whose run 0 has every source off."""
    import dataclasses

    from lunarmc.mc import runner

    cands = [s for s in runner.scenarios(cfg) if s.mission == mission and (scenario is None or s.name == scenario)]
    if nominal:
        base = cands[0] if cands else runner.Scenario(name=f"{mission}_nominal", mission=mission, runs=1,
                                                       sampler="oat", navigation="perfect", chunks=1, overrides=(),
                                                       saltelli_n_base=2, oat_k_sigma=3.0, series_runs=1)
        return dataclasses.replace(base, sampler="oat", navigation="perfect")
    if not cands:
        raise InputError(f"record: no Monte Carlo scenario of mission {mission!r}"
                         + (f" named {scenario!r}" if scenario else ""))
    return cands[0]


def fly_run(cfg: Mapping, mission: str, run: int | None, scenario: str | None, observer=None) -> tuple:
    """Re-fly run ``run`` of a scenario of ``mission`` (``None``: the nominal, run 0 of a
    one-at-a-time design with every source off) as the Monte Carlo runner does, telling
    ``observer`` of it as it flies; returns ``(scenario, table row, result)``."""
    from lunarmc.mc import runner

    sc = _scenario(cfg, mission, scenario, run is None)
    rid = 0 if run is None else int(run)
    n = runner.total_runs(cfg, sc)
    if not 0 <= rid < n:
        raise InputError(f"record: run {rid} is outside 0..{n - 1} of scenario {sc.name!r}")
    table, results, _units = runner.run_runs(cfg, sc, [rid], progress=False, observer=observer)
    return sc, table.iloc[0], results[0]


def _fly(cfg: Mapping, mission: str, run: int | None, scenario: str | None) -> tuple:
    sc, _row, res = fly_run(cfg, mission, run, scenario)
    if res.get("series") is None:
        raise InputError(f"record: run {0 if run is None else run} of {sc.name!r} produced no time series "
                         f"({res.get('reason', '')})")
    return sc, res


def descent_run_kwargs(cfg: Mapping, run: int, scenario: str | None = None) -> dict:
    """record_descent arguments for Monte Carlo run ``run``, re-flown from its seed.

    The fine terrain (mesh and hazard maps) is the fine DEM of the run's selected coarse
    site (:meth:`lunarmc.descent.simulate.DescentTerrain.run_fine`)."""
    from lunarmc.descent.montecarlo import cached_setup

    def hazard_arrays_from_selection(sel):
        m = sel.maps
        return {"slope_deg": m.slope_deg, "roughness_m": m.roughness_m, "clearance_m": m.clearance_m,
                "safe": m.safe, "evaluable": m.evaluable}

    sc, res = _fly(cfg, "descent", run, scenario)
    series = res["series"]
    setup = cached_setup(cfg)
    t = setup.terrain
    terrain = None
    if t is not None:
        # the fine DEM of the run's coarse site (candidate 0's if that site has none)
        ci = (res.get("metrics") or {}).get("coarse_site_index")
        ci = int(ci) if ci is not None and ci == ci else 0
        if t.fine_for(ci)[0] is None:
            ci = 0
        fine_sel = t.fine_selection_maps(ci)
        terrain = {"coarse": t.coarse, "fine": t.fine_for(ci)[0],
                   "hazard_coarse": hazard_arrays_from_selection(t.coarse_selection),
                   "hazard_fine": hazard_arrays_from_selection(fine_sel)}
    nav_cols = [c for c in series.columns if c.startswith(("err_", "sigma_", "cov_"))]
    nav = series[["t_s", *nav_cols]].dropna() if nav_cols else None
    return {"traj_df": series, "events": res.get("events"), "terrain": terrain,
            "nav_df": nav if nav is not None and len(nav) else None,
            "thrust_max_n": float(cfg["descent"]["vehicle"]["thrust_max_n"])}


def rendezvous_run_kwargs(cfg: Mapping, run: int | None, scenario: str | None = None) -> dict:
    """record_rendezvous arguments for Monte Carlo run ``run`` (None: the nominal, no dispersions)."""
    import numpy as np
    import pandas as pd

    from lunarmc.rendezvous.montecarlo import prepare_context

    sc, res = _fly(cfg, "rendezvous", run, scenario)
    s = res["series"]
    ctx = prepare_context(cfg)
    dt = float(ctx.tracking.sample_interval_s * ctx.series_every)
    t_orb = np.arange(ctx.orbiter_r.shape[0]) * dt
    orbits = {"ascender": s[["t_s", "x_mci_m", "y_mci_m", "z_mci_m", "vx_mci_mps", "vy_mci_mps", "vz_mci_mps"]],
              "orbiter": pd.DataFrame({"t_s": t_orb, "x_mci_m": ctx.orbiter_r[:, 0], "y_mci_m": ctx.orbiter_r[:, 1],
                                       "z_mci_m": ctx.orbiter_r[:, 2]})}
    man = [e for e in res.get("events") or [] if str(e.get("event", "")).startswith("maneuver_")]
    maneuvers = []
    for k, e in enumerate(man[:4]):
        dv = np.asarray(ctx.nominal.dv_rtn[k], float)
        scale = e.get("dv_mps", np.linalg.norm(dv)) / max(np.linalg.norm(dv), 1e-12)
        maneuvers.append({"t_s": e["t_s"], "index": k + 1, "dv_rtn_mps": (dv * scale).tolist()})
    from lunarmc.recording.rendezvous import NAV_ERR_COLUMNS, NAV_SIGMA_COLUMNS

    nav_cols = ["t_s", *NAV_ERR_COLUMNS, *NAV_SIGMA_COLUMNS, "nees"]
    nav = s[nav_cols].dropna() if all(c in s.columns for c in nav_cols) else None
    return {"plan": None, "orbits": orbits, "maneuvers": maneuvers,
            "rel_lvlh_df": s[["t_s", "radial_m", "along_m", "cross_m"]],
            "tracking_arcs": _tracking_arcs(ctx, s), "elements_df": _elements(ctx, s),
            "nav_df": nav if nav is not None and len(nav) else None}


def _tracking_arcs(ctx, s) -> list[dict]:
    """Visibility arcs of the ascender from each station (elevation mask, lunar occultation)."""
    import numpy as np

    from lunarmc.navigation.tracking import station_states_mci, visible

    t = s["t_s"].to_numpy()
    r = s[["x_mci_m", "y_mci_m", "z_mci_m"]].to_numpy()
    stations = list(ctx.tracking.stations)
    st_r, _st_v, st_up = station_states_mci(stations, ctx.t0 + t, ctx.table)
    mask = float(ctx.cfg["rendezvous"]["windows"]["elevation_mask_deg"])
    vis = visible(r, st_r, st_up, mask, ctx.r_moon_m)
    arcs = []
    for k, st in enumerate(stations):
        v = np.concatenate([[False], vis[k], [False]]).astype(int)
        starts = np.flatnonzero(np.diff(v) == 1)
        ends = np.flatnonzero(np.diff(v) == -1) - 1
        for a, b in zip(starts, ends):
            if b > a:
                arcs.append({"t_aos": float(t[a]), "t_los": float(t[b]), "station": st.get("name", f"station {k}")})
    return arcs


def _elements(ctx, s):
    """Near-circular elements [a, ex, ey, i, Omega, u] of the ascender in MCE against time, from
    the series' states (a burn's epoch appears twice: before and after the impulse)."""
    from lunarmc.recording.live_rendezvous import ascender_elements

    return ascender_elements(ctx.mu, s["t_s"].to_numpy(), s[["x_mci_m", "y_mci_m", "z_mci_m"]].to_numpy(),
                             s[["vx_mci_mps", "vy_mci_mps", "vz_mci_mps"]].to_numpy())


#: metric -> whether larger is worse, for picking the worst runs of a descent study
WORST_BY = {"fuel_kg": True, "landing_error_m": True, "touchdown_vertical_speed_mps": True,
            "touchdown_horizontal_speed_mps": True, "fuel_margin_kg": False}


def record_descent_study(cfg: Mapping, scenario: str, mc_dir: Path, out, terrain_dir: Path | None = None,
                         n_trajectories: int = 20) -> dict:
    """Landing cloud with its ellipses over the terrain, sampled trajectories, every run's summary,
    and the worst case of each key metric re-flown from its seed and recorded in full."""
    import numpy as np
    import pandas as pd

    from lunarmc import recording as R
    from lunarmc import tables
    from lunarmc.analysis.statistics import covariance_ellipse, empirical_ellipse
    from lunarmc.mc import runner

    sc = runner.get_scenario(cfg, scenario)
    runs, _ = tables.read_table(Path(mc_dir) / sc.mission / sc.name / "runs.parquet")
    ok = runs[runs.status == "ok"]
    pts = pd.DataFrame({"east_m": runs["landing_east_m"], "north_m": runs["landing_north_m"],
                        "run_id": runs["run_id"], "status": runs["status"]}).dropna(subset=["east_m", "north_m"])
    ell = {}
    if len(ok) >= 3:
        ell["3sigma"] = covariance_ellipse(ok["landing_east_m"].to_numpy(), ok["landing_north_m"].to_numpy(), 3.0)
        ell["empirical_99"] = empirical_ellipse(ok["landing_east_m"].to_numpy(), ok["landing_north_m"].to_numpy(), 0.99)
    series = tables.read_dataset(Path(mc_dir) / "series", filters=[("scenario", "=", sc.name)])
    samples = {int(r): g.sort_values("t_s") for r, g in series.groupby("run_id")} if len(series) else {}
    samples = dict(list(samples.items())[:n_trajectories])
    worst = {}
    for metric, larger in WORST_BY.items():
        if metric not in ok.columns or ok[metric].isna().all():
            continue
        rid = int(ok.loc[ok[metric].idxmax() if larger else ok[metric].idxmin(), "run_id"])
        _sc, res = _fly(cfg, "descent", rid, sc.name)
        worst[f"{metric}_run{rid}"] = {"traj_df": res["series"], "events": res.get("events"), "run_id": rid,
                                       "metric": metric, "value": float(ok.set_index("run_id").loc[rid, metric])}
    terrain = None
    if terrain_dir is not None and (Path(terrain_dir) / "dem_2400m.tif").is_file():
        from lunarmc.recording.inputs import load_hazard_geotiff
        from lunarmc.terrain import read_dem

        d = Path(terrain_dir)
        terrain = {"coarse": read_dem(d / "dem_2400m.tif"), "hazard_coarse": load_hazard_geotiff(d / "hazard_2400m.tif")}
    R.write_montecarlo(out, runs, pts, ell or None, samples, worst, terrain=terrain,
                       recording_name=f"descent study {sc.name}", run_id=0)
    return {"runs": len(runs), "worst": list(worst), "trajectories": len(samples)}

"""Closed-loop descent simulation: config -> setup -> one-call numba run -> outputs.

* :func:`build_setup` turns a validated config into everything a run needs: truth and
  onboard force models (:mod:`lunarmc.models`), the site frame, the packed guidance and
  engine arrays, the start geometry (solved, with the aim point shifted so that the fast
  adjustment ends above the site), and the site candidates from the terrain.
* :func:`simulate` flies one descent with :func:`lunarmc.core.descent.run_descent` from the
  nominal or any dispersed initial state, with optional engine errors and navigation
  errors, and returns a :class:`DescentResult`.
* :func:`run_nominal` is the ``lunarmc descent nominal`` command: nominal run, the
  fuel-optimal reference, and the files ``summary.json``, ``trajectory.parquet``,
  ``hazard_2400m.tif``, ``hazard_100m.tif`` and the figures.

Frames: states MCI (m, m/s), times TDB s past J2000 (UTC strings in outputs); surface
quantities relative to the rotating Moon; heights radial above the site surface
(phases 1-2: the nominal site; 3-6: the selected site).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from lunarmc.core import descent as kd
from lunarmc.core import forces as cf
from lunarmc.descent.engine import EngineErrors, Vehicle, pack_truth_engine, vehicle_from_config
from lunarmc.descent.geometry import SiteFrame, StartGeometry, site_frame, solve_start_geometry
from lunarmc.descent.guidance import (GuidanceConfig, guidance_from_config, new_guidance_state,
                                      pack_guidance)
from lunarmc.descent.phases import (PHASE_NAMES, STATUS_NAMES, PhaseTargets, Tolerances,
                                    targets_from_config, tolerances_from_config)
from lunarmc.errors import ConfigError, InputError

log = logging.getLogger(__name__)

__all__ = ["DescentSetup", "DescentTerrain", "DescentResult", "build_setup", "simulate",
           "navigation_noise",
           "run_nominal", "descent_config", "terrain_for_descent", "candidates_array",
           "fine_candidates_array", "fine_dem_for_candidate", "MAX_FINE_PER_COARSE_SITE",
           "optimal_reference", "TRAJECTORY_UNITS"]

#: Units of the trajectory table columns (also written as Parquet field metadata).
TRAJECTORY_UNITS = {
    "t_s": "s", "t_tdb_s": "s", "phase": "", "phase_name": "",
    "x_mci_m": "m", "y_mci_m": "m", "z_mci_m": "m",
    "vx_mci_mps": "m/s", "vy_mci_mps": "m/s", "vz_mci_mps": "m/s", "mass_kg": "kg",
    "thrust_n": "N", "thrust_cmd_n": "N", "ux_mci": "", "uy_mci": "", "uz_mci": "",
    "mass_flow_kgps": "kg/s", "saturated": "",
    "height_m": "m", "speed_mps": "m/s", "horizontal_speed_mps": "m/s",
    "vertical_speed_mps": "m/s", "east_m": "m", "north_m": "m", "up_m": "m",
    "lat_deg": "deg", "lon_deg": "deg", "thrust_tilt_deg": "deg",
}

_DEFAULTS = {
    "epoch_utc": "2013-12-14T13:00:00Z",
    "site": {"lat_deg": 44.12, "lon_deg": -19.51, "elevation_m": -2641.0},
    "orbit": {"periapsis_height_m": 15000.0, "apoapsis_height_m": 100000.0,
              "approach_azimuth_deg": 0.0, "aim_iterations": 2},
    "navigation": {"position_sigma_m": 0.0, "velocity_sigma_mps": 0.0,
                   "correlation_time_s": 20.0, "filter": {}},
    "optimal": {"enabled": True, "segments_braking": 24, "segments_adjust": 5,
                "segments_arc": 5, "substeps": 8, "max_iterations": 300},
    "output": {"record_every": 1, "figures": True, "max_rows": 20000},
}


def descent_config(cfg: Mapping) -> dict:
    """The ``descent`` block of a config with the defaults of this module filled in."""
    d = dict((cfg or {}).get("descent") or {})
    out = {}
    for k, v in _DEFAULTS.items():
        if isinstance(v, dict):
            sub = dict(v)
            sub.update(d.get(k) or {})
            out[k] = sub
        else:
            out[k] = d.get(k, v)
    for k in ("vehicle", "phases", "guidance", "tolerances"):
        out[k] = dict(d.get(k) or {})
    return out


# ============================================================================ terrain
#: Most coarse candidates that get a fine DEM of their own (``terrain.fine_per_coarse_site``).
MAX_FINE_PER_COARSE_SITE = 8


@dataclass
class DescentTerrain:
    """The two DEMs of the avoidance phases and their site selections.

    ``coarse``/``fine`` are :class:`lunarmc.terrain.Dem`; ``coarse_selection`` and
    ``fine_selection`` are :class:`lunarmc.terrain.SiteSelection`. ``fine`` and
    ``fine_selection`` are those of coarse candidate 0 (the best coarse site).

    ``fine_dems[k]`` / ``fine_selections[k]`` are the fine DEM (100 m view) around coarse
    candidate ``k`` and its fine site selection (nadir = the coarse candidate), for
    ``k < len(fine_dems)``; entry 0 is ``fine`` / ``fine_selection`` (the default when not
    given), an entry may be None (no fine DEM for that candidate). Selections of
    ``k >= 1`` keep their candidates and settings but not their per-pixel maps
    (``maps = None``, ~50 MB each; :meth:`fine_selection_maps` recomputes them).
    """

    coarse: object
    fine: object
    coarse_selection: object
    fine_selection: object
    description: dict = field(default_factory=dict)
    fine_dems: list | None = None
    fine_selections: list | None = None

    def __post_init__(self):
        if self.fine_dems is None:
            self.fine_dems = [self.fine]
        if self.fine_selections is None:
            self.fine_selections = [self.fine_selection]
        if len(self.fine_dems) != len(self.fine_selections):
            raise InputError(f"DescentTerrain: {len(self.fine_dems)} fine DEMs but "
                             f"{len(self.fine_selections)} fine selections")
        if len(self.fine_dems) == 0:
            raise InputError("DescentTerrain.fine_dems: expected at least candidate 0's fine DEM")

    def fine_for(self, coarse_index: int):
        """``(dem, selection)`` of coarse candidate ``coarse_index``; ``(None, None)`` when it
        has no fine DEM (index < 0 or beyond ``fine_dems``)."""
        k = int(coarse_index)
        if 0 <= k < len(self.fine_dems) and self.fine_dems[k] is not None:
            return self.fine_dems[k], self.fine_selections[k]
        return None, None

    def run_fine(self, coarse_index: int):
        """``(dem, selection)`` for a run that selected coarse candidate ``coarse_index``:
        its own fine DEM, or candidate 0's when it has none (the terrain a run sees)."""
        dem, sel = self.fine_for(coarse_index)
        if dem is None:
            return self.fine, self.fine_selection
        return dem, sel

    def fine_selection_maps(self, coarse_index: int):
        """The fine selection of ``coarse_index`` with its per-pixel hazard maps (recomputed
        with :func:`lunarmc.terrain.select_sites` and the same nadir if they were dropped);
        None without a fine DEM."""
        dem, sel = self.fine_for(coarse_index)
        if dem is None or getattr(sel, "maps", None) is not None:
            return sel
        from lunarmc.terrain import select_sites

        c = self.coarse_selection.candidates[int(coarse_index)]
        return select_sites(dem, nadir_xy_m=(c.x_m, c.y_m))


def _fine_per_coarse_site(tcfg: Mapping) -> int:
    v = tcfg.get("fine_per_coarse_site")
    if v is None:
        return MAX_FINE_PER_COARSE_SITE
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= MAX_FINE_PER_COARSE_SITE:
        raise ConfigError("terrain.fine_per_coarse_site",
                          f"expected an integer 1..{MAX_FINE_PER_COARSE_SITE} or null, got {v!r}")
    return int(v)


def fine_dem_for_candidate(coarse, candidate_xy_m, seed: int, k: int, like=None,
                           coarse_is_float32: bool = False):
    """Synthetic fine DEM around coarse candidate ``k >= 1`` (candidate 0's is the study's).

    :func:`lunarmc.terrain.generate_fine_dem` on ``coarse`` with the heights rounded to
    float32 (the precision of the GeoTIFF the terrain stage writes, so a job reading the
    coarse DEM from file gets the same fine DEM bit for bit as one that generated it),
    seed ``SeedSequence([seed, k])``, the shape and pixel of ``like`` (candidate 0's fine
    DEM; default 1000 x 1000 px at 0.1 m), centred on the candidate (clamped so that the
    window fits inside the coarse DEM, as :func:`generate_reference_pair` does).
    ``coarse_is_float32``: the heights are float32 values already (skips the rounded copy).

    Raises
    ------
    lunarmc.terrain.DemError
        The window does not fit in the coarse DEM's valid data.
    """
    from lunarmc.terrain import generate_fine_dem

    n_px, pixel_m = (like.shape, like.pixel_m) if like is not None else (1000, 0.1)
    if like is not None and not pixel_m < coarse.pixel_m:
        n_px, pixel_m = 1000, 0.1
    nf = n_px if np.isscalar(n_px) else max(n_px)
    cl, cb, cr, ct = coarse.bounds
    half = 0.5 * nf * pixel_m + 10.0 * coarse.pixel_m
    cx = min(max(float(candidate_xy_m[0]), cl + half), cr - half)
    cy = min(max(float(candidate_xy_m[1]), cb + half), ct - half)
    base = coarse if coarse_is_float32 else _float32_heights(coarse)
    return generate_fine_dem(base, (cx, cy), np.random.SeedSequence([int(seed), int(k)]),
                             n_px=n_px, pixel_m=pixel_m).dem


def _float32_heights(dem):
    return dem.with_heights(np.asarray(dem.heights, dtype=np.float32).astype(np.float64))


def terrain_for_descent(cfg: Mapping, site_lat_deg: float, site_lon_deg: float,
                        fine_per_coarse_site: int | None = None) -> DescentTerrain:
    """Build the coarse (2.4 km view) and fine (100 m view) DEMs and select the sites.

    Reads the optional ``terrain`` block: ``coarse_dem`` / ``fine_dem`` (paths of DEM files
    read with :func:`lunarmc.terrain.read_dem`; ``{data_dir}`` expanded) and ``seed`` (int,
    default ``study.seed``) for the synthetic pair of
    :func:`lunarmc.terrain.generate_reference_pair` (2300 x 2300 px at 1 m and 1000 x 1000
    px at 0.1 m). Sites come from :func:`lunarmc.terrain.select_sites`: on the coarse DEM
    with the nominal site as nadir, on the fine DEM with the best coarse site as nadir.

    Each of the top ``K`` coarse candidates (``K = terrain.fine_per_coarse_site``, default
    all, at most :data:`MAX_FINE_PER_COARSE_SITE`; the argument overrides the config)
    gets its own fine DEM and fine selection (nadir = that candidate): candidate 0 the
    ``fine_dem`` file or the synthetic DEM above (unchanged), candidates ``k >= 1`` a
    synthetic one from :func:`fine_dem_for_candidate` (in memory; a candidate whose
    window does not fit in the coarse DEM gets none). See :class:`DescentTerrain`.

    Raises
    ------
    lunarmc.terrain.DemError
        For an unreadable DEM or one that does not cover the site.
    ConfigError
        Bad ``terrain.fine_per_coarse_site``.
    """
    from lunarmc.config import resolve_path
    from lunarmc.terrain import (DemError, generate_fine_dem, generate_reference_pair, read_dem,
                                 select_sites)

    tcfg = dict((cfg or {}).get("terrain") or {})
    n_fine = _fine_per_coarse_site(tcfg if fine_per_coarse_site is None
                                   else {"fine_per_coarse_site": fine_per_coarse_site})
    seed = tcfg.get("seed")
    seed = int(seed if seed is not None else (cfg.get("study") or {}).get("seed", 20261214))
    coarse_path = resolve_path(cfg, tcfg.get("coarse_dem"))
    fine_path = resolve_path(cfg, tcfg.get("fine_dem"))
    desc = {"seed": seed}
    ss_pair, ss_fine = np.random.SeedSequence(seed).spawn(2)
    fine = None
    csel = None
    if coarse_path is not None:
        coarse = read_dem(coarse_path)
        desc["coarse"] = str(coarse_path)
    else:
        c, f, csel = generate_reference_pair(ss_pair, site_lat_deg=site_lat_deg,
                                             site_lon_deg=site_lon_deg)
        coarse = c.dem
        desc["coarse"] = f"synthetic crater field (lunarmc.terrain.synth, seed {seed})"
        regional_path = resolve_path(cfg, tcfg.get("regional_dem"))
        if regional_path is not None:
            # real regional relief (e.g. LOLA LDEM_4) under the synthetic local field: the
            # site's elevation and regional slope come from the regional DEM
            from lunarmc.terrain.dem import compose, regional_terrain_from_ldem

            half = 0.5 * coarse.shape[1] * coarse.pixel_m
            regional = regional_terrain_from_ldem(regional_path, site_lat_deg, site_lon_deg, half,
                                                  pixel_m=coarse.pixel_m)
            coarse = compose(regional, coarse)
            desc["coarse"] += f" over regional terrain {regional_path}"
            desc["regional_site_elevation_m"] = float(np.ravel(coarse.height_at(0.0, 0.0))[0])
            csel = None  # select again on the composed terrain; fine DEM from it
        elif fine_path is None:
            fine = f.dem
            desc["fine"] = "synthetic fine DEM centred on the best coarse site"
    # the coarse view must contain the nominal site and room around it
    coarse.require_covers(0.0, 0.0, 50.0)
    if csel is None or not csel.candidates:
        csel = select_sites(coarse, nadir_xy_m=(0.0, 0.0))
    if not csel.candidates:
        raise InputError(f"{coarse.name}: no safe landing site on the coarse DEM")
    best = csel.candidates[0]
    if fine_path is not None:
        fine = read_dem(fine_path)
        desc["fine"] = str(fine_path)
    elif fine is None:
        fine = generate_fine_dem(coarse, (best.x_m, best.y_m), ss_fine).dem
        desc["fine"] = "synthetic fine DEM centred on the best coarse site"
    fine.require_covers(best.x_m, best.y_m, 10.0)
    fsel = select_sites(fine, nadir_xy_m=(best.x_m, best.y_m))
    fine_dems, fine_sels = [fine], [fsel]
    n_k = min(n_fine, len(csel.candidates))
    missing = []
    base = _float32_heights(coarse) if n_k > 1 else None
    for k in range(1, n_k):
        ck = csel.candidates[k]
        try:
            dem_k = fine_dem_for_candidate(base, (ck.x_m, ck.y_m), seed, k, like=fine,
                                           coarse_is_float32=True)
            dem_k.require_covers(ck.x_m, ck.y_m, 10.0)
        except DemError as exc:
            log.warning("no fine DEM for coarse candidate %d: %s", k, exc)
            fine_dems.append(None)
            fine_sels.append(None)
            missing.append(k)
            continue
        sel_k = select_sites(dem_k, nadir_xy_m=(ck.x_m, ck.y_m))
        sel_k.maps = None      # memory: the runs need the candidates only
        fine_dems.append(dem_k)
        fine_sels.append(sel_k)
    desc["fine_per_coarse_site"] = {
        "coarse_candidates": len(csel.candidates), "with_fine_dem": n_k - len(missing),
        "missing": missing,
        "others": "candidates k >= 1: synthetic fine DEM centred on the candidate "
                  "(lunarmc.descent.simulate.fine_dem_for_candidate, seed [terrain seed, k])"}
    return DescentTerrain(coarse, fine, csel, fsel, desc, fine_dems, fine_sels)


def _check_terrain(terrain: DescentTerrain) -> None:
    """The coarse DEM must cover the nominal site (map origin) and the fine DEM the chosen
    coarse site, each with a margin; raises :class:`lunarmc.terrain.DemError`."""
    terrain.coarse.require_covers(0.0, 0.0, 50.0)
    if not terrain.coarse_selection.candidates:
        raise InputError(f"{terrain.coarse.name}: no safe landing site on the coarse DEM")
    best = terrain.coarse_selection.candidates[0]
    terrain.fine.require_covers(best.x_m, best.y_m, 10.0)
    if terrain.fine_dems[0] is not terrain.fine:
        raise InputError("DescentTerrain: fine_dems[0] must be the fine DEM of coarse candidate 0")
    if len(terrain.fine_dems) > len(terrain.coarse_selection.candidates):
        raise InputError(f"DescentTerrain: {len(terrain.fine_dems)} fine DEMs for "
                         f"{len(terrain.coarse_selection.candidates)} coarse candidates")


def candidates_array(site: SiteFrame, selection, dem, elevation_m: float,
                     group: int = 0) -> np.ndarray:
    """Site candidates as the kernel array ``float64[K, N_CAND]``.

    Surface point = :meth:`SiteFrame.map_to_pa` of the candidate's map position and
    height (``height_m - elevation_m`` above the site surface radius); the kernel score is
    the selector's score without its diversion term, and the penalty per metre is the
    slope of that term (``weights.fuel * fuel(d) / fuel_ref / d``) so the kernel can re-rank
    the candidates for the nadir point it actually reaches. Column ``C_GROUP`` is
    ``group`` (fine candidates: the index of the coarse candidate they belong to).
    """
    cands = list(selection.candidates)
    out = np.zeros((len(cands), kd.N_CAND))
    if not cands:
        return out
    w_fuel = float(selection.settings.get("weights", {}).get("fuel", 1.0))
    fuel_ref = None
    pen = 0.0
    d = np.array([c.diversion_m for c in cands])
    f = np.array([c.fuel_cost_kg for c in cands])
    p = dem.pixel_m
    half = 0.5 * min(dem.shape) * p
    # fuel_ref of select_sites: fuel to divert half the shorter image side; the fuel model
    # is (nearly) linear in d, so the per-metre slope follows from any candidate with d > 0
    k = np.nonzero(d > 0)[0]
    if k.size:
        slope = float(np.median(f[k] / d[k]))
        fuel_ref = slope * half
        pen = w_fuel * slope / fuel_ref if fuel_ref > 0 else 0.0
    for i, c in enumerate(cands):
        out[i, kd.C_P:kd.C_P + 3] = site.map_to_pa(c.x_m, c.y_m, c.height_m - elevation_m)
        out[i, kd.C_X] = c.x_m
        out[i, kd.C_Y] = c.y_m
        out[i, kd.C_SCORE] = c.score + pen * c.diversion_m
        out[i, kd.C_PEN] = pen
        out[i, kd.C_GROUP] = float(group)
    return out


def fine_candidates_array(site: SiteFrame, terrain: DescentTerrain, elevation_m: float) -> np.ndarray:
    """The fine candidates of every coarse candidate with a fine DEM, concatenated in
    coarse-candidate order, ``C_GROUP`` = the coarse index (``float64[K, N_CAND]``)."""
    parts = [candidates_array(site, sel, dem, elevation_m, group=k)
             for k, (dem, sel) in enumerate(zip(terrain.fine_dems, terrain.fine_selections))
             if dem is not None]
    return np.ascontiguousarray(np.concatenate(parts, axis=0)) if parts else np.zeros((0, kd.N_CAND))


# ============================================================================= setup
@dataclass
class DescentSetup:
    """Everything a descent run needs (built once; runs reuse it)."""

    cfg: dict
    vehicle: Vehicle
    targets: PhaseTargets
    tol: Tolerances
    gcfg: GuidanceConfig
    dcfg: dict
    site: SiteFrame
    truth: object
    onboard: object
    gm_onboard_m3ps2: float
    approach_azimuth_rad: float
    gp: np.ndarray
    tp: np.ndarray
    start: StartGeometry
    cand_c: np.ndarray
    cand_f: np.ndarray
    terrain: DescentTerrain | None
    t0_tdb_s: float
    work: np.ndarray
    models: dict

    @property
    def x0(self) -> np.ndarray:
        """Nominal ignition state (MCI m, m/s; kg)."""
        return np.concatenate([self.start.r0_mci_m, self.start.v0_mci_mps, [self.vehicle.mass_kg]])


def _gm_override(cfg: Mapping, which: str):
    g = (cfg.get("gravity") or {}).get(which) or {}
    if g.get("gm_m3ps2") is not None:
        return float(g["gm_m3ps2"])
    if g.get("file") is None:
        return float((cfg.get("constants") or {}).get("gm_moon_m3ps2", 4.902800066e12))
    return None


def _build_models(cfg, t0, t_end):
    from lunarmc.models import build_model

    over_t = {}
    gm_t = _gm_override(cfg, "truth")
    if gm_t is not None:
        over_t["gm_moon_m3ps2"] = gm_t
    truth = build_model(cfg, "truth", t0, t_end, **over_t)
    over_o = {}
    gm_o = _gm_override(cfg, "onboard")
    if gm_o is not None:
        over_o["gm_moon_m3ps2"] = gm_o
    onboard = build_model(cfg, "onboard", t0, t_end, ephemeris_table=truth.ephemeris_table, **over_o)
    return truth, onboard


def build_setup(cfg: Mapping, terrain: DescentTerrain | None | str = "auto",
                solve_aim: bool = True) -> DescentSetup:
    """Build a :class:`DescentSetup` from a validated config.

    Parameters
    ----------
    cfg : mapping
        Validated study config (``descent`` block; ``gravity``, ``forces``,
        ``constants``, ``spacecraft`` for the models).
    terrain : DescentTerrain, None or 'auto'
        'auto' builds it with :func:`terrain_for_descent`; None flies to the nominal site
        (no DEM, no site selection).
    solve_aim : bool
        Shift the braking aim point (``descent.orbit.aim_iterations`` nominal runs) so that
        the fast adjustment ends above the site.

    Raises
    ------
    ConfigError, InputError
        Impossible vehicle (e.g. maximum thrust below the lunar weight), bad site/orbit,
        start geometry that cannot be solved, DEM not covering the site.
    """
    from lunarmc.timescales import utc_to_tdb_s

    dcfg = descent_config(cfg)
    vehicle = vehicle_from_config(cfg)
    targets = targets_from_config(cfg)
    tol = tolerances_from_config(cfg)
    gcfg = guidance_from_config(cfg)
    try:
        t0 = float(utc_to_tdb_s(dcfg["epoch_utc"]))
    except ValueError as exc:
        raise ConfigError("descent.epoch_utc", str(exc)) from None
    k = cfg.get("constants") or {}
    r_sphere = float(k.get("r_moon_sphere_m", 1737.4e3))
    s = dcfg["site"]
    orbit = dcfg["orbit"]
    span_before = 0.5 * 2 * math.pi * math.sqrt((r_sphere + 0.6e5) ** 3 / 4.9e12) + 600.0
    truth, onboard = _build_models(cfg, t0 - span_before, t0 + gcfg.timeout_s)
    gm_on = float(onboard.force_arrays.params[cf.P_GM_MOON] * onboard.force_arrays.C[0, 0])
    site = site_frame(float(s["lat_deg"]), float(s["lon_deg"]), float(s["elevation_m"]), r_sphere,
                      t0 + 300.0, truth.force_arrays, truth.ephemeris_table)
    g_surf = gm_on / site.r_site_m ** 2
    vehicle.check(g_surf)
    az = math.radians(float(orbit["approach_azimuth_deg"]))
    gp = pack_guidance(site, vehicle, targets, tol, gcfg, gm_on, az)
    thrust_design = gcfg.braking_throttle * vehicle.thrust_max_n
    start = solve_start_geometry(site, gp, t0, vehicle.mass_kg, float(orbit["periapsis_height_m"]),
                                 float(orbit["apoapsis_height_m"]), az, thrust_design, gm_on)
    tp = pack_truth_engine(vehicle)
    if isinstance(terrain, str):
        if terrain != "auto":
            raise InputError(f"build_setup: terrain must be a DescentTerrain, None or 'auto', got {terrain!r}")
        terrain = terrain_for_descent(cfg, site.lat_deg, site.lon_deg)
    if terrain is not None:
        _check_terrain(terrain)
        cand_c = candidates_array(site, terrain.coarse_selection, terrain.coarse, site.elevation_m)
        for i in range(cand_c.shape[0]):
            cand_c[i, kd.C_GROUP] = float(i)
        cand_f = fine_candidates_array(site, terrain, site.elevation_m)
    else:
        cand_c = np.zeros((0, kd.N_CAND))
        cand_f = np.zeros((0, kd.N_CAND))
    from lunarmc.forces import make_work

    models = {"truth": truth.description, "onboard": onboard.description,
              "onboard_guidance_model": f"point mass, GM = {gm_on:.9e} m^3/s^2",
              "moon_orientation": {"model": site.rotation,
                                   "linearised_about_tdb_s": site.t_ref_tdb_s,
                                   "linearisation_error_m": site.linearisation_error_m},
              "terrain": terrain.description if terrain is not None else None}
    setup = DescentSetup(dict(cfg), vehicle, targets, tol, gcfg, dcfg, site, truth, onboard, gm_on,
                         az, gp, tp, start, cand_c, cand_f, terrain, t0,
                         make_work(truth.force_arrays), models)
    if solve_aim:
        for _ in range(int(orbit.get("aim_iterations", 2))):
            res = simulate(setup, record=False)
            e = res.ev[kd.PH_ADJUST]
            if e[kd.E_DONE] != 1.0:
                break
            enu = site.pa_to_enu(e[kd.E_R:kd.E_R + 3])
            along = enu[0] * math.sin(az) + enu[1] * math.cos(az)
            cross = enu[0] * math.cos(az) - enu[1] * math.sin(az)
            gp[kd.G_AIM_DR] -= along
            gp[kd.G_AIM_CR] -= cross
            setup.start = solve_start_geometry(site, gp, t0, vehicle.mass_kg,
                                               float(orbit["periapsis_height_m"]),
                                               float(orbit["apoapsis_height_m"]), az,
                                               thrust_design, gm_on,
                                               initial_params=setup.start.braking_params)
    return setup


# ========================================================================= one run
@dataclass
class DescentResult:
    """Outcome of one descent.

    Attributes
    ----------
    status : str
        'ok' or the failure ('fuel_exhausted', 'crash', 'constraint_missed', ...).
    status_code : int
    fail_phase : str or None
    rec : ndarray (n, N_REC)
        Trajectory rows (see :mod:`lunarmc.core.descent` ``R_*``).
    ev : ndarray (N_PHASES, N_EV)
        Per-phase end states and checks (``E_*``).
    info : ndarray (N_INFO,)
    gs : ndarray
        Final guidance state (selected sites etc.).
    t0_tdb_s, m0_kg : float
    wall_s : float
        Wall time of the kernel call.
    """

    status: str
    status_code: int
    fail_phase: str | None
    rec: np.ndarray
    ev: np.ndarray
    info: np.ndarray
    gs: np.ndarray
    t0_tdb_s: float
    m0_kg: float
    wall_s: float

    @property
    def fuel_kg(self) -> float:
        """Propellant used up to the end of the run, kg."""
        return float(self.m0_kg - self.final_state[6])

    @property
    def final_state(self) -> np.ndarray:
        n = int(self.info[kd.I_NROWS])
        if n > 0:
            return self.rec[n - 1, kd.R_X:kd.R_X + 7].copy()
        done = np.nonzero(self.ev[:, kd.E_DONE] == 1.0)[0]
        return np.r_[np.full(6, np.nan), self.ev[done[-1], kd.E_M] if done.size else np.nan]

    @property
    def duration_s(self) -> float:
        """Ignition to the end of the run, s."""
        return float(self.info[kd.I_TEL])

    @property
    def rows(self) -> np.ndarray:
        return self.rec[: int(self.info[kd.I_NROWS])]


def navigation_noise(rng: np.random.Generator, n_cycles: int, position_sigma_m: float,
                     velocity_sigma_mps: float, correlation_time_s: float,
                     cycle_s: float = 0.5) -> np.ndarray:
    """Stand-in navigation errors (until a filter provides the estimate), one row per
    guidance cycle of nominal length ``cycle_s``: columns 0-2 position (m), 3-5 velocity
    (m/s), 6 mass (0), MCI axes.

    A filtered estimate is smooth and self-consistent, so the errors are a second-order
    Gauss-Markov process: a velocity error ``e_v`` (correlation time
    ``correlation_time_s``) whose integral, decaying with the same time constant, is the
    position error ``e_p`` (stationary sigma about ``position_sigma_m``); an independent
    first-order Gauss-Markov velocity term of sigma ``velocity_sigma_mps`` is added.
    White noise per cycle would be unphysical and would be amplified by the terminal
    gains of explicit guidance.
    """
    tau = max(float(correlation_time_s), cycle_s)
    phi = math.exp(-cycle_s / tau)
    q = math.sqrt(max(1.0 - phi * phi, 0.0))
    # var(e_p) ~ (cycle sigma_vd)^2 / (1 - phi)^3 for phi -> 1 (doubly accumulated)
    sig_vd = position_sigma_m * (1.0 - phi) ** 1.5 / cycle_s / q * math.sqrt(2.0)
    n = int(n_cycles)
    out = np.zeros((n, 7))
    w = rng.standard_normal((n, 9))
    vd = np.zeros(3)
    ep = w[0, :3] * position_sigma_m
    ev = w[0, 3:6] * velocity_sigma_mps
    for k in range(n):
        if k:
            vd = phi * vd + q * sig_vd * w[k, 6:9]
            ep = phi * ep + cycle_s * vd
            ev = phi * ev + q * velocity_sigma_mps * w[k, 3:6]
        out[k, :3] = ep
        out[k, 3:6] = vd + ev
    return out


def simulate(setup: DescentSetup, x0=None, t0_tdb_s: float | None = None,
             engine_errors: EngineErrors | None = None, nav_err=None, thrust_noise=None,
             record: bool = True, record_every: int | None = None, gp=None,
             force_arrays=None, observer=None) -> DescentResult:
    """Fly one closed-loop descent.

    Parameters
    ----------
    setup : DescentSetup
    x0 : array_like (7,), optional
        Truth state at ignition (MCI m, m/s; kg); default the nominal.
    t0_tdb_s : float, optional
        Ignition time (TDB s); default the nominal.
    engine_errors : EngineErrors, optional
        Truth engine errors of this run.
    nav_err : array_like (K, 7), optional
        Navigation errors added to the truth per guidance cycle (cycled); default zeros.
    thrust_noise : array_like (L,), optional
        Standard normal draws of the thrust noise per cycle (cycled).
    record : bool
        Keep the trajectory rows (False: only the phase summary, a few rows).
    record_every : int, optional
        Record every n-th step (default ``descent.output.record_every``).
    gp : ndarray, optional
        Guidance parameters (default ``setup.gp``).
    force_arrays : ForceArrays, optional
        Truth model override (e.g. the onboard point mass for a same-model comparison).
    observer : lunarmc.descent.live.DescentObserver, optional
        Told of every trajectory row and phase end as the descent flies (the same run, cycle
        by cycle from Python: :func:`lunarmc.descent.live.fly_stepwise`).
    """
    x = setup.x0 if x0 is None else np.ascontiguousarray(x0, dtype=np.float64).reshape(7)
    t0 = setup.t0_tdb_s if t0_tdb_s is None else float(t0_tdb_s)
    tp = setup.tp if engine_errors is None else pack_truth_engine(setup.vehicle, engine_errors)
    ne = np.zeros((1, 7)) if nav_err is None else np.ascontiguousarray(nav_err, dtype=np.float64)
    if ne.ndim != 2 or ne.shape[1] != 7 or ne.shape[0] < 1:
        raise InputError(f"simulate.nav_err: expected shape (K, 7), got {ne.shape}")
    tn = np.zeros(1) if thrust_noise is None else np.ascontiguousarray(thrust_noise, dtype=np.float64)
    every = int(setup.dcfg["output"]["record_every"]) if record_every is None else int(record_every)
    nmax = int(setup.dcfg["output"]["max_rows"]) if record else 16
    rec = np.zeros((nmax, kd.N_REC))
    ev = np.zeros((kd.N_PHASES, kd.N_EV))
    info = np.zeros(kd.N_INFO)
    gs = new_guidance_state(setup.start.braking_params, setup.start.braking_tgo_s,
                            setup.x0, setup.t0_tdb_s)
    fa = setup.truth.force_arrays if force_arrays is None else force_arrays
    work = setup.work if force_arrays is None else np.empty(int(fa.flags[cf.F_WORK_SIZE]))
    g = setup.gp if gp is None else gp
    t_start = time.perf_counter()
    every = max(every, 1) if record else 1_000_000
    if observer is None:
        kd.run_descent(t0, x, fa, work, g, tp, gs, setup.cand_c, setup.cand_f, ne, tn, rec, every, ev, info)
    else:
        from lunarmc.descent.live import fly_stepwise

        fly_stepwise(t0, x, fa, work, g, tp, gs, setup.cand_c, setup.cand_f, ne, tn, rec, every, ev, info, observer)
    wall = time.perf_counter() - t_start
    code = int(info[kd.I_STATUS])
    fp = int(info[kd.I_FAIL_PHASE])
    return DescentResult(STATUS_NAMES.get(code, f"status_{code}"), code,
                         PHASE_NAMES[fp] if 0 <= fp < len(PHASE_NAMES) else None,
                         rec, ev, info, gs, t0, float(x[6]), wall)


# ======================================================================= reporting
def trajectory_table(setup: DescentSetup, result: DescentResult) -> dict:
    """Trajectory columns (numpy arrays, SI units, see :data:`TRAJECTORY_UNITS`)."""
    return trajectory_columns(setup, result.rows, result.gs)


def trajectory_columns(setup: DescentSetup, rows: np.ndarray, gs: np.ndarray) -> dict:
    """Trajectory columns of kernel rows ``rows`` (``R_*``) with the guidance state ``gs``
    (its selected sites set the height reference of phases 3-6); see :func:`trajectory_table`."""
    r = rows
    site = setup.site
    t = r[:, kd.R_T]
    pos = r[:, kd.R_X:kd.R_X + 3]
    vel = r[:, kd.R_X + 3:kd.R_X + 6]
    r_pa, v_pa = site.mci_to_pa_state(t, pos, vel)
    rn = np.linalg.norm(r_pa, axis=1)
    up = r_pa / rn[:, None]
    vz = np.sum(v_pa * up, axis=1)
    vh = np.linalg.norm(v_pa - vz[:, None] * up, axis=1)
    phase = r[:, kd.R_PHASE].astype(np.int64)
    # height above the phase's reference surface
    r_ref = np.full(t.shape, site.r_site_m)
    rs = float(np.linalg.norm(gs[kd.GS_FINE:kd.GS_FINE + 3]))
    rc = float(np.linalg.norm(gs[kd.GS_COARSE:kd.GS_COARSE + 3]))
    if rc > 0:
        r_ref[phase == kd.PH_COARSE] = rc
    if rs > 0:
        r_ref[phase >= kd.PH_FINE] = rs
    enu = site.pa_to_enu(r_pa)
    lat, lon, _ = site.pa_to_latlon(r_pa)
    u = r[:, kd.R_DIR:kd.R_DIR + 3]
    u_pa = site.mci_to_pa(t, u)
    with np.errstate(invalid="ignore"):
        tilt = np.degrees(np.arccos(np.clip(np.sum(u_pa * up, axis=1), -1.0, 1.0)))
    tilt[r[:, kd.R_THRUST] <= 0] = np.nan
    cols = {
        "t_s": r[:, kd.R_TEL], "t_tdb_s": t, "phase": phase,
        "phase_name": np.array([PHASE_NAMES[min(max(p, 0), 5)] for p in phase]),
        "x_mci_m": pos[:, 0], "y_mci_m": pos[:, 1], "z_mci_m": pos[:, 2],
        "vx_mci_mps": vel[:, 0], "vy_mci_mps": vel[:, 1], "vz_mci_mps": vel[:, 2],
        "mass_kg": r[:, kd.R_X + 6], "thrust_n": r[:, kd.R_THRUST],
        "thrust_cmd_n": r[:, kd.R_TCMD], "ux_mci": u[:, 0], "uy_mci": u[:, 1], "uz_mci": u[:, 2],
        "mass_flow_kgps": r[:, kd.R_MDOT], "saturated": r[:, kd.R_SAT] > 0,
        "height_m": rn - r_ref, "speed_mps": np.linalg.norm(v_pa, axis=1),
        "horizontal_speed_mps": vh, "vertical_speed_mps": vz,
        "east_m": enu[:, 0], "north_m": enu[:, 1], "up_m": enu[:, 2],
        "lat_deg": lat, "lon_deg": lon, "thrust_tilt_deg": tilt,
    }
    return cols


def write_trajectory_parquet(path, cols: dict, metadata: dict | None = None) -> None:
    """Write the trajectory table with units in the field metadata (pyarrow)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = []
    arrays = []
    for k, v in cols.items():
        arr = pa.array(v)
        fields.append(pa.field(k, arr.type, metadata={"unit": TRAJECTORY_UNITS.get(k, "")}))
        arrays.append(arr)
    meta = {k: json.dumps(v, default=str) for k, v in (metadata or {}).items()}
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))
    from lunarmc.io import atomic_path

    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def phases_summary(setup: DescentSetup, result: DescentResult) -> list[dict]:
    """Per-phase entries of ``summary.json`` (state at the end of each phase, flight order)."""
    out = []
    for i, name in enumerate(PHASE_NAMES):
        e = result.ev[i]
        if e[kd.E_DONE] != 1.0:
            continue
        d = {"name": name, "t_start_s": float(e[kd.E_T0] - result.t0_tdb_s),
             "t_end_s": float(e[kd.E_T1] - result.t0_tdb_s), "height_m": float(e[kd.E_H]),
             "speed_mps": float(e[kd.E_SPEED]), "horizontal_speed_mps": float(e[kd.E_VH]),
             "vertical_speed_mps": float(e[kd.E_VZ]), "mass_kg": float(e[kd.E_M]),
             "fuel_kg": float(e[kd.E_FUEL]),
             "thrust_mean_n": float(e[kd.E_TMEAN]), "thrust_min_n": float(e[kd.E_TMIN]),
             "thrust_max_n": float(e[kd.E_TMAX]), "time_at_thrust_bound_s": float(e[kd.E_SAT]),
             "thrust_tilt_deg": float(e[kd.E_TILT]), "terminal_condition_met": bool(e[kd.E_OK]),
             "checks": _checks(i, e, setup)}
        out.append(d)
    return out


def _checks(i, e, setup):
    t = setup.tol
    if i == kd.PH_BRAKING:
        return {"height_error_m": float(e[kd.E_C1]), "height_tol_m": t.braking_height_m,
                "speed_error_mps": float(e[kd.E_C2]), "speed_tol_mps": t.braking_speed_mps}
    if i == kd.PH_ADJUST:
        return {"horizontal_speed_mps": float(e[kd.E_C1]),
                "horizontal_speed_tol_mps": t.adjust_horizontal_speed_mps,
                "thrust_tilt_deg": float(e[kd.E_C2]), "thrust_tilt_tol_deg": t.adjust_tilt_deg}
    if i == kd.PH_FREEFALL:
        return {"vertical_speed_mps": float(e[kd.E_C1]),
                "vertical_limit_mps": t.touchdown_vertical_mps,
                "horizontal_speed_mps": float(e[kd.E_C2]),
                "horizontal_limit_mps": t.touchdown_horizontal_mps}
    tv, th = {kd.PH_COARSE: (t.coarse_speed_mps, t.coarse_height_m),
              kd.PH_FINE: (t.fine_speed_mps, t.fine_height_m),
              kd.PH_SLOW: (t.slow_speed_mps, t.slow_height_m)}[i]
    return {"speed_mps": float(e[kd.E_C1]), "speed_tol_mps": tv,
            "height_error_m": float(e[kd.E_C2]), "height_tol_m": th,
            "position_miss_m": float(e[kd.E_C3]), "position_tol_m": t.hover_position_m}


# ================================================================ optimal reference
def optimal_reference(setup: DescentSetup, guess: DescentResult):
    """Solve the open-loop fuel-optimal reference for the setup's boundary conditions.

    The hover points are the ones the guess (normally the closed-loop nominal) selected;
    the initial guess is its trajectory. Returns
    :class:`lunarmc.descent.optimal.OptimalResult`.
    """
    from lunarmc.descent.optimal import OptimalProblem, solve_optimal_reference

    oc = setup.dcfg["optimal"]
    ev = guess.ev
    if not np.all(ev[:kd.PH_FREEFALL, kd.E_DONE] == 1.0):
        raise InputError("optimal_reference: the guess trajectory did not complete phases 1-5")
    gs = guess.gs
    tg = []
    for surf, h in ((gs[kd.GS_COARSE:kd.GS_COARSE + 3], setup.targets.coarse_hover_height_m),
                    (gs[kd.GS_FINE:kd.GS_FINE + 3], setup.targets.fine_hover_height_m),
                    (gs[kd.GS_FINE:kd.GS_FINE + 3], setup.targets.slow_end_height_m)):
        up = surf / np.linalg.norm(surf)
        tg.append(surf + h * up)
    ka = int(oc["segments_arc"])
    arcs = ((0, int(oc["segments_braking"])), (1, int(oc["segments_adjust"])),
            (2, ka), (2, ka), (3, max(ka - 1, 2)), (3, max(ka - 1, 2)), (4, max(ka - 1, 2)),
            (4, max(ka - 1, 2)))
    v = setup.vehicle
    prob = OptimalProblem(setup.t0_tdb_s, setup.x0, setup.gm_onboard_m3ps2,
                          v.exhaust_velocity_mps, v.thrust_min_n, v.thrust_max_n,
                          math.radians(v.rate_limit_dps), setup.site,
                          setup.targets.braking_end_height_m, setup.targets.braking_end_speed_mps,
                          setup.targets.adjust_end_height_m, np.array(tg), arcs=arcs,
                          nsub=int(oc["substeps"]))
    r = guess.rows
    t_rec = r[:, kd.R_T]
    x_rec = r[:, kd.R_X:kd.R_X + 7]
    u_rec = r[:, kd.R_DIR:kd.R_DIR + 3] * r[:, kd.R_THRUST:kd.R_THRUST + 1]
    arc_times = [setup.t0_tdb_s, ev[0, kd.E_T1], ev[1, kd.E_T1]]
    for p in (kd.PH_COARSE, kd.PH_FINE, kd.PH_SLOW):
        tsw = ev[p, kd.E_TSWITCH]
        if not (ev[p, kd.E_T0] < tsw < ev[p, kd.E_T1]):
            tsw = 0.5 * (ev[p, kd.E_T0] + ev[p, kd.E_T1])
        arc_times += [tsw, ev[p, kd.E_T1]]
    return solve_optimal_reference(prob, t_rec, x_rec, u_rec, arc_times,
                                   maxiter=int(oc["max_iterations"]))


def point_mass_model(setup: DescentSetup):
    """The onboard point-mass model as a truth :class:`ForceArrays` (same-model runs)."""
    from lunarmc.forces import ForceModelConfig, pack_force_model
    from lunarmc.gravity.io import builtin_low_degree_field

    fc = ForceModelConfig(earth=False, sun=False, jupiter=False, srp=False, rotation="none",
                          gm_moon_m3ps2=setup.gm_onboard_m3ps2)
    return pack_force_model(fc, gravity_field=builtin_low_degree_field(0), nmax=0)


# ====================================================================== nominal run
def _touchdown(setup: DescentSetup, result: DescentResult) -> dict:
    e = result.ev[kd.PH_FREEFALL]
    site = setup.site
    out = {"vertical_speed_mps": None, "horizontal_speed_mps": None, "lat_deg": None,
           "lon_deg": None, "x_m": None, "y_m": None, "distance_to_site_m": None,
           "slope_deg": None, "roughness_m": None, "safe": False}
    if e[kd.E_DONE] != 1.0:
        return out
    r_pa = e[kd.E_R:kd.E_R + 3]
    lat, lon, _ = site.pa_to_latlon(r_pa)
    x, y = site.pa_to_map(r_pa)
    fine = result.gs[kd.GS_FINE:kd.GS_FINE + 3]
    fx, fy = site.pa_to_map(fine)
    out.update(vertical_speed_mps=float(-e[kd.E_VZ]), horizontal_speed_mps=float(e[kd.E_VH]),
               lat_deg=float(lat), lon_deg=float(lon), x_m=float(x), y_m=float(y),
               distance_to_site_m=float(math.hypot(float(x - fx), float(y - fy))),
               distance_to_nominal_site_m=float(math.hypot(float(x), float(y))))
    safe_speed = bool(e[kd.E_OK])
    if setup.terrain is not None:
        from lunarmc.terrain import evaluate_point

        dem = setup.terrain.run_fine(int(result.gs[kd.GS_COARSE_I]))[0]
        b = dem.bounds
        if not (b[0] <= x <= b[2] and b[1] <= y <= b[3]):
            dem = setup.terrain.coarse
        ps = evaluate_point(dem, float(x), float(y))
        out.update(slope_deg=ps.slope_deg, roughness_m=ps.roughness_m,
                   safe=bool(ps.safe and safe_speed), terrain_evaluable=ps.evaluable,
                   dem=dem.name)
    else:
        out["safe"] = safe_speed
    return out


def _sites(setup: DescentSetup, result: DescentResult) -> dict:
    out = {}
    t = setup.terrain
    ci = int(result.gs[kd.GS_COARSE_I])
    for key, sel, idx in (("coarse", t.coarse_selection if t else None, ci),
                          ("fine", t.fine_for(ci)[1] if t else None, int(result.gs[kd.GS_FINE_I]))):
        if sel is None or idx < 0 or idx >= len(sel.candidates):
            surf = result.gs[(kd.GS_COARSE if key == "coarse" else kd.GS_FINE):][:3]
            if np.linalg.norm(surf) == 0.0:
                out[key] = None       # the run ended before this site was selected
                continue
            x, y = setup.site.pa_to_map(surf)
            out[key] = {"x_m": float(x), "y_m": float(y),
                        "note": "no DEM candidate: nominal site (coarse) / coarse site (fine)"}
            continue
        c = sel.candidates[idx].as_dict()
        c["candidate_index"] = idx
        out[key] = c
    return out


def run_nominal(cfg: dict, out_dir: Path, navigation: str = "perfect", *,
                terrain: DescentTerrain | None | str = "auto") -> dict:
    """The ``lunarmc descent nominal`` command: nominal closed-loop descent and its outputs.

    Writes into ``out_dir``: ``trajectory.parquet`` (units in the field metadata),
    ``hazard_2400m.tif`` and ``hazard_100m.tif`` (hazard maps of the two DEMs),
    ``dem_2400m.tif`` and ``dem_100m.tif`` (the DEMs), ``trajectory.png`` and ``sites.png``,
    and last ``summary.json`` (fuel, duration, margin, optimum and gap, touchdown, orbit,
    phases, sites, models; standard JSON, non-finite numbers as null). Every file is written
    atomically and the old summary is removed before the first (:func:`begin_nominal_outputs`):
    a killed run leaves no summary, never a new trajectory beside an old summary.

    Parameters
    ----------
    cfg : dict
        Validated config.
    out_dir : Path
    navigation : {'perfect', 'noisy', 'filter'}
        'filter' flies on the onboard EKF's estimate
        (:func:`lunarmc.navigation.descent.run_nominal_filtered`, which also writes
        ``navigation.parquet`` and the consistency figures); 'noisy' adds correlated position/velocity errors (:func:`navigation_noise` with
        the ``descent.navigation`` sigmas and correlation time, seeded from
        ``study.seed``) to the estimate the guidance uses.
    terrain : DescentTerrain, None or 'auto', keyword-only
        As :func:`build_setup` (tests pass small DEMs; the command uses 'auto').

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    from lunarmc.io import write_json

    if navigation == "filter":
        from lunarmc.navigation.descent import run_nominal_filtered

        return run_nominal_filtered(cfg, out_dir, terrain=terrain)
    if navigation not in ("perfect", "noisy"):
        raise InputError(f"navigation must be 'perfect', 'noisy' or 'filter', got {navigation!r}")
    t_start = time.perf_counter()
    setup = build_setup(cfg, terrain=terrain)
    nav = None
    if navigation == "noisy":
        nc = setup.dcfg["navigation"]
        seed = int((cfg.get("study") or {}).get("seed", 0))
        rng = np.random.default_rng(np.random.SeedSequence([seed, 3]))
        nav = navigation_noise(rng, 20000, float(nc["position_sigma_m"]),
                               float(nc["velocity_sigma_mps"]), float(nc["correlation_time_s"]))
    res = simulate(setup, nav_err=nav)
    summary = nominal_summary(setup, res, navigation=navigation)
    if setup.dcfg["optimal"]["enabled"] and res.ev[kd.PH_SLOW, kd.E_DONE] == 1.0:
        opt = optimal_reference(setup, res)
        same = simulate(setup, force_arrays=point_mass_model(setup), record=False)
        fuel_cl = float(res.ev[kd.PH_SLOW, kd.E_M])
        summary["optimal_reference_fuel_kg"] = opt.fuel_kg
        summary["optimal_reference"] = opt.summary()
        summary["gap_to_optimum_percent"] = 100.0 * ((setup.vehicle.mass_kg - fuel_cl) - opt.fuel_kg) / opt.fuel_kg
        fuel_same = setup.vehicle.mass_kg - float(same.ev[kd.PH_SLOW, kd.E_M])
        summary["closed_loop_same_model_fuel_kg"] = fuel_same
        summary["gap_same_model_percent"] = 100.0 * (fuel_same - opt.fuel_kg) / opt.fuel_kg
    else:
        summary["optimal_reference_fuel_kg"] = None
    summary["wall_time_s"] = time.perf_counter() - t_start
    cols = trajectory_table(setup, res)
    out = begin_nominal_outputs(out_dir)
    write_trajectory_parquet(out / "trajectory.parquet", cols,
                             {"lunarmc": {"kind": "descent_nominal", "status": res.status},
                              "units": TRAJECTORY_UNITS})
    if setup.terrain is not None:
        from lunarmc.terrain import write_hazard_geotiff
        from lunarmc.terrain.dem import write_dem_geotiff

        write_hazard_geotiff(out / "hazard_2400m.tif", setup.terrain.coarse, setup.terrain.coarse_selection)
        write_hazard_geotiff(out / "hazard_100m.tif", setup.terrain.fine, setup.terrain.fine_selection)
        # the DEMs themselves, for the report's hillshade and the Rerun terrain meshes
        write_dem_geotiff(out / "dem_2400m.tif", setup.terrain.coarse)
        write_dem_geotiff(out / "dem_100m.tif", setup.terrain.fine)
    if setup.dcfg["output"]["figures"]:
        from lunarmc.descent.figures import plot_sites, plot_trajectory

        plot_trajectory(cols, setup, out / "trajectory.png")
        if setup.terrain is not None:
            plot_sites(setup, res, cols, out / "sites.png")
    write_json(out / "summary.json", summary)  # last: the marker of a complete output
    return summary


#: Files ``descent nominal`` may write besides ``summary.json`` (which it writes last).
NOMINAL_OUTPUTS = ("trajectory.parquet", "hazard_2400m.tif", "hazard_100m.tif", "dem_2400m.tif", "dem_100m.tif",
                   "trajectory.png", "sites.png", "navigation.parquet", "navigation_errors.png",
                   "navigation_consistency.png")


def begin_nominal_outputs(out_dir) -> Path:
    """Start the outputs of ``descent nominal`` in ``out_dir`` (:func:`lunarmc.io.begin_outputs`):
    the previous ``summary.json``, the files a run may not rewrite and orphan temporaries go,
    so the folder never shows new files beside an old summary."""
    from lunarmc.io import begin_outputs

    return begin_outputs(out_dir, ["trajectory.parquet"], marker="summary.json", optional=NOMINAL_OUTPUTS[1:])


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    return str(o)


def nominal_summary(setup: DescentSetup, res: DescentResult, navigation: str = "perfect") -> dict:
    """The ``summary.json`` content of a run (without the optimal reference)."""
    from lunarmc.timescales import tdb_s_to_utc

    fuel = res.fuel_kg
    return {
        "status": res.status,
        "fail_phase": res.fail_phase,
        "navigation": navigation,
        "fuel_kg": fuel,
        "duration_s": res.duration_s,
        "fuel_margin_kg": setup.vehicle.propellant_kg - fuel,
        "ignition_utc": tdb_s_to_utc(res.t0_tdb_s),
        "touchdown_utc": tdb_s_to_utc(float(res.info[kd.I_T_END])),
        "touchdown": _touchdown(setup, res),
        "orbit": setup.start.summary(),
        "phases": phases_summary(setup, res),
        "sites": _sites(setup, res),
        "models": setup.models,
        "braking": {"design_thrust_n": setup.gcfg.braking_throttle * setup.vehicle.thrust_max_n,
                    "aim_along_m": float(setup.gp[kd.G_AIM_DR]),
                    "aim_cross_m": float(setup.gp[kd.G_AIM_CR]),
                    "guidance_max_residual": float(res.info[kd.I_NPC_MAXRES]),
                    "guidance_failures": int(res.gs[kd.GS_NPC_FAIL])},
        "kernel_wall_s": res.wall_s,
        "steps": int(res.info[kd.I_STEPS]),
    }

"""Monte Carlo adapter of Mission A (powered descent) for :mod:`lunarmc.mc.runner`.

Interface (see the runner's module docstring): :data:`METRICS`, :data:`STATISTICS`,
:data:`RANKING_METRICS`, :func:`sources`, :func:`prepare`, :func:`run_one`,
:func:`run_many`.

Context (once per chunk, :func:`prepare`)
-----------------------------------------
The :class:`~lunarmc.descent.simulate.DescentSetup` (terrain, site selection, start
geometry, solved aim point, truth and onboard models) is built **once per process** for the
config the adapter flies, :func:`setup_config` (the scenario config with the default
model-mismatch switches applied, :func:`lunarmc.mc.dispersions.apply_mismatches`, and the
per-run gravity anomaly switched off, see below), and cached (:func:`cached_setup`): scenarios and
chunks with the same models and terrain share it. Truth force arrays are cached per
distinct combination of mismatch switches that the runs use (built lazily, so the
one-at-a-time ranking, which switches each mismatch alone, builds one model per case
kind, not per run).

One run (``run_one``)
---------------------
1. **Models**: the truth force model of the run's mismatch switches (bool input columns,
   default the source's ``enabled``). The onboard side (guidance point-mass GM, onboard
   engine model, candidate sites) is the setup's: mismatches only change the truth.
   With ``descent.truth_gravity_table.enabled`` (default), the truth's SH field comes from
   a table along the descent corridor (:func:`gravity_table`, built once per field and
   setup; max 1e-10 m/s^2 from the exact degree-50 sum), the central term, point mascons
   and every other force term exactly, and the exact sum wherever a run leaves the table.
2. **Ignition time** ``ignition_time`` (s): the engine ignites ``dt`` late; the nominal
   ignition state is propagated along the coasting orbit by ``dt`` in the run's truth model
   (RK4, steps <= 1 s, thrust off) and the run starts at ``t0 + dt`` from that state.
3. **Initial state** ``initial_position_rtn`` / ``initial_velocity_rtn``: added in the
   RTN frame of that (time-shifted) state (R radial, N along ``r x v``, T = N x R);
   ``initial_mass`` is added to the mass (the dry mass is fixed, so the extra mass is
   propellant: ``fuel_margin_kg`` is the final mass minus the dry mass).
4. **Engine** (truth): ``T_true = T_cmd (1 + thrust_scale_factor) + thrust_bias T_max``,
   direction rotated by ``thrust_misalignment`` (a fixed rotation vector; the kernel
   applies it in MCI axes since the lander attitude is not simulated), exhaust velocity
   ``ve (1 + exhaust_velocity_scale)``.
5. **DEM height error** ``dem_height_error`` (m, onboard DEM minus true terrain, a
   constant offset of both avoidance DEMs): the onboard heights of the hover points and of
   the engine cut-off refer to the onboard DEM, so with perfect navigation the truth
   hovers ``h3/h4/h5 + e`` above the true surface (the guidance parameters of the run are
   shifted by ``e``) and the free fall starts ``h5 + e`` above the ground it falls to.
   A constant offset does not change footprint slope or roughness, so the terrain-safety
   evaluation of the touchdown point (on the true DEM) is unaffected. In filter runs the
   offset goes to the filter as ``sensor_errors["dem_height_error_m"]`` (its altimeter
   model sees the true terrain) and the guidance parameters are not shifted.
6. **Gravity anomaly** (:mod:`lunarmc.gravity.anomaly`): with ``forces.truth.mascons`` the
   basin point mascons fitted once per study to the truth field's basin signal
   (:func:`lunarmc.gravity.mascons.cached_basin_fit`; basins = the ``dims`` of
   ``mascon_mass_scale``) are dispersed by ``mascon_mass_scale`` (GM x (1 + e)) and
   ``mascon_position`` (east/north/up at the point) and the run adds the dispersed minus the
   nominal points, high-passed above ``gravity.mascons.base_degree``; with
   ``forces.truth.gravity_uncertainty`` the ``gravity_coefficients`` source draws a
   perturbation of the truth coefficients from its own stream. Both are one separate term of
   the run's truth force arrays (:func:`lunarmc.forces.with_anomaly`), the nominal truth
   field untouched. A run with zero mascon draws and the coefficient source off flies the
   setup's truth arrays themselves (bit-identical to the field alone). The setup (aim point)
   is solved without the anomaly.
7. **Navigation**: ``perfect`` - the guidance sees the truth; sensor biases and noise
   sources are unused. ``filter`` - :func:`lunarmc.navigation.descent.simulate_filtered`
   with the run's sensor errors and the generator ``source_generator(run_ss,
   "navigation")``; if that module is not importable the run fails with reason
   ``"navigation filter not available"``.
8. **Injected failure** (reliability test): if ``descent.inject_zero_thrust_run`` equals
   the run id, the true thrust is zero (scale factor -1); the run ends as the kernel
   decides (in practice a ``timeout`` of the main braking) and its reason says
   ``[injected zero thrust]``.

Statuses: the kernel's (``lunarmc.descent.phases.STATUS_NAMES``) map to the runner's
failure reasons ``fuel_exhausted``, ``crash``, ``numerical_failure``,
``constraint_missed`` (also for ``guidance_failure`` and ``timeout``); the ``reason`` is
``"<category>: <details>"``. Metrics of a failed run are given where defined (a run that
missed a hover tolerance still lands) and NaN otherwise; bool metrics are False when
undefined. A run whose touchdown point is unsafe terrain keeps ``status = ok`` (the
kernel met every terminal condition) with ``safe_landing = False``.

Outputs per run: ``metrics`` (:data:`METRICS`), ``series`` (trajectory decimated to
:data:`SERIES_DT_S`, columns :data:`SERIES_UNITS`; filter runs add the navigation
errors ``err_*`` / ``sigma_*`` at the nearest earlier filter time), ``events``
(``phase_end:<phase>`` with ``height_m``, ``speed_mps``, ``condition_met``;
``site_selected:coarse|fine`` with map ``x_m``, ``y_m`` and ``candidate_index``;
``failed:<category>`` at the end of a failed run).

Map frame: ``landing_east_m`` / ``landing_north_m`` are the orthographic map coordinates
of the DEMs (x east, y north, origin at the nominal site; :meth:`SiteFrame.pa_to_map`), the
frame of the hazard maps and site candidates; the series' ``east_m`` / ``north_m`` /
``up_m`` are the topocentric ENU of the site (as ``trajectory.parquet``).
"""

from __future__ import annotations

import importlib
import json
import math
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from lunarmc.core import descent as kd
from lunarmc.core import forces as cf
from lunarmc.errors import ConfigError

__all__ = [
    "METRICS", "STATISTICS", "RANKING_METRICS", "SERIES_DT_S", "SERIES_UNITS", "INJECT_KEY",
    "DescentContext", "sources", "setup_config", "setup_key", "cached_setup", "clear_cache",
    "prepare", "prepare_context", "run_one", "run_many", "dispersed_start",
]

#: Outcome metrics -> SI unit (deg for surface slope; "1" for flags, indices, counts).
METRICS: dict[str, str] = {
    "fuel_kg": "kg",
    "fuel_margin_kg": "kg",
    "duration_s": "s",
    "touchdown_vertical_speed_mps": "m/s",
    "touchdown_horizontal_speed_mps": "m/s",
    "landing_east_m": "m",
    "landing_north_m": "m",
    "landing_error_m": "m",
    "landing_miss_east_m": "m",
    "landing_miss_north_m": "m",
    "site_offset_m": "m",
    "touchdown_slope_deg": "deg",
    "touchdown_roughness_m": "m",
    "safe_landing": "1",
    "terminal_conditions_met": "1",
    "braking_end_height_error_m": "m",
    "braking_end_speed_error_mps": "m/s",
    "adjust_end_horizontal_speed_mps": "m/s",
    "adjust_end_tilt_deg": "deg",
    "coarse_hover_position_error_m": "m",
    "hover_position_error_m": "m",
    "slow_end_position_error_m": "m",
    "slow_end_speed_mps": "m/s",
    "coarse_site_index": "1",
    "fine_site_index": "1",
    "nav_pos_err_m_touchdown": "m",
    "nav_vel_err_mps_touchdown": "m/s",
    "nav_3sigma_m": "m",
}

#: Metric descriptions (for reports).
METRIC_DESCRIPTIONS: dict[str, str] = {
    "fuel_kg": "propellant used from ignition to the end of the run",
    "fuel_margin_kg": "mass left above the dry mass at the end of the run",
    "duration_s": "ignition to touchdown (or to the end of a failed run)",
    "touchdown_vertical_speed_mps": "downward surface-relative speed at touchdown",
    "touchdown_horizontal_speed_mps": "horizontal surface-relative speed at touchdown",
    "landing_east_m": "touchdown point, DEM map x (east) from the nominal site",
    "landing_north_m": "touchdown point, DEM map y (north) from the nominal site",
    "landing_error_m": "horizontal distance of the touchdown point from the selected fine site",
    "landing_miss_east_m": "touchdown minus selected fine site, map x",
    "landing_miss_north_m": "touchdown minus selected fine site, map y",
    "site_offset_m": "distance of the selected fine site from the nominal site (map)",
    "touchdown_slope_deg": "footprint plane slope at the touchdown point (true DEM)",
    "touchdown_roughness_m": "footprint roughness at the touchdown point (true DEM)",
    "safe_landing": "terrain safe at the touchdown point (site-selection criteria) and touchdown speeds within limits",
    "terminal_conditions_met": "every phase met its terminal condition (status ok)",
    "braking_end_height_error_m": "height at the end of main braking minus its target",
    "braking_end_speed_error_mps": "surface speed at the end of main braking minus its target",
    "adjust_end_horizontal_speed_mps": "horizontal speed at the end of the fast adjustment",
    "adjust_end_tilt_deg": "thrust tilt from the vertical at the end of the fast adjustment",
    "coarse_hover_position_error_m": "horizontal miss of the coarse hover point (100 m)",
    "hover_position_error_m": "horizontal miss of the fine hover point (30 m)",
    "slow_end_position_error_m": "horizontal miss of the engine cut-off point (4 m)",
    "slow_end_speed_mps": "speed at engine cut-off",
    "coarse_site_index": "index of the selected coarse candidate (-1: nominal site)",
    "fine_site_index": "index of the selected fine candidate in the fine selection of the selected coarse site (-1: coarse site)",
    "nav_pos_err_m_touchdown": "filter position error norm at the last navigation sample (filter runs)",
    "nav_vel_err_mps_touchdown": "filter velocity error norm at the last navigation sample (filter runs)",
    "nav_3sigma_m": "3 x filter position sigma (root of the variance trace) at the last sample (filter runs)",
}

#: Success flags and 2-D dispersions for :func:`lunarmc.mc.runner.scenario_stats`.
STATISTICS = {
    "success": ["safe_landing", "terminal_conditions_met"],
    "ellipses": {"landing_point": ("landing_east_m", "landing_north_m"),
                 "landing_miss": ("landing_miss_east_m", "landing_miss_north_m")},
}

#: Metrics the error-source ranking uses (:mod:`lunarmc.analysis.study`).
RANKING_METRICS = [
    "fuel_kg", "duration_s", "touchdown_vertical_speed_mps", "touchdown_horizontal_speed_mps",
    "landing_east_m", "landing_north_m", "landing_error_m", "braking_end_height_error_m",
    "braking_end_speed_error_mps", "adjust_end_horizontal_speed_mps", "hover_position_error_m",
]

#: Sample interval of the stored (decimated) trajectory, s.
SERIES_DT_S = 1.0

#: Trajectory series columns -> unit.
SERIES_UNITS: dict[str, str] = {
    "t_s": "s", "t_tdb_s": "s", "east_m": "m", "north_m": "m", "up_m": "m", "height_m": "m",
    "speed_mps": "m/s", "horizontal_speed_mps": "m/s", "vertical_speed_mps": "m/s",
    "mass_kg": "kg", "thrust_n": "N", "throttle": "1", "thrust_east_n": "N",
    "thrust_north_n": "N", "thrust_up_n": "N", "phase": "1", "phase_name": "",
}

#: Config key (in the ``descent`` block) of the injected zero-thrust run: integer run id or null.
INJECT_KEY = "inject_zero_thrust_run"

#: Kernel status name -> runner failure category.
_CATEGORY = {"fuel_exhausted": "fuel_exhausted", "crash": "crash",
             "constraint_missed": "constraint_missed", "numerical_failure": "numerical_failure",
             "guidance_failure": "constraint_missed", "timeout": "constraint_missed"}

_CACHE_SIZE = 2
_SETUPS: dict[str, "_SetupEntry"] = {}
_MAX_PROPAGATION_STEP_S = 1.0
_FILTER_MODULE = "lunarmc.navigation.descent"
_NO_FILTER = "navigation filter not available"


# =============================================================================== sources
def sources(cfg: Mapping):
    """The descent error sources of a config (:func:`lunarmc.mc.dispersions.mission_error_sources`)."""
    from lunarmc.mc.dispersions import mission_error_sources

    return mission_error_sources(cfg, "descent")


# ================================================================= setup and its cache
def setup_config(cfg: Mapping, srcs=None) -> dict:
    """The config the adapter's :class:`DescentSetup` is built from.

    ``cfg`` with the default model-mismatch switches of ``srcs`` (default
    :func:`sources` of ``cfg``) applied, the per-run anomaly switches (``mascons``,
    ``gravity_uncertainty``) switched off in the truth (the anomaly is added per run, see the
    module docstring) and ``descent.inject_zero_thrust_run`` removed (it does not change the
    setup).

    Raises
    ------
    ConfigError
        ``forces.onboard.mascons`` on (the onboard model of the descent has no mascons).
    """
    from lunarmc.mc.dispersions import apply_mismatches

    srcs = list(sources(cfg) if srcs is None else srcs)
    if ((cfg.get("forces") or {}).get("onboard") or {}).get("mascons"):
        raise ConfigError("forces.onboard.mascons", "the descent's onboard model has no point mascons; switch them off")
    c = apply_mismatches(cfg, srcs)
    if isinstance((c.get("forces") or {}).get("truth"), Mapping):
        c["forces"]["truth"]["mascons"] = False
        c["forces"]["truth"]["gravity_uncertainty"] = False
    d = c.get("descent")
    if isinstance(d, Mapping) and INJECT_KEY in d:
        d = dict(d)
        d.pop(INJECT_KEY)
        c["descent"] = d
    return c


def setup_key(cfg: Mapping, srcs=None) -> str:
    """Cache key of the setup of ``cfg``: JSON of the sections of :func:`setup_config` a
    descent setup reads (:data:`lunarmc.config.MISSION_SECTIONS` ``['descent']``)."""
    from lunarmc.config import MISSION_SECTIONS, sections

    c = setup_config(cfg, srcs)
    return json.dumps(sections(c, MISSION_SECTIONS["descent"]), sort_keys=True, default=str)


@dataclass
class _SetupEntry:
    setup: Any
    cfg: dict
    truth: dict = field(default_factory=dict)      # switch key -> (force arrays, work, description)
    anomalies: dict = field(default_factory=dict)  # anomaly key -> TruthAnomaly
    ephemeris_table: Any = None
    tables: dict = field(default_factory=dict)     # field_key -> GravityTable (corridor tables)
    table_of: dict = field(default_factory=dict)   # id-based memo -> field_key
    nominal_track: Any = None                      # (t_tdb_s, r_mci_m) of the nominal flight


def cached_setup(cfg: Mapping, terrain="auto", srcs=None):
    """The :class:`~lunarmc.descent.simulate.DescentSetup` of ``cfg`` (built on first use).

    Parameters
    ----------
    cfg : mapping
        Validated study (or scenario) config.
    terrain : DescentTerrain, None or 'auto'
        Used only when the setup is built here (see
        :func:`lunarmc.descent.simulate.build_setup`); tests and benchmarks pass small DEMs
        so that later :func:`prepare` calls for the same config find them.
    srcs : list of ErrorSource, optional
        Default :func:`sources` of ``cfg``.

    Returns
    -------
    DescentSetup
        Shared, never modified by the runs (at most two setups are kept per process). A
        setup built here with a custom ``terrain`` is what later :func:`prepare` calls for
        the same config get, until :func:`clear_cache`.
    """
    return _entry(cfg, terrain, srcs).setup


def _entry(cfg: Mapping, terrain="auto", srcs=None) -> _SetupEntry:
    from lunarmc.descent.simulate import build_setup

    key = setup_key(cfg, srcs)
    ent = _SETUPS.get(key)
    if ent is None:
        c = setup_config(cfg, srcs)
        setup = build_setup(c, terrain=terrain)
        ent = _SetupEntry(setup, c, ephemeris_table=setup.truth.ephemeris_table)
        while len(_SETUPS) >= _CACHE_SIZE:
            _SETUPS.pop(next(iter(_SETUPS)))
        _SETUPS[key] = ent
    return ent


def clear_cache() -> None:
    """Forget the cached setups (and their truth models)."""
    _SETUPS.clear()


# ======================================================================= gravity anomaly
def _anomaly_key(cfg: Mapping, srcs) -> str:
    from lunarmc.gravity.anomaly import COEFFICIENT_SOURCE, MASS_SOURCE, POSITION_SOURCE

    t = (cfg.get("forces") or {}).get("truth") or {}
    g = cfg.get("gravity") or {}
    spec = {s.name: [list(s.dims), s.params if s.kind == "field" else None] for s in srcs
            if s.name in (MASS_SOURCE, POSITION_SOURCE, COEFFICIENT_SOURCE)}
    return json.dumps({"switches": [bool(t.get("mascons")), bool(t.get("gravity_uncertainty"))],
                       "truth": g.get("truth"), "mascons": g.get("mascons"),
                       "r_sphere": (cfg.get("constants") or {}).get("r_moon_sphere_m"),
                       "paths": cfg.get("paths"), "sources": spec}, sort_keys=True, default=str)


def _truth_anomaly(ent: _SetupEntry, cfg: Mapping, srcs):
    """The (cached) :class:`lunarmc.gravity.anomaly.TruthAnomaly` of the scenario ``cfg``."""
    from lunarmc.gravity.anomaly import truth_anomaly

    key = _anomaly_key(cfg, srcs)
    an = ent.anomalies.get(key)
    if an is None:
        t = (cfg.get("forces") or {}).get("truth") or {}
        fld = None
        if (t.get("mascons") or t.get("gravity_uncertainty")) and \
                (ent.cfg.get("gravity") or {}).get("truth") == (cfg.get("gravity") or {}).get("truth"):
            fld = ent.setup.truth.gravity_field  # the configured truth field, already read
        an = truth_anomaly(cfg, srcs, "descent", field=fld)
        ent.anomalies[key] = an
    return an


# =============================================================================== context
@dataclass
class DescentContext:
    """Shared state of a chunk's runs (built by :func:`prepare_context`).

    Attributes
    ----------
    cfg : dict
        Scenario config (mismatch switches not applied).
    navigation : str
        ``perfect`` or ``filter``.
    setup : DescentSetup
        The shared setup (:func:`cached_setup`).
    sources : list of ErrorSource
        The scenario's error sources (runs may bring their own, e.g. one-at-a-time cases).
    inject_zero_thrust_run : int or None
        ``descent.inject_zero_thrust_run``.
    anomaly : lunarmc.gravity.anomaly.TruthAnomaly
        The per-run gravity anomaly of the truth (mascon dispersion, coefficient uncertainty).
    filter_fn : callable or None
        ``simulate_filtered`` of :mod:`lunarmc.navigation.descent` (filter scenarios).
    filter_error : str
        Why ``filter_fn`` is None.
    prepare_s : float
        Wall time of :func:`prepare_context`, s.
    """

    cfg: dict
    navigation: str
    setup: Any
    sources: list
    inject_zero_thrust_run: int | None
    anomaly: Any
    filter_fn: Any
    filter_error: str
    prepare_s: float
    entry: _SetupEntry = field(repr=False, default=None)
    filter_takes_table: bool = False
    rec: np.ndarray = field(repr=False, default=None)
    gs0: np.ndarray = field(repr=False, default=None)
    nav0: np.ndarray = field(repr=False, default=None)
    thr0: np.ndarray = field(repr=False, default=None)
    safety: dict = field(default_factory=dict)
    default_switches: dict = field(default_factory=dict)
    table_settings: Any = None
    works: dict = field(repr=False, default_factory=dict)  # work-buffer size -> buffer (anomaly runs)

    @property
    def mascons_on(self) -> bool:
        """True when the runs disperse the basin mascons."""
        return self.anomaly is not None and self.anomaly.mascons is not None

    @property
    def models(self) -> dict:
        """Descriptions of the setup's models and of every truth variant built so far."""
        out = dict(self.setup.models)
        out["truth_variants"] = {k: v[2] for k, v in self.entry.truth.items()}
        if self.anomaly is not None and self.anomaly.description:
            out["gravity_anomaly"] = self.anomaly.description
        return out

    def work_for(self, fa) -> np.ndarray:
        """A (shared) work buffer for force arrays ``fa``."""
        n = int(fa.flags[cf.F_WORK_SIZE])
        w = self.works.get(n)
        if w is None:
            w = self.works[n] = np.empty(n)
        return w


def _filter_function():
    try:
        mod = importlib.import_module(_FILTER_MODULE)
    except ModuleNotFoundError as exc:
        if exc.name == _FILTER_MODULE:
            return None, _NO_FILTER
        return None, f"{_NO_FILTER} ({type(exc).__name__}: {exc})"
    except Exception as exc:  # a broken module: say why
        return None, f"{_NO_FILTER} ({type(exc).__name__}: {exc})"
    fn = getattr(mod, "simulate_filtered", None)
    if fn is None:
        return None, f"{_NO_FILTER} ({_FILTER_MODULE} has no simulate_filtered)"
    return fn, ""


def _takes_gravity_table(fn) -> bool:
    import inspect

    try:
        ps = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False
    return "gravity_table" in ps or any(p.kind == p.VAR_KEYWORD for p in ps.values())


def _safety_settings(dem, selection) -> dict:
    """Criteria of ``selection`` and the grid of ``dem`` for :func:`_terrain_safety`."""
    from lunarmc.terrain.hazard import (FOOTPRINT_DIAMETER_M, MAX_ROUGHNESS_M, MAX_SLOPE_DEG,
                                        evaluate_points)

    s = dict(getattr(selection, "settings", None) or {})
    out = {"footprint_diameter_m": float(s.get("footprint_diameter_m", FOOTPRINT_DIAMETER_M)),
           "max_slope_deg": float(s.get("max_slope_deg", MAX_SLOPE_DEG)),
           "max_roughness_m": float(s.get("max_roughness_m", MAX_ROUGHNESS_M))}
    b = dem.bounds
    evaluate_points(dem, 0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]), **out)  # raises for a non-metric DEM
    out.update(bounds=tuple(float(v) for v in b), grid_args=tuple(float(v) for v in dem.grid_args()),
               heights=np.ascontiguousarray(dem.heights, dtype=np.float64))
    return out


def prepare_context(cfg: Mapping, navigation: str = "perfect", srcs=None, terrain="auto") -> DescentContext:
    """Build the shared context of a chunk.

    Parameters
    ----------
    cfg : mapping
        Validated scenario config (:func:`lunarmc.mc.runner.scenario_config`).
    navigation : {'perfect', 'filter'}
    srcs : list of ErrorSource, optional
        Default :func:`sources` of ``cfg``.
    terrain : DescentTerrain, None or 'auto'
        Terrain of the setup if it has to be built (see :func:`cached_setup`).

    Raises
    ------
    ConfigError
        Unknown navigation mode, bad ``descent.inject_zero_thrust_run``, onboard anomaly
        switches, unknown mascon basins, bad ``gravity_coefficients`` parameters; and whatever :func:`~lunarmc.descent.simulate.build_setup`
        raises.
    """
    t_start = time.perf_counter()
    if navigation not in ("perfect", "filter"):
        raise ConfigError("montecarlo.scenarios.navigation", f"expected 'perfect' or 'filter', got {navigation!r}")
    srcs = list(sources(cfg) if srcs is None else srcs)
    inject = ((cfg.get("descent") or {}).get(INJECT_KEY))
    if inject is not None and (isinstance(inject, bool) or not isinstance(inject, (int, np.integer)) or inject < 0):
        raise ConfigError(f"descent.{INJECT_KEY}", f"expected a run id (integer >= 0) or null, got {inject!r}")
    ent = _entry(cfg, terrain, srcs)
    setup = ent.setup
    anomaly = _truth_anomaly(ent, cfg, srcs)
    fn, err = (None, "")
    if navigation == "filter":
        fn, err = _filter_function()
    from lunarmc.descent.guidance import new_guidance_state

    gc = setup.gcfg
    cycle = min(float(gc.braking_cycle_s), float(gc.coast_cycle_s), float(gc.terminal_cycle_s))
    n_rec = int(max(int(setup.dcfg["output"]["max_rows"]), float(gc.timeout_s) / cycle + 1000))
    gs0 = new_guidance_state(setup.start.braking_params, setup.start.braking_tgo_s, setup.x0, setup.t0_tdb_s)
    terr = setup.terrain
    safety = {}
    if terr is not None:
        safety = {"fine": _safety_settings(terr.fine, terr.fine_selection),
                  "coarse": _safety_settings(terr.coarse, terr.coarse_selection)}
        # the fine DEM of each coarse candidate (index -> settings; 0 is "fine")
        safety["fine_by_coarse"] = {k: (safety["fine"] if k == 0 else _safety_settings(d, sel))
                                    for k, (d, sel) in enumerate(zip(terr.fine_dems, terr.fine_selections))
                                    if d is not None}
    default = {s.name: bool(s.enabled) for s in srcs if s.kind == "mismatch"}
    from lunarmc.descent.gravity_table import table_settings

    tset = table_settings(cfg)
    ctx = DescentContext(cfg=dict(cfg), navigation=navigation, setup=setup, sources=srcs,
                         inject_zero_thrust_run=None if inject is None else int(inject),
                         anomaly=anomaly, filter_fn=fn, filter_error=err, prepare_s=0.0, entry=ent,
                         rec=np.zeros((n_rec, kd.N_REC)), gs0=gs0, nav0=np.zeros((1, 7)), thr0=np.zeros(1),
                         safety=safety, default_switches=default, table_settings=tset,
                         filter_takes_table=fn is not None and _takes_gravity_table(fn))
    # the setup's own truth is the default switch combination
    key = _switch_key(default)
    if key not in ent.truth:
        ent.truth[key] = (setup.truth.force_arrays, setup.work, setup.truth.description)
    ctx.prepare_s = time.perf_counter() - t_start
    return ctx


def prepare(cfg: Mapping, scenario=None) -> DescentContext:
    """Runner hook: the context of a scenario's chunk (the setup is cached per process)."""
    nav = getattr(scenario, "navigation", "perfect") if scenario is not None else "perfect"
    return prepare_context(cfg, nav)


# ============================================================================ truth model
def _switch_key(active: Mapping[str, bool]) -> str:
    return ",".join(f"{k}={int(bool(v))}" for k, v in sorted(active.items()))


def _truth_model(ctx: DescentContext, srcs, active: Mapping[str, bool]):
    """(force arrays, work buffer) of the truth model for the mismatch switches ``active``."""
    from lunarmc.mc.dispersions import apply_mismatches
    from lunarmc.models import build_model

    key = _switch_key(active)
    ent = ctx.entry
    hit = ent.truth.get(key)
    if hit is not None:
        return hit[0], hit[1]
    c = apply_mismatches(ctx.cfg, srcs, active)
    c["forces"]["truth"]["mascons"] = False
    c["forces"]["truth"]["gravity_uncertainty"] = False
    for section in ("gravity", "forces"):
        if c[section]["onboard"] != ent.cfg[section]["onboard"]:
            raise ConfigError(f"{section}.onboard", "a model-mismatch switch changes the onboard model; the descent "
                                                    "adapter only varies the truth per run (set the source's "
                                                    "onboard values to null)")
    over = {}
    g = (c.get("gravity") or {}).get("truth") or {}
    if g.get("gm_m3ps2") is not None:
        over["gm_moon_m3ps2"] = float(g["gm_m3ps2"])
    elif g.get("file") is None:
        over["gm_moon_m3ps2"] = float((c.get("constants") or {}).get("gm_moon_m3ps2", 4.902800066e12))
    t0 = ctx.setup.t0_tdb_s
    built = build_model(c, "truth", t0 - 7200.0, t0 + float(ctx.setup.gcfg.timeout_s) + 600.0,
                        ephemeris_table=ent.ephemeris_table, **over)
    if ent.ephemeris_table is None:
        ent.ephemeris_table = built.ephemeris_table
    from lunarmc.forces import make_work

    fa = built.force_arrays
    ent.truth[key] = (fa, make_work(fa), built.description)
    return ent.truth[key][0], ent.truth[key][1]


# ============================================================================ run inputs
def _vec(values: Mapping, name: str, n: int) -> np.ndarray:
    v = values.get(name)
    if v is None:
        return np.zeros(n)
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size != n:
        raise ValueError(f"error source {name!r}: expected {n} components, got {a.size}")
    return a


def _scalar(values: Mapping, name: str) -> float:
    v = values.get(name)
    return 0.0 if v is None else float(np.asarray(v, dtype=np.float64).reshape(-1)[0])


def dispersed_start(ctx: DescentContext, dr_rtn_m=(0.0, 0.0, 0.0), dv_rtn_mps=(0.0, 0.0, 0.0),
                    dt_ignition_s: float = 0.0, dm_kg: float = 0.0, force_arrays=None, work=None):
    """Dispersed ignition time and state of a run.

    Parameters
    ----------
    ctx : DescentContext
    dr_rtn_m, dv_rtn_mps : array_like (3,)
        Position (m) and velocity (m/s) errors in the RTN frame of the time-shifted
        nominal state: R = r/|r|, N = (r x v)/|r x v|, T = N x R.
    dt_ignition_s : float
        Ignition delay, s (negative: early). The nominal state is propagated by ``dt``
        along the coasting orbit (RK4 with the truth model, steps <= 1 s, no thrust).
    dm_kg : float
        Mass error, kg.
    force_arrays, work : optional
        Truth model for the coast (default: the setup's truth).

    Returns
    -------
    (t0_tdb_s, x0) : (float, ndarray (7,))
        Ignition time (TDB s) and truth state (MCI m, m/s; kg).
    """
    setup = ctx.setup
    fa = setup.truth.force_arrays if force_arrays is None else force_arrays
    wk = setup.work if work is None else work
    x = np.array(setup.x0, dtype=np.float64)
    t = float(setup.t0_tdb_s)
    dt = float(dt_ignition_s)
    if not math.isfinite(dt):
        raise ValueError(f"ignition time error must be finite, got {dt_ignition_s!r}")
    if dt != 0.0:
        n = max(1, int(math.ceil(abs(dt) / _MAX_PROPAGATION_STEP_S)))
        h = dt / n
        out = np.empty(7)
        for k in range(n):
            kd.truth_rk4(t + k * h, x, h, 0.0, 0.0, 0.0, 0.0, fa, wk, out)
            x[:] = out
        t = t + dt
    dr = np.asarray(dr_rtn_m, dtype=np.float64).reshape(3)
    dv = np.asarray(dv_rtn_mps, dtype=np.float64).reshape(3)
    if np.any(dr != 0.0) or np.any(dv != 0.0):
        r, v = x[:3].copy(), x[3:6].copy()
        R = r / np.linalg.norm(r)
        h_vec = np.cross(r, v)
        N = h_vec / np.linalg.norm(h_vec)
        T = np.cross(N, R)
        x[:3] = r + dr[0] * R + dr[1] * T + dr[2] * N
        x[3:6] = v + dv[0] * R + dv[1] * T + dv[2] * N
    x[6] = x[6] + float(dm_kg)
    return t, x


@dataclass
class _RunSpec:
    t0: float
    x0: np.ndarray
    engine: Any
    tp: np.ndarray
    gp: np.ndarray
    fa: Any
    work: np.ndarray
    dem_err_m: float
    values: dict
    injected: bool
    gt: Any = None


def _run_spec(ctx: DescentContext, run_id: int, inputs: Mapping, srcs, run_ss=None) -> _RunSpec:
    from lunarmc.descent.engine import EngineErrors, pack_truth_engine
    from lunarmc.mc.samplers import inputs_by_source

    setup = ctx.setup
    vals = inputs_by_source(inputs, srcs)
    active = dict(ctx.default_switches)
    for s in srcs:
        if s.kind == "mismatch":
            active[s.name] = bool(vals.get(s.name, s.enabled))
    fa, work = _truth_model(ctx, srcs, active)
    if ctx.anomaly is not None:
        fa_run = ctx.anomaly.apply(fa, vals, run_ss, srcs)
        if fa_run is not fa:
            fa, work = fa_run, ctx.work_for(fa_run)
    t0, x0 = dispersed_start(ctx, _vec(vals, "initial_position_rtn", 3), _vec(vals, "initial_velocity_rtn", 3),
                             _scalar(vals, "ignition_time"), _scalar(vals, "initial_mass"), fa, work)
    v = setup.vehicle
    injected = ctx.inject_zero_thrust_run is not None and int(run_id) == ctx.inject_zero_thrust_run
    if injected:
        ee = EngineErrors(scale=-1.0)
    else:
        ee = EngineErrors(scale=_scalar(vals, "thrust_scale_factor"),
                          bias_n=_scalar(vals, "thrust_bias") * v.thrust_max_n,
                          exhaust_velocity_scale=_scalar(vals, "exhaust_velocity_scale"),
                          misalignment_rad=tuple(_vec(vals, "thrust_misalignment", 3)))
    tp = pack_truth_engine(v, ee)
    dem = _scalar(vals, "dem_height_error")
    gp = setup.gp
    if dem != 0.0 and ctx.navigation == "perfect":
        gp = gp.copy()
        for i in (kd.G_H3, kd.G_H4, kd.G_H5):
            gp[i] += dem
    return _RunSpec(t0, x0, ee, tp, gp, fa, work, dem, vals, injected, gravity_table(ctx, fa))


def gravity_table(ctx: DescentContext, fa):
    """The corridor table of the SH field of truth force model ``fa``
    (:func:`lunarmc.descent.gravity_table.build_gravity_table` along the setup's nominal
    flight, built once per distinct field and kept with the setup), or None when
    ``descent.truth_gravity_table.enabled`` is false or the field has no SH terms.

    Runs of the same field share one table (the one-at-a-time mismatch cases switch third
    bodies and minor effects, not the field); per-run mascons are not in it (evaluated
    exactly, :func:`lunarmc.core.gravity_table.gravity_pa_table`). A force model with fields,
    flags or parameters the table path does not know (``KNOWN_*`` of
    :mod:`lunarmc.core.gravity_table`) gets None: a new per-run term is never dropped.
    """
    from lunarmc.descent.gravity_table import build_gravity_table, field_key

    from lunarmc.core import gravity_table as kg

    st = ctx.table_settings
    if st is None or not st.enabled or int(fa.flags[cf.F_NMAX]) < 1:
        return None
    if (tuple(fa._fields) != kg.KNOWN_FORCE_FIELDS or fa.flags.shape[0] != kg.KNOWN_N_FLAGS
            or fa.params.shape[0] != kg.KNOWN_N_PARAMS):
        return None   # a force term the table path does not know: exact (see kg.KNOWN_FORCE_FIELDS)
    ent = ctx.entry
    memo = (id(fa.C), id(fa.S), int(fa.flags[cf.F_NMAX]), int(fa.flags[cf.F_MMAX]),
            float(fa.params[cf.P_GM_MOON]), float(fa.params[cf.P_R_REF]), st)
    key = ent.table_of.get(memo)
    if key is None:
        key = (field_key(fa), st)
        ent.table_of[memo] = key
        ent.table_of.setdefault("_keep", []).append((fa.C, fa.S))  # ids stay valid
    gt = ent.tables.get(key)
    if gt is None:
        if ent.nominal_track is None:
            from lunarmc.descent.simulate import simulate

            nom = simulate(ctx.setup, record=True)
            rows = nom.rows
            ent.nominal_track = (rows[:, kd.R_T].copy(), rows[:, kd.R_X:kd.R_X + 3].copy())
        gt = build_gravity_table(fa, ent.nominal_track[0], ent.nominal_track[1], st)
        ent.tables[key] = gt
    return gt


def _sensor_errors(vals: Mapping, srcs, dem_err_m: float) -> dict:
    def sigma(name):
        s = next((x for x in srcs if x.name == name), None)
        if s is None or not s.enabled or s.kind != "process":
            return 0.0
        return float(np.sqrt(np.mean(np.asarray(s.params["sigma"], dtype=float) ** 2)))

    return {"accel_bias_mps2": _vec(vals, "accelerometer_bias", 3),
            "accel_noise_sigma_mps2": sigma("accelerometer_noise"),
            "alt_bias_m": _scalar(vals, "altimeter_bias"),
            "alt_scale": _scalar(vals, "altimeter_scale_factor"),
            "alt_noise_sigma_m": sigma("altimeter_noise"),
            "vel_bias_mps": _vec(vals, "velocimeter_bias", 3),
            "vel_noise_sigma_mps": sigma("velocimeter_noise"),
            "dem_height_error_m": float(dem_err_m)}


# ================================================================================ flying
def _fly_perfect(ctx: DescentContext, spec: _RunSpec, observer=None):
    """One kernel call with the context's buffers (or, with ``observer``, the same run cycle by
    cycle: :func:`lunarmc.descent.live.fly_stepwise`); returns a DescentResult viewing ``ctx.rec``."""
    from lunarmc.descent.phases import PHASE_NAMES, STATUS_NAMES
    from lunarmc.descent.simulate import DescentResult

    setup = ctx.setup
    ev = np.zeros((kd.N_PHASES, kd.N_EV))
    info = np.zeros(kd.N_INFO)
    gs = ctx.gs0.copy()
    x = np.ascontiguousarray(spec.x0, dtype=np.float64)
    t_start = time.perf_counter()
    if observer is None:
        if spec.gt is None:
            kd.run_descent(spec.t0, x, spec.fa, spec.work, spec.gp, spec.tp, gs, setup.cand_c, setup.cand_f,
                           ctx.nav0, ctx.thr0, ctx.rec, 1, ev, info)
        else:
            kd.run_descent(spec.t0, x, spec.fa, spec.work, spec.gp, spec.tp, gs, setup.cand_c, setup.cand_f,
                           ctx.nav0, ctx.thr0, ctx.rec, 1, ev, info, spec.gt)
    else:
        from lunarmc.descent.live import fly_stepwise

        fly_stepwise(spec.t0, x, spec.fa, spec.work, spec.gp, spec.tp, gs, setup.cand_c, setup.cand_f,
                     ctx.nav0, ctx.thr0, ctx.rec, 1, ev, info, observer, gravity_table=spec.gt)
    wall = time.perf_counter() - t_start
    code = int(info[kd.I_STATUS])
    fp = int(info[kd.I_FAIL_PHASE])
    return DescentResult(STATUS_NAMES.get(code, f"status_{code}"), code,
                         PHASE_NAMES[fp] if 0 <= fp < len(PHASE_NAMES) else None,
                         ctx.rec, ev, info, gs, spec.t0, float(x[6]), wall)


def _fly_filter(ctx: DescentContext, spec: _RunSpec, run_ss, srcs, observer=None):
    from lunarmc.mc.seeding import source_generator

    rng = source_generator(run_ss, "navigation")
    sens = _sensor_errors(spec.values, srcs, spec.dem_err_m)
    res, nav = ctx.filter_fn(ctx.setup, x0=spec.x0, t0_tdb_s=spec.t0, engine_errors=spec.engine,
                             sensor_errors=sens, rng=rng, record=True, record_every=1, force_arrays=spec.fa,
                             **({} if observer is None else {"observer": observer}),
                             **({} if spec.gt is None or not ctx.filter_takes_table else {"gravity_table": spec.gt}))
    return res, nav


# =============================================================================== outputs
def _nan_metrics() -> dict:
    out = {m: math.nan for m in METRICS}
    out["safe_landing"] = False
    out["terminal_conditions_met"] = False
    return out


def _map_xy(site, r_pa) -> tuple[float, float]:
    x, y = site.pa_to_map(np.asarray(r_pa, dtype=np.float64))
    return float(x), float(y)


def _terrain_safety(ctx: DescentContext, x: float, y: float, coarse_index: int = 0) -> dict | None:
    """Footprint slope, roughness and safety at a touchdown point on the true fine DEM of the
    run's coarse site ``coarse_index`` (candidate 0's if that site has none; the coarse DEM
    outside it or where the fine footprint is not evaluable).

    Same computation and criteria as :func:`lunarmc.terrain.hazard.evaluate_points` with
    the site selection's settings, calling its kernel directly: the DEMs' metric CRS was
    checked once in :func:`prepare_context` (the per-call CRS parse costs ~2 ms).
    """
    from lunarmc.core import terrain as kt

    out = None
    by = ctx.safety.get("fine_by_coarse") or {}
    fine = by.get(int(coarse_index), ctx.safety.get("fine"))
    for key in ("fine", "coarse"):
        s = fine if key == "fine" else ctx.safety.get(key)
        if s is None:
            continue
        b = s["bounds"]
        if not (b[0] <= x <= b[2] and b[1] <= y <= b[3]):
            continue
        buf = np.empty((1, 6))
        kt.footprint_fit_points(s["heights"], *s["grid_args"], np.array([x]), np.array([y]),
                                0.5 * s["footprint_diameter_m"], buf)
        slope = math.degrees(math.atan(math.hypot(buf[0, 1], buf[0, 2])))
        rough = float(buf[0, 3])
        evaluable = bool(buf[0, 5] > 0.5)
        safe = evaluable and slope <= s["max_slope_deg"] and rough <= s["max_roughness_m"]
        out = {"slope_deg": slope, "roughness_m": rough, "safe": bool(safe), "evaluable": evaluable, "dem": key}
        if evaluable:
            return out
    return out


def _metrics(ctx: DescentContext, res) -> dict:
    setup = ctx.setup
    site = setup.site
    ev = res.ev
    gs = res.gs
    m = _nan_metrics()
    fin = res.final_state
    m["fuel_kg"] = float(res.m0_kg - fin[6])
    m["fuel_margin_kg"] = float(fin[6] - setup.vehicle.dry_mass_kg)
    m["duration_s"] = float(res.duration_s)
    m["terminal_conditions_met"] = res.status == "ok"
    tg = setup.targets
    e = ev[kd.PH_BRAKING]
    if e[kd.E_DONE] == 1.0:
        m["braking_end_height_error_m"] = float(e[kd.E_H] - tg.braking_end_height_m)
        m["braking_end_speed_error_mps"] = float(e[kd.E_SPEED] - tg.braking_end_speed_mps)
    e = ev[kd.PH_ADJUST]
    if e[kd.E_DONE] == 1.0:
        m["adjust_end_horizontal_speed_mps"] = float(e[kd.E_VH])
        m["adjust_end_tilt_deg"] = float(e[kd.E_TILT])
    for ph, name in ((kd.PH_COARSE, "coarse_hover_position_error_m"), (kd.PH_FINE, "hover_position_error_m"),
                     (kd.PH_SLOW, "slow_end_position_error_m")):
        if ev[ph, kd.E_DONE] == 1.0:
            m[name] = float(ev[ph, kd.E_C3])
    if ev[kd.PH_SLOW, kd.E_DONE] == 1.0:
        m["slow_end_speed_mps"] = float(ev[kd.PH_SLOW, kd.E_SPEED])
    if ev[kd.PH_COARSE, kd.E_T0] > 0.0:
        m["coarse_site_index"] = float(gs[kd.GS_COARSE_I])
    if ev[kd.PH_FINE, kd.E_T0] > 0.0:
        m["fine_site_index"] = float(gs[kd.GS_FINE_I])
    fine = gs[kd.GS_FINE:kd.GS_FINE + 3]
    have_fine = bool(np.linalg.norm(fine) > 0.0)
    if have_fine:
        fx, fy = _map_xy(site, fine)
        m["site_offset_m"] = math.hypot(fx, fy)
    e = ev[kd.PH_FREEFALL]
    if e[kd.E_DONE] == 1.0:
        x, y = _map_xy(site, e[kd.E_R:kd.E_R + 3])
        m["touchdown_vertical_speed_mps"] = float(-e[kd.E_VZ])
        m["touchdown_horizontal_speed_mps"] = float(e[kd.E_VH])
        m["landing_east_m"] = x
        m["landing_north_m"] = y
        if have_fine:
            m["landing_miss_east_m"] = x - fx
            m["landing_miss_north_m"] = y - fy
            m["landing_error_m"] = math.hypot(x - fx, y - fy)
        speeds_ok = bool(e[kd.E_OK] == 1.0)
        ci = int(gs[kd.GS_COARSE_I]) if ev[kd.PH_COARSE, kd.E_T0] > 0.0 else 0
        ts = _terrain_safety(ctx, x, y, ci)
        if ts is None:
            m["safe_landing"] = speeds_ok
        else:
            m["touchdown_slope_deg"] = ts["slope_deg"]
            m["touchdown_roughness_m"] = ts["roughness_m"]
            m["safe_landing"] = bool(ts["safe"] and speeds_ok)
    return m


_CHECKS = {  # phase -> (label, ev column, tolerance attribute or None) of phase_end
    kd.PH_BRAKING: (("height error", kd.E_C1, "m", "braking_height_m"),
                    ("speed error", kd.E_C2, "m/s", "braking_speed_mps")),
    kd.PH_ADJUST: (("horizontal speed", kd.E_C1, "m/s", "adjust_horizontal_speed_mps"),
                   ("thrust tilt", kd.E_C2, "deg", "adjust_tilt_deg")),
    kd.PH_COARSE: (("speed", kd.E_C1, "m/s", "coarse_speed_mps"), ("height error", kd.E_C2, "m", "coarse_height_m"),
                   ("miss", kd.E_C3, "m", "hover_position_m")),
    kd.PH_FINE: (("speed", kd.E_C1, "m/s", "fine_speed_mps"), ("height error", kd.E_C2, "m", "fine_height_m"),
                 ("miss", kd.E_C3, "m", "hover_position_m")),
    kd.PH_SLOW: (("speed", kd.E_C1, "m/s", "slow_speed_mps"), ("height error", kd.E_C2, "m", "slow_height_m"),
                 ("miss", kd.E_C3, "m", "hover_position_m")),
    kd.PH_FREEFALL: (("touchdown vertical speed", kd.E_C1, "m/s", "touchdown_vertical_mps"),
                     ("touchdown horizontal speed", kd.E_C2, "m/s", "touchdown_horizontal_mps")),
}


def _reason(ctx: DescentContext, res, injected: bool) -> tuple[str, str]:
    """(category, reason text) of a failed run."""
    from lunarmc.descent.phases import PHASE_NAMES

    status = res.status
    cat = _CATEGORY.get(status, "numerical_failure")
    phase = res.fail_phase or "?"
    detail = f"{status} in {phase}"
    fp = int(res.info[kd.I_FAIL_PHASE])
    if status == "timeout":
        detail += f" (descent longer than {ctx.setup.gcfg.timeout_s:g} s)"
    elif status == "fuel_exhausted":
        detail += f" (mass at the dry limit {ctx.setup.vehicle.dry_mass_kg:g} kg)"
    elif status in ("constraint_missed", "crash") and 0 <= fp < len(PHASE_NAMES) and res.ev[fp, kd.E_DONE] == 1.0:
        e = res.ev[fp]
        bad = []
        for label, col, unit, tol_name in _CHECKS.get(fp, ()):
            tol = float(getattr(ctx.setup.tol, tol_name))
            if not e[col] <= tol:
                bad.append(f"{label} {e[col]:.3g} {unit} > {tol:g} {unit}")
        if bad:
            detail += " (" + ", ".join(bad) + ")"
    elif status == "crash":
        detail += " (ground contact before the free fall)"
    text = f"{cat}: {detail}"
    if injected:
        text += " [injected zero thrust]"
    return cat, text


def _events(ctx: DescentContext, res, failed: str | None) -> list[dict]:
    from lunarmc.descent.phases import PHASE_NAMES

    site = ctx.setup.site
    t0 = res.t0_tdb_s
    ev = res.ev
    out = []
    for ph, name in enumerate(PHASE_NAMES):
        e = ev[ph]
        if ph in (kd.PH_COARSE, kd.PH_FINE) and e[kd.E_T0] > 0.0:
            key = "coarse" if ph == kd.PH_COARSE else "fine"
            b = kd.GS_COARSE if ph == kd.PH_COARSE else kd.GS_FINE
            surf = res.gs[b:b + 3]
            if np.linalg.norm(surf) > 0.0:
                x, y = _map_xy(site, surf)
                idx = res.gs[kd.GS_COARSE_I if ph == kd.PH_COARSE else kd.GS_FINE_I]
                out.append({"t_s": float(e[kd.E_T0] - t0), "event": f"site_selected:{key}", "x_m": x, "y_m": y,
                            "candidate_index": float(idx)})
        if e[kd.E_DONE] == 1.0:
            out.append({"t_s": float(e[kd.E_T1] - t0), "event": f"phase_end:{name}", "height_m": float(e[kd.E_H]),
                        "speed_mps": float(e[kd.E_SPEED]), "condition_met": float(e[kd.E_OK])})
    if failed is not None:
        out.append({"t_s": float(res.duration_s), "event": f"failed:{failed}"})
    out.sort(key=lambda d: d["t_s"])
    return out


def _decimated(res):
    """A DescentResult holding only the rows of the decimated series (copies)."""
    from lunarmc.descent.simulate import DescentResult

    rows = res.rows
    n = rows.shape[0]
    if n == 0:
        keep = np.zeros(0, dtype=bool)
    else:
        b = np.floor(rows[:, kd.R_TEL] / SERIES_DT_S + 1e-9)
        ph = rows[:, kd.R_PHASE]
        keep = np.ones(n, dtype=bool)
        keep[1:] = (b[1:] != b[:-1]) | (ph[1:] != ph[:-1])
        keep[-1] = True
    sub = np.ascontiguousarray(rows[keep])
    info = res.info.copy()
    info[kd.I_NROWS] = sub.shape[0]
    return DescentResult(res.status, res.status_code, res.fail_phase, sub, res.ev, info, res.gs,
                         res.t0_tdb_s, res.m0_kg, res.wall_s)


def series_columns(setup, rows: np.ndarray, gs: np.ndarray) -> dict:
    """The columns of a run's series (:data:`SERIES_UNITS`) for kernel trajectory rows ``rows``
    and guidance state ``gs`` (numpy arrays; ``phase_name`` strings)."""
    from lunarmc.descent.simulate import trajectory_columns

    cols = trajectory_columns(setup, rows, gs)
    thrust = np.asarray(cols["thrust_n"], dtype=float)
    u = np.column_stack([cols["ux_mci"], cols["uy_mci"], cols["uz_mci"]])
    u_enu = setup.site.mci_to_pa(np.asarray(cols["t_tdb_s"], float), u) @ setup.site.enu_pa.T
    out = {k: cols[k] for k in ("t_s", "t_tdb_s", "east_m", "north_m", "up_m", "height_m", "speed_mps",
                                "horizontal_speed_mps", "vertical_speed_mps", "mass_kg", "thrust_n")}
    out["throttle"] = thrust / setup.vehicle.thrust_max_n
    out["thrust_east_n"] = thrust * u_enu[:, 0]
    out["thrust_north_n"] = thrust * u_enu[:, 1]
    out["thrust_up_n"] = thrust * u_enu[:, 2]
    out["phase"] = np.asarray(cols["phase"], dtype=np.int64)
    out["phase_name"] = cols["phase_name"]
    return out


def _series(ctx: DescentContext, res, nav: pd.DataFrame | None = None) -> pd.DataFrame:
    d = _decimated(res)
    df = pd.DataFrame(series_columns(ctx.setup, d.rows, d.gs))
    units = dict(SERIES_UNITS)
    if nav is not None and len(nav) and "t_s" in nav.columns:
        extra = [c for c in nav.columns if (c.startswith("err_") or c.startswith("sigma_")) and c not in df.columns]
        if extra:
            nv = nav[["t_s", *extra]].sort_values("t_s", kind="stable")
            df = pd.merge_asof(df.sort_values("t_s", kind="stable"), nv.astype({"t_s": float}), on="t_s",
                               direction="backward")
            for c in extra:
                units[c] = _unit_from_name(c)
    df.attrs["units"] = {c: units.get(c, "") for c in df.columns}
    return df


def _unit_from_name(name: str) -> str:
    for suffix, unit in (("_mps2", "m/s^2"), ("_mps", "m/s"), ("_m2", "m^2"), ("_m", "m"), ("_rad", "rad"),
                         ("_s", "s")):
        if name.endswith(suffix):
            return unit
    return ""


def _nav_metrics(nav: pd.DataFrame | None) -> dict:
    out = {}
    if nav is None or not len(nav):
        return out
    last = nav.iloc[-1]
    cols = list(nav.columns)

    def pick(prefix):
        enu = [f"{prefix}{a}_m" for a in ("east", "north", "up")]
        if all(c in cols for c in enu):
            return enu
        return [c for c in cols if c.startswith(prefix) and c.endswith("_m")]

    pos = pick("err_")
    if pos:
        out["nav_pos_err_m_touchdown"] = float(np.sqrt(np.sum(np.square(last[pos].to_numpy(dtype=float)))))
    sig = pick("sigma_")
    if sig:
        out["nav_3sigma_m"] = 3.0 * float(np.sqrt(np.sum(np.square(last[sig].to_numpy(dtype=float)))))
    vel = [c for c in cols if c.startswith("err_") and c.endswith("_mps")]
    if vel:
        out["nav_vel_err_mps_touchdown"] = float(np.sqrt(np.sum(np.square(last[vel].to_numpy(dtype=float)))))
    return out


# ================================================================================= runs
def run_one(context: DescentContext, run_id: int, inputs: Mapping, run_ss: np.random.SeedSequence,
            srcs=None, observer=None, series: bool = True) -> dict:
    """Runner hook: one descent (see the module docstring).

    Parameters
    ----------
    context : DescentContext
    run_id : int
    inputs : mapping
        The run's row of the inputs table (columns ``<source>.<dim>`` / ``<source>``).
    run_ss : numpy.random.SeedSequence
        The run's root seed sequence (filter runs draw their noise from its
        ``navigation`` child stream).
    srcs : list of ErrorSource, optional
        The sources the row was sampled with (default: the context's).
    observer : lunarmc.descent.live.DescentObserver, optional
        Told of the run as it flies (``lunarmc record --connect``); the results are the same.
    series : bool
        False: leave ``series`` None if the run is ok (the series of a failed run is always
        built); everything else is the same.

    Returns
    -------
    dict
        ``status``, ``reason``, ``metrics`` (:data:`METRICS`), ``series`` (DataFrame with
        ``attrs['units']``), ``events`` (list of dicts with ``t_s`` and ``event``).
    """
    ctx = context
    srcs = ctx.sources if srcs is None else list(srcs)
    if ctx.navigation == "filter" and ctx.filter_fn is None:
        return {"status": "failed", "reason": ctx.filter_error or _NO_FILTER, "metrics": _nan_metrics(),
                "series": None, "events": []}
    spec = _run_spec(ctx, run_id, inputs, srcs, run_ss)
    nav = None
    if ctx.navigation == "filter":
        res, nav = _fly_filter(ctx, spec, run_ss, srcs, observer)
        if nav is not None and not isinstance(nav, pd.DataFrame):
            nav = pd.DataFrame(nav)
    else:
        res = _fly_perfect(ctx, spec, observer)
    metrics = _metrics(ctx, res)
    metrics.update(_nav_metrics(nav))
    failed = None
    reason = ""
    if res.status != "ok":
        failed, reason = _reason(ctx, res, spec.injected)
    elif spec.injected:
        reason = "[injected zero thrust]"
    events = _events(ctx, res, failed)
    if spec.injected:
        events.insert(0, {"t_s": 0.0, "event": "injected_failure:zero_thrust"})
    series = _series(ctx, res, nav) if (series or failed is not None) else None
    return {"status": "ok" if failed is None else "failed", "reason": reason, "metrics": metrics,
            "series": series, "events": events}


def _exception_result(exc: BaseException) -> dict:
    tb = traceback.extract_tb(exc.__traceback__)[-1]
    return {"status": "failed", "metrics": {}, "series": None, "events": [],
            "reason": f"exception: {type(exc).__name__}: {exc} ({Path(tb.filename).name}:{tb.lineno})"}


def run_many(context: DescentContext, items: Sequence, progress=None, series_runs: int | None = None) -> list[dict]:
    """Runner hook: the runs of a chunk, in order (``items``: ``(run_id, inputs, run_ss, sources)``).

    Perfect navigation: one numba kernel call per run with the context's buffers (trajectory
    rows, guidance state template, truth work buffers) reused; the Python work per run is
    the input unpacking, the touchdown evaluation and the decimated series. A run that
    raises becomes a failed row with the exception in its reason (as the runner does), so
    the batch never falls back to one-by-one. ``progress`` (tqdm-like, optional) is
    updated once per run. ``series_runs`` (optional): the series of an ok run with id
    ``>= series_runs`` is not built (``series`` None; the chunk does not keep it, see
    :func:`lunarmc.mc.runner.run_chunk`); the other outputs are the same.
    """
    out = []
    for rid, inputs, rss, srcs in items:
        try:
            res = run_one(context, int(rid), inputs, rss, srcs,
                          series=series_runs is None or int(rid) < int(series_runs))
        except Exception as exc:  # recorded, the chunk goes on
            res = _exception_result(exc)
        out.append(res)
        if progress is not None:
            progress.update(1)
    return out

"""Descent navigation: a filterpy EKF in the closed loop of the six-phase powered descent.

:func:`simulate_filtered` flies one descent like :func:`lunarmc.descent.simulate.simulate`
but the guidance sees only the onboard filter's estimate. The loop is the Python
composition of the descent kernels (:func:`~lunarmc.core.descent.guidance_step`,
:func:`~lunarmc.core.descent.engine_apply`, :func:`~lunarmc.core.descent.advance`,
:func:`~lunarmc.core.descent.phase_begin`, :func:`~lunarmc.core.descent.phase_end`) with,
per guidance step, the truth sensors (:mod:`lunarmc.navigation.sensors`), the filter
prediction (:func:`lunarmc.core.navigation.nav_predict`) and, when due, the updates.

Filter design
-------------
* ``filterpy.kalman.ExtendedKalmanFilter`` (filterpy does the covariance propagation,
  the gains and the Joseph-form updates); state (16, :mod:`lunarmc.core.navigation`):
  position and inertial velocity in MCI, accelerometer bias (MCI; it also absorbs the
  onboard gravity-model error), altimeter bias and scale factor, velocimeter bias (site
  ENU), onboard-DEM offset, terrain mismatch under the altimeter. Mass is not
  estimated: the guidance gets the true mass (propellant gauging is outside this issue).
* Prediction at every guidance step (1 s in main braking, 0.5 s in fast adjustment and
  the coast arcs, 0.1 s / 0.05 s in the braking arcs of the avoidance phases): strapdown
  integration of the accelerometer's velocity increments with the ONBOARD gravity model
  (``setup.onboard``); a filter step is exactly a guidance step, so the guidance always
  gets an estimate at its own time.
* Updates, altimeter and velocimeter stacked in one filterpy update, at the rates (Hz)
  per phase (braking, adjustment, coarse, fine, slow, free fall) ``(1, 2, 2, 5, 0, 0)``.
  Main braking lasts ~440 s with the height changing by 12 km and the errors evolving on
  time scales of tens of seconds: 1 Hz, the guidance rate, is ample. Below 3 km the
  guidance runs at 2-10 Hz against hover tolerances of 0.1 m/s and 0.5-1 m: 2 Hz in the
  adjustment and the coarse avoidance (2.4 km -> 100 m, ~47 s), 5 Hz in the fine
  avoidance (100 m -> 30 m, ~19 s). None in the slow descent (30 m -> 4 m, ~11 s, it
  starts from a hover at the end of 5 Hz updates: the IMU alone drifts < 0.1 m) and the
  free fall (engine off). About 1150 filterpy calls per descent.
* No update in the braking arcs of phases 3-5 nor in the last 6 s (at the current
  descent rate, below 40 m) of their coast arcs: the terminal E-guidance gains (``12/t_go^2``) turn the
  centimetre steps the estimate takes at each update (velocity and accelerometer-bias
  corrections reaching back to the position) into thrust transients that miss the
  0.05-0.1 m/s hover tolerances; the filter coasts on the IMU for those few seconds.
* Hazard-avoidance position fixes (:mod:`lunarmc.navigation.sensors`): camera at the
  start of the coarse avoidance, lidar at the start of the fine avoidance, applied before
  the site selection of the phase.
* Initial state: the nominal ignition state (the ground orbit determination solution),
  moved to the run's ignition time along the coast; covariance: the spec's OD
  dispersion, RTN position 100/300/100 m, velocity 0.1/0.3/0.1 m/s (1 sigma), the
  sensor-bias sigmas of the spec, and the onboard gravity-model error (``'auto'``: per
  RTN axis, the RMS of truth minus onboard gravity along the nominal trajectory, a
  design-time analysis with the truth model).
* Altimeter terrain mismatch: the filter predicts the range to the onboard DEM at its
  ESTIMATED hit point; the true hit point is off by the horizontal error, so the terrain
  differs by ``sqrt(SF(sqrt(2) sigma_h))`` (structure function of the DEM,
  :meth:`~lunarmc.navigation.sensors.OnboardTerrain.mismatch_sigma`). The filter carries
  it as a Gauss-Markov state (constant while hovering, decorrelating as the ground track
  moves by ``sqrt(2) sigma_h``), reset when a position fix moves the estimated hit point;
  altimeter updates are skipped while its sigma exceeds ``terrain_gate_m`` (1.5 m:
  before the coarse fix, when the horizontal error is hundreds of metres). The altimeter
  Jacobian does not use the DEM slope (``alt_terrain_slopes``): the relief varies on
  scales far below the horizontal uncertainty, and linearising on it fed wrong
  horizontal corrections (ensemble NEES ~40 at the end with slopes, ~6 without).
* Guidance uses only the estimate: phases 1-5 end and are checked on the estimate (the
  site-relative terminal conditions are met in estimate); the free fall ends at the true
  touchdown and its speeds are checked on the truth. The truth checks of every phase
  are in ``result.ev_truth``.
* The thrust-efficiency estimate of the braking guidance is fed the propagation only:
  after an update the stored previous estimate is moved by the same correction, so the
  sample it takes is the accelerometer's (non-gravitational velocity change).
* The onboard site candidates are points of the onboard DEM: with a DEM height error
  ``e`` (onboard minus true) their radii are ``+ e``, and the free fall ends on the true
  ground (radius ``- e``). Without DEMs (``setup.terrain is None``) ``e`` is ignored.
* The altimeter terrain (truth and onboard map) holds candidate 0's fine DEM until the
  coarse site is selected, then the fine DEM of the selected coarse candidate
  (``DescentTerrain.fine_dems``; candidate 0's if it has none), packed once per setup.

Frames and outputs: errors are estimate minus truth in the site ENU frame (position;
surface-relative velocity); the covariance is transformed with the same linear map
(:func:`lunarmc.core.navigation.nav_errors`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd
from filterpy.kalman import ExtendedKalmanFilter

from lunarmc.core import descent as kd
from lunarmc.core import navigation as kn
from lunarmc.errors import ConfigError, InputError
from lunarmc.io import atomic_path, save_figure, write_json
from lunarmc.navigation.sensors import (SPEC_SIGMAS, OnboardTerrain, SensorConfig, SensorErrors,
                                        altimeter_measure,
                                        pack_terrain, position_fix_measure, velocimeter_measure,
                                        with_fine_dem)

__all__ = ["FilterConfig", "filter_config", "simulate_filtered", "run_nominal_filtered",
           "NAV_UNITS", "chi2_band", "ensemble_consistency", "plot_consistency", "DescentEKF",
           "initial_covariance", "navigation_summary", "write_navigation_parquet"]

#: Units of the navigation table columns.
NAV_UNITS = {
    "t_s": "s", "t_tdb_s": "s", "phase": "",
    "err_east_m": "m", "err_north_m": "m", "err_up_m": "m",
    "err_ve_mps": "m/s", "err_vn_mps": "m/s", "err_vu_mps": "m/s",
    "sigma_east_m": "m", "sigma_north_m": "m", "sigma_up_m": "m",
    "sigma_ve_mps": "m/s", "sigma_vn_mps": "m/s", "sigma_vu_mps": "m/s",
    "cov_en_m2": "m^2", "cov_eu_m2": "m^2", "cov_nu_m2": "m^2",
    "nees": "", "nis_alt": "", "nis_vel": "", "nis_fix": "",
    "alt_used": "", "vel_used": "", "alt_terrain_sigma_m": "m",
}
_ERR_COLS = ("err_east_m", "err_north_m", "err_up_m", "err_ve_mps", "err_vn_mps", "err_vu_mps",
             "sigma_east_m", "sigma_north_m", "sigma_up_m", "sigma_ve_mps", "sigma_vn_mps",
             "sigma_vu_mps", "cov_en_m2", "cov_eu_m2", "cov_nu_m2", "nees")
#: columns of the navigation table (one row per filter step), in order
NAV_FRAME_COLUMNS = ["t_s", "t_tdb_s", "phase", *_ERR_COLS, "nis_alt", "nis_vel", "nis_fix", "alt_used",
                     "vel_used", "alt_terrain_sigma_m"]


# ============================================================================ config
@dataclass(frozen=True)
class FilterConfig:
    """Onboard filter settings (``descent.navigation.filter``; defaults = spec values).

    Attributes
    ----------
    position_sigma_rtn_m, velocity_sigma_rtn_mps : (float, float, float)
        Initial covariance: ground OD dispersion, RTN, 1 sigma (100/300/100 m,
        0.1/0.3/0.1 m/s).
    accel_bias_sigma_mps2 : float
        Accelerometer bias prior (3e-4 m/s^2 per axis).
    gravity_error_sigma_mps2 : float or 'auto'
        Onboard gravity-model error added to the bias prior (m/s^2; a float: every axis);
        'auto': per RTN axis, the RMS of truth minus onboard gravity along the nominal
        trajectory (a design-time analysis with the truth model).
    gravity_error_walk_psd : float or 'auto'
        Random-walk PSD (m^2/s^5) of that error as the vehicle moves (0); 'auto': mean
        square change over the nominal descent divided by its duration (measured: that
        makes the filter conservative, NEES ~5 instead of 6, so the default is 0: over the
        9-minute descent the error acts as a bias).
    accel_bias_walk_psd : float
        Floor of the bias random walk PSD (1e-12 m^2/s^5).
    accel_noise_sigma_mps2 : float
        Accelerometer noise per sample the filter assumes (1e-4 m/s^2 at the sample rate).
    alt_bias_sigma_m, alt_scale_sigma, alt_noise_sigma_m : float
        Altimeter bias (0.5 m), scale factor (1e-3), noise (0.3 m).
    vel_bias_sigma_mps, vel_noise_sigma_mps : float
        Velocimeter bias per axis (0.05 m/s), noise per beam (0.05 m/s).
    dem_height_sigma_m : float
        DEM height error (0.2 m): prior of the DEM-offset state (seen by the altimeter on
        a DEM and by the lidar fix).
    alt_rate_hz, vel_rate_hz : 6 floats
        Update rates per phase (see the module docstring).
    terrain_gate_m : float
        Altimeter updates skipped while the terrain mismatch sigma exceeds this (1.5 m).
    quiet_height_m, quiet_time_s : float
        No updates in the braking arcs of phases 3-5 and in their coast arcs once the
        estimated height above the hover target is below ``quiet_height_m`` (40 m) and
        less than ``quiet_time_s`` (6 s) of descent at the current rate (0 disables).
    alt_terrain_slopes : bool
        Use the DEM slope in the altimeter Jacobian (False).
    sensors : SensorConfig
    """

    position_sigma_rtn_m: tuple = (100.0, 300.0, 100.0)
    velocity_sigma_rtn_mps: tuple = (0.1, 0.3, 0.1)
    accel_bias_sigma_mps2: float = SPEC_SIGMAS["accel_bias_mps2"]
    gravity_error_sigma_mps2: object = "auto"
    gravity_error_walk_psd: object = 0.0
    accel_bias_walk_psd: float = 1e-12
    accel_noise_sigma_mps2: float = SPEC_SIGMAS["accel_noise_sigma_mps2"]
    alt_bias_sigma_m: float = SPEC_SIGMAS["alt_bias_m"]
    alt_scale_sigma: float = SPEC_SIGMAS["alt_scale"]
    alt_noise_sigma_m: float = SPEC_SIGMAS["alt_noise_sigma_m"]
    vel_bias_sigma_mps: float = SPEC_SIGMAS["vel_bias_mps"]
    vel_noise_sigma_mps: float = SPEC_SIGMAS["vel_noise_sigma_mps"]
    dem_height_sigma_m: float = SPEC_SIGMAS["dem_height_error_m"]
    alt_rate_hz: tuple = (1.0, 2.0, 2.0, 5.0, 5.0, 0.0)
    vel_rate_hz: tuple = (1.0, 2.0, 2.0, 5.0, 5.0, 0.0)
    terrain_gate_m: float = 1.5
    quiet_height_m: float = 40.0
    quiet_time_s: float = 6.0
    alt_terrain_slopes: bool = False
    sensors: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self):
        where = "descent.navigation.filter"
        for k in ("position_sigma_rtn_m", "velocity_sigma_rtn_mps"):
            v = np.asarray(getattr(self, k), dtype=float).reshape(-1)
            if v.size != 3 or not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise ConfigError(f"{where}.{k}", f"expected 3 positive values, got {getattr(self, k)!r}")
            object.__setattr__(self, k, tuple(float(a) for a in v))
        for k in ("alt_rate_hz", "vel_rate_hz"):
            v = np.asarray(getattr(self, k), dtype=float).reshape(-1)
            if v.size != kd.N_PHASES or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ConfigError(f"{where}.{k}", f"expected {kd.N_PHASES} rates >= 0 (Hz), got {getattr(self, k)!r}")
            object.__setattr__(self, k, tuple(float(a) for a in v))
        for k in ("accel_bias_sigma_mps2", "accel_bias_walk_psd", "accel_noise_sigma_mps2",
                  "alt_bias_sigma_m", "alt_scale_sigma", "alt_noise_sigma_m", "vel_bias_sigma_mps",
                  "vel_noise_sigma_mps", "dem_height_sigma_m", "terrain_gate_m", "quiet_height_m", "quiet_time_s"):
            v = getattr(self, k)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{where}.{k}", f"expected a finite value >= 0, got {v!r}")
        if not isinstance(self.alt_terrain_slopes, bool):
            raise ConfigError(f"{where}.alt_terrain_slopes", f"expected true/false, got {self.alt_terrain_slopes!r}")
        if not isinstance(self.sensors, SensorConfig):
            raise ConfigError(f"{where}.sensors", "expected a SensorConfig")
        for k in ("gravity_error_sigma_mps2", "gravity_error_walk_psd"):
            v = getattr(self, k)
            if v != "auto" and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"{where}.{k}", f"expected 'auto' or a finite value >= 0, got {v!r}")
        if self.alt_noise_sigma_m <= 0 or self.vel_noise_sigma_mps <= 0:
            raise ConfigError(f"{where}.alt_noise_sigma_m", "measurement noise sigmas must be > 0")


def filter_config(cfg: Mapping | None) -> FilterConfig:
    """:class:`FilterConfig` from ``descent.navigation.filter`` (its ``sensors`` sub-block
    gives the :class:`SensorConfig`); missing keys take the defaults."""
    d = dict((((cfg or {}).get("descent") or {}).get("navigation") or {}).get("filter") or {})
    sens = dict(d.pop("sensors", None) or {})
    try:
        sc = SensorConfig(**sens)
    except TypeError as exc:
        raise ConfigError("descent.navigation.filter.sensors", str(exc)) from None
    try:
        return FilterConfig(sensors=sc, **d)
    except TypeError as exc:
        raise ConfigError("descent.navigation.filter", str(exc)) from None


# ============================================================================ filter
class DescentEKF(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction is supplied by the strapdown kernel.

    ``predict()`` takes ``x`` from :attr:`x_next` (set by the caller from
    :func:`lunarmc.core.navigation.nav_predict`) and propagates ``P = F P F^T + Q`` with
    the kernel's transition matrix and process noise (filterpy's own code).
    """

    def __init__(self, dim_x: int = kn.N_X):
        super().__init__(dim_x, 1)
        self.x = np.zeros(dim_x)
        self.x_next = np.zeros(dim_x)

    def predict_x(self, u=0):
        self.x = self.x_next.copy()


# ================================================================= per-setup context
@dataclass
class _NavContext:
    terrain: OnboardTerrain
    fa_on: object
    work_on: np.ndarray
    gravity_sigma_rtn_mps2: np.ndarray
    gravity_walk_psd: float
    site: object = None
    descent_terrain: object = None
    by_coarse: dict = field(default_factory=dict)

    def terrain_for(self, coarse_index: int) -> OnboardTerrain:
        """The packed terrain of a run that selected coarse candidate ``coarse_index``: the
        fine DEM of that candidate (packed on first use, cached), candidate 0's if it has none."""
        k = int(coarse_index)
        t = self.descent_terrain
        if k <= 0 or t is None:
            return self.terrain
        got = self.by_coarse.get(k)
        if got is None:
            dem, _ = t.fine_for(k)
            got = self.terrain if dem is None else with_fine_dem(self.terrain, self.site, dem)
            self.by_coarse[k] = got
        return got


def _gravity_budget(setup) -> tuple[np.ndarray, float]:
    """RMS of truth minus onboard gravity along the nominal trajectory per axis of the RTN
    frame of the ignition state (m/s^2, 3 values) and the mean square change over the descent per
    second (m^2/s^5, mean over the axes)."""
    from lunarmc.core import forces as cf
    from lunarmc.descent.simulate import simulate
    from lunarmc.forces import make_work

    res = simulate(setup, record=True, record_every=5)
    rows = res.rows
    ft, fo = setup.truth.force_arrays, setup.onboard.force_arrays
    wt, wo = make_work(ft), make_work(fo)
    d = np.empty((rows.shape[0], 3))
    d_rtn = np.empty((rows.shape[0], 3))
    R0 = _rtn_rows(rows[0, kd.R_X:kd.R_X + 3], rows[0, kd.R_X + 3:kd.R_X + 6])
    for k, row in enumerate(rows):
        t = row[kd.R_T]
        x = row[kd.R_X:kd.R_X + 7]
        a = cf.accel_mci(t, x[0], x[1], x[2], x[3], x[4], x[5], x[6], ft, wt)
        b = cf.accel_mci(t, x[0], x[1], x[2], x[3], x[4], x[5], x[6], fo, wo)
        d[k] = (a[0] - b[0], a[1] - b[1], a[2] - b[2])
        d_rtn[k] = R0 @ d[k]
    if d.shape[0] < 2:
        return np.zeros(3), 0.0
    sig = np.sqrt(np.mean(d_rtn * d_rtn, axis=0))
    dur = max(float(rows[-1, kd.R_TEL] - rows[0, kd.R_TEL]), 1.0)
    walk = float(np.mean((d[-1] - d[0]) ** 2)) / dur
    return sig, walk


def _context(setup) -> _NavContext:
    """Per-setup navigation context (packed terrain, onboard model, gravity budget),
    built once and cached on the setup object."""
    cached = getattr(setup, "_nav_context", None)
    if cached is not None and cached[0] == id(setup.terrain):
        return cached[1]
    from lunarmc.forces import make_work

    terr = pack_terrain(setup.site, setup.terrain)
    sig, walk = _gravity_budget(setup)
    value = _NavContext(terr, setup.onboard.force_arrays, make_work(setup.onboard.force_arrays),
                        sig, walk, setup.site, setup.terrain)
    setup._nav_context = (id(setup.terrain), value)
    return value


def _rtn_rows(r, v) -> np.ndarray:
    from lunarmc.frames import rtn_matrix

    return np.asarray(rtn_matrix(r, v), dtype=np.float64)


def initial_covariance(fc: FilterConfig, x_est: np.ndarray, gravity_sigma_rtn) -> np.ndarray:
    """Initial filter covariance (N_X x N_X) about the estimated ignition state.

    ``gravity_sigma_rtn`` (3,): onboard gravity-model error per RTN axis (m/s^2), added to
    the accelerometer-bias block in the RTN frame of the ignition state.
    """
    P = np.zeros((kn.N_X, kn.N_X))
    R = _rtn_rows(x_est[:3], x_est[3:6])
    P[0:3, 0:3] = R.T @ np.diag(np.square(fc.position_sigma_rtn_m)) @ R
    P[3:6, 3:6] = R.T @ np.diag(np.square(fc.velocity_sigma_rtn_mps)) @ R
    g = np.broadcast_to(np.asarray(gravity_sigma_rtn, dtype=float), (3,))
    P[kn.X_BA:kn.X_BA + 3, kn.X_BA:kn.X_BA + 3] = (np.eye(3) * max(fc.accel_bias_sigma_mps2 ** 2, 1e-16)
                                                   + R.T @ np.diag(g * g) @ R)
    for i in range(3):
        P[kn.X_BVEL + i, kn.X_BVEL + i] = max(fc.vel_bias_sigma_mps ** 2, 1e-12)
    P[kn.X_BALT, kn.X_BALT] = max(fc.alt_bias_sigma_m ** 2, 1e-12)
    P[kn.X_BDEM, kn.X_BDEM] = max(fc.dem_height_sigma_m ** 2, 1e-12)
    P[kn.X_SALT, kn.X_SALT] = max(fc.alt_scale_sigma ** 2, 1e-16)
    return P


def _coast_estimate(x, t_start, dt, fa, work):
    """Move an MCI state along the coast by ``dt`` (|dt| <~ 1 s): second-order Taylor step
    with the onboard gravity (error ~ jerk dt^3 / 6 ~ 3e-7 m for 0.1 s)."""
    from lunarmc.core import forces as cf

    if dt == 0.0:
        return x.copy()
    out = x.copy()
    n = max(1, int(math.ceil(abs(dt) / 0.1)))
    h = dt / n
    t = t_start
    for _ in range(n):
        g = np.array(cf.accel_mci(t, out[0], out[1], out[2], out[3], out[4], out[5], 1000.0, fa, work))
        out[0:3] += out[3:6] * h + 0.5 * g * h * h
        t += h
        gn = np.array(cf.accel_mci(t, out[0], out[1], out[2], out[3], out[4], out[5], 1000.0, fa, work))
        out[3:6] += 0.5 * (g + gn) * h
    return out


# ============================================================================ one run
def simulate_filtered(setup, x0=None, t0_tdb_s=None, engine_errors=None, thrust_noise=None,
                      sensor_errors: dict | None = None, rng: np.random.Generator = None,
                      record=True, record_every=None, force_arrays=None, *,
                      filter_cfg: FilterConfig | None = None, x0_estimate=None, observer=None,
                      gravity_table=None, truth_substeps: int = 1):
    """Fly one closed-loop descent with the onboard EKF in the loop.

    Parameters
    ----------
    setup : lunarmc.descent.simulate.DescentSetup
    x0 : array_like (7,), optional
        TRUE state at ignition (MCI m, m/s; kg); default the nominal.
    t0_tdb_s : float, optional
        Ignition time (TDB s); default the nominal.
    engine_errors : EngineErrors, optional
        Truth engine errors.
    thrust_noise : array_like (L,), optional
        Standard normal draws of the thrust noise per cycle (cycled).
    sensor_errors : dict, optional
        Keys of :class:`lunarmc.navigation.sensors.SensorErrors` (``accel_bias_mps2``
        (3,), ``accel_noise_sigma_mps2``, ``alt_bias_m``, ``alt_scale``,
        ``alt_noise_sigma_m``, ``vel_bias_mps`` (3,), ``vel_noise_sigma_mps``,
        ``dem_height_error_m``); missing noise sigmas take the spec defaults, missing
        biases 0.
    rng : numpy.random.Generator, optional
        Source of the sensor noise (default ``default_rng(0)``).
    record : bool
        Keep the trajectory rows; the navigation table has a row per filter step
        (``record_every``-th) when True, every 10th step otherwise (always the first and
        last and the phase ends).
    record_every : int, optional
        Default ``descent.output.record_every``.
    force_arrays : ForceArrays, optional
        Truth force-model override.
    filter_cfg : FilterConfig, optional, keyword-only
        Default :func:`filter_config` of ``setup.cfg``.
    x0_estimate : array_like (6,), optional, keyword-only
        Onboard initial position/velocity (MCI) at ignition; default the nominal ignition
        state moved to ``t0_tdb_s``.
    observer : lunarmc.descent.live.DescentObserver, optional, keyword-only
        Told of every trajectory row, phase end and navigation row as the run flies.
    gravity_table : GravityTable, optional, keyword-only
        Tabulated truth SH field (:mod:`lunarmc.core.gravity_table`, for ``force_arrays``'s
        field); None (default): the exact sum.
    truth_substeps : int, keyword-only
        RK4 sub-steps of the truth per guidance step (1: one step, as the Monte Carlo flies;
        more: the omission ranking's 10x finer truth, :func:`lunarmc.core.replay.advance_substeps`,
        on the exact field: ``gravity_table`` is then not used).

    Returns
    -------
    (DescentResult, pandas.DataFrame)
        The result (``ev``: phases 1-5 checked on the estimate, the free fall on the
        truth; extra attributes ``ev_truth`` (every phase checked on the truth) and
        ``navigation`` (counts, settings)), and the navigation table (columns
        :data:`NAV_UNITS`, units in ``attrs['units']``; NIS NaN without an update).
    """
    from lunarmc.descent.engine import pack_truth_engine
    from lunarmc.descent.guidance import new_guidance_state
    from lunarmc.descent.phases import PHASE_NAMES, STATUS_NAMES
    from lunarmc.descent.simulate import DescentResult

    fc = filter_cfg if filter_cfg is not None else filter_config(setup.cfg)
    sc = fc.sensors
    n_sub = int(truth_substeps)
    if n_sub < 1:
        raise InputError(f"simulate_filtered.truth_substeps: expected an integer >= 1, got {truth_substeps!r}")
    err = sensor_errors if isinstance(sensor_errors, SensorErrors) else SensorErrors.from_mapping(sensor_errors)
    if rng is None:
        rng = np.random.default_rng(0)
    elif not isinstance(rng, np.random.Generator):
        raise InputError(f"simulate_filtered.rng: expected a numpy Generator, got {type(rng).__name__}")
    ctx = _context(setup)
    terr = ctx.terrain
    x = setup.x0.copy() if x0 is None else np.ascontiguousarray(x0, dtype=np.float64).reshape(7).copy()
    t0 = setup.t0_tdb_s if t0_tdb_s is None else float(t0_tdb_s)
    tp = setup.tp if engine_errors is None else pack_truth_engine(setup.vehicle, engine_errors)
    tn = np.zeros(1) if thrust_noise is None else np.ascontiguousarray(thrust_noise, dtype=np.float64).reshape(-1)
    if tn.size == 0:
        tn = np.zeros(1)
    every = int(setup.dcfg["output"]["record_every"]) if record_every is None else int(record_every)
    every = max(every, 1)
    nav_every = every if record else 10
    nmax = int(setup.dcfg["output"]["max_rows"]) if record else 16
    rec_every = every if record else 1_000_000
    fa = setup.truth.force_arrays if force_arrays is None else force_arrays
    from lunarmc.core import forces as cf

    work = setup.work if force_arrays is None else np.empty(int(fa.flags[cf.F_WORK_SIZE]))
    gp = setup.gp
    # the DEM error only exists where there are DEMs
    e_dem = float(err.dem_height_error_m) if setup.terrain is not None else 0.0
    cand_c, cand_f = setup.cand_c, setup.cand_f
    if e_dem != 0.0:
        cand_c = _raise_candidates(cand_c, e_dem)
        cand_f = _raise_candidates(cand_f, e_dem)

    # ---------------------------------------------------------------- filter
    if x0_estimate is None:
        xe0 = _coast_estimate(setup.x0[:6], setup.t0_tdb_s, t0 - setup.t0_tdb_s, ctx.fa_on, ctx.work_on)
    else:
        xe0 = np.asarray(x0_estimate, dtype=np.float64).reshape(-1)[:6]
        if xe0.size != 6 or not np.all(np.isfinite(xe0)):
            raise InputError(f"simulate_filtered.x0_estimate: expected 6 finite values, got {x0_estimate!r}")
    gsig = (ctx.gravity_sigma_rtn_mps2 if fc.gravity_error_sigma_mps2 == "auto"
            else np.full(3, float(fc.gravity_error_sigma_mps2)))
    gwalk = ctx.gravity_walk_psd if fc.gravity_error_walk_psd == "auto" else float(fc.gravity_error_walk_psd)
    kf = DescentEKF()
    kf.x = np.zeros(kn.N_X)
    kf.x[:6] = xe0
    kf.P = initial_covariance(fc, kf.x, gsig)
    qp = np.zeros(kn.N_QP)
    qp[kn.Q_ACC] = sc.accel_psd(fc.accel_noise_sigma_mps2)
    qp[kn.Q_BA] = max(fc.accel_bias_walk_psd, gwalk)
    qp[kn.Q_BALT] = 1e-10
    qp[kn.Q_SALT] = 1e-16
    qp[kn.Q_BVEL] = 1e-10
    qp[kn.Q_W:kn.Q_W + 3] = gp[kd.G_W:kd.G_W + 3]
    qp[kn.Q_HT_LEN] = 1.0
    q_true = sc.accel_psd(err.accel_noise_sigma_mps2)
    phi = np.empty((kn.N_X, kn.N_X))
    Q = np.empty((kn.N_X, kn.N_X))
    nb = int(sc.vel_n_beams)
    half = math.radians(sc.vel_beam_half_angle_deg)
    az0 = math.radians(sc.vel_beam_azimuth0_deg)
    beams = np.empty((nb, 3))
    M = np.empty((3, 3))
    Hbuf = np.zeros((1 + nb, kn.N_X))
    hbuf = np.zeros(1 + nb)
    zbuf = np.zeros(1 + nb)
    Halt = np.zeros(kn.N_X)
    hvel = np.zeros(nb)
    Hvel = np.zeros((nb, kn.N_X))
    zvel = np.zeros(nb)
    sx = np.zeros(kn.N_X)
    sh = np.zeros((nb, kn.N_X))
    dbore = np.empty(3)
    dv = np.empty(3)
    dr = np.empty(3)
    errbuf = np.empty(kn.N_ERR)
    errsc = np.empty(kn.N_ERR_SCRATCH)
    r_alt = fc.alt_noise_sigma_m ** 2
    r_vel = fc.vel_noise_sigma_mps ** 2

    # ---------------------------------------------------------------- loop buffers
    rec = np.zeros((nmax, kd.N_REC))
    ev = np.zeros((kd.N_PHASES, kd.N_EV))
    ev_t = np.zeros((kd.N_PHASES, kd.N_EV))
    info = np.zeros(kd.N_INFO)
    gs = new_guidance_state(setup.start.braking_params, setup.start.braking_tgo_s, setup.x0, setup.t0_tdb_s)
    y = x.copy()
    yn = np.empty(7)
    est = np.empty(7)
    off = np.zeros(7)
    cmd = np.empty(4)
    applied = np.zeros(6)
    scratch = np.zeros(kd.N_SCRATCH)
    sub_tmp = np.empty(7)
    NW = 16
    block = rng.standard_normal((512, NW))
    kw = 0
    nav_rows = []
    t = t0
    tel = 0.0
    phase = kd.PH_BRAKING
    status = kd.ST_OK
    fail_phase = -1
    krow = 0
    nstep = 0
    kcyc = 0
    nthr = tn.shape[0]
    est[:6] = kf.x[:6]
    est[6] = y[6]
    kd.phase_begin(phase, t, est, gp, gs, cand_c, cand_f)
    ev[phase, kd.E_T0] = t
    ev_t[phase, kd.E_T0] = t
    m_phase = y[6]
    t_sum = 0.0
    tmin_p = 1e300
    tmax_p = 0.0
    sat_p = 0.0
    npc_maxres = 0.0
    mdry = gp[kd.G_MDRY]
    force_rec = True
    next_alt = t
    next_vel = t
    counts = {"predict": 0, "update": 0, "alt": 0, "vel": 0, "alt_gated": 0, "fix": 0}
    rsite = float(gp[kd.G_RSITE])
    wall0 = time.perf_counter()

    def _nav_row(nis_alt, nis_vel, nis_fix, alt_used, vel_used, sig_terr):
        kn.nav_errors(t, gp, kf.x, y, kf.P, errbuf, errsc)
        nav_rows.append((tel, t, phase, *errbuf, nis_alt, nis_vel, nis_fix, alt_used, vel_used, sig_terr))
        if observer is not None:
            observer.navigation(dict(zip(NAV_FRAME_COLUMNS, nav_rows[-1])))

    def _update(z, h, H, R):
        xp = kf.x.copy()
        kf.update(z, lambda _x: H, lambda _x: h, R=R)
        counts["update"] += 1
        if phase == kd.PH_BRAKING and gs[kd.GS_PREV_T] != 0.0:
            d = kf.x[:6] - xp[:6]
            gs[kd.GS_PREV_X:kd.GS_PREV_X + 6] += d
        return kf.y, kf.S

    _nav_row(np.nan, np.nan, np.nan, 0.0, 0.0, np.nan)
    acc = np.array([float(err.accel_scale), *np.asarray(err.accel_bias_mps2, dtype=np.float64).reshape(3),
                    float(q_true)])
    iout = np.zeros(kn.N_CYC, dtype=np.int64)
    gt_args = () if gravity_table is None or n_sub > 1 else (gravity_table,)
    while True:
        if kw >= block.shape[0]:
            block = rng.standard_normal((512, NW))
            kw = 0
        w = block[kw]
        # guidance on the estimate, engine, trajectory row, truth step, accelerometer and the
        # strapdown prediction: one kernel call (kn.filter_cycle), then filterpy's predict
        dt, mdot, dtt, m0 = kn.filter_cycle(phase, t, kf.x, y, est, gp, gs, cmd, scratch, tp, tn[kcyc % nthr],
                                            applied, rec, krow, force_rec or nstep % rec_every == 0, tel, off,
                                            fa, work, yn, acc, w, dv, dr, ctx.fa_on, ctx.work_on, qp, kf.x_next,
                                            phi, Q, status == kd.ST_OK, iout, *gt_args,
                                            **({} if n_sub == 1 else {"n_sub": n_sub, "sub_tmp": sub_tmp}))
        gst = int(iout[kn.C_GST])
        if phase == kd.PH_BRAKING and gs[kd.GS_NPC_RES] > npc_maxres and gs[kd.GS_NPC_MODE] != 3.0:
            npc_maxres = gs[kd.GS_NPC_RES]
        if gst != kd.ST_OK and status == kd.ST_OK:
            status = gst
            fail_phase = phase
            if gst == kd.ST_GUIDANCE:
                break
        kcyc += 1
        if iout[kn.C_RECORDED]:
            krow += 1
            force_rec = False
            if observer is not None and krow <= nmax:
                observer.rows(rec[krow - 1:krow].copy(), gs)
        hit = bool(iout[kn.C_HIT])
        nstep += 1
        kw += 1
        kf.F = phi
        kf.Q = Q
        kf.predict()
        counts["predict"] += 1
        t_sum += applied[3] * dtt
        if dtt > 0.0:
            tmin_p = min(tmin_p, applied[3])
            tmax_p = max(tmax_p, applied[3])
        if applied[5] > 0.0:
            sat_p += dtt
        tel += dtt
        t = t0 + tel
        if not math.isfinite(y[0] + y[3] + y[6] + kf.x[0] + kf.x[3]):
            status = kd.ST_NUMERICAL
            fail_phase = phase
            break
        if y[6] <= mdry:
            status = kd.ST_FUEL
            fail_phase = phase
            break
        if t - t0 > gp[kd.G_TIMEOUT]:
            status = kd.ST_TIMEOUT
            fail_phase = phase
            break
        if phase < kd.PH_FREEFALL:
            rs = rsite if phase <= kd.PH_ADJUST else gs[kd.GS_RSURF] - e_dem
            if math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]) < rs:
                status = kd.ST_CRASH
                fail_phase = phase
                break
        nis_fix = np.nan
        if hit:
            est[:6] = kf.x[:6]
            est[6] = y[6]
            if phase < kd.PH_FREEFALL:
                ok = kd.phase_end(phase, t, est, m_phase, gp, gs, ev)
            else:
                ok = kd.phase_end(phase, t, y, m_phase, gp, gs, ev)
            _truth_phase_end(phase, t, y, m_phase, gp, gs, ev_t, e_dem)
            dur = t - ev[phase, kd.E_T0]
            for e_ in (ev, ev_t):
                e_[phase, kd.E_TMEAN] = t_sum / dur if dur > 0.0 else applied[3]
                e_[phase, kd.E_TMIN] = tmin_p if tmin_p < 1e299 else 0.0
                e_[phase, kd.E_TMAX] = tmax_p
                e_[phase, kd.E_SAT] = sat_p
            if not ok and status == kd.ST_OK:
                status = kd.ST_CRASH if phase == kd.PH_FREEFALL else kd.ST_CONSTRAINT
                fail_phase = phase
            force_rec = True
            if observer is not None:
                observer.phase_end(phase, ev[phase].copy(), tel)
            if phase == kd.PH_FREEFALL:
                _nav_row(np.nan, np.nan, np.nan, 0.0, 0.0, np.nan)
                break
            if sc.fixes and phase in (kd.PH_ADJUST, kd.PH_COARSE):
                nis_fix = _fix_update(kf, _update, t, y, gp, phase, err, fc, w[11:14])
                counts["fix"] += 1
                # the estimated hit point moved to an independent patch of terrain
                kf.x[kn.X_HTER] = 0.0
                kf.P[kn.X_HTER, :] = 0.0
                kf.P[:, kn.X_HTER] = 0.0
                kf.P[kn.X_HTER, kn.X_HTER] = 0.0
            phase += 1
            est[:6] = kf.x[:6]
            est[6] = y[6]
            kd.phase_begin(phase, t, est, gp, gs, cand_c, cand_f)
            if phase == kd.PH_COARSE:
                # the true terrain (and the onboard map) near the selected coarse site is
                # that site's fine DEM
                terr = ctx.terrain_for(int(gs[kd.GS_COARSE_I]))
            if phase == kd.PH_FREEFALL:
                gs[kd.GS_RSURF] -= e_dem      # the true ground under the onboard site point
            ev[phase, kd.E_T0] = t
            ev_t[phase, kd.E_T0] = t
            m_phase = y[6]
            t_sum = 0.0
            tmin_p = 1e300
            tmax_p = 0.0
            sat_p = 0.0
            ra = fc.alt_rate_hz[phase]
            rv = fc.vel_rate_hz[phase]
            next_alt = min(next_alt, t + 1.0 / ra) if ra > 0 else math.inf
            next_vel = min(next_vel, t + 1.0 / rv) if rv > 0 else math.inf
        # ------------------------------------------------------------ updates
        quiet = False
        if fc.quiet_height_m > 0.0 and kd.PH_COARSE <= phase <= kd.PH_SLOW:
            if gs[kd.GS_STAGE] == 1.0:
                quiet = True
            else:
                dh_, vd_ = _height_above_target(t, kf.x, gp, gs)
                quiet = dh_ < fc.quiet_height_m and dh_ < fc.quiet_time_s * max(vd_, 0.0)
        do_alt = t >= next_alt - 1e-6 and not quiet
        do_vel = t >= next_vel - 1e-6 and not quiet
        nis_alt = np.nan
        nis_vel = np.nan
        alt_used = 0.0
        vel_used = 0.0
        sig_terr = np.nan
        if do_alt or do_vel:
            m = 0
            if do_alt:
                ra = fc.alt_rate_hz[phase]
                next_alt = t + 1.0 / ra if ra > 0 else math.inf
                if sc.alt_boresight == "nadir":
                    rn = math.sqrt(kf.x[0] ** 2 + kf.x[1] ** 2 + kf.x[2] ** 2)
                    dbore[0] = -kf.x[0] / rn
                    dbore[1] = -kf.x[1] / rn
                    dbore[2] = -kf.x[2] / rn
                else:
                    dbore[:] = -gs[kd.GS_DIR:kd.GS_DIR + 3]
                z_a = altimeter_measure(t, y, dbore, gp, terr, err, sc, w[6])
                if math.isfinite(z_a):
                    h_a, rho_a, hk, he, hn = kn.alt_predict(t, kf.x, dbore, gp, terr.grid_f, terr.grid_c,
                                                            terr.tpar, e_dem, fc.alt_terrain_slopes, Halt)
                    if math.isfinite(h_a):
                        sig_terr = 0.0
                        if terr.stats:
                            sh_ = _sigma_h(t, gp, kf.P, M)
                            sig_terr = terr.mismatch_sigma(he, hn, sh_)
                            _set_terrain_process(kf, qp, sig_terr, sh_, hk != kn.HIT_SPHERE)
                        if sig_terr <= fc.terrain_gate_m:
                            zbuf[0] = z_a
                            hbuf[0] = h_a
                            Hbuf[0] = Halt
                            m = 1
                        else:
                            counts["alt_gated"] += 1
            n_alt = m
            if do_vel:
                rv = fc.vel_rate_hz[phase]
                next_vel = t + 1.0 / rv if rv > 0 else math.inf
                kn.beam_directions(t, kf.x, gp, half, az0, beams)
                kn.enu_to_mci(t, gp, M)
                if velocimeter_measure(t, y, beams, gp, M, err, sc, w[7:7 + nb], zvel, sx, sh):
                    kn.vel_predict(t, kf.x, beams, gp, M, hvel, Hvel)
                    zbuf[m:m + nb] = zvel
                    hbuf[m:m + nb] = hvel
                    Hbuf[m:m + nb] = Hvel
                    m += nb
            if m > 0:
                R = np.zeros((m, m))
                if n_alt:
                    R[0, 0] = r_alt
                for i in range(n_alt, m):
                    R[i, i] = r_vel
                yv, S = _update(zbuf[:m].copy(), hbuf[:m].copy(), Hbuf[:m].copy(), R)
                if n_alt:
                    nis_alt = float(yv[0] ** 2 / S[0, 0])
                    alt_used = 1.0
                    counts["alt"] += 1
                if m > n_alt:
                    yy = yv[n_alt:]
                    nis_vel = float(yy @ np.linalg.solve(S[n_alt:, n_alt:], yy))
                    vel_used = 1.0
                    counts["vel"] += 1
        if hit or nstep % nav_every == 0:
            _nav_row(nis_alt, nis_vel, nis_fix, alt_used, vel_used, sig_terr)
    # final row
    if krow < rec.shape[0]:
        applied[:] = 0.0
        kd._record(rec, krow, t, tel, y, applied, phase, 0.0)
        krow += 1
        if observer is not None:
            observer.rows(rec[krow - 1:krow].copy(), gs)
    info[kd.I_STATUS] = status
    info[kd.I_FAIL_PHASE] = fail_phase
    info[kd.I_NROWS] = min(krow, rec.shape[0])
    info[kd.I_T_END] = t
    info[kd.I_PHASE] = phase
    info[kd.I_NPC_MAXRES] = npc_maxres
    info[kd.I_STEPS] = nstep
    info[kd.I_TEL] = tel
    wall = time.perf_counter() - wall0
    code = int(status)
    res = DescentResult(STATUS_NAMES.get(code, f"status_{code}"), code,
                        PHASE_NAMES[fail_phase] if 0 <= fail_phase < len(PHASE_NAMES) else None,
                        rec, ev, info, gs, t0, float(x[6]), wall)
    res.ev_truth = ev_t
    res.navigation = {"counts": counts, "gravity_error_sigma_rtn_mps2": [float(v) for v in gsig],
                      "gravity_error_walk_psd": gwalk,
                      "sensor_errors": err.as_dict()}
    return res, _nav_frame(nav_rows)


def _truth_phase_end(phase, t, y, m_phase, gp, gs, ev_t, e_dem) -> None:
    """``phase_end`` on the truth, with the hover targets of phases 3-5 moved from the
    onboard DEM (raised by ``e_dem``) to the true terrain."""
    if e_dem == 0.0 or not (kd.PH_COARSE <= phase <= kd.PH_SLOW):
        kd.phase_end(phase, t, y, m_phase, gp, gs, ev_t)
        return
    save = gs[kd.GS_RSURF], gs[kd.GS_TGT:kd.GS_TGT + 3].copy()
    gs[kd.GS_RSURF] -= e_dem
    gs[kd.GS_TGT:kd.GS_TGT + 3] -= e_dem * gs[kd.GS_TGT_UP:kd.GS_TGT_UP + 3]
    try:
        kd.phase_end(phase, t, y, m_phase, gp, gs, ev_t)
    finally:
        gs[kd.GS_RSURF] = save[0]
        gs[kd.GS_TGT:kd.GS_TGT + 3] = save[1]


def _set_terrain_process(kf, qp, sig_terr, sigma_h, on_dem) -> None:
    """Terrain-mismatch process for the current hit point: steady-state variance
    ``sig_terr^2`` on a DEM (0 on the sphere), correlation length ``max(sqrt(2) sigma_h,
    0.5 m)``; a rise of the steady-state variance is added to the state's variance."""
    var = sig_terr * sig_terr if on_dem else 0.0
    qp[kn.Q_HT_VAR] = var
    qp[kn.Q_HT_LEN] = max(math.sqrt(2.0) * sigma_h, 0.5)
    p = kf.P[kn.X_HTER, kn.X_HTER]
    if var > p:
        kf.P[kn.X_HTER, kn.X_HTER] = var


def _height_above_target(t, x, gp, gs) -> tuple[float, float]:
    """Estimated height above the current hover target (m) and descent rate along its
    vertical (m/s, > 0 down), phases 3-5."""
    px, py, pz, vx, vy, vz = kd._state_pa(t, gp, x)
    ux, uy, uz = gs[kd.GS_TGT_UP], gs[kd.GS_TGT_UP + 1], gs[kd.GS_TGT_UP + 2]
    dh = (px - gs[kd.GS_TGT]) * ux + (py - gs[kd.GS_TGT + 1]) * uy + (pz - gs[kd.GS_TGT + 2]) * uz
    return dh, -(vx * ux + vy * uy + vz * uz)


def _sigma_h(t, gp, P, M) -> float:
    """2-D RMS horizontal position sigma (site ENU) of the filter covariance, m."""
    kn.enu_to_mci(t, gp, M)
    E = M[:, 0]
    N = M[:, 1]
    Pr = P[0:3, 0:3]
    return math.sqrt(max(float(E @ Pr @ E + N @ Pr @ N), 0.0))


def _fix_update(kf, update, t, y, gp, phase, err, fc, w) -> float:
    """Hazard-avoidance fix update at the end of ``phase`` (coarse: end of adjustment,
    horizontal; fine: end of coarse avoidance, 3-D); returns its NIS."""
    sc = fc.sensors
    kind = "coarse" if phase == kd.PH_ADJUST else "fine"
    z = position_fix_measure(t, y, gp, kind, err, sc, w)
    M = np.empty((3, 3))
    kn.enu_to_mci(t, gp, M)
    e, n, u = kn.site_enu(t, gp, kf.x[0], kf.x[1], kf.x[2])
    k = z.size
    H = np.zeros((k, kn.N_X))
    H[:, 0:3] = M[:, :k].T
    h = np.array([e, n, u + kf.x[kn.X_BDEM]][:k])
    if k == 3:
        H[2, kn.X_BDEM] = 1.0
    if kind == "coarse":
        R = np.eye(2) * sc.coarse_fix_sigma_m ** 2
    else:
        R = np.diag([sc.fine_fix_sigma_h_m ** 2, sc.fine_fix_sigma_h_m ** 2,
                     sc.fine_fix_sigma_v_m ** 2])
    yv, S = update(z, h, H, R)
    return float(yv @ np.linalg.solve(S, yv))


def _raise_candidates(cands: np.ndarray, e_m: float) -> np.ndarray:
    out = np.array(cands, dtype=np.float64, copy=True)
    if out.shape[0]:
        p = out[:, kd.C_P:kd.C_P + 3]
        r = np.linalg.norm(p, axis=1, keepdims=True)
        out[:, kd.C_P:kd.C_P + 3] = p * (r + e_m) / r
    return out


def _nav_frame(rows) -> pd.DataFrame:
    cols = NAV_FRAME_COLUMNS
    a = np.array(rows, dtype=np.float64).reshape(-1, len(cols))
    df = pd.DataFrame(a, columns=cols)
    df["phase"] = df["phase"].astype(np.int64)
    df["alt_used"] = df["alt_used"] > 0.5
    df["vel_used"] = df["vel_used"] > 0.5
    df.attrs["units"] = {c: NAV_UNITS.get(c, "") for c in df.columns}
    return df


# ===================================================================== consistency
def chi2_band(dof: int, n_runs: int = 1, p: float = 0.95) -> tuple[float, float]:
    """Two-sided ``p`` band of the mean of ``n_runs`` independent chi-square(dof) values:
    ``chi2.ppf((1 -+ p)/2, n dof) / n``."""
    from scipy.stats import chi2

    n = max(int(n_runs), 1)
    a = 0.5 * (1.0 - p)
    return float(chi2.ppf(a, n * dof) / n), float(chi2.ppf(1.0 - a, n * dof) / n)


def ensemble_consistency(navs: list, grid_s=None, p: float = 0.95) -> dict:
    """Ensemble NEES and NIS of several runs' navigation tables.

    NEES: each run's value at the last row at or before each grid time (default every
    10 s up to the shortest run), averaged over the runs, against the band of
    :func:`chi2_band` (6 dof). NIS: the mean of every altimeter (1 dof) / velocimeter
    (``nb`` dof) NIS over all runs, against its band (innovations of a consistent filter
    are white, so all samples are independent).

    Returns
    -------
    dict
        ``grid_s``, ``nees_mean`` (per grid time), ``nees_band``, ``nees_fraction_in_band``,
        ``nees_time_mean``, ``nis_alt_mean``, ``nis_alt_band``, ``nis_alt_n``,
        ``nis_vel_mean``, ``nis_vel_band``, ``nis_vel_n``, ``n_runs``.
    """
    n = len(navs)
    if n == 0:
        raise InputError("ensemble_consistency: no runs")
    if grid_s is None:
        tmax = min(float(d["t_s"].iloc[-1]) for d in navs)
        grid_s = np.arange(10.0, tmax, 10.0)
    grid = np.asarray(grid_s, dtype=float)
    ne = np.empty((n, grid.size))
    for i, d in enumerate(navs):
        t = d["t_s"].to_numpy()
        k = np.searchsorted(t, grid, side="right") - 1
        ne[i] = d["nees"].to_numpy()[np.clip(k, 0, len(t) - 1)]
    mean = np.nanmean(ne, axis=0)
    lo, hi = chi2_band(6, n, p)
    na = np.concatenate([d["nis_alt"].to_numpy() for d in navs])
    na = na[np.isfinite(na)]
    nv = np.concatenate([d["nis_vel"].to_numpy() for d in navs])
    nv = nv[np.isfinite(nv)]
    nb = 4
    out = {"n_runs": n, "grid_s": grid, "nees_mean": mean, "nees_band": (lo, hi),
           "nees_fraction_in_band": float(np.mean((mean >= lo) & (mean <= hi))) if grid.size else math.nan,
           "nees_time_mean": float(np.nanmean(mean)) if grid.size else math.nan,
           "nis_alt_mean": float(np.mean(na)) if na.size else math.nan, "nis_alt_n": int(na.size),
           "nis_alt_band": chi2_band(1, max(na.size, 1), p),
           "nis_vel_mean": float(np.mean(nv)) if nv.size else math.nan, "nis_vel_n": int(nv.size),
           "nis_vel_band": chi2_band(nb, max(nv.size, 1), p)}
    return out


def plot_consistency(nav: pd.DataFrame, out_dir, prefix: str = "navigation", n_beams: int = 4) -> list:
    """Write ``<prefix>_errors.png`` (errors with +-3 sigma per ENU axis, position and
    velocity) and ``<prefix>_consistency.png`` (NEES with the chi-square(6) 95 % band,
    NIS of the altimeter and velocimeter with their bands) into ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    t = nav["t_s"].to_numpy()
    files = []
    fig, axs = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    for j, (ax_, pre) in enumerate(zip(axs.ravel(), ("east_m", "north_m", "up_m", "ve_mps", "vn_mps", "vu_mps"))):
        e = nav[f"err_{pre}"].to_numpy()
        s = nav[f"sigma_{pre}"].to_numpy()
        ax_.fill_between(t, -3 * s, 3 * s, color="0.85", label="filter 3-sigma")
        ax_.plot(t, e, lw=0.8, color="C0", label="estimate - truth")
        unit = "m" if pre.endswith("_m") else "m/s"
        ax_.set_ylabel(f"{pre.split('_')[0]} error ({unit})")
        ax_.set_yscale("symlog", linthresh=0.1 if unit == "m" else 1e-3)
        ax_.grid(alpha=0.3)
        if j >= 3:
            ax_.set_xlabel("time since ignition (s)")
    axs[0, 0].legend(fontsize=8)
    fig.suptitle("Descent navigation error (site ENU) against the filter's 3-sigma bound")
    fig.tight_layout()
    p1 = out / f"{prefix}_errors.png"
    save_figure(fig, p1, dpi=110)
    plt.close(fig)
    files.append(p1)
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for ax_, col, dof, label in ((axs[0], "nees", 6, "NEES (position + velocity)"),
                                 (axs[1], "nis_alt", 1, "NIS altimeter"),
                                 (axs[2], "nis_vel", n_beams, "NIS velocimeter")):
        v = nav[col].to_numpy()
        ok = np.isfinite(v)
        lo, hi = chi2_band(dof, 1)
        ax_.plot(t[ok], v[ok], ".", ms=2, color="C0", label=label)
        ax_.axhspan(lo, hi, color="C2", alpha=0.15, label=f"chi-square({dof}) 95 %")
        ax_.axhline(dof, color="C2", lw=0.8)
        ax_.set_yscale("log")
        ax_.grid(alpha=0.3)
        ax_.legend(fontsize=8, loc="upper right")
    axs[-1].set_xlabel("time since ignition (s)")
    fig.suptitle("Filter consistency of the run")
    fig.tight_layout()
    p2 = out / f"{prefix}_consistency.png"
    save_figure(fig, p2, dpi=110)
    plt.close(fig)
    files.append(p2)
    return files


def write_navigation_parquet(path, nav: pd.DataFrame, metadata: dict | None = None) -> None:
    """Write the navigation table with units in the field metadata (pyarrow)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    units = nav.attrs.get("units", NAV_UNITS)
    fields_, arrays = [], []
    for c in nav.columns:
        arr = pa.array(nav[c].to_numpy())
        fields_.append(pa.field(c, arr.type, metadata={"unit": units.get(c, "")}))
        arrays.append(arr)
    meta = {k: json.dumps(v, default=str) for k, v in (metadata or {}).items()}
    with atomic_path(path) as tmp:
        pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields_, metadata=meta)), tmp)


# ==================================================================== nominal command
def run_nominal_filtered(cfg: dict, out_dir, *, terrain="auto") -> dict:
    """``lunarmc descent nominal --navigation filter``: the nominal descent flown on the
    onboard filter's estimate, with the outputs of
    :func:`lunarmc.descent.simulate.run_nominal` plus the navigation series.

    The truth starts from the nominal ignition state; the sensors have their spec noise
    and no bias (a nominal run); the noise stream is seeded from ``study.seed``. Writes
    ``summary.json`` (with a ``navigation`` block: final errors and 3-sigma, mean NEES and
    NIS with their single-run 95 % bands, update counts), ``trajectory.parquet``,
    ``navigation.parquet``, the hazard maps and figures of ``run_nominal``, and
    ``navigation_errors.png`` / ``navigation_consistency.png``.

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    from lunarmc.descent import simulate as sim

    t_start = time.perf_counter()
    setup = sim.build_setup(cfg, terrain=terrain)
    fc = filter_config(cfg)
    seed = int((cfg.get("study") or {}).get("seed", 0))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 5]))
    res, nav = simulate_filtered(setup, rng=rng, filter_cfg=fc)
    summary = sim.nominal_summary(setup, res, navigation="filter")
    summary["optimal_reference_fuel_kg"] = None
    if setup.dcfg["optimal"]["enabled"] and res.ev[kd.PH_SLOW, kd.E_DONE] == 1.0:
        opt = sim.optimal_reference(setup, res)
        summary["optimal_reference_fuel_kg"] = opt.fuel_kg
        summary["optimal_reference"] = opt.summary()
        fuel_cl = setup.vehicle.mass_kg - float(res.ev[kd.PH_SLOW, kd.E_M])
        summary["gap_to_optimum_percent"] = 100.0 * (fuel_cl - opt.fuel_kg) / opt.fuel_kg
    summary["navigation"] = navigation_summary(nav, res, fc)
    summary["wall_time_s"] = time.perf_counter() - t_start
    cols = sim.trajectory_table(setup, res)
    out = sim.begin_nominal_outputs(out_dir)
    sim.write_trajectory_parquet(out / "trajectory.parquet", cols,
                                 {"lunarmc": {"kind": "descent_nominal", "status": res.status,
                                              "navigation": "filter"},
                                  "units": sim.TRAJECTORY_UNITS})
    write_navigation_parquet(out / "navigation.parquet", nav,
                             {"lunarmc": {"kind": "descent_navigation", "status": res.status},
                              "units": nav.attrs["units"]})
    if setup.terrain is not None:
        from lunarmc.terrain import write_hazard_geotiff

        write_hazard_geotiff(out / "hazard_2400m.tif", setup.terrain.coarse, setup.terrain.coarse_selection)
        write_hazard_geotiff(out / "hazard_100m.tif", setup.terrain.fine, setup.terrain.fine_selection)
    if setup.dcfg["output"]["figures"]:
        from lunarmc.descent.figures import plot_sites, plot_trajectory

        plot_trajectory(cols, setup, out / "trajectory.png")
        if setup.terrain is not None:
            plot_sites(setup, res, cols, out / "sites.png")
        plot_consistency(nav, out, n_beams=fc.sensors.vel_n_beams)
    write_json(out / "summary.json", summary)  # last: the marker of a complete output
    return summary


def navigation_summary(nav: pd.DataFrame, res, fc: FilterConfig) -> dict:
    """Per-run navigation figures for ``summary.json``."""
    last = nav.iloc[-1]
    pos = [float(last[f"err_{a}_m"]) for a in ("east", "north", "up")]
    sig = [float(last[f"sigma_{a}_m"]) for a in ("east", "north", "up")]
    nees = nav["nees"].to_numpy()
    na = nav["nis_alt"].to_numpy()
    nv = nav["nis_vel"].to_numpy()
    na = na[np.isfinite(na)]
    nv = nv[np.isfinite(nv)]
    nb = int(fc.sensors.vel_n_beams)
    return {
        "filter": "filterpy ExtendedKalmanFilter, 15 states (r, v MCI; accelerometer bias; "
                  "altimeter bias, scale; velocimeter bias; DEM offset)",
        "touchdown_position_error_enu_m": pos,
        "touchdown_position_sigma_enu_m": sig,
        "nees_mean": float(np.nanmean(nees)), "nees_band_single_run": chi2_band(6, 1),
        "nis_alt_mean": float(np.mean(na)) if na.size else None, "nis_alt_n": int(na.size),
        "nis_alt_band_mean": chi2_band(1, max(na.size, 1)),
        "nis_vel_mean": float(np.mean(nv)) if nv.size else None, "nis_vel_n": int(nv.size),
        "nis_vel_band_mean": chi2_band(nb, max(nv.size, 1)),
        "counts": res.navigation["counts"],
        "gravity_error_sigma_rtn_mps2": res.navigation["gravity_error_sigma_rtn_mps2"],
        "rates_hz": {"altimeter": list(fc.alt_rate_hz), "velocimeter": list(fc.vel_rate_hz)},
        "truth_checks": [{"phase": i, "condition_met_in_truth": bool(res.ev_truth[i, kd.E_OK])}
                         for i in range(kd.N_PHASES) if res.ev_truth[i, kd.E_DONE] == 1.0],
    }

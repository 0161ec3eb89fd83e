"""Descent navigation sensors, truth side: what the lander's sensors measure in a run.

Sensors (defaults from ``montecarlo.md``; *assumptions* where the spec gives none)
--------------------------------------------------------------------------------
Accelerometer (IMU)
    Measures the non-gravitational acceleration, i.e. the true thrust over the true mass
    (SRP and drag, ~1e-8 m/s^2, are neglected). Per guidance step it delivers the
    velocity increment ``dv`` and its time integral ``dr`` (coning/sculling-compensated
    sums of the samples at ``accel_rate_hz``, 10 Hz): ``(1 + k) * exact + bias * (dt,
    dt^2/2) + noise``. The noise is white per sample (``accel_noise_sigma_mps2`` per
    sample, 1e-4 m/s^2 at 10 Hz), i.e. white acceleration noise of PSD
    ``q = sigma^2 / rate`` (m^2/s^3); ``(dv, dr)`` noise is drawn with its exact joint
    covariance ``q [[dt, dt^2/2], [dt^2/2, dt^3/3]]``. The bias (3,) is constant in MCI
    axes (the lander's attitude is not simulated beyond its thrust direction).
Slant-range altimeter
    Range along its boresight to where the ray meets the terrain: the fine DEM, else the
    coarse DEM, else the sphere of the nominal site radius
    (:func:`lunarmc.core.navigation.terrain_range`, which uses
    :func:`lunarmc.core.terrain.ray_dem_intersect` in the site ENU frame with the sphere
    curvature). Boresight ``'nadir'`` (default): pointed along the estimated local
    vertical ``-r_est/|r_est|`` (the lander knows its attitude; the direction is a known
    quantity for the filter); ``'thrust'``: along the body axis opposite the thrust.
    Measured ``rho (1 + scale) + bias + noise``; valid while the true height above the
    nominal site sphere is below ``alt_max_height_m`` (15 km) and the ray hits.
Multi-beam Doppler velocimeter
    ``vel_n_beams`` (4) beams tilted ``vel_beam_half_angle_deg`` (20 deg) from the same
    estimated nadir at azimuths ``vel_beam_azimuth0_deg + k 360/K`` from site east; each
    measures the velocity along its beam relative to the rotating surface,
    ``d . (v - w x r) + d . b + noise`` with a bias vector ``b`` (3,) in site ENU axes;
    valid below ``vel_max_height_m`` (5 km) of true height (above the nominal site sphere).
Hazard-avoidance position fixes (*assumption*, on by default)
    The avoidance phases image the terrain whose map (the DEMs) holds the candidate
    sites, so the image gives the vehicle position relative to the map: at the start of
    the coarse avoidance (optical camera at ~2.4 km) a horizontal fix (site ENU east,
    north; 5 m), at the start of the fine avoidance (lidar at ~100 m) a 3-D fix (0.3 m
    horizontal, 0.1 m vertical). The lidar sees the true terrain, the map is the onboard
    DEM, so its vertical fix carries the DEM height error.

DEM height error: ``dem_height_error_m`` is the onboard DEM minus the true terrain (as in
:mod:`lunarmc.descent.montecarlo`): the truth sensors see the setup's DEMs, the onboard
terrain model is those DEMs raised by it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Mapping

import numpy as np

from lunarmc.core import descent as kd
from lunarmc.core import navigation as kn
from lunarmc.errors import ConfigError, InputError

__all__ = ["SensorErrors", "SensorConfig", "OnboardTerrain", "pack_terrain", "with_fine_dem",
           "accelerometer_increments", "altimeter_measure", "velocimeter_measure",
           "position_fix_measure", "SPEC_SIGMAS"]

#: 1-sigma defaults of the descent sensor errors (``montecarlo.md`` error-source table).
SPEC_SIGMAS = {
    "accel_bias_mps2": 3e-4, "accel_noise_sigma_mps2": 1e-4, "alt_bias_m": 0.5,
    "alt_scale": 1e-3, "alt_noise_sigma_m": 0.3, "vel_bias_mps": 0.05,
    "vel_noise_sigma_mps": 0.05, "dem_height_error_m": 0.2,
}


@dataclass(frozen=True)
class SensorErrors:
    """Truth errors of the sensors in one run.

    Missing keys of :meth:`from_mapping`: the noise sigmas take the spec defaults, the
    biases, scale factors and the DEM error are 0.

    Attributes
    ----------
    accel_bias_mps2 : ndarray (3,)
        Accelerometer bias, MCI axes, m/s^2.
    accel_noise_sigma_mps2 : float
        White noise per sample at the sample rate, m/s^2 (1e-4).
    accel_scale : float
        Accelerometer scale-factor error (fraction; 0). Not estimated by the filter.
    alt_bias_m, alt_scale, alt_noise_sigma_m : float
        Altimeter bias (m), proportional error (fraction), noise (m, 0.3).
    vel_bias_mps : ndarray (3,)
        Velocimeter bias, site ENU axes, m/s.
    vel_noise_sigma_mps : float
        Velocimeter noise per beam, m/s (0.05).
    dem_height_error_m : float
        Onboard DEM minus true terrain, m.
    fix_noise_scale : float
        Multiplier of the hazard-fix noise (1; 0 for exact fixes).
    """

    accel_bias_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_noise_sigma_mps2: float = SPEC_SIGMAS["accel_noise_sigma_mps2"]
    accel_scale: float = 0.0
    alt_bias_m: float = 0.0
    alt_scale: float = 0.0
    alt_noise_sigma_m: float = SPEC_SIGMAS["alt_noise_sigma_m"]
    vel_bias_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_noise_sigma_mps: float = SPEC_SIGMAS["vel_noise_sigma_mps"]
    dem_height_error_m: float = 0.0
    fix_noise_scale: float = 1.0

    @classmethod
    def from_mapping(cls, d: Mapping | None) -> "SensorErrors":
        """Validate a ``sensor_errors`` dict (unknown keys, shapes, finite values)."""
        d = dict(d or {})
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise InputError(f"sensor_errors: unknown key(s) {bad}; expected some of {sorted(names)}")
        kw = {}
        for k, v in d.items():
            if k in ("accel_bias_mps2", "vel_bias_mps"):
                a = np.asarray(v, dtype=np.float64).reshape(-1)
                if a.size != 3 or not np.all(np.isfinite(a)):
                    raise InputError(f"sensor_errors.{k}: expected 3 finite values, got {v!r}")
                kw[k] = a
            else:
                try:
                    x = float(v)
                except (TypeError, ValueError):
                    raise InputError(f"sensor_errors.{k}: expected a number, got {v!r}") from None
                if not math.isfinite(x):
                    raise InputError(f"sensor_errors.{k}: expected a finite number, got {v!r}")
                if k.endswith("sigma_mps2") or k.endswith("sigma_m") or k.endswith("sigma_mps") \
                        or k == "fix_noise_scale":
                    if x < 0:
                        raise InputError(f"sensor_errors.{k}: expected >= 0, got {x}")
                kw[k] = x
        return cls(**kw)

    @classmethod
    def sample(cls, rng: np.random.Generator, sigmas: Mapping | None = None) -> "SensorErrors":
        """Draw the biases, scale factor and DEM error from zero-mean normals with the spec
        1-sigma values (``sigmas`` overrides), noise sigmas at their defaults."""
        s = dict(SPEC_SIGMAS)
        s.update(sigmas or {})
        return cls(accel_bias_mps2=rng.normal(0.0, s["accel_bias_mps2"], 3),
                   accel_noise_sigma_mps2=s["accel_noise_sigma_mps2"],
                   alt_bias_m=float(rng.normal(0.0, s["alt_bias_m"])),
                   alt_scale=float(rng.normal(0.0, s["alt_scale"])),
                   alt_noise_sigma_m=s["alt_noise_sigma_m"],
                   vel_bias_mps=rng.normal(0.0, s["vel_bias_mps"], 3),
                   vel_noise_sigma_mps=s["vel_noise_sigma_mps"],
                   dem_height_error_m=float(rng.normal(0.0, s["dem_height_error_m"])))

    def as_dict(self) -> dict:
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


@dataclass(frozen=True)
class SensorConfig:
    """Sensor geometry and validity (shared by the truth sensors and the filter's models).

    Attributes
    ----------
    accel_rate_hz : float
        Accelerometer sample rate (10 Hz): sets the noise PSD ``sigma^2 / rate``.
    alt_max_height_m : float
        Altimeter valid below this true height above the nominal site sphere (15 km).
    alt_boresight : {'nadir', 'thrust'}
        Altimeter pointing (see the module docstring).
    vel_max_height_m : float
        Velocimeter valid below this true height (5 km).
    vel_n_beams : int
        Number of Doppler beams (3 or 4).
    vel_beam_half_angle_deg, vel_beam_azimuth0_deg : float
        Beam tilt from the nadir (20 deg) and azimuth of the first beam from site east
        (45 deg).
    fixes : bool
        Hazard-avoidance position fixes at the start of the coarse and fine avoidance.
    coarse_fix_sigma_m : float
        Horizontal 1-sigma per axis of the camera fix at the coarse avoidance (5 m).
    fine_fix_sigma_h_m, fine_fix_sigma_v_m : float
        Lidar fix at the fine avoidance, horizontal per axis / vertical (0.3 m, 0.1 m).
    """

    accel_rate_hz: float = 10.0
    alt_max_height_m: float = 15000.0
    alt_boresight: str = "nadir"
    vel_max_height_m: float = 5000.0
    vel_n_beams: int = 4
    vel_beam_half_angle_deg: float = 20.0
    vel_beam_azimuth0_deg: float = 45.0
    fixes: bool = True
    coarse_fix_sigma_m: float = 5.0
    fine_fix_sigma_h_m: float = 0.3
    fine_fix_sigma_v_m: float = 0.1

    def __post_init__(self):
        for k in ("accel_rate_hz", "alt_max_height_m", "vel_max_height_m",
                  "coarse_fix_sigma_m", "fine_fix_sigma_h_m", "fine_fix_sigma_v_m"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"descent.navigation.sensors.{k}", f"expected a finite value > 0, got {v!r}")
        if self.alt_boresight not in ("nadir", "thrust"):
            raise ConfigError("descent.navigation.sensors.alt_boresight",
                              f"expected 'nadir' or 'thrust', got {self.alt_boresight!r}")
        if int(self.vel_n_beams) not in (3, 4):
            raise ConfigError("descent.navigation.sensors.vel_n_beams", f"expected 3 or 4, got {self.vel_n_beams!r}")
        if not 1.0 <= self.vel_beam_half_angle_deg <= 60.0:
            raise ConfigError("descent.navigation.sensors.vel_beam_half_angle_deg", "expected 1 .. 60 deg")

    def accel_psd(self, sigma_per_sample_mps2: float) -> float:
        """White acceleration-noise PSD of a per-sample sigma, ``sigma^2 / rate`` (m^2/s^3)."""
        return float(sigma_per_sample_mps2) ** 2 / self.accel_rate_hz


# ============================================================================ terrain
@dataclass
class _DemStats:
    bounds_enu: tuple           # (left, bottom, right, top), site ENU m
    lags_m: np.ndarray
    sf_m2: np.ndarray           # structure function E[(h(p + l) - h(p))^2]
    var_m2: float               # height variance
    relief_ms_m2: float         # mean square of (h - site elevation)

    def sf(self, lag_m: float) -> float:
        """Structure function at a lag (log-log interpolation; quadratic below the first
        lag, constant beyond the last)."""
        l0 = self.lags_m[0]
        if lag_m <= l0:
            return float(self.sf_m2[0] * (lag_m / l0) ** 2)
        if lag_m >= self.lags_m[-1]:
            return float(self.sf_m2[-1])
        return float(np.exp(np.interp(math.log(lag_m), np.log(self.lags_m), np.log(self.sf_m2))))


@dataclass
class OnboardTerrain:
    """The DEMs packed for the kernels, with the statistics the filter needs.

    ``grid_f``/``grid_c`` (fine/coarse heights, m, C-contiguous), ``tpar``
    (float64[N_TPAR], see :mod:`lunarmc.core.navigation`), ``stats`` per present DEM
    (``'fine'``, ``'coarse'``).
    """

    grid_f: np.ndarray
    grid_c: np.ndarray
    tpar: np.ndarray
    stats: dict

    def mismatch_sigma(self, east_m: float, north_m: float, sigma_h_m: float) -> float:
        """1-sigma of (true terrain - onboard terrain at the estimated hit point) when the
        horizontal position is uncertain by ``sigma_h_m`` (2-D RMS), m.

        Inside a DEM by more than 3 sigma: ``sqrt(SF(sigma_h))`` of that DEM (the height
        difference of two points ``sigma_h`` apart); within 3 sigma of its edge: the
        larger, plus the relief against the surface outside (the coarse DEM for the
        fine one, the sphere for the coarse one); farther than 3 sigma outside every DEM:
        0 (sphere against sphere).
        """
        sh = max(float(sigma_h_m), 0.0)
        lag = math.sqrt(2.0) * sh
        for key in ("fine", "coarse"):
            st = self.stats.get(key)
            if st is None:
                continue
            l, b, r, t = st.bounds_enu
            inside = min(east_m - l, r - east_m, north_m - b, t - north_m)
            if inside >= 3.0 * sh:
                return math.sqrt(st.sf(lag))
            if inside > -3.0 * sh:
                var = st.sf(lag)
                if key == "fine" and "coarse" in self.stats:
                    var = max(var, self.stats["coarse"].sf(lag)) + st.var_m2
                else:
                    var += st.relief_ms_m2
                return math.sqrt(var)
        return 0.0


def _dem_stats(dem, scale: float, elevation_m: float) -> _DemStats:
    h = np.asarray(dem.heights, dtype=np.float64)
    n, m = h.shape
    step = max(1, min(n, m) // 400)
    p = float(dem.pixel_m)
    lags = []
    sf = []
    k = 1
    while k < min(n, m) // 2:
        a = h[::step, k:] - h[::step, :-k]
        b = h[k:, ::step] - h[:-k, ::step]
        v = 0.5 * (np.nanmean(a * a) + np.nanmean(b * b))
        if v > 0 and math.isfinite(v):
            lags.append(k * p * scale)
            sf.append(v)
        k *= 2
    if not lags:
        lags, sf = [p * scale], [1e-12]
    lft, bot, rgt, top = dem.bounds
    return _DemStats((lft * scale, bot * scale, rgt * scale, top * scale), np.array(lags),
                     np.maximum(np.array(sf), 1e-12), float(np.nanvar(h)),
                     float(np.nanmean((h - elevation_m) ** 2)))


def _pack_dem(tpar, base, dem, scale):
    x0, y0, dx, dy = dem.grid_args()
    grid = np.ascontiguousarray(dem.heights, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        gx = np.nanmax(np.abs(np.diff(grid, axis=1))) / abs(dx * scale)
        gy = np.nanmax(np.abs(np.diff(grid, axis=0))) / abs(dy * scale)
    l, b, r, t = dem.bounds
    rmax = max(math.hypot(x, y) for x in (l, r) for y in (b, t)) * scale
    tpar[base + kn.D_PRESENT] = 1.0
    tpar[base + kn.D_X0] = x0 * scale
    tpar[base + kn.D_Y0] = y0 * scale
    tpar[base + kn.D_DX] = dx * scale
    tpar[base + kn.D_DY] = dy * scale
    tpar[base + kn.D_LIP] = float(math.hypot(gx, gy) + 2.0 * rmax * tpar[kn.TP_INV2R]) * 1.001 + 1e-9
    tpar[base + kn.D_MINSTEP] = 0.25 * abs(dx * scale)
    tpar[base + kn.D_TOL] = 1e-4
    tpar[base + kn.D_NROW] = grid.shape[0]
    tpar[base + kn.D_NCOL] = grid.shape[1]
    return grid


def pack_terrain(site, terrain=None, max_range_m: float = 20000.0) -> OnboardTerrain:
    """Pack the descent terrain (or none) for the altimeter kernels.

    Parameters
    ----------
    site : lunarmc.descent.geometry.SiteFrame
    terrain : lunarmc.descent.simulate.DescentTerrain or None
        Its ``fine`` and ``coarse`` DEMs (metric maps of the site); None: sphere only.

    Notes
    -----
    The DEM maps are orthographic on the map sphere (``site.map_sphere_m``); for points
    on the terrain the site-ENU east/north are the map coordinates times
    ``r_site / R_map`` (exact for the radial projection to ~1e-5 relative), so the grids
    are packed in ENU metres. Heights refer to the site frame's sphere: a DEM height
    ``h`` is the radius ``r_sphere_m + h``; the ENU vertical datum is the site elevation.
    The sphere outside the DEMs has the nominal site radius.
    """
    tpar = np.zeros(kn.N_TPAR)
    scale = site.r_site_m / site.map_sphere_m
    tpar[kn.TP_RSPHERE] = site.r_site_m
    tpar[kn.TP_INV2R] = 0.5 / site.r_site_m
    tpar[kn.TP_ZDATUM] = site.elevation_m
    tpar[kn.TP_MAXRANGE] = float(max_range_m)
    dummy = np.zeros((2, 2))
    stats = {}
    grid_f = grid_c = dummy
    if terrain is not None:
        for key, base in (("fine", kn.TP_FINE), ("coarse", kn.TP_COARSE)):
            dem = getattr(terrain, key, None)
            if dem is None:
                continue
            if dem.is_geographic:
                raise InputError(f"{dem.name}: the altimeter needs a metric map DEM")
            g = _pack_dem(tpar, base, dem, scale)
            if key == "fine":
                grid_f = g
            else:
                grid_c = g
            stats[key] = _dem_stats(dem, scale, site.elevation_m)
    return OnboardTerrain(grid_f, grid_c, tpar, stats)


def with_fine_dem(onboard: OnboardTerrain, site, dem) -> OnboardTerrain:
    """``onboard`` with its fine DEM replaced by ``dem`` (the fine DEM of another coarse
    candidate, :class:`lunarmc.descent.simulate.DescentTerrain` ``fine_dems``).

    The coarse grid, its statistics and the sphere parameters are shared with ``onboard``
    (not copied); ``tpar`` is a copy with the fine block repacked as :func:`pack_terrain`
    packs it. ``dem`` None: the fine DEM is removed (sphere + coarse DEM only).
    """
    tpar = onboard.tpar.copy()
    stats = dict(onboard.stats)
    tpar[kn.TP_FINE:kn.TP_FINE + kn.NTP_DEM] = 0.0
    stats.pop("fine", None)
    grid_f = np.zeros((2, 2))
    if dem is not None:
        if dem.is_geographic:
            raise InputError(f"{dem.name}: the altimeter needs a metric map DEM")
        scale = site.r_site_m / site.map_sphere_m
        grid_f = _pack_dem(tpar, kn.TP_FINE, dem, scale)
        stats["fine"] = _dem_stats(dem, scale, site.elevation_m)
    return OnboardTerrain(grid_f, onboard.grid_c, tpar, stats)


# ====================================================================== accelerometer
def accelerometer_increments(applied, mdot_kgps: float, m0_kg: float, dt_s: float,
                             err: SensorErrors, q_psd: float, w, out_dv, out_dr) -> None:
    """Measured ``(dv, dr)`` of one step (see the module docstring).

    Parameters
    ----------
    applied : array (>= 3)
        True thrust vector over the step, N, MCI.
    mdot_kgps, m0_kg, dt_s : float
        True mass flow, mass at the step start, step length.
    err : SensorErrors
    q_psd : float
        White acceleration noise PSD (m^2/s^3) = sigma^2 / rate.
    w : array (6,)
        Standard normal draws.
    out_dv, out_dr : float64[3]
        Outputs (m/s, m).
    """
    dvx, dvy, dvz, drx, dry, drz = kn.thrust_increments(applied[0], applied[1], applied[2],
                                                        mdot_kgps, m0_kg, dt_s)
    k = 1.0 + err.accel_scale
    b = err.accel_bias_mps2
    h = 0.5 * dt_s * dt_s
    sv = math.sqrt(q_psd * dt_s)
    sr = math.sqrt(q_psd * dt_s ** 3 / 12.0)
    out_dv[0] = k * dvx + b[0] * dt_s + sv * w[0]
    out_dv[1] = k * dvy + b[1] * dt_s + sv * w[1]
    out_dv[2] = k * dvz + b[2] * dt_s + sv * w[2]
    out_dr[0] = k * drx + b[0] * h + 0.5 * dt_s * sv * w[0] + sr * w[3]
    out_dr[1] = k * dry + b[1] * h + 0.5 * dt_s * sv * w[1] + sr * w[4]
    out_dr[2] = k * drz + b[2] * h + 0.5 * dt_s * sv * w[2] + sr * w[5]


# ========================================================================= altimeter
def altimeter_measure(t_tdb_s: float, y, d, gp, terrain: OnboardTerrain, err: SensorErrors,
                      cfg: SensorConfig, w: float) -> float:
    """True slant-range measurement (m), NaN when out of range / no hit.

    Parameters
    ----------
    t_tdb_s : float
    y : array (>= 3)
        True position, MCI, m.
    d : float64[3]
        Boresight unit vector, MCI.
    gp : ndarray
        Guidance parameters (site frame and Moon rotation, :mod:`lunarmc.core.descent`).
    terrain : OnboardTerrain
        The DEMs as they are (the true terrain; the onboard model adds the DEM error).
    w : float
        Standard normal draw.
    """
    r = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
    if r - terrain.tpar[kn.TP_RSPHERE] > cfg.alt_max_height_m:
        return math.nan
    rho = kn.terrain_range(t_tdb_s, y[0], y[1], y[2], d[0], d[1], d[2], gp, terrain.grid_f,
                           terrain.grid_c, terrain.tpar, 0.0)[0]
    if not math.isfinite(rho):
        return math.nan
    return rho * (1.0 + err.alt_scale) + err.alt_bias_m + err.alt_noise_sigma_m * w


# ======================================================================= velocimeter
def velocimeter_measure(t_tdb_s: float, y, beams, gp, M, err: SensorErrors, cfg: SensorConfig,
                        w, out, scratch_x, scratch_h) -> bool:
    """True beam velocities (m/s) into ``out``; False (``out`` untouched) when out of range.

    ``y`` true MCI state (>= 6), ``beams`` float64[K, 3] MCI unit vectors, ``M`` site ENU
    -> MCI at ``t`` (:func:`lunarmc.core.navigation.enu_to_mci`), ``w`` K standard normal
    draws; ``scratch_x`` float64[N_X], ``scratch_h`` float64[K, N_X].
    """
    r = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
    if r - gp[kd.G_RSITE] > cfg.vel_max_height_m:
        return False
    scratch_x[:6] = y[:6]
    scratch_x[kn.X_BVEL:kn.X_BVEL + 3] = err.vel_bias_mps
    kn.vel_predict(t_tdb_s, scratch_x, beams, gp, M, out, scratch_h)
    out += err.vel_noise_sigma_mps * np.asarray(w)
    return True


# ===================================================================== position fixes
def position_fix_measure(t_tdb_s: float, y, gp, kind: str, err: SensorErrors, cfg: SensorConfig,
                         w) -> np.ndarray:
    """Hazard-avoidance position fix: the true site-ENU position (m) plus noise.

    ``kind='coarse'``: (east, north), ``cfg.coarse_fix_sigma_m``; ``kind='fine'``: (east,
    north, up) with ``fine_fix_sigma_h_m`` / ``fine_fix_sigma_v_m`` and the DEM height error
    on the up component (the lidar sees the true terrain, the map is the onboard DEM).
    Noise scaled by ``err.fix_noise_scale``.
    """
    e, n, u = kn.site_enu(t_tdb_s, gp, y[0], y[1], y[2])
    k = err.fix_noise_scale
    if kind == "coarse":
        s = cfg.coarse_fix_sigma_m * k
        return np.array([e + s * w[0], n + s * w[1]])
    if kind == "fine":
        sh = cfg.fine_fix_sigma_h_m * k
        sv = cfg.fine_fix_sigma_v_m * k
        return np.array([e + sh * w[0], n + sh * w[1], u + err.dem_height_error_m + sv * w[2]])
    raise InputError(f"position fix kind: expected 'coarse' or 'fine', got {kind!r}")

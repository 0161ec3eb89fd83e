"""Landing-site selection on a DEM: the reference baseline and the project's selector.

Two methods:

* :func:`baseline_select` reproduces the reference solution's method (smoothed gradient
  magnitude averaged over blocks, inverted, weighted by a radial decay mask). It knows
  nothing of the lander and is kept as the baseline to beat.
* :func:`select_sites` evaluates what a lander needs at every pixel taken as a touchdown
  point: slope of the least-squares plane over the circular footprint, roughness (largest
  deviation from that plane inside the footprint: rocks, crater rims), clearance from the
  nearest hazardous touchdown point compared with the touchdown dispersion, and the fuel
  cost of diverting there; it returns ranked candidates with their safety figures and the
  hazard maps. :func:`evaluate_point` applies the same criteria at any point (Monte Carlo
  touchdown points).

Footprint: the pixels whose centres lie within ``footprint_diameter_m / 2`` of the
touchdown point (membership test ``di^2 + dj^2 <= (R / pixel)^2 + 1e-6`` in pixel units).
A footprint that reaches outside the grid or onto nodata is *not evaluable* and counts as a
hazard (unknown terrain), so image borders are never selected.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
import rasterio
from scipy import ndimage
from scipy.signal import fftconvolve

from lunarmc.core import terrain as kt
from lunarmc.errors import InputError
from lunarmc.terrain.dem import NODATA_DEFAULT, Dem, DemError, check_lunar_crs

#: Default lander footprint diameter (m, *assumption*, descent.md).
FOOTPRINT_DIAMETER_M = 4.8
#: Default slope limit (deg, *assumption*).
MAX_SLOPE_DEG = 8.0
#: Default roughness limit (m, *assumption*).
MAX_ROUGHNESS_M = 0.2
#: Kernels larger than this (pixels per side) are correlated by FFT.
_FFT_KERNEL_MIN = 16


# =============================================================================== baseline
@dataclass
class BaselineSite:
    """One block chosen by :func:`baseline_select` (``row, col``: block centre, pixels)."""

    rank: int
    block_row: int
    block_col: int
    row: float
    col: float
    x_m: float
    y_m: float
    score: float


@dataclass
class BaselineResult:
    """Output of :func:`baseline_select`: block maps and the ranked blocks."""

    mean_gradient: np.ndarray
    score: np.ndarray
    sites: list[BaselineSite]


def baseline_select(dem_heights, pixel_m: float, sigma_px: float = 2.0, block: int = 5,
                    k: float = 0.0005, n_best: int = 10, transform=None) -> BaselineResult:
    """The reference solution's site selection (the baseline to beat).

    Steps: ``s = gaussian_filter(h, sigma_px)`` (scipy, ``mode='reflect'``, truncate 4);
    ``g = |grad s|`` with ``np.gradient(s, pixel_m)`` (central differences, one-sided at the
    edges); mean of ``g`` over non-overlapping ``block x block`` pixel blocks (rows/columns
    that do not fill a block at the bottom/right are dropped); inverted ``max - mean``;
    multiplied by ``1 / (k d + 1)`` with ``d`` the distance (pixels) of the block centre from
    the image centre ``((rows-1)/2, (cols-1)/2)``; blocks ranked by that score (ties by
    index order).

    Parameters
    ----------
    dem_heights : ndarray (rows, cols) or Dem
        Heights (m); no NaN allowed.
    pixel_m : float
        Pixel size (m). Ignored (taken from the DEM) if a :class:`Dem` is given.
    sigma_px, block, k, n_best :
        Smoothing sigma (px), block size (px), radial decay (1/px), number of blocks returned.
    transform : affine.Affine, optional
        For map coordinates of the blocks; default: metres from the image centre, x right
        (east), y up (north).
    """
    if isinstance(dem_heights, Dem):
        transform = dem_heights.transform if transform is None else transform
        pixel_m = dem_heights.pixel_m
        dem_heights = dem_heights.heights
    h = np.asarray(dem_heights, dtype=np.float64)
    if h.ndim != 2 or min(h.shape) < block:
        raise InputError(f"baseline_select.dem_heights: expected a 2-D array of at least "
                         f"{block} x {block}, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise InputError("baseline_select.dem_heights: NaN/inf heights (the baseline has no "
                         "nodata handling)")
    if not pixel_m > 0:
        raise InputError(f"baseline_select.pixel_m: expected > 0, got {pixel_m}")
    rows, cols = h.shape
    smooth = ndimage.gaussian_filter(h, sigma_px)
    gy, gx = np.gradient(smooth, pixel_m)
    g = np.hypot(gx, gy)
    nby, nbx = rows // block, cols // block
    gb = g[:nby * block, :nbx * block].reshape(nby, block, nbx, block).mean(axis=(1, 3))
    inv = gb.max() - gb
    bi = np.arange(nby) * block + 0.5 * (block - 1)
    bj = np.arange(nbx) * block + 0.5 * (block - 1)
    d = np.hypot(bi[:, None] - 0.5 * (rows - 1), bj[None, :] - 0.5 * (cols - 1))
    score = inv / (k * d + 1.0)
    order = np.argsort(-score.ravel(), kind="stable")[:n_best]
    sites = []
    for rank, idx in enumerate(order):
        r, c = divmod(int(idx), nbx)
        if transform is not None:
            t = transform
            x = t.c + t.a * (bj[c] + 0.5) + t.b * (bi[r] + 0.5)
            y = t.f + t.d * (bj[c] + 0.5) + t.e * (bi[r] + 0.5)
        else:
            x, y = (bj[c] - 0.5 * (cols - 1)) * pixel_m, -(bi[r] - 0.5 * (rows - 1)) * pixel_m
        sites.append(BaselineSite(rank, r, c, float(bi[r]), float(bj[c]), float(x), float(y),
                                  float(score[r, c])))
    return BaselineResult(gb, score, sites)


# ============================================================================ fuel model
@dataclass(frozen=True)
class DiversionFuelModel:
    """Fuel to divert horizontally by a distance ``d`` in a fixed time (rest to rest).

    Constant-acceleration bang-bang translation (accelerate for ``T/2``, decelerate for
    ``T/2``): ``a = 4 d / T^2``, horizontal delta-v ``dv = a T = 4 d / T``; fuel from the
    rocket equation ``m (1 - exp(-dv / ve))``. Vertical (gravity) costs are the same for
    every site and left out. Defaults (*assumptions*): 1300 kg at the start of the
    avoidance phase, ve = 2940 m/s, 100 s available (2.4 km -> 100 m).
    """

    mass_kg: float = 1300.0
    exhaust_velocity_mps: float = 2940.0
    time_available_s: float = 100.0

    def delta_v_mps(self, diversion_m):
        """Horizontal delta-v (m/s) for diversion distances (m)."""
        return 4.0 * np.asarray(diversion_m, float) / self.time_available_s

    def __call__(self, diversion_m):
        """Fuel (kg) for diversion distances (m)."""
        return self.mass_kg * -np.expm1(-self.delta_v_mps(diversion_m) / self.exhaust_velocity_mps)


@dataclass(frozen=True)
class ScoreWeights:
    """Weights of the combined site score (see :func:`select_sites`)."""

    clearance: float = 1.0
    slope: float = 0.5
    roughness: float = 0.5
    fuel: float = 1.0


# ============================================================================ selector
@dataclass
class SiteCandidate:
    """A ranked landing site with its safety figures (m, deg, kg)."""

    rank: int
    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    row: int
    col: int
    height_m: float
    slope_deg: float
    roughness_m: float
    clearance_m: float
    diversion_m: float
    fuel_cost_kg: float
    score: float

    def as_dict(self) -> dict:
        """Plain dict."""
        return asdict(self)


@dataclass
class HazardMaps:
    """Per-pixel maps of :func:`select_sites` (touchdown at each pixel centre).

    ``evaluable``: footprint fully on valid data; ``safe``: evaluable and within the slope
    and roughness limits; ``eligible``: safe with ``clearance_m >= required_clearance_m``;
    ``score`` is NaN where not eligible. Slope/roughness are NaN where not evaluable.
    """

    slope_deg: np.ndarray
    roughness_m: np.ndarray
    clearance_m: np.ndarray
    evaluable: np.ndarray
    safe: np.ndarray
    eligible: np.ndarray
    diversion_m: np.ndarray
    fuel_cost_kg: np.ndarray
    score: np.ndarray
    required_clearance_m: float


@dataclass
class SiteSelection:
    """Result of :func:`select_sites`."""

    candidates: list[SiteCandidate]
    maps: HazardMaps
    settings: dict = field(default_factory=dict)

    def table(self) -> list[dict]:
        """Candidates as a list of dicts (e.g. for ``pandas.DataFrame``)."""
        return [c.as_dict() for c in self.candidates]


def footprint_kernel(radius_px: float):
    """Disk footprint: boolean kernel ``(2w+1, 2w+1)``, row offsets and half spans.

    Returns ``(kernel, span_di, span_half)`` with ``span_half[k] = max |dj|`` on row offset
    ``span_di[k]`` (int64 arrays for :func:`lunarmc.core.terrain.footprint_roughness`).
    """
    w = int(math.floor(radius_px + 1e-9))
    lim = radius_px * radius_px + 1e-6
    di, dj = np.mgrid[-w:w + 1, -w:w + 1]
    kern = (di * di + dj * dj) <= lim
    span_di = np.arange(-w, w + 1, dtype=np.int64)
    span_half = np.array([int(math.floor(math.sqrt(max(lim - d * d, 0.0)) + 1e-9))
                          for d in span_di], dtype=np.int64)
    return kern, span_di, span_half


def _correlate(z: np.ndarray, kern: np.ndarray) -> np.ndarray:
    """``out[i, j] = sum kern[a, b] z[i + a - w, j + b - w]`` with zeros outside ``z``."""
    if kern.shape[0] >= _FFT_KERNEL_MIN:
        return fftconvolve(z, kern[::-1, ::-1], mode="same")
    return ndimage.correlate(z, kern, mode="constant", cval=0.0)


def _metric_dem(dem: Dem, what: str) -> None:
    if not isinstance(dem, Dem):
        raise InputError(f"{what}: expected a lunarmc.terrain.Dem, got {type(dem)}")
    if dem.is_geographic:
        raise DemError(f"{dem.name}: {what} needs a DEM on a metric map grid (resample it, "
                       "e.g. with regional_terrain_from_ldem)")


def footprint_slope_roughness(dem: Dem, footprint_diameter_m: float = FOOTPRINT_DIAMETER_M):
    """Footprint plane slope and roughness at every pixel centre.

    The plane ``z = a + p_col dj + p_row di`` over the footprint offsets ``(di, dj)`` is the
    least-squares fit; because the disk is symmetric its normal equations decouple, so
    ``a = sum z / n``, ``p_col = sum dj z / sum dj^2``, ``p_row = sum di z / sum di^2``: three
    correlations of the heights with the disk moments (FFT for large disks). Roughness is
    the exact largest ``|z - plane|`` over the footprint (numba kernel).

    Returns
    -------
    slope_deg, roughness_m : ndarray
        NaN where the footprint is not evaluable.
    evaluable : ndarray of bool
    gradient : (ndarray, ndarray)
        Plane gradient ``dz/dx`` (east), ``dz/dy`` (north), dimensionless.
    """
    _metric_dem(dem, "footprint_slope_roughness")
    if not footprint_diameter_m > 0:
        raise InputError(f"footprint_diameter_m: expected > 0, got {footprint_diameter_m}")
    dem.require_resolution(footprint_diameter_m)
    x0, y0, dx, dy = dem.grid_args()
    p = abs(dx)
    kern, span_di, span_half = footprint_kernel(0.5 * footprint_diameter_m / p)
    w = kern.shape[0] // 2
    di, dj = np.mgrid[-w:w + 1, -w:w + 1]
    kf = kern.astype(np.float64)
    n = kf.sum()
    suu = float((dj * dj * kf).sum())
    svv = float((di * di * kf).sum())
    z = np.ascontiguousarray(dem.heights, dtype=np.float64)
    valid = np.isfinite(z)
    if not valid.any():
        raise DemError(f"{dem.name}: no valid heights")
    zref = float(np.median(z[valid]))
    zz = np.where(valid, z - zref, 0.0)
    cnt = _correlate(valid.astype(np.float64), kf)
    evaluable = cnt > n - 0.5
    s0 = _correlate(zz, kf)
    p_col = _correlate(zz, dj * kf) / suu  # suu, svv > 0: the disk spans >= 1 px each way
    p_row = _correlate(zz, di * kf) / svv
    a = s0 / n + zref
    gx = p_col / dx
    gy = p_row / dy
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    rough = np.empty_like(zz)
    kt.footprint_roughness(z, np.ascontiguousarray(a), np.ascontiguousarray(p_col),
                           np.ascontiguousarray(p_row), evaluable.astype(np.int64),
                           span_di, span_half, rough)
    slope[~evaluable] = np.nan
    gx[~evaluable] = np.nan
    gy[~evaluable] = np.nan
    return slope, rough, evaluable, (gx, gy)


def select_sites(dem: Dem, footprint_diameter_m: float = FOOTPRINT_DIAMETER_M,
                 max_slope_deg: float = MAX_SLOPE_DEG, max_roughness_m: float = MAX_ROUGHNESS_M,
                 dispersion_sigma_m: float = 1.0, clearance_sigmas: float = 3.0,
                 fuel_cost_fn: Callable | float | None = None, n_candidates: int = 10,
                 nadir_xy_m=None, min_separation_m: float | None = None,
                 weights: ScoreWeights | None = None) -> SiteSelection:
    """Rank landing sites on a DEM by lander safety, clearance and diversion fuel.

    For every pixel centre taken as the touchdown point: footprint plane slope and
    roughness (:func:`footprint_slope_roughness`); ``safe`` = evaluable, slope <= limit,
    roughness <= limit; ``clearance_m`` = Euclidean distance to the nearest unsafe pixel
    centre (``scipy.ndimage.distance_transform_edt``; 0 on unsafe pixels); eligible if
    ``clearance_m >= clearance_sigmas * dispersion_sigma_m`` (with a circular Gaussian
    touchdown error of per-axis sigma, 3 sigma holds 98.9 % of the touchdowns);
    ``diversion_m`` = distance from the nadir point; ``fuel_cost_kg`` = ``fuel_cost_fn``.

    Score on eligible pixels (weights ``w``, default :class:`ScoreWeights`)::

        w.clearance * min(clearance / c_sat, 1) + w.slope * (1 - slope / max_slope)
        + w.roughness * (1 - roughness / max_roughness) - w.fuel * fuel / fuel_ref

    with ``c_sat = 2 x`` the required clearance (or the footprint diameter if that is 0)
    and ``fuel_ref`` the fuel to divert half the shorter image side. Candidates are picked
    greedily by score, each at least ``min_separation_m`` from the previous ones.

    Parameters
    ----------
    dem : Dem
        Metric map DEM (e.g. the local orthographic grid), square pixels.
    footprint_diameter_m, max_slope_deg, max_roughness_m : float
        Lander footprint and limits (defaults 4.8 m, 8 deg, 0.2 m, *assumptions*).
    dispersion_sigma_m, clearance_sigmas : float
        Per-axis 1-sigma touchdown dispersion (m, default 1 m *assumption*) and the required
        clearance in sigmas (3).
    fuel_cost_fn : callable, float or None
        ``f(diversion_m ndarray) -> fuel kg``; a float is a cost per metre (kg/m); None uses
        :class:`DiversionFuelModel` defaults.
    n_candidates : int
        Number of candidates returned (fewer if not enough eligible sites).
    nadir_xy_m : (float, float), optional
        Current nadir point on the map (default: image centre).
    min_separation_m : float, optional
        Default: 10 % of the shorter image side.
    weights : ScoreWeights, optional

    Returns
    -------
    SiteSelection
        ``candidates`` (best first; empty if no eligible pixel), ``maps`` (HazardMaps),
        ``settings``.
    """
    _metric_dem(dem, "select_sites")
    for name, v in (("max_slope_deg", max_slope_deg), ("max_roughness_m", max_roughness_m)):
        if not v > 0:
            raise InputError(f"select_sites.{name}: expected > 0, got {v}")
    if not (dispersion_sigma_m >= 0 and clearance_sigmas >= 0):
        raise InputError("select_sites.dispersion_sigma_m / clearance_sigmas: expected >= 0")
    weights = weights or ScoreWeights()
    if fuel_cost_fn is None:
        fuel_fn = DiversionFuelModel()
    elif callable(fuel_cost_fn):
        fuel_fn = fuel_cost_fn
    else:
        per_m = float(fuel_cost_fn)
        fuel_fn = lambda d: per_m * np.asarray(d, float)  # noqa: E731
    slope, rough, evaluable, _ = footprint_slope_roughness(dem, footprint_diameter_m)
    with np.errstate(invalid="ignore"):
        safe = evaluable & (slope <= max_slope_deg) & (rough <= max_roughness_m)
    p = dem.pixel_m
    if safe.all():
        clearance = np.full(safe.shape, np.inf)
    else:
        clearance = ndimage.distance_transform_edt(safe, sampling=p)
    required = clearance_sigmas * dispersion_sigma_m
    eligible = safe & (clearance >= required)
    xc, yc = dem.x_centres(), dem.y_centres()
    if nadir_xy_m is None:
        b = dem.bounds
        nadir_xy_m = (0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]))
    nx, ny = (float(v) for v in nadir_xy_m)
    diversion = np.hypot(xc[None, :] - nx, yc[:, None] - ny)
    fuel = np.asarray(fuel_fn(diversion), float)
    c_sat = 2.0 * required if required > 0 else footprint_diameter_m
    fuel_ref = float(np.asarray(fuel_fn(np.array([0.5 * min(dem.shape) * p]))).ravel()[0])
    fuel_ref = fuel_ref if fuel_ref > 0 else 1.0
    with np.errstate(invalid="ignore"):
        score = (weights.clearance * np.minimum(clearance / c_sat, 1.0)
                 + weights.slope * (1.0 - slope / max_slope_deg)
                 + weights.roughness * (1.0 - rough / max_roughness_m)
                 - weights.fuel * fuel / fuel_ref)
    score = np.where(eligible, score, np.nan)
    sep = 0.1 * min(dem.shape) * p if min_separation_m is None else float(min_separation_m)
    cands = _pick(dem, score, sep, n_candidates, slope, rough, clearance, diversion, fuel)
    maps = HazardMaps(slope, rough, clearance, evaluable, safe, eligible, diversion, fuel,
                      score, required)
    settings = dict(footprint_diameter_m=footprint_diameter_m, max_slope_deg=max_slope_deg,
                    max_roughness_m=max_roughness_m, dispersion_sigma_m=dispersion_sigma_m,
                    clearance_sigmas=clearance_sigmas, required_clearance_m=required,
                    nadir_xy_m=[nx, ny], min_separation_m=sep, weights=asdict(weights),
                    fuel_model=repr(fuel_fn), dem=dem.name)
    return SiteSelection(cands, maps, settings)


def _pick(dem, score, sep, n, slope, rough, clearance, diversion, fuel) -> list[SiteCandidate]:
    s = np.where(np.isfinite(score), score, -np.inf)
    rows, cols = s.shape
    p = dem.pixel_m
    rpx = sep / p
    w = int(math.ceil(rpx))
    di, dj = np.mgrid[-w:w + 1, -w:w + 1]
    disk = (di * di + dj * dj) < rpx * rpx if sep > 0 else np.zeros((1, 1), bool)
    if sep <= 0:
        w = 0
        disk[0, 0] = True
    out = []
    picked = []
    for rank in range(int(n)):
        idx = int(np.argmax(s))
        r, c = divmod(idx, cols)
        if not np.isfinite(s[r, c]):
            break
        picked.append((r, c))
        r0, r1 = max(r - w, 0), min(r + w + 1, rows)
        c0, c1 = max(c - w, 0), min(c + w + 1, cols)
        sub = disk[r0 - (r - w):r1 - (r - w), c0 - (c - w):c1 - (c - w)]
        s[r0:r1, c0:c1][sub] = -np.inf
    if not picked:
        return out
    rr = np.array([q[0] for q in picked])
    cc = np.array([q[1] for q in picked])
    xs, ys = dem.xy(rr, cc)
    lon = lat = np.full(rr.size, np.nan)
    if dem.crs is not None:
        try:
            lon, lat = dem.lonlat(xs, ys)
        except Exception:  # noqa: BLE001 - CRS without an inverse: leave NaN
            pass
    for rank, (r, c) in enumerate(picked):
        out.append(SiteCandidate(rank, float(xs[rank]), float(ys[rank]), float(lat[rank]),
                                 float(lon[rank]), int(r), int(c), float(dem.heights[r, c]),
                                 float(slope[r, c]), float(rough[r, c]),
                                 float(clearance[r, c]), float(diversion[r, c]),
                                 float(fuel[r, c]), float(score[r, c])))
    return out


# ======================================================================== point checks
@dataclass
class PointSafety:
    """Terrain safety at one touchdown point (m, deg)."""

    x_m: float
    y_m: float
    height_m: float
    slope_deg: float
    roughness_m: float
    n_pixels: int
    evaluable: bool
    safe: bool


def evaluate_points(dem: Dem, x_m, y_m, footprint_diameter_m: float = FOOTPRINT_DIAMETER_M,
                    max_slope_deg: float = MAX_SLOPE_DEG,
                    max_roughness_m: float = MAX_ROUGHNESS_M) -> dict[str, np.ndarray]:
    """Footprint slope, roughness and safety at arbitrary touchdown points (vectorised).

    The plane is the general least-squares fit over the footprint pixels around each point
    (:func:`lunarmc.core.terrain.footprint_fit_point`); at a pixel centre it equals the
    gridded selector's fit. Returns arrays ``height_m`` (plane height at the point),
    ``slope_deg``, ``roughness_m``, ``n_pixels``, ``evaluable``, ``safe``; a point whose
    footprint leaves the grid or touches nodata is not evaluable and not safe.
    """
    _metric_dem(dem, "evaluate_points")
    dem.require_resolution(footprint_diameter_m)
    xs, ys = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float))
    shape = xs.shape
    xs = np.ascontiguousarray(xs.ravel())
    ys = np.ascontiguousarray(ys.ravel())
    out = np.empty((xs.size, 6))
    kt.footprint_fit_points(np.ascontiguousarray(dem.heights, dtype=np.float64),
                            *dem.grid_args(), xs, ys, 0.5 * float(footprint_diameter_m), out)
    slope = np.degrees(np.arctan(np.hypot(out[:, 1], out[:, 2])))
    evaluable = out[:, 5] > 0.5
    with np.errstate(invalid="ignore"):
        safe = evaluable & (slope <= max_slope_deg) & (out[:, 3] <= max_roughness_m)
    res = dict(height_m=out[:, 0], slope_deg=slope, roughness_m=out[:, 3],
               n_pixels=out[:, 4].astype(np.int64), evaluable=evaluable, safe=safe)
    return {k: v.reshape(shape) for k, v in res.items()}


def evaluate_point(dem: Dem, x_m: float, y_m: float,
                   footprint_diameter_m: float = FOOTPRINT_DIAMETER_M,
                   max_slope_deg: float = MAX_SLOPE_DEG,
                   max_roughness_m: float = MAX_ROUGHNESS_M) -> PointSafety:
    """Slope, roughness and safety of the footprint at one touchdown point (see
    :func:`evaluate_points`)."""
    r = evaluate_points(dem, float(x_m), float(y_m), footprint_diameter_m, max_slope_deg,
                        max_roughness_m)
    return PointSafety(float(x_m), float(y_m), float(r["height_m"]), float(r["slope_deg"]),
                       float(r["roughness_m"]), int(r["n_pixels"]), bool(r["evaluable"]),
                       bool(r["safe"]))


# ============================================================================== output
HAZARD_BANDS = ("slope_deg", "roughness_m", "clearance_m", "safe")


def write_hazard_geotiff(path, dem: Dem, hazard_arrays, nodata: float = NODATA_DEFAULT) -> str:
    """Write the hazard maps as a 4-band float32 GeoTIFF on the DEM's grid.

    Bands (descriptions set): 1 ``slope_deg``, 2 ``roughness_m`` (nodata where the footprint
    is not evaluable), 3 ``clearance_m`` (0 on unsafe pixels; capped at the image diagonal
    where there is no hazard at all), 4 ``safe`` (1 safe, 0 not). Same CRS and transform as
    ``dem``.

    Parameters
    ----------
    hazard_arrays : HazardMaps, SiteSelection or dict
        Must provide the four arrays above (dict keys as the band names).
    """
    path = os.fspath(path)
    if isinstance(hazard_arrays, SiteSelection):
        hazard_arrays = hazard_arrays.maps
    if isinstance(hazard_arrays, HazardMaps):
        arrs = {k: getattr(hazard_arrays, k) for k in HAZARD_BANDS}
    else:
        missing = [k for k in HAZARD_BANDS if k not in hazard_arrays]
        if missing:
            raise InputError(f"write_hazard_geotiff.hazard_arrays: missing {missing}")
        arrs = {k: hazard_arrays[k] for k in HAZARD_BANDS}
    for k, v in arrs.items():
        if np.shape(v) != dem.shape:
            raise InputError(f"write_hazard_geotiff.{k}: shape {np.shape(v)} != DEM {dem.shape}")
    check_lunar_crs(dem.crs, path)
    diag = math.hypot(*dem.shape) * dem.pixel_m
    bands = []
    for k in HAZARD_BANDS:
        a = np.asarray(arrs[k], dtype=np.float64)
        if k == "clearance_m":
            a = np.minimum(a, diag)
        a = np.where(np.isfinite(a), a, nodata)
        bands.append(a.astype(np.float32))
    rows, cols = dem.shape
    profile = dict(driver="GTiff", width=cols, height=rows, count=len(bands), dtype="float32",
                   crs=dem.crs, transform=dem.transform, nodata=nodata, compress="deflate")
    from lunarmc.io import atomic_path

    with atomic_path(path) as tmp, rasterio.open(tmp, "w", **profile) as dst:
        for i, (k, b) in enumerate(zip(HAZARD_BANDS, bands), start=1):
            dst.write(b, i)
            dst.set_band_description(i, k)
        dst.update_tags(source_dem=dem.name, kind="hazard_maps")
    return path

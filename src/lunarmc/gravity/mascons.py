"""Point mascons: a set of point masses below the lunar surface, and their fit.

The large positive gravity anomalies of the mare basins can be represented (i) by the
high-degree harmonics of a field, or (ii) explicitly as point masses at depth. This
module holds the explicit model (:class:`MasconSet`, evaluated by
:mod:`lunarmc.core.mascons`) and fits its GMs by linear least squares to the
residual acceleration between a high-degree "truth" field and a low-degree "base"
field (:func:`fit_mascons`). See ``../shared/spec/models.md`` "Lunar gravity field".

Positions are in the PA frame. Latitudes/longitudes here are taken as PA-frame
spherical coordinates; the difference between the PA and mean-Earth (ME) frames is
below 1 km on the surface (the DE421 PA->ME rotation is about 1.7 arcmin), far below
the ~20 km position uncertainty of a point-mascon model, and is ignored. Depths and altitudes
are relative to the 1737.4 km reference sphere
(:data:`lunarmc.constants.R_MOON_SPHERE_M`) unless ``r_sphere_m`` says otherwise.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from lunarmc.constants import R_MOON_SPHERE_M
from lunarmc.core import mascons as _k
from lunarmc.errors import InputError

#: Default mascon basins: ``(name, latitude_deg, east_longitude_deg)`` of the mare /
#: basin centres. Sources: IAU Gazetteer of Planetary Nomenclature centres of the maria
#: (as tabulated in "List of maria on the Moon"); Grimaldi from the Gazetteer entry of
#: the crater (5.38 S, 68.36 W). These are surface-feature centres; the gravity peaks
#: can be offset from them by a degree or so.
DEFAULT_BASINS = (
    ("Imbrium", 32.8, -15.6),
    ("Serenitatis", 28.0, 17.5),
    ("Crisium", 17.0, 59.1),
    ("Nectaris", -15.2, 35.5),
    ("Humorum", -24.4, -38.6),
    ("Orientale", -19.4, -92.8),
    ("Smythii", 1.3, 87.5),
    ("Grimaldi", -5.38, -68.36),
    ("Humboldtianum", 56.8, 81.5),
    ("Moscoviense", 27.3, 147.9),
)


def latlon_to_pa(lat_deg, lon_deg, radius_m):
    """PA-frame Cartesian position (m), shape ``(..., 3)``, from spherical coordinates."""
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    r = np.asarray(radius_m, dtype=float)
    cl = np.cos(lat)
    return np.stack([r * cl * np.cos(lon), r * cl * np.sin(lon), r * np.sin(lat)], axis=-1)


@dataclasses.dataclass(frozen=True, eq=False)
class MasconSet:
    """Point masses in the PA frame.

    Parameters
    ----------
    names : tuple of str
        One name per mascon.
    r_pa_m : numpy.ndarray
        Positions, ``(K, 3)``, PA frame, m (read-only copy).
    gm_m3ps2 : numpy.ndarray
        GMs, ``(K,)``, m^3/s^2 (may be negative for a fitted deficit).
    source : str
        Where the set came from (e.g. a fit description).
    """

    names: tuple
    r_pa_m: np.ndarray
    gm_m3ps2: np.ndarray
    source: str = ""

    def __post_init__(self):
        r = np.array(self.r_pa_m, dtype=np.float64).reshape(-1, 3)
        gm = np.array(self.gm_m3ps2, dtype=np.float64).reshape(-1)
        names = tuple(str(n) for n in self.names)
        if not (len(names) == r.shape[0] == gm.shape[0]):
            raise InputError(
                f"mascon set: names ({len(names)}), positions ({r.shape[0]}) and GMs "
                f"({gm.shape[0]}) must have the same length"
            )
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(gm))):
            raise InputError("mascon set: positions and GMs must be finite")
        r.flags.writeable = False
        gm.flags.writeable = False
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "r_pa_m", r)
        object.__setattr__(self, "gm_m3ps2", gm)

    @classmethod
    def from_latlon(cls, names, lat_deg, lon_deg, depth_m, gm_m3ps2, r_sphere_m=R_MOON_SPHERE_M,
                    source=""):
        """Mascons at PA latitude/longitude (deg) and depth (m) below the sphere ``r_sphere_m``."""
        lat = np.atleast_1d(np.asarray(lat_deg, dtype=float))
        lon = np.atleast_1d(np.asarray(lon_deg, dtype=float))
        depth = np.broadcast_to(np.asarray(depth_m, dtype=float), lat.shape)
        if np.any(np.abs(lat) > 90.0):
            raise InputError("mascon set: latitudes must be within [-90, 90] deg")
        if np.any(depth >= r_sphere_m) or np.any(depth < 0.0):
            raise InputError("mascon set: depth must be in [0, r_sphere_m) m")
        gm = np.broadcast_to(np.asarray(gm_m3ps2, dtype=float), lat.shape)
        return cls(tuple(names), latlon_to_pa(lat, lon, r_sphere_m - depth), gm, source)

    def __len__(self):
        return len(self.names)

    def as_array(self):
        """``(K, 4)`` contiguous float64 ``[x, y, z, gm]`` for :mod:`lunarmc.core.mascons`."""
        return np.ascontiguousarray(np.column_stack([self.r_pa_m, self.gm_m3ps2]))

    def latlon_depth(self, r_sphere_m=R_MOON_SPHERE_M):
        """``(lat_deg, lon_deg, depth_m)`` arrays of the mascons (PA spherical coordinates)."""
        r = np.linalg.norm(self.r_pa_m, axis=1)
        lat = np.degrees(np.arcsin(self.r_pa_m[:, 2] / r))
        lon = np.degrees(np.arctan2(self.r_pa_m[:, 1], self.r_pa_m[:, 0]))
        return lat, lon, r_sphere_m - r

    def accel(self, r_pa_m):
        """Acceleration (m/s^2, PA) at PA positions ``r_pa_m`` (m), shape ``(..., 3)``."""
        r = np.asarray(r_pa_m, dtype=np.float64)
        flat = np.ascontiguousarray(r.reshape(-1, 3))
        A = np.empty((3 * flat.shape[0], len(self)))
        _k.mascon_unit_accel_matrix(flat, np.ascontiguousarray(self.r_pa_m), A)
        return (A @ self.gm_m3ps2).reshape(r.shape)

    def dispersed(self, rng, gm_frac_sigma=0.2, pos_sigma_m=20e3):
        """A Monte Carlo draw: GM scaled by ``1 + gm_frac_sigma N(0,1)``, each position
        shifted by ``pos_sigma_m N(0,1)`` per PA axis (isotropic), independently per mascon.

        Parameters
        ----------
        rng : numpy.random.Generator
            Random source (derived from the run's seed by the caller).
        gm_frac_sigma : float
            Relative one-sigma of each GM (models.md default 20 %).
        pos_sigma_m : float
            One-sigma per axis of each position, m (default 20 km).
        """
        k = len(self)
        gm = self.gm_m3ps2 * (1.0 + gm_frac_sigma * rng.standard_normal(k))
        r = self.r_pa_m + pos_sigma_m * rng.standard_normal((k, 3))
        return MasconSet(self.names, r, gm, self.source + " (dispersed)")

    def describe(self):
        """JSON-serialisable summary for the outputs' ``models`` field."""
        lat, lon, depth = self.latlon_depth()
        return {
            "source": self.source,
            "count": len(self),
            "mascons": [
                {"name": n, "lat_deg": float(a), "lon_deg": float(o), "depth_m": float(d),
                 "gm_m3ps2": float(g)}
                for n, a, o, d, g in zip(self.names, lat, lon, depth, self.gm_m3ps2)
            ],
        }


@dataclasses.dataclass(frozen=True, eq=False)
class MasconFit:
    """Result of :func:`fit_mascons`.

    Attributes
    ----------
    mascons : MasconSet
        Fitted set (best depth).
    rms_before_mps2, rms_after_mps2 : float
        RMS over the sample points of the residual acceleration vector norm, before and
        after subtracting the fitted mascons, m/s^2.
    reduction : float
        ``1 - rms_after / rms_before``.
    depth_m : float
        Depth of the solution (common to all mascons), m.
    depth_scan : tuple of (float, float)
        ``(depth_m, rms_after_mps2)`` for every depth tried.
    n_points : int
        Number of sample points.
    altitude_m : float
        Altitude of the sample points above ``r_sphere_m``, m.
    condition_number : float
        2-norm condition number of the design matrix at the best depth.
    points_pa_m : numpy.ndarray
        Sample points ``(P, 3)``, PA, m.
    residual_mps2 : numpy.ndarray
        Truth minus base acceleration at the points ``(P, 3)``, m/s^2.
    """

    mascons: MasconSet
    rms_before_mps2: float
    rms_after_mps2: float
    reduction: float
    depth_m: float
    depth_scan: tuple
    n_points: int
    altitude_m: float
    condition_number: float
    points_pa_m: np.ndarray
    residual_mps2: np.ndarray

    def describe(self):
        """Summary dict (no arrays)."""
        return {
            "rms_before_mps2": self.rms_before_mps2,
            "rms_after_mps2": self.rms_after_mps2,
            "reduction": self.reduction,
            "depth_m": self.depth_m,
            "depth_scan": [list(d) for d in self.depth_scan],
            "n_points": self.n_points,
            "altitude_m": self.altitude_m,
            "condition_number": self.condition_number,
            "mascons": self.mascons.describe(),
        }


def sample_grid(altitude_m, region=None, grid_step_deg=2.0, r_sphere_m=R_MOON_SPHERE_M):
    """Sample points at ``altitude_m`` above the sphere over a region or the globe.

    Parameters
    ----------
    altitude_m : float
        Height above ``r_sphere_m``, m.
    region : (lat_min, lat_max, lon_min, lon_max) in deg, or None
        Regular lat/lon grid with ``grid_step_deg`` spacing, cell-centred; longitudes
        east, ``lon_max < lon_min`` wraps through 180 deg. ``None``: the whole sphere
        with latitude rings ``grid_step_deg`` apart and ``grid_step_deg / cos(lat)``
        longitude spacing (nearly equal area).
    grid_step_deg : float
        Grid spacing, deg.

    Returns
    -------
    numpy.ndarray
        ``(P, 3)`` PA positions, m.
    """
    step = float(grid_step_deg)
    if not step > 0.0:
        raise InputError(f"grid_step_deg must be > 0, got {grid_step_deg}")
    lats, lons = [], []
    if region is None:
        for lat in np.arange(-90.0 + step / 2, 90.0, step):
            nlon = max(1, int(round(360.0 / step * math.cos(math.radians(lat)))))
            lon = (np.arange(nlon) + 0.5) * 360.0 / nlon - 180.0
            lats.append(np.full(nlon, lat))
            lons.append(lon)
    else:
        if len(region) != 4:
            raise InputError("region must be (lat_min, lat_max, lon_min, lon_max) in deg")
        la0, la1, lo0, lo1 = (float(v) for v in region)
        if not -90.0 <= la0 < la1 <= 90.0:
            raise InputError(f"region latitudes must satisfy -90 <= lat_min < lat_max <= 90, got {region}")
        if lo1 <= lo0:
            lo1 += 360.0
        lat_c = np.arange(la0 + step / 2, la1, step)
        lon_c = np.arange(lo0 + step / 2, lo1, step)
        g_lat, g_lon = np.meshgrid(lat_c, lon_c, indexing="ij")
        lats.append(g_lat.ravel())
        lons.append(g_lon.ravel())
    lat = np.concatenate(lats)
    lon = np.concatenate(lons)
    return latlon_to_pa(lat, lon, np.full(lat.shape, r_sphere_m + float(altitude_m)))


def _rms(v):
    return float(np.sqrt(np.mean(np.sum(v * v, axis=1))))


def fit_mascons(field_truth, field_base, centers_latlon_deg=None, depth_m=100e3, *,
                names=None, altitude_m=30e3, region=None, grid_step_deg=2.0,
                r_sphere_m=R_MOON_SPHERE_M, nonnegative=False, residual_mps2=None,
                points_pa_m=None):
    """Fit the GMs of point masses to the residual of a high-degree field.

    The residual ``a_truth - a_base`` is sampled at points ``altitude_m`` above the
    sphere (:func:`sample_grid` over ``region`` or the globe); the GMs of point masses
    at the given centres and ``depth_m`` minimise ``sum |residual - a_mascons|^2``
    (linear least squares, or non-negative least squares). If ``depth_m`` is a
    sequence, each value is tried (common to all mascons) and the one with the smallest
    post-fit RMS is kept.

    Parameters
    ----------
    field_truth, field_base : GravityField
        Truth (high degree) and base (low degree) fields; the residual includes any GM
        difference between them, so use the same file at two degrees.
    centers_latlon_deg : sequence of (lat_deg, lon_deg), or None
        Mascon centres (PA). ``None``: :data:`DEFAULT_BASINS`.
    depth_m : float or sequence of float
        Depth(s) below ``r_sphere_m``, m.
    names : sequence of str or None
        Mascon names (default: the basin names, or ``"mascon<i>"``).
    altitude_m, region, grid_step_deg, r_sphere_m
        Sampling, see :func:`sample_grid`.
    nonnegative : bool
        Constrain GMs to be >= 0 (``scipy.optimize.nnls``).
    residual_mps2, points_pa_m : numpy.ndarray or None
        Give both to fit a precomputed residual ``(P, 3)`` at points ``(P, 3)`` instead of
        evaluating the fields (``field_truth``/``field_base`` are then ignored).

    Returns
    -------
    MasconFit
    """
    if centers_latlon_deg is None:
        centers = np.array([(b[1], b[2]) for b in DEFAULT_BASINS], dtype=float)
        default_names = tuple(b[0] for b in DEFAULT_BASINS)
    else:
        centers = np.asarray(centers_latlon_deg, dtype=float).reshape(-1, 2)
        default_names = tuple(f"mascon{i}" for i in range(len(centers)))
    names = default_names if names is None else tuple(names)
    if len(names) != len(centers):
        raise InputError(f"fit_mascons: {len(names)} names for {len(centers)} centres")
    depths = (
        [float(d) for d in depth_m] if isinstance(depth_m, (Sequence, np.ndarray)) else [float(depth_m)]
    )
    if not depths:
        raise InputError("fit_mascons: depth_m is empty")

    if (residual_mps2 is None) != (points_pa_m is None):
        raise InputError("fit_mascons: give both residual_mps2 and points_pa_m, or neither")
    if residual_mps2 is None:
        pts = sample_grid(altitude_m, region, grid_step_deg, r_sphere_m)
        res = field_truth.accel(pts) - field_base.accel(pts)
    else:
        pts = np.ascontiguousarray(np.asarray(points_pa_m, dtype=float).reshape(-1, 3))
        res = np.asarray(residual_mps2, dtype=float).reshape(-1, 3)
        if res.shape != pts.shape:
            raise InputError("fit_mascons: residual_mps2 and points_pa_m must have the same shape")
    if pts.shape[0] < len(centers):
        raise InputError(
            f"fit_mascons: {pts.shape[0]} sample points for {len(centers)} mascons; refine the grid"
        )
    b = res.reshape(-1)
    rms_before = _rms(res)

    best = None
    scan = []
    for depth in depths:
        ms = MasconSet.from_latlon(names, centers[:, 0], centers[:, 1], depth, 0.0, r_sphere_m)
        A = np.empty((b.size, len(ms)))
        _k.mascon_unit_accel_matrix(pts, np.ascontiguousarray(ms.r_pa_m), A)
        # Column scaling: unit-GM accelerations are ~1e-13 m/s^2 per m^3/s^2.
        scale = np.linalg.norm(A, axis=0)
        scale[scale == 0.0] = 1.0
        As = A / scale
        if nonnegative:
            from scipy.optimize import nnls

            xs, _ = nnls(As, b)
        else:
            xs = np.linalg.lstsq(As, b, rcond=None)[0]
        gm = xs / scale
        after = _rms((b - A @ gm).reshape(-1, 3))
        scan.append((depth, after))
        if best is None or after < best[0]:
            sv = np.linalg.svd(As, compute_uv=False)
            cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
            best = (after, depth, gm, ms.r_pa_m, cond)
    after, depth, gm, r_pa, cond = best
    src = (
        f"fit to residual (truth '{getattr(field_truth, 'name', '?')}' deg "
        f"{getattr(field_truth, 'nmax', '?')} minus base '{getattr(field_base, 'name', '?')}' "
        f"deg {getattr(field_base, 'nmax', '?')}) at {altitude_m / 1e3:g} km altitude"
    )
    return MasconFit(
        mascons=MasconSet(names, r_pa, gm, src),
        rms_before_mps2=rms_before,
        rms_after_mps2=after,
        reduction=1.0 - after / rms_before if rms_before > 0 else 0.0,
        depth_m=depth,
        depth_scan=tuple(scan),
        n_points=int(pts.shape[0]),
        altitude_m=float(altitude_m),
        condition_number=cond,
        points_pa_m=pts,
        residual_mps2=res,
    )


# =============================================================================
# Basin mascons as an uncertainty of a real field
# =============================================================================
#
# What the fitted point masses represent. A basin's mascon is a localised mass excess whose
# gravity is the bulk of the field's short-wavelength signal over the basin. The
# long-wavelength part of the field (degrees <= L, the "base degree") is determined by
# decades of tracking far better than 20 %: LP165P and GRAIL GL0660B agree to < 2 % of the
# Kaula signal up to degree 8 (gravity.uncertainty). So the basin signal is defined as the
# field above degree L, sampled on a cap around the basin, and the model of one basin is a
# point mass *high-passed the same way*: its Newtonian field minus the degree <= L part of
# its exterior spherical-harmonic expansion. The depth sets the width of the anomaly (a point
# at depth d gives a bump of half-width ~ d + h at height h) and is chosen by the fit, with
# the position, per basin; the GMs are the linear part (non-negative least squares) of a
# variable-projection fit (scipy.optimize.least_squares over depth, latitude, longitude).
# A Monte Carlo run disperses each point mass (GM x (1 + e), position + d) and adds the
# dispersed-minus-nominal difference high-passed the same way (the degree <= L part goes into
# the anomaly coefficients with the opposite sign): the Moon's GM, centre of mass and
# long-wavelength field stay as the tracking determined them, and what varies from run to run
# is the basins' short-wavelength signal, by the 20 % / 20 km the spec asks for. The GM of a
# fitted point mass is therefore that of the point whose above-degree-L field matches the
# basin's; deep points carry much low-degree signal that the high pass removes, so deep basins
# (Imbrium) get GMs larger than their mass excess.

#: Version of the basin fit (part of its cache key: bump when the fit changes).
BASIN_FIT_VERSION = 1

#: Default settings of :func:`fit_basin_mascons` (the ``gravity.mascons`` block of the config).
BASIN_FIT_DEFAULTS = {
    "base_degree": 8,
    "fit_altitude_km": 30.0,
    "cap_radius_deg": 10.0,
    "grid_step_deg": 1.0,
    "depth_km": [10.0, 600.0],
    "max_offset_deg": 8.0,
    "check_altitude_km": 60.0,
}


def normalized_legendre(nmax, x):
    """Fully normalised associated Legendre functions ``Pbar_nm(x)``, ``(nmax+1, nmax+1)``.

    Geodesy normalisation (``int Pbar_nm^2 (cos^2 or sin^2)(m lon) dOmega = 4 pi``, no
    Condon-Shortley phase), as the coefficients of :class:`lunarmc.gravity.io.GravityField`;
    standard column recursion in ``n`` at fixed ``m`` (Holmes & Featherstone 2002, eq. 11-12).

    Parameters
    ----------
    nmax : int
        Largest degree (>= 0).
    x : float
        ``sin(latitude)``, in [-1, 1].
    """
    nmax = int(nmax)
    x = float(x)
    c = math.sqrt(max(0.0, 1.0 - x * x))
    P = np.zeros((nmax + 1, nmax + 1))
    P[0, 0] = 1.0
    for m in range(1, nmax + 1):
        f = math.sqrt(3.0) if m == 1 else math.sqrt((2.0 * m + 1.0) / (2.0 * m))
        P[m, m] = f * c * P[m - 1, m - 1]
    for m in range(nmax):
        P[m + 1, m] = math.sqrt(2.0 * m + 3.0) * x * P[m, m]
        for n in range(m + 2, nmax + 1):
            a = math.sqrt((2.0 * n + 1.0) * (2.0 * n - 1.0) / ((n - m) * (n + m)))
            b = math.sqrt((2.0 * n + 1.0) * (n - m - 1.0) * (n + m - 1.0) / ((2.0 * n - 3.0) * (n + m) * (n - m)))
            P[n, m] = a * x * P[n - 1, m] - b * P[n - 2, m]
    return P


def point_mass_coefficients(r_pa_m, gm_m3ps2, gm_ref_m3ps2, r_ref_m, nmax):
    """Exterior spherical-harmonic coefficients of point masses, to degree ``nmax``.

    From the addition theorem, a point mass ``gm`` at ``r_k`` (``|r| > |r_k|``) has
    ``Cbar_nm + i Sbar_nm = gm / gm_ref (|r_k| / R)^n Pbar_nm(sin lat_k) e^(i m lon_k) / (2n + 1)``
    for a field of GM ``gm_ref`` and reference radius ``R`` (geodesy normalisation).

    Parameters
    ----------
    r_pa_m : array_like (K, 3) or (3,)
        Positions, PA frame, m.
    gm_m3ps2 : array_like (K,) or float
        GMs, m^3/s^2 (signed: a negative GM removes a mass).
    gm_ref_m3ps2, r_ref_m : float
        GM (m^3/s^2) and reference radius (m) the coefficients refer to.
    nmax : int

    Returns
    -------
    (C, S) : numpy.ndarray, ``(nmax+1, nmax+1)``
        Summed over the masses; ``S[:, 0] = 0``, zero above the diagonal.
    """
    r = np.atleast_2d(np.asarray(r_pa_m, dtype=np.float64)).reshape(-1, 3)
    gm = np.broadcast_to(np.asarray(gm_m3ps2, dtype=np.float64), (r.shape[0],))
    n = np.arange(nmax + 1, dtype=np.float64)[:, None]
    m = np.arange(nmax + 1, dtype=np.float64)[None, :]
    C = np.zeros((nmax + 1, nmax + 1))
    S = np.zeros((nmax + 1, nmax + 1))
    for k in range(r.shape[0]):
        rk = float(np.linalg.norm(r[k]))
        lon = math.atan2(r[k, 1], r[k, 0])
        P = normalized_legendre(nmax, r[k, 2] / rk)
        f = gm[k] / float(gm_ref_m3ps2) * (rk / float(r_ref_m)) ** n / (2.0 * n + 1.0) * P
        C += f * np.cos(m * lon)
        S += f * np.sin(m * lon)
    return np.tril(C), np.tril(S)


def _sh_accel_points(points, gm, r_ref, C, S, nmax):
    from lunarmc.core import harmonics as _h
    from lunarmc.gravity.io import harmonic_table

    out = np.empty_like(points)
    work = np.empty(_h.sh_workspace_size(nmax))
    _h.sh_accel_many(points, float(gm), float(r_ref), np.ascontiguousarray(C[: nmax + 1, : nmax + 1]),
                     np.ascontiguousarray(S[: nmax + 1, : nmax + 1]), int(nmax), int(nmax),
                     harmonic_table(int(nmax)), work, out)
    return out


def high_pass_unit_matrix(points_pa_m, positions_pa_m, base_degree, r_ref_m):
    """Design matrix of unit-GM point masses high-passed above ``base_degree``.

    ``out[3 i + c, k]``: component ``c`` (PA) at ``points[i]`` of a unit-GM point mass at
    ``positions[k]`` minus the degree ``<= base_degree`` part of its exterior expansion
    (:func:`point_mass_coefficients`): acceleration per unit GM, m^-2 (m/s^2 per m^3/s^2).
    ``base_degree < 0``: no high pass.
    """
    pts = np.ascontiguousarray(np.asarray(points_pa_m, dtype=np.float64).reshape(-1, 3))
    pos = np.ascontiguousarray(np.asarray(positions_pa_m, dtype=np.float64).reshape(-1, 3))
    A = np.empty((3 * pts.shape[0], pos.shape[0]))
    _k.mascon_unit_accel_matrix(pts, pos, A)
    L = int(base_degree)
    if L >= 0:
        for k in range(pos.shape[0]):
            C, S = point_mass_coefficients(pos[k], 1.0, 1.0, r_ref_m, L)
            A[:, k] -= _sh_accel_points(pts, 1.0, r_ref_m, C, S, L).reshape(-1)
    return A


def _angular_distance_deg(lat1, lon1, lat2, lon2):
    la1, lo1, la2, lo2 = (np.radians(np.asarray(v, dtype=float)) for v in (lat1, lon1, lat2, lon2))
    c = np.sin(la1) * np.sin(la2) + np.cos(la1) * np.cos(la2) * np.cos(lo1 - lo2)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def basin_cap_points(centres_latlon_deg, altitude_m, cap_radius_deg, grid_step_deg=1.0, offset_deg=0.0,
                     r_sphere_m=R_MOON_SPHERE_M):
    """Sample points on caps around basin centres.

    The nearly-equal-area global grid of :func:`sample_grid` (``grid_step_deg``), shifted by
    ``offset_deg`` in latitude and longitude (a held-out grid), kept where it lies within
    ``cap_radius_deg`` of a centre.

    Returns
    -------
    points : numpy.ndarray (P, 3)
        PA positions at ``altitude_m`` above ``r_sphere_m``, m.
    owner : numpy.ndarray (P,)
        Index of the nearest centre.
    """
    centres = np.asarray(centres_latlon_deg, dtype=float).reshape(-1, 2)
    pts = sample_grid(altitude_m, None, grid_step_deg, r_sphere_m)
    r = np.linalg.norm(pts, axis=1)
    lat = np.degrees(np.arcsin(pts[:, 2] / r))
    lon = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    if offset_deg:
        lat = np.clip(lat + offset_deg, -90.0, 90.0)
        lon = lon + offset_deg
    d = np.stack([_angular_distance_deg(lat, lon, c[0], c[1]) for c in centres], axis=1)
    keep = d.min(axis=1) < float(cap_radius_deg)
    return (np.ascontiguousarray(latlon_to_pa(lat[keep], lon[keep], r[keep])),
            np.asarray(d[keep].argmin(axis=1), dtype=np.int64))


def basin_signal(field, points_pa_m, base_degree):
    """The field above ``base_degree`` at PA points (m): ``a_field - a_field<=L``, m/s^2 (P, 3)."""
    pts = np.ascontiguousarray(np.asarray(points_pa_m, dtype=np.float64).reshape(-1, 3))
    L = int(base_degree)
    return field.accel(pts) - _sh_accel_points(pts, field.gm_m3ps2, field.r_ref_m, field.C, field.S, L)


@dataclasses.dataclass(frozen=True, eq=False)
class BasinFit:
    """Result of :func:`fit_basin_mascons`.

    Attributes
    ----------
    mascons : MasconSet
        The fitted point masses (PA), one per basin.
    base_degree : int
        Degree ``L`` of the high pass.
    gm_ref_m3ps2, r_ref_m : float
        GM and reference radius of the field fitted (the anomaly coefficients refer to them).
    basins : tuple of dict
        Per basin: ``name``, ``centre_lat_deg``, ``centre_lon_deg`` (the nominal centre),
        ``lat_deg``, ``lon_deg``, ``depth_m``, ``gm_m3ps2``, ``mass_kg`` (GM / G),
        ``points`` (cap points owned), ``rms_signal_mps2``, ``rms_residual_mps2`` (fit
        altitude) and ``rms_check_signal_mps2``, ``rms_check_residual_mps2`` (held-out grid).
    summary : dict
        Overall RMS before/after at the fit and held-out grids, settings, optimiser status.
    """

    mascons: MasconSet
    base_degree: int
    gm_ref_m3ps2: float
    r_ref_m: float
    basins: tuple
    summary: dict

    def describe(self):
        """JSON-serialisable summary (with the exact PA positions, for a cache)."""
        return {"base_degree": int(self.base_degree), "gm_ref_m3ps2": float(self.gm_ref_m3ps2),
                "r_ref_m": float(self.r_ref_m), "basins": [dict(b) for b in self.basins],
                "r_pa_m": [[float(v) for v in row] for row in self.mascons.r_pa_m],
                "summary": dict(self.summary), "source": self.mascons.source}

    @classmethod
    def from_description(cls, d):
        """Inverse of :meth:`describe` (bit-exact: JSON keeps every float)."""
        names = tuple(b["name"] for b in d["basins"])
        ms = MasconSet(names, np.array(d["r_pa_m"], dtype=np.float64),
                       np.array([b["gm_m3ps2"] for b in d["basins"]], dtype=np.float64), d.get("source", ""))
        return cls(ms, int(d["base_degree"]), float(d["gm_ref_m3ps2"]), float(d["r_ref_m"]),
                   tuple(dict(b) for b in d["basins"]), dict(d["summary"]))


_G_SI = 6.67430e-11  # CODATA 2018, m^3 kg^-1 s^-2 (masses in the description only)


def fit_basin_mascons(field, basins, base_degree=8, fit_altitude_m=30e3, cap_radius_deg=10.0,
                      grid_step_deg=1.0, depth_bounds_m=(10e3, 600e3), max_offset_deg=8.0,
                      check_altitude_m=60e3, r_sphere_m=R_MOON_SPHERE_M):
    """Fit one point mass per basin to the basin signal of a field (see the section comment).

    The data are :func:`basin_signal` (field minus its degree ``<= base_degree`` part) on
    :func:`basin_cap_points` at ``fit_altitude_m``; the model is one high-passed point mass
    per basin (:func:`high_pass_unit_matrix`), all basins at once. Depth, latitude and
    longitude of each point are fitted by :func:`scipy.optimize.least_squares` (bounded:
    ``depth_bounds_m``, +/- ``max_offset_deg`` about the basin centre), the GMs by
    non-negative least squares at every step (variable projection). A held-out check
    evaluates the same mascons against the basin signal on a grid shifted by half a step at
    ``check_altitude_m``, data the fit did not see.

    Parameters
    ----------
    field : GravityField
        The (truth) field, degree > ``base_degree``.
    basins : sequence of (name, lat_deg, lon_deg)
        Basin centres (PA; e.g. :data:`DEFAULT_BASINS`), the starting positions.
    base_degree : int
    fit_altitude_m, check_altitude_m : float
        Heights of the fit and check grids above ``r_sphere_m``, m.
    cap_radius_deg, grid_step_deg : float
    depth_bounds_m : (float, float)
    max_offset_deg : float

    Returns
    -------
    BasinFit

    Raises
    ------
    InputError
        Field degree not above ``base_degree``; no basins; bad settings.
    """
    from scipy.optimize import least_squares, nnls

    L = int(base_degree)
    if int(field.nmax) <= L:
        raise InputError(f"fit_basin_mascons: the field ({getattr(field, 'name', '?')}, degree {field.nmax}) has "
                         f"no signal above the base degree {L}")
    basins = [(str(b[0]), float(b[1]), float(b[2])) for b in basins]
    if not basins:
        raise InputError("fit_basin_mascons: no basins")
    d_lo, d_hi = (float(v) for v in depth_bounds_m)
    if not 0.0 < d_lo < d_hi < r_sphere_m:
        raise InputError(f"fit_basin_mascons: depth bounds must satisfy 0 < min < max < {r_sphere_m} m, got "
                         f"{depth_bounds_m}")
    if not (cap_radius_deg > 0 and grid_step_deg > 0 and max_offset_deg > 0):
        raise InputError("fit_basin_mascons: cap_radius_deg, grid_step_deg and max_offset_deg must be > 0")
    names = tuple(b[0] for b in basins)
    centres = np.array([(b[1], b[2]) for b in basins])
    K = len(basins)
    pts, owner = basin_cap_points(centres, fit_altitude_m, cap_radius_deg, grid_step_deg, 0.0, r_sphere_m)
    if pts.shape[0] < 4 * K:
        raise InputError(f"fit_basin_mascons: {pts.shape[0]} cap points for {K} basins; refine the grid")
    b = basin_signal(field, pts, L).reshape(-1)
    R = float(field.r_ref_m)

    def positions(theta):
        t = np.asarray(theta).reshape(K, 3)  # depth km, lat deg, lon deg
        return latlon_to_pa(t[:, 1], t[:, 2], r_sphere_m - t[:, 0] * 1e3)

    def solve(theta):
        A = high_pass_unit_matrix(pts, positions(theta), L, R)
        s = np.linalg.norm(A, axis=0)
        s[s == 0.0] = 1.0
        g, _ = nnls(A / s, b)
        return g / s, A

    def residual(theta):
        g, A = solve(theta)
        return (b - A @ g) * 1e3  # mm/s^2: O(0.1-1) numbers for the optimiser

    x0 = np.column_stack([np.full(K, np.clip(100.0, d_lo / 1e3, d_hi / 1e3)), centres]).ravel()
    lb = np.column_stack([np.full(K, d_lo / 1e3), centres - max_offset_deg]).ravel()
    ub = np.column_stack([np.full(K, d_hi / 1e3), centres + max_offset_deg]).ravel()
    lb[1::3] = np.maximum(lb[1::3], -89.0)
    ub[1::3] = np.minimum(ub[1::3], 89.0)
    sol = least_squares(residual, x0, bounds=(lb, ub), x_scale=np.tile([50.0, 1.0, 1.0], K), diff_step=1e-4)
    gm, A = solve(sol.x)
    theta = sol.x.reshape(K, 3)
    r_pa = positions(sol.x)
    res = (b - A @ gm).reshape(-1, 3)
    sig = b.reshape(-1, 3)
    # held-out check: half-step shifted grid, another altitude
    pc, oc = basin_cap_points(centres, check_altitude_m, cap_radius_deg, grid_step_deg, 0.5 * grid_step_deg,
                              r_sphere_m)
    bc = basin_signal(field, pc, L)
    rc = bc - (high_pass_unit_matrix(pc, r_pa, L, R) @ gm).reshape(-1, 3)

    def rms(v):
        return float(np.sqrt(np.mean(np.sum(v * v, axis=1)))) if v.size else math.nan

    rows = []
    for k in range(K):
        sk, ck = owner == k, oc == k
        rows.append({"name": names[k], "centre_lat_deg": float(centres[k, 0]), "centre_lon_deg": float(centres[k, 1]),
                     "lat_deg": float(theta[k, 1]), "lon_deg": float(theta[k, 2]), "depth_m": float(theta[k, 0] * 1e3),
                     "gm_m3ps2": float(gm[k]), "mass_kg": float(gm[k] / _G_SI), "points": int(sk.sum()),
                     "rms_signal_mps2": rms(sig[sk]), "rms_residual_mps2": rms(res[sk]),
                     "rms_check_signal_mps2": rms(bc[ck]), "rms_check_residual_mps2": rms(rc[ck]),
                     "at_bound": bool(np.any(np.isclose(sol.x[3 * k:3 * k + 3], lb[3 * k:3 * k + 3]))
                                      or np.any(np.isclose(sol.x[3 * k:3 * k + 3], ub[3 * k:3 * k + 3])))})
    summary = {"fit_altitude_m": float(fit_altitude_m), "check_altitude_m": float(check_altitude_m),
               "cap_radius_deg": float(cap_radius_deg), "grid_step_deg": float(grid_step_deg),
               "depth_bounds_m": [d_lo, d_hi], "max_offset_deg": float(max_offset_deg),
               "n_points": int(pts.shape[0]), "n_check_points": int(pc.shape[0]),
               "rms_signal_mps2": rms(sig), "rms_residual_mps2": rms(res),
               "reduction": 1.0 - rms(res) / rms(sig),
               "rms_check_signal_mps2": rms(bc), "rms_check_residual_mps2": rms(rc),
               "check_reduction": 1.0 - rms(rc) / rms(bc),
               "optimizer": {"status": int(sol.status), "nfev": int(sol.nfev), "message": str(sol.message)}}
    src = (f"basin mascons fitted to '{getattr(field, 'name', '?')}' (degree {field.nmax}) above degree {L} at "
           f"{fit_altitude_m / 1e3:g} km on {cap_radius_deg:g} deg caps")
    return BasinFit(MasconSet(names, r_pa, gm, src), L, float(field.gm_m3ps2), R, tuple(rows), summary)


@dataclasses.dataclass(frozen=True, eq=False)
class MasconDispersion:
    """The basin mascons of a truth field as a zero-mean per-run anomaly.

    Attributes
    ----------
    fit : BasinFit
        The nominal point masses (one per basin, names as the error-source dims).
    enu : numpy.ndarray (K, 3, 3)
        Rows east, north, up (PA) at each nominal point: the axes of the position draws.
    min_depth_m : float
        A dispersed point is kept at least this far below the reference sphere.
    r_sphere_m : float
    """

    fit: BasinFit
    enu: np.ndarray
    min_depth_m: float
    r_sphere_m: float = R_MOON_SPHERE_M

    @classmethod
    def from_fit(cls, fit, min_depth_m=None, r_sphere_m=R_MOON_SPHERE_M):
        r = np.array(fit.mascons.r_pa_m, dtype=np.float64)
        u = r / np.linalg.norm(r, axis=1, keepdims=True)
        east = np.cross(np.array([0.0, 0.0, 1.0]), u)
        east /= np.linalg.norm(east, axis=1, keepdims=True)
        north = np.cross(u, east)
        md = float(fit.summary.get("depth_bounds_m", [1e3])[0]) if min_depth_m is None else float(min_depth_m)
        return cls(fit, np.stack([east, north, u], axis=1), md, float(r_sphere_m))

    @property
    def names(self):
        return self.fit.mascons.names

    def dispersed_positions(self, offset_enu_m):
        """Nominal positions plus ENU offsets ``(K, 3)`` m, kept ``min_depth_m`` below the sphere."""
        off = np.asarray(offset_enu_m, dtype=np.float64).reshape(-1, 3)
        r = self.fit.mascons.r_pa_m + np.einsum("ki,kij->kj", off, self.enu)
        rn = np.linalg.norm(r, axis=1)
        top = self.r_sphere_m - self.min_depth_m
        over = rn > top
        if np.any(over):
            r[over] *= (top / rn[over])[:, None]
        return r

    def anomaly(self, mass_scale, offset_enu_m):
        """The run's anomaly: point-mass rows and the high-pass coefficients.

        Parameters
        ----------
        mass_scale : array_like (K,)
            ``e_k``: dispersed GM = GM_k (1 + e_k).
        offset_enu_m : array_like (K, 3)
            East/north/up offsets of the points, m.

        Returns
        -------
        rows : numpy.ndarray (2J, 4)
            ``[x, y, z, gm]`` PA: the dispersed points then the nominal ones with negated GMs,
            for the J basins with a non-zero draw (empty when every draw is zero).
        dC, dS : numpy.ndarray (L+1, L+1) or None
            Minus the degree ``<= L`` expansion of those rows (GM and R of the field): the
            anomaly has no long-wavelength part (GM, centre of mass and degrees <= L
            unchanged). None when every draw is zero.
        """
        ms = self.fit.mascons
        k = len(ms)
        e = np.asarray(mass_scale, dtype=np.float64).reshape(k)
        off = np.asarray(offset_enu_m, dtype=np.float64).reshape(k, 3)
        j = np.nonzero((e != 0.0) | np.any(off != 0.0, axis=1))[0]
        if j.size == 0:
            return np.zeros((0, 4)), None, None
        r1 = self.dispersed_positions(off)[j]
        g1 = ms.gm_m3ps2[j] * (1.0 + e[j])
        rows = np.empty((2 * j.size, 4))
        rows[: j.size, :3] = r1
        rows[: j.size, 3] = g1
        rows[j.size:, :3] = ms.r_pa_m[j]
        rows[j.size:, 3] = -ms.gm_m3ps2[j]
        L = self.fit.base_degree
        C, S = point_mass_coefficients(rows[:, :3], rows[:, 3], self.fit.gm_ref_m3ps2, self.fit.r_ref_m, L)
        return np.ascontiguousarray(rows), -C, -S

    def describe(self):
        d = self.fit.describe()
        d.pop("r_pa_m", None)
        d["use"] = ("per run: (dispersed - nominal) point masses minus their degree <= "
                    f"{self.fit.base_degree} expansion; nominal truth = the field alone")
        d["min_depth_m"] = self.min_depth_m
        return d


def basin_table(names):
    """``[(name, lat_deg, lon_deg)]`` of basins named (case-insensitive) in :data:`DEFAULT_BASINS`.

    Raises
    ------
    KeyError
        Naming the unknown basins and the known ones.
    """
    table = {b[0].lower(): b for b in DEFAULT_BASINS}
    unknown = [n for n in names if str(n).lower() not in table]
    if unknown:
        raise KeyError(f"unknown mascon basin(s) {', '.join(map(str, unknown))} (known: {', '.join(sorted(table))})")
    return [(str(n), table[str(n).lower()][1], table[str(n).lower()][2]) for n in names]


def fit_settings(cfg):
    """The ``gravity.mascons`` settings of a config with the defaults filled in."""
    s = dict(BASIN_FIT_DEFAULTS)
    s.update(((cfg.get("gravity") or {}).get("mascons") or {}))
    return s


def _fit_key(field, basins, settings, r_sphere_m):
    import hashlib
    import json

    h = hashlib.sha256()
    h.update(json.dumps({"version": BASIN_FIT_VERSION, "basins": [list(b) for b in basins],
                         "settings": {k: settings[k] for k in sorted(BASIN_FIT_DEFAULTS)},
                         "gm": float(field.gm_m3ps2), "r": float(field.r_ref_m), "nmax": int(field.nmax),
                         "mmax": int(field.mmax), "r_sphere": float(r_sphere_m)}, sort_keys=True).encode())
    h.update(np.ascontiguousarray(field.C).tobytes())
    h.update(np.ascontiguousarray(field.S).tobytes())
    return h.hexdigest()


def cache_dir(cfg):
    """Folder of the on-disk fit cache: ``$LUNARMC_CACHE_DIR`` or ``<paths.results_dir>/.cache``."""
    import os
    from pathlib import Path

    env = os.environ.get("LUNARMC_CACHE_DIR")
    if env:
        return Path(env)
    return Path(str(((cfg.get("paths") or {}).get("results_dir")) or "results")) / ".cache"


_FITS: dict = {}


def cached_basin_fit(cfg, field, names, use_cache=True):
    """:func:`fit_basin_mascons` of ``field`` for the basins ``names`` with the config's settings.

    A pure function of the field's coefficients, the basins and ``gravity.mascons``: the
    result is kept in memory and on disk (:func:`cache_dir`, ``mascon_fit_<key>.json``,
    key = SHA-256 of those inputs and :data:`BASIN_FIT_VERSION`, written atomically), so a
    study pays the fit (a few seconds) once, whichever job needs it first; a cached fit is
    the same to the last bit as a fresh one (JSON keeps every float).

    Returns
    -------
    (BasinFit, dict)
        The fit and ``{"cache": "memory" | "disk" | "computed", "key": ..., "path": ...}``.
    """
    import json
    import os

    basins = basin_table(names)
    s = fit_settings(cfg)
    r_sphere = float((cfg.get("constants") or {}).get("r_moon_sphere_m", R_MOON_SPHERE_M))
    key = _fit_key(field, basins, s, r_sphere)
    if key in _FITS:
        return _FITS[key], {"cache": "memory", "key": key}
    path = cache_dir(cfg) / f"mascon_fit_{key[:24]}.json"
    if use_cache and path.is_file():
        try:
            d = json.loads(path.read_text())
            if d.get("key") == key:
                fit = BasinFit.from_description(d["fit"])
                _FITS[key] = fit
                return fit, {"cache": "disk", "key": key, "path": str(path)}
        except (OSError, ValueError, KeyError, TypeError):
            pass  # unreadable cache entry: recompute and overwrite
    fit = fit_basin_mascons(field, basins, base_degree=int(s["base_degree"]),
                            fit_altitude_m=float(s["fit_altitude_km"]) * 1e3, cap_radius_deg=float(s["cap_radius_deg"]),
                            grid_step_deg=float(s["grid_step_deg"]),
                            depth_bounds_m=tuple(float(v) * 1e3 for v in s["depth_km"]),
                            max_offset_deg=float(s["max_offset_deg"]),
                            check_altitude_m=float(s["check_altitude_km"]) * 1e3, r_sphere_m=r_sphere)
    # round-trip through the description so that fresh and cached fits are identical
    fit = BasinFit.from_description(json.loads(json.dumps(fit.describe())))
    _FITS[key] = fit
    info = {"cache": "computed", "key": key}
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            tmp.write_text(json.dumps({"key": key, "fit": fit.describe()}, indent=1))
            os.replace(tmp, path)
            info["path"] = str(path)
        except OSError as exc:  # a read-only results folder: the fit is still used
            info["cache_error"] = str(exc)
    return fit, info

"""Digital elevation models: the :class:`Dem` container, GeoTIFF writing, checked reading.

Conventions
-----------
* ``Dem.heights[row, col]`` are float64 heights in metres **relative to the 1737.4 km
  lunar reference sphere** (:data:`lunarmc.constants.R_MOON_SPHERE_M`); NaN marks no data.
  Row 0 is the top (north) edge for north-up rasters.
* ``Dem.transform`` is the rasterio/GDAL affine (pixel *corner* convention): the centre of
  pixel ``(row, col)`` is at ``transform * (col + 0.5, row + 0.5)``.
* Local DEMs made by the project use :func:`local_site_crs`: an orthographic projection on
  the IAU 2015 Moon sphere (``IAU_2015:30100``, R = 1737.4 km) centred on the landing site.
  Map x is east and map y north (m), the site is at ``(0, 0)``; for points on the sphere
  the map coordinates equal the site's topocentric ENU east/north coordinates exactly, and
  map distances equal surface distances to 7e-5 m at 1.15 km from the site.
* Heights are radial (normal to the sphere); over a local map they are used as the "up"
  coordinate. The sphere lies ``(x^2 + y^2) / (2 R)`` below the site's tangent plane
  (0.38 m at 1.15 km); :func:`lunarmc.terrain.ray_range` can add that drop.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyproj
import rasterio
from affine import Affine
from rasterio.crs import CRS

from lunarmc.constants import R_MOON_SPHERE_M
from lunarmc.core import terrain as kt
from lunarmc.errors import InputError

#: Accepted range of the CRS ellipsoid semi-axes for a lunar DEM, m.
LUNAR_RADIUS_RANGE_M = (1736.0e3, 1739.0e3)
#: Nodata value written to GeoTIFFs.
NODATA_DEFAULT = -32768.0
#: Valid heights must lie within +-this of the reference sphere, m (Moon: -9.1 .. +10.8 km).
MAX_ABS_HEIGHT_M = 25_000.0
#: Offsets above this are taken as a radius offset (PDS ``OFFSET`` = reference radius), m.
RADIUS_OFFSET_THRESHOLD_M = 1.0e6

_WKT_MOON_SPHERE = (
    'GEOGCRS["Moon (2015) - Sphere / Ocentric",DATUM["Moon (2015) - Sphere",'
    'ELLIPSOID["Moon (2015) - Sphere",1737400,0,LENGTHUNIT["metre",1]]],'
    'PRIMEM["Reference Meridian",0,ANGLEUNIT["degree",0.0174532925199433]],'
    'CS[ellipsoidal,2],AXIS["latitude",north,ORDER[1],ANGLEUNIT["degree",0.0174532925199433]],'
    'AXIS["longitude",east,ORDER[2],ANGLEUNIT["degree",0.0174532925199433]]]'
)


class DemError(InputError):
    """A DEM file or DEM input is unusable; the message names the file and the problem."""


def moon_geographic_crs() -> pyproj.CRS:
    """The IAU 2015 Moon sphere (``IAU_2015:30100``), or an equivalent WKT if PROJ lacks it."""
    try:
        return pyproj.CRS("IAU_2015:30100")
    except pyproj.exceptions.CRSError:  # pragma: no cover - old PROJ databases
        return pyproj.CRS.from_wkt(_WKT_MOON_SPHERE)


def local_site_crs(lat_deg: float, lon_deg: float) -> CRS:
    """Local orthographic map CRS on the Moon sphere centred at a site.

    Parameters
    ----------
    lat_deg, lon_deg : float
        Planetocentric latitude and east longitude of the site (deg).

    Returns
    -------
    rasterio.crs.CRS
        Orthographic projection (EPSG method 9840) on ``IAU_2015:30100``; map x east,
        map y north (m), the site at ``(0, 0)``.
    """
    from pyproj.crs import ProjectedCRS
    from pyproj.crs.coordinate_operation import OrthographicConversion

    if not (-90.0 <= lat_deg <= 90.0) or not np.isfinite(lon_deg):
        raise DemError(f"site latitude/longitude ({lat_deg}, {lon_deg}) deg out of range")
    lon = (float(lon_deg) + 180.0) % 360.0 - 180.0
    conv = OrthographicConversion(latitude_natural_origin=float(lat_deg),
                                  longitude_natural_origin=lon)
    pcrs = ProjectedCRS(conversion=conv, geodetic_crs=moon_geographic_crs(),
                        name=f"lunarmc local orthographic at {lat_deg:.6f}N {lon:.6f}E")
    return CRS.from_wkt(pcrs.to_wkt())


def _pyproj(crs) -> pyproj.CRS:
    return pyproj.CRS.from_wkt(crs.to_wkt()) if isinstance(crs, CRS) else pyproj.CRS(crs)


def check_lunar_crs(crs, where: str) -> pyproj.CRS:
    """Raise :class:`DemError` unless ``crs`` is defined on a lunar sphere/ellipsoid.

    ``where`` names the file or input in the message. Returns the pyproj CRS.
    """
    if crs is None:
        raise DemError(f"{where}: no CRS in the file; pass crs_override with a lunar CRS")
    try:
        pc = _pyproj(crs)
    except Exception as exc:  # noqa: BLE001 - any parse failure is a bad CRS
        raise DemError(f"{where}: cannot parse the CRS ({exc})") from exc
    ell = pc.ellipsoid
    if ell is None:
        raise DemError(f"{where}: CRS '{pc.name}' has no ellipsoid; expected a lunar CRS")
    lo, hi = LUNAR_RADIUS_RANGE_M
    a, b = ell.semi_major_metre, ell.semi_minor_metre
    if not (lo <= a <= hi and lo <= b <= hi):
        raise DemError(
            f"{where}: CRS '{pc.name}' is on ellipsoid '{ell.name}' with semi-axes "
            f"{a:.1f} m / {b:.1f} m; expected a lunar sphere or ellipsoid "
            f"({lo / 1e3:.0f}-{hi / 1e3:.0f} km), e.g. IAU_2015:30100")
    return pc


@dataclass
class Dem:
    """A height grid with its georeferencing.

    Attributes
    ----------
    heights : ndarray of float64, shape (rows, cols)
        Heights relative to the 1737.4 km sphere (m); NaN where there is no data.
    transform : affine.Affine
        Pixel-corner affine transform to map coordinates (CRS units).
    crs : rasterio.crs.CRS
        Map CRS (lunar; checked by :func:`read_dem`).
    path : str or None
        The file it came from, if any.
    meta : dict
        Free-form metadata (GeoTIFF tags, generator parameters, seed, site elevation).
    """

    heights: np.ndarray
    transform: Affine
    crs: CRS | None
    path: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    # ---------------------------------------------------------------- geometry
    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return self.heights.shape

    @property
    def is_geographic(self) -> bool:
        """True if the CRS is geographic (pixel sizes in degrees)."""
        return self.crs is not None and _pyproj(self.crs).is_geographic

    @property
    def name(self) -> str:
        """The path, or ``'<in-memory DEM>'``."""
        return self.path or "<in-memory DEM>"

    @property
    def pixel_m(self) -> float:
        """Pixel size in metres.

        Projected CRS: ``|transform.a|`` in CRS linear units (metres for the CRSs the
        project writes). Geographic CRS: the north-south size ``R * |transform.e|`` (rad)
        with ``R`` the CRS sphere radius; the east-west size is that times ``cos(lat)``.
        """
        if self.is_geographic:
            r_m = _pyproj(self.crs).ellipsoid.semi_major_metre
            return r_m * math.radians(abs(self.transform.e))
        return abs(self.transform.a)

    def require_resolution(self, footprint_diameter_m: float, what: str = "the lander footprint") -> None:
        """Raise :class:`DemError` unless the pixels resolve a footprint of that diameter (m).

        The footprint plane (slope) and the deviations from it (roughness) are evaluated over
        the pixel centres within the footprint disk; with pixels larger than half the
        diameter the disk holds only its centre pixel, no plane can be fitted and every pixel
        would pass as flat and smooth. So the pixel size must be at most ``D / 2``.
        """
        d = float(footprint_diameter_m)
        p = self.pixel_m
        if not (math.isfinite(p) and p <= 0.5 * d):
            raise DemError(f"{self.name}: pixels of {p:.4g} m cannot resolve {what} ({d:g} m across: its slope "
                           f"and roughness need pixels of at most {0.5 * d:g} m)")

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(left, bottom, right, top)`` in CRS units."""
        rows, cols = self.shape
        t = self.transform
        x_a, y_a = t.c, t.f
        x_b, y_b = t.c + t.a * cols + t.b * rows, t.f + t.d * cols + t.e * rows
        return (min(x_a, x_b), min(y_a, y_b), max(x_a, x_b), max(y_a, y_b))

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of pixels holding data."""
        return np.isfinite(self.heights)

    def grid_args(self) -> tuple[float, float, float, float]:
        """``(x0, y0, dx, dy)`` for the kernels of :mod:`lunarmc.core.terrain`."""
        t = self.transform
        return (t.c + 0.5 * t.a, t.f + 0.5 * t.e, t.a, t.e)

    def x_centres(self) -> np.ndarray:
        """Map x of the pixel-centre columns (CRS units)."""
        x0, _, dx, _ = self.grid_args()
        return x0 + dx * np.arange(self.shape[1])

    def y_centres(self) -> np.ndarray:
        """Map y of the pixel-centre rows (CRS units)."""
        _, y0, _, dy = self.grid_args()
        return y0 + dy * np.arange(self.shape[0])

    def xy(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates of pixel centres (accepts fractional indices)."""
        x0, y0, dx, dy = self.grid_args()
        return x0 + dx * np.asarray(col, float), y0 + dy * np.asarray(row, float)

    def frac_index(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Fractional ``(row, col)`` of map points (pixel centres at integers)."""
        x0, y0, dx, dy = self.grid_args()
        return (np.asarray(y, float) - y0) / dy, (np.asarray(x, float) - x0) / dx

    def height_at(self, x, y) -> np.ndarray:
        """Bilinear height (m) at map points; NaN outside the pixel-centre hull."""
        xs = np.ascontiguousarray(np.ravel(np.asarray(x, float)))
        ys = np.ascontiguousarray(np.ravel(np.asarray(y, float)))
        xs, ys = np.broadcast_arrays(xs, ys)
        xs, ys = np.ascontiguousarray(xs), np.ascontiguousarray(ys)
        out = np.empty(xs.shape[0])
        kt.bilinear_heights(np.ascontiguousarray(self.heights, dtype=np.float64),
                            *self.grid_args(), xs, ys, out)
        return out.reshape(np.broadcast(np.asarray(x), np.asarray(y)).shape)

    # ---------------------------------------------------------- geodetic link
    def lonlat(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """East longitude in (-180, 180] and latitude (deg) of map points."""
        pc = _pyproj(self.crs)
        tr = pyproj.Transformer.from_crs(pc, pc.geodetic_crs, always_xy=True)
        lon, lat = tr.transform(np.asarray(x, float), np.asarray(y, float))
        lon = np.asarray(lon, float)
        lon = np.where(lon > 180.0, lon - 360.0, lon)
        return lon, np.asarray(lat, float)

    def xy_from_lonlat(self, lon_deg, lat_deg) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates of points given by east longitude and latitude (deg)."""
        pc = _pyproj(self.crs)
        tr = pyproj.Transformer.from_crs(pc.geodetic_crs, pc, always_xy=True)
        lon = (np.asarray(lon_deg, float) + 180.0) % 360.0 - 180.0
        x, y = tr.transform(lon, np.asarray(lat_deg, float))
        return np.asarray(x, float), np.asarray(y, float)

    # ----------------------------------------------------------------- checks
    def require_bounds(self, required_bounds) -> None:
        """Raise :class:`DemError` unless ``(left, bottom, right, top)`` lies inside the DEM
        and holds only valid pixels."""
        left, bottom, right, top = (float(v) for v in required_bounds)
        b = self.bounds
        if left < b[0] or bottom < b[1] or right > b[2] or top > b[3]:
            raise DemError(
                f"{self.name}: DEM bounds {tuple(round(v, 3) for v in b)} do not cover the "
                f"required region {(left, bottom, right, top)} (CRS units)")
        xc, yc = self.x_centres(), self.y_centres()
        cols = (xc >= left) & (xc <= right)
        rows = (yc >= bottom) & (yc <= top)
        sub = self.heights[np.ix_(rows, cols)]
        if sub.size and not np.all(np.isfinite(sub)):
            raise DemError(f"{self.name}: {int(np.sum(~np.isfinite(sub)))} nodata pixels "
                           f"inside the required region {(left, bottom, right, top)}")

    def require_covers(self, x: float, y: float, radius_m: float) -> None:
        """Raise :class:`DemError` unless the disk of ``radius_m`` around map point
        ``(x, y)`` lies inside the DEM with valid data at every pixel centre in it.

        For a geographic DEM ``x, y`` are longitude/latitude (deg) and the radius is
        converted with the sphere radius (east-west scaled by ``cos(lat)``).
        """
        if self.is_geographic:
            r_sph = _pyproj(self.crs).ellipsoid.semi_major_metre
            ry = math.degrees(radius_m / r_sph)
            rx = ry / max(math.cos(math.radians(y)), 1e-12)
        else:
            rx = ry = float(radius_m)
        b = self.bounds
        if x - rx < b[0] or x + rx > b[2] or y - ry < b[1] or y + ry > b[3]:
            raise DemError(
                f"{self.name}: the disk of radius {radius_m} m around ({x}, {y}) is not "
                f"inside the DEM bounds {tuple(round(v, 3) for v in b)}")
        xc, yc = self.x_centres(), self.y_centres()
        cols = np.nonzero(np.abs(xc - x) <= rx)[0]
        rows = np.nonzero(np.abs(yc - y) <= ry)[0]
        if cols.size and rows.size:
            sub = self.heights[np.ix_(rows, cols)]
            inside = (((xc[cols][None, :] - x) / rx) ** 2
                      + ((yc[rows][:, None] - y) / ry) ** 2) <= 1.0
            bad = inside & ~np.isfinite(sub)
            if bad.any():
                raise DemError(f"{self.name}: {int(bad.sum())} nodata pixels within "
                               f"{radius_m} m of ({x}, {y})")

    def describe(self) -> str:
        """One-paragraph human-readable summary."""
        rows, cols = self.shape
        v = self.valid
        h = self.heights[v]
        crs_name = _pyproj(self.crs).name if self.crs is not None else "none"
        hr = f"{h.min():.2f} .. {h.max():.2f} m" if h.size else "no valid data"
        return (f"DEM {self.name}: {rows} x {cols} px, pixel {self.pixel_m:.4g} m, "
                f"bounds {tuple(round(b, 3) for b in self.bounds)}, CRS '{crs_name}', "
                f"heights {hr} (vs {R_MOON_SPHERE_M / 1e3:.1f} km sphere), "
                f"{100.0 * (1 - v.mean()):.2f} % nodata")

    def with_heights(self, heights: np.ndarray, **meta) -> "Dem":
        """Copy with other heights (same grid) and extra metadata."""
        m = dict(self.meta)
        m.update(meta)
        return dataclasses.replace(self, heights=np.asarray(heights, float), meta=m)


def make_local_dem(heights: np.ndarray, pixel_m: float, centre_xy_m=(0.0, 0.0),
                   site_lat_deg: float = 44.12, site_lon_deg: float = -19.51,
                   meta: dict | None = None, crs: CRS | None = None) -> Dem:
    """Wrap a height array as a north-up :class:`Dem` on the site's local map.

    Parameters
    ----------
    heights : ndarray (rows, cols)
        Heights (m, vs the 1737.4 km sphere), row 0 north.
    pixel_m : float
        Square pixel size (m).
    centre_xy_m : (float, float)
        Map coordinates of the image centre (m east, m north of the site).
    site_lat_deg, site_lon_deg : float
        Site defining :func:`local_site_crs` (ignored if ``crs`` is given).
    """
    h = np.asarray(heights, dtype=np.float64)
    if h.ndim != 2 or min(h.shape) < 2:
        raise DemError(f"heights: expected a 2-D array of at least 2 x 2, got {h.shape}")
    if not (pixel_m > 0 and np.isfinite(pixel_m)):
        raise DemError(f"pixel_m: expected a positive size in m, got {pixel_m}")
    rows, cols = h.shape
    cx, cy = (float(v) for v in centre_xy_m)
    tr = Affine(pixel_m, 0.0, cx - 0.5 * cols * pixel_m, 0.0, -pixel_m, cy + 0.5 * rows * pixel_m)
    m = {"site_lat_deg": site_lat_deg, "site_lon_deg": site_lon_deg}
    m.update(meta or {})
    return Dem(np.ascontiguousarray(h), tr, crs or local_site_crs(site_lat_deg, site_lon_deg),
               None, m)


# ------------------------------------------------------------------------ writing
def _tag_str(v) -> str:
    if isinstance(v, str):
        return v
    try:
        return json.dumps(v, default=_json_default)
    except TypeError:
        return str(v)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    raise TypeError(type(o))


def write_dem_geotiff(path, dem: Dem, nodata: float = NODATA_DEFAULT,
                      tags: dict | None = None, compress: str = "deflate") -> str:
    """Write a :class:`Dem` as a single-band float32 GeoTIFF.

    Parameters
    ----------
    path : str or path-like
        Output file.
    dem : Dem
        Heights (m vs the 1737.4 km sphere); NaN pixels are written as ``nodata``.
    nodata : float
        Nodata value (default -32768).
    tags : dict, optional
        Extra dataset tags (values that are not strings are JSON-encoded); ``dem.meta``
        is always written too, so generator parameters and the seed travel with the file.

    Returns
    -------
    str
        The path written. The band description is ``height_m`` and its unit ``m``.
    """
    path = os.fspath(path)
    if dem.crs is None:
        raise DemError(f"{path}: refusing to write a DEM without a CRS")
    check_lunar_crs(dem.crs, path)
    h = np.asarray(dem.heights, dtype=np.float64)
    if np.any(h[np.isfinite(h)] == nodata):
        raise DemError(f"{path}: valid heights equal the nodata value {nodata}")
    data = np.where(np.isfinite(h), h, nodata).astype(np.float32)
    rows, cols = h.shape
    all_tags = {k: _tag_str(v) for k, v in dem.meta.items()}
    all_tags.update({k: _tag_str(v) for k, v in (tags or {}).items()})
    all_tags.setdefault("HEIGHT_REFERENCE", f"sphere of radius {R_MOON_SPHERE_M:.1f} m")
    profile = dict(driver="GTiff", width=cols, height=rows, count=1, dtype="float32",
                   crs=dem.crs, transform=dem.transform, nodata=nodata, compress=compress)
    if rows >= 256 and cols >= 256:
        profile.update(tiled=True, blockxsize=256, blockysize=256)
    from lunarmc.io import atomic_path

    with atomic_path(path) as tmp, rasterio.open(tmp, "w", **profile) as dst:
        dst.write(data, 1)
        dst.update_tags(**all_tags)
        dst.set_band_description(1, "height_m")
        dst.update_tags(1, units="m")
        dst.units = ("m",)
    return path


# ------------------------------------------------------------------------ reading
def read_dem(path, crs_override=None, required_bounds=None, band: int = 1) -> Dem:
    """Read and check a DEM from any rasterio-readable file (GeoTIFF, PDS ``.LBL``, ...).

    Heights are ``DN * scale + offset`` with the band's scale/offset; an offset above
    1000 km is a reference *radius* (PDS convention, e.g. LOLA ``OFFSET = 1737400``) and
    the heights are then referred to the 1737.4 km sphere:
    ``DN * scale + offset - 1737400``.

    Parameters
    ----------
    path : str or path-like
        The raster. For PDS3 products open the ``.LBL`` label.
    crs_override : CRS-like, optional
        Use this CRS instead of the file's (e.g. for a file without one).
    required_bounds : (left, bottom, right, top), optional
        Region (CRS units) that must be covered by valid data.
    band : int
        Band number (1-based).

    Returns
    -------
    Dem

    Raises
    ------
    DemError (a ValueError)
        Naming the file, if it cannot be opened, has no lunar CRS (ellipsoid radius outside
        1736-1739 km), has rotated or non-square pixels, holds NaN/inf heights not declared
        nodata, holds implausible heights (beyond +-25 km: radii without offset?), has no
        valid data, or does not cover ``required_bounds``.
    """
    spath = os.fspath(path)
    try:
        ds = rasterio.open(spath)
    except Exception as exc:  # noqa: BLE001 - rasterio raises several types
        raise DemError(f"{spath}: cannot open as a raster ({exc})") from exc
    with ds:
        if band < 1 or band > ds.count:
            raise DemError(f"{spath}: band {band} requested, file has {ds.count}")
        crs = CRS.from_user_input(crs_override) if crs_override is not None else ds.crs
        check_lunar_crs(crs, spath)
        t = ds.transform
        if abs(t.b) > 1e-12 * abs(t.a) or abs(t.d) > 1e-12 * abs(t.e):
            raise DemError(f"{spath}: rotated/sheared pixel grid (transform {tuple(t)[:6]}); "
                           "expected a north-up grid")
        if t.a == 0 or t.e == 0 or abs(abs(t.a) - abs(t.e)) > 1e-6 * abs(t.a):
            raise DemError(f"{spath}: non-square pixels ({abs(t.a)} x {abs(t.e)} CRS units); "
                           "expected square pixels")
        raw = ds.read(band, masked=True)
        scale = ds.scales[band - 1] if ds.scales[band - 1] is not None else 1.0
        offset = ds.offsets[band - 1] if ds.offsets[band - 1] is not None else 0.0
        tags = ds.tags()
        nodata = ds.nodata
    data = np.ma.getdata(raw).astype(np.float64)
    mask = np.ma.getmaskarray(raw)
    if offset > RADIUS_OFFSET_THRESHOLD_M:
        offset = offset - R_MOON_SPHERE_M
    heights = data * scale + offset
    nonfinite = ~mask & ~np.isfinite(heights)
    if nonfinite.any():
        raise DemError(f"{spath}: {int(nonfinite.sum())} NaN/inf heights not flagged as "
                       f"nodata (nodata = {nodata}); declare a nodata value or fix the file")
    heights[mask] = np.nan
    valid = ~mask
    if not valid.any():
        raise DemError(f"{spath}: no valid pixels (all nodata)")
    hv = heights[valid]
    if np.max(np.abs(hv)) > MAX_ABS_HEIGHT_M:
        raise DemError(
            f"{spath}: heights {hv.min():.1f} .. {hv.max():.1f} m exceed +-{MAX_ABS_HEIGHT_M:.0f} m "
            "of the reference sphere; radii stored without an offset, or wrong units?")
    meta: dict[str, Any] = dict(tags)
    meta.update(scale=scale, file_offset=offset, nodata=nodata)
    dem = Dem(heights, t, crs, spath, meta)
    if required_bounds is not None:
        dem.require_bounds(required_bounds)
    return dem


def meta_float(dem: Dem, key: str, default: float | None = None) -> float | None:
    """A numeric metadata entry (tags read from files are strings)."""
    v = dem.meta.get(key, default)
    return None if v is None else float(v)


# --------------------------------------------------------------- regional terrain
def regional_terrain_from_ldem(path, lat_deg: float, lon_deg: float, half_width_m: float,
                               pixel_m: float = 1.0, crs_override=None,
                               control_spacing_m: float = 100.0) -> Dem:
    """Sample a global/regional DEM (e.g. LOLA LDEM_4) onto the site's local map grid.

    The output grid is the north-up local orthographic map of :func:`local_site_crs`,
    centred on the site, ``round(2 half_width_m / pixel_m)`` pixels square. Each output
    pixel centre is mapped to the source raster's fractional pixel indices (exactly by
    pyproj on a control lattice of ``control_spacing_m``, bilinearly in between: the
    projection's curvature over 100 m moves points by < 1e-3 m), then the source heights
    are interpolated bilinearly. Longitudes wrap for rasters spanning 360 deg.

    Parameters
    ----------
    path : str
        Source raster (e.g. ``.../LDEM_4.LBL``), read with :func:`read_dem`.
    lat_deg, lon_deg : float
        Site latitude and east longitude (deg); 340.49 E and -19.51 are the same.
    half_width_m, pixel_m : float
        Half the side of the local grid and its pixel size (m).

    Returns
    -------
    Dem
        Heights vs the 1737.4 km sphere on the local map; ``meta['source']`` is ``path``.
    """
    src = read_dem(path, crs_override=crs_override)
    n = int(round(2.0 * half_width_m / pixel_m))
    if n < 2:
        raise DemError(f"half_width_m={half_width_m}, pixel_m={pixel_m}: grid smaller than 2 px")
    crs = local_site_crs(lat_deg, lon_deg)
    local = make_local_dem(np.zeros((n, n)), pixel_m, (0.0, 0.0), lat_deg, lon_deg, crs=crs)
    xc, yc = local.x_centres(), local.y_centres()
    nxc = max(2, int(math.ceil((xc[-1] - xc[0]) / control_spacing_m)) + 1)
    nyc = max(2, int(math.ceil((yc[0] - yc[-1]) / control_spacing_m)) + 1)
    xcl = np.linspace(xc[0], xc[-1], nxc)
    ycl = np.linspace(yc[0], yc[-1], nyc)
    gx, gy = np.meshgrid(xcl, ycl)
    tr = pyproj.Transformer.from_crs(_pyproj(crs), _pyproj(src.crs), always_xy=True)
    sx, sy = tr.transform(gx, gy)
    if not (np.all(np.isfinite(sx)) and np.all(np.isfinite(sy))):
        raise DemError(f"{src.name}: the local grid around ({lat_deg}, {lon_deg}) cannot be "
                       "projected into the DEM's CRS")
    fi_c, fj_c = src.frac_index(sx, sy)
    wx = _lin_weights(xcl, xc)
    wy = _lin_weights(ycl, yc)
    fi = wy @ fi_c @ wx.T
    fj = wy @ fj_c @ wx.T
    grid = np.ascontiguousarray(src.heights)
    rows, cols = grid.shape
    span = abs(src.transform.a) * cols
    r_sph = _pyproj(src.crs).ellipsoid.semi_major_metre
    full_turn = 360.0 if src.is_geographic else 2.0 * math.pi * r_sph
    if abs(span - full_turn) <= 1e-6 * full_turn:  # global in longitude: wrap
        fj = np.mod(fj, cols)
        grid = np.ascontiguousarray(np.concatenate([grid, grid[:, :1]], axis=1))
    out = np.empty(fi.size)
    kt.bilinear_heights(grid, 0.0, 0.0, 1.0, 1.0, np.ascontiguousarray(fj.ravel()),
                        np.ascontiguousarray(fi.ravel()), out)
    heights = out.reshape(n, n)
    if not np.all(np.isfinite(heights)):
        raise DemError(f"{src.name}: does not cover the {2 * half_width_m} m square around "
                       f"({lat_deg} N, {lon_deg} E) with valid data")
    return local.with_heights(heights, source=src.name, kind="regional",
                              site_elevation_m=float(heights[n // 2, n // 2]))


def _lin_weights(xk: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Dense linear-interpolation matrix ``W`` with ``W @ f(xk) = interp(x)`` (xk monotone)."""
    asc = xk[-1] > xk[0]
    k = xk if asc else xk[::-1]
    idx = np.clip(np.searchsorted(k, x) - 1, 0, k.size - 2)
    t = (x - k[idx]) / (k[idx + 1] - k[idx])
    w = np.zeros((x.size, k.size))
    w[np.arange(x.size), idx] = 1.0 - t
    w[np.arange(x.size), idx + 1] = t
    return w if asc else w[:, ::-1]


def compose(regional: Dem, local: Dem, local_datum_m: float | None = None) -> Dem:
    """Put a local synthetic relief on top of regional terrain sampled on the same grid.

    ``heights = regional.heights + (local.heights - local_datum_m)``; ``local_datum_m``
    defaults to ``local.meta['site_elevation_m']`` (the level the synthetic field was built
    around), else 0. Generate the local field with ``regional_slope_deg = 0`` so that the
    regional slope comes from the regional DEM only.

    Raises
    ------
    DemError
        If the grids (shape, transform, CRS) differ.
    """
    if regional.shape != local.shape:
        raise DemError(f"compose: grid shapes differ: regional {regional.shape}, "
                       f"local {local.shape}")
    if not regional.transform.almost_equals(local.transform, precision=1e-6):
        raise DemError(f"compose: transforms differ: regional {tuple(regional.transform)[:6]}, "
                       f"local {tuple(local.transform)[:6]}")
    if _pyproj(regional.crs) != _pyproj(local.crs):
        raise DemError("compose: CRSs differ; sample the regional DEM on the local map first")
    datum = local_datum_m if local_datum_m is not None else meta_float(local, "site_elevation_m", 0.0)
    meta = dict(local.meta)
    meta.update(regional_source=regional.meta.get("source", regional.path), kind="composed",
                site_elevation_m=meta_float(regional, "site_elevation_m",
                                            float(np.nanmedian(regional.heights))))
    return Dem(regional.heights + (local.heights - datum), regional.transform, regional.crs,
               None, meta)


# ------------------------------------------------------------------- ray casting
class TerrainRaycaster:
    """Slant ranges from a point along a direction to a DEM's terrain (altimeter model).

    Wraps :func:`lunarmc.core.terrain.ray_dem_intersect`. Coordinates are the DEM's map
    x (east), y (north) and a height ``z`` (m) measured from ``z_datum_m`` in the DEM's
    vertical datum: with the local map of :func:`local_site_crs` and
    ``z_datum_m = site elevation``, ``(x, y, z)`` are topocentric ENU coordinates at the
    site (map x, y = ENU east, north). With ``curvature=True`` the terrain is lowered by
    ``(x^2 + y^2) / (2 R)`` (R = 1737.4 km sphere), the drop of the sphere below the ENU
    tangent plane at the map origin.

    Parameters
    ----------
    dem : Dem
        Metric map DEM.
    z_datum_m : float
        Height (DEM datum) of the ENU origin, m.
    curvature : bool
    min_step_m : float, optional
        Smallest march step (default a quarter pixel).
    tol_m : float
        Bisection tolerance on the range (m).
    """

    def __init__(self, dem: Dem, z_datum_m: float = 0.0, curvature: bool = True,
                 min_step_m: float | None = None, tol_m: float = 1e-4):
        if dem.is_geographic:
            raise DemError(f"{dem.name}: ray casting needs a metric map grid")
        self.dem = dem
        self.grid = np.ascontiguousarray(dem.heights, dtype=np.float64)
        self.args = dem.grid_args()
        self.z_datum_m = float(z_datum_m)
        self.inv_2r = 0.5 / R_MOON_SPHERE_M if curvature else 0.0
        p = dem.pixel_m
        with np.errstate(invalid="ignore"):
            gx = np.nanmax(np.abs(np.diff(self.grid, axis=1))) / p
            gy = np.nanmax(np.abs(np.diff(self.grid, axis=0))) / p
        l, b, r, t = dem.bounds
        r_max = max(math.hypot(x, y) for x in (l, r) for y in (b, t))
        self.lipschitz = float(math.hypot(gx, gy) + 2.0 * r_max * self.inv_2r) * 1.0001 + 1e-9
        self.min_step_m = 0.25 * p if min_step_m is None else float(min_step_m)
        self.tol_m = float(tol_m)

    def range(self, origin_xyz_m, direction, max_range_m: float = 20_000.0) -> float:
        """Range (m) to the first terrain hit along ``direction`` (normalised here); NaN if
        none within ``max_range_m`` or the ray leaves the DEM."""
        ox, oy, oz = (float(v) for v in origin_xyz_m)
        u = np.asarray(direction, float)
        nrm = float(np.linalg.norm(u))
        if not nrm > 0:
            raise InputError(f"direction: expected a non-zero vector, got {direction}")
        ux, uy, uz = (float(v) / nrm for v in u)
        return kt.ray_dem_intersect(ox, oy, oz + self.z_datum_m, ux, uy, uz, self.grid,
                                    *self.args, self.lipschitz, self.min_step_m,
                                    float(max_range_m), self.tol_m, self.inv_2r)


def ray_range(dem: Dem, origin_xyz_m, direction, z_datum_m: float = 0.0,
              curvature: bool = True, max_range_m: float = 20_000.0) -> float:
    """One-off slant range (m); see :class:`TerrainRaycaster` (build one for many rays)."""
    return TerrainRaycaster(dem, z_datum_m, curvature).range(origin_xyz_m, direction, max_range_m)

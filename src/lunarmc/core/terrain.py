"""Terrain kernels: grid lookup, ray casting, crater/boulder synthesis, footprint fits.

Grid convention shared by every kernel here
-------------------------------------------
A height grid ``grid[i, j]`` (float64, C-contiguous, NaN = no data) holds the height of
the *pixel centre* at map coordinates

    x = x0 + j * dx,    y = y0 + i * dy

so ``(x0, y0)`` is the centre of pixel ``[0, 0]``. For a north-up GeoTIFF ``dx > 0`` and
``dy < 0`` (row 0 is the northern edge). Heights and ``z`` coordinates share one vertical
datum (metres). The kernels assume valid input (at least 2 x 2 pixels, ``dx != 0``,
``dy != 0``); validation is done by :mod:`lunarmc.terrain`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from lunarmc.core._jit import njit, pnjit


# --------------------------------------------------------------------------- lookup
@njit
def bilinear_cell(grid, x0, y0, dx, dy, x, y):
    """Interpolation cell of map point ``(x, y)`` (grid convention of the module docstring).

    Returns
    -------
    (inside, ti, tj, h00, h01, h10, h11) : bool and 6 floats
        ``inside`` is False (and the rest 0) outside the pixel-centre hull
        ``[x0, x0+(m-1)dx] x [y0, y0+(n-1)dy]``. Else ``ti``/``tj`` are the fractions of
        the point within the cell along rows/columns (the last row/column belongs to the
        cell before it) and ``h00, h01, h10, h11`` the heights at its corners
        ``[i, j], [i, j+1], [i+1, j], [i+1, j+1]`` (may be NaN).
    """
    n = grid.shape[0]
    m = grid.shape[1]
    fi = (y - y0) / dy
    fj = (x - x0) / dx
    if not (fi >= 0.0 and fi <= n - 1.0 and fj >= 0.0 and fj <= m - 1.0):
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    i = int(math.floor(fi))
    j = int(math.floor(fj))
    if i > n - 2:
        i = n - 2
    if j > m - 2:
        j = m - 2
    return (True, fi - i, fj - j, grid[i, j], grid[i, j + 1], grid[i + 1, j],
            grid[i + 1, j + 1])


@njit
def bilinear_height(grid, x0, y0, dx, dy, x, y):
    """Bilinear height at map point ``(x, y)``; NaN outside the pixel-centre hull.

    Returns NaN if ``(x, y)`` lies outside ``[x0, x0+(m-1)dx] x [y0, y0+(n-1)dy]``
    or if any of the four surrounding samples is NaN.
    """
    inside, ti, tj, h00, h01, h10, h11 = bilinear_cell(grid, x0, y0, dx, dy, x, y)
    if not inside:
        return np.nan
    return ((1.0 - ti) * ((1.0 - tj) * h00 + tj * h01)
            + ti * ((1.0 - tj) * h10 + tj * h11))


@njit
def bilinear_heights(grid, x0, y0, dx, dy, xs, ys, out):
    """Batch :func:`bilinear_height` for 1-D arrays ``xs, ys``; results written to ``out``."""
    for k in range(xs.shape[0]):
        out[k] = bilinear_height(grid, x0, y0, dx, dy, xs[k], ys[k])


@njit
def _gap(grid, x0, y0, dx, dy, inv_2r, ox, oy, oz, ux, uy, uz, s):
    """Height of the ray point at parameter ``s`` above the (curved) terrain."""
    x = ox + s * ux
    y = oy + s * uy
    h = bilinear_height(grid, x0, y0, dx, dy, x, y)
    return oz + s * uz - (h - (x * x + y * y) * inv_2r)


@njit
def ray_dem_intersect(ox, oy, oz, ux, uy, uz, grid, x0, y0, dx, dy,
                      lipschitz, min_step_m, max_range_m, tol_m, inv_2r):
    """Range (m) along a unit ray to its first intersection with the terrain.

    The terrain surface is ``t(x, y) = h(x, y) - (x^2 + y^2) * inv_2r`` with ``h`` the
    bilinear interpolant of ``grid`` (``inv_2r = 1 / (2 R)`` adds the drop of a sphere of
    radius ``R`` below its tangent plane at the map origin; pass 0 for a flat map).
    Marching uses safe steps ``max(gap / (L |u_h| - u_z), min_step_m)`` where ``gap`` is
    the height of the ray above the terrain and ``L`` (``lipschitz``) bounds the
    horizontal gradient magnitude of ``t`` (so no intersection is skipped unless the
    minimum step forces it); the bracketing step is then bisected to ``tol_m``.

    Parameters
    ----------
    ox, oy, oz : float
        Ray origin: map x, y (m) and height z (m) in the grid's vertical datum.
    ux, uy, uz : float
        Unit direction (x east, y north, z up).
    grid, x0, y0, dx, dy : see module docstring.
    lipschitz : float
        Upper bound of ``|grad t|`` over the grid (dimensionless).
    min_step_m, max_range_m, tol_m : float
        Smallest march step, largest range searched, bisection tolerance (m).
    inv_2r : float
        ``1/(2 R)`` curvature term (1/m), or 0.

    Returns
    -------
    float
        Range to the first hit (m); 0 if the origin is at or below the terrain; NaN if
        there is no hit within ``max_range_m`` or the ray leaves the grid first.
    """
    f = _gap(grid, x0, y0, dx, dy, inv_2r, ox, oy, oz, ux, uy, uz, 0.0)
    if math.isnan(f):
        return np.nan
    if f <= 0.0:
        return 0.0
    rate = lipschitz * math.sqrt(ux * ux + uy * uy) - uz
    if rate <= 0.0:
        return np.nan  # the ray climbs faster than the terrain can
    s = 0.0
    max_iter = int(max_range_m / min_step_m) + 100
    for _ in range(max_iter):
        if s >= max_range_m:
            return np.nan
        step = f / rate
        if step < min_step_m:
            step = min_step_m
        s_new = s + step
        if s_new > max_range_m:
            s_new = max_range_m
        f_new = _gap(grid, x0, y0, dx, dy, inv_2r, ox, oy, oz, ux, uy, uz, s_new)
        if math.isnan(f_new):
            return np.nan
        if f_new <= 0.0:
            lo = s
            hi = s_new
            while hi - lo > tol_m:
                mid = 0.5 * (lo + hi)
                fm = _gap(grid, x0, y0, dx, dy, inv_2r, ox, oy, oz, ux, uy, uz, mid)
                if fm > 0.0:
                    lo = mid
                else:
                    hi = mid
            return 0.5 * (lo + hi)
        s = s_new
        f = f_new
    return np.nan


# ------------------------------------------------------------------------ synthesis
@njit
def _index_range(c, half, origin, step, n):
    """Inclusive index range of samples ``origin + k*step`` within ``[c-half, c+half]``."""
    a = (c - half - origin) / step
    b = (c + half - origin) / step
    if a > b:
        a, b = b, a
    lo = int(math.ceil(a))
    hi = int(math.floor(b))
    if lo < 0:
        lo = 0
    if hi > n - 1:
        hi = n - 1
    return lo, hi


@njit
def add_craters(grid, x0, y0, dx, dy, cx, cy, diameter, depth, rim,
                ejecta_exponent, taper_start, extent):
    """Add bowl craters with raised rims and ejecta blankets to ``grid`` (in place).

    Profile of crater ``k`` of radius ``R = diameter[k]/2`` at ``rho = r / R``:

    * ``rho <= 1``: paraboloid bowl ``z = -(depth - rim) + depth * rho^2`` (floor
      ``depth - rim`` below the pre-impact surface, rim crest ``rim`` above it, so
      ``depth`` is the rim-to-floor depth);
    * ``1 < rho < extent``: ejecta ``z = rim * rho^-ejecta_exponent * w(rho)`` with a
      cosine taper ``w`` from 1 at ``taper_start`` to 0 at ``extent``.

    Craters are superposed additively. Arrays ``cx, cy, diameter, depth, rim`` (m) have
    one entry per crater.
    """
    n = grid.shape[0]
    m = grid.shape[1]
    for k in range(cx.shape[0]):
        r_c = 0.5 * diameter[k]
        r_ext = extent * r_c
        ilo, ihi = _index_range(cy[k], r_ext, y0, dy, n)
        jlo, jhi = _index_range(cx[k], r_ext, x0, dx, m)
        d_floor = depth[k] - rim[k]
        inv_r = 1.0 / r_c
        for i in range(ilo, ihi + 1):
            yy = (y0 + i * dy - cy[k]) * inv_r
            for j in range(jlo, jhi + 1):
                xx = (x0 + j * dx - cx[k]) * inv_r
                rho2 = xx * xx + yy * yy
                if rho2 <= 1.0:
                    grid[i, j] += -d_floor + depth[k] * rho2
                else:
                    rho = math.sqrt(rho2)
                    if rho >= extent:
                        continue
                    z = rim[k] * rho ** (-ejecta_exponent)
                    if rho > taper_start:
                        z *= 0.5 * (1.0 + math.cos(math.pi * (rho - taper_start)
                                                   / (extent - taper_start)))
                    grid[i, j] += z


@njit
def add_boulders(grid, x0, y0, dx, dy, bx, by, semi_major, semi_minor, angle, height):
    """Add half-ellipsoid boulders to ``grid`` (in place).

    Boulder ``k`` adds ``height[k] * sqrt(1 - (u/a)^2 - (v/b)^2)`` where ``(u, v)`` are
    the offsets from its centre ``(bx, by)`` rotated by ``angle[k]`` (rad, from +x
    towards +y) and ``a, b`` its semi-axes (m).
    """
    n = grid.shape[0]
    m = grid.shape[1]
    for k in range(bx.shape[0]):
        a = semi_major[k]
        b = semi_minor[k]
        ca = math.cos(angle[k])
        sa = math.sin(angle[k])
        ilo, ihi = _index_range(by[k], a, y0, dy, n)
        jlo, jhi = _index_range(bx[k], a, x0, dx, m)
        for i in range(ilo, ihi + 1):
            ey = y0 + i * dy - by[k]
            for j in range(jlo, jhi + 1):
                ex = x0 + j * dx - bx[k]
                u = (ex * ca + ey * sa) / a
                v = (-ex * sa + ey * ca) / b
                q = 1.0 - u * u - v * v
                if q > 0.0:
                    grid[i, j] += height[k] * math.sqrt(q)


# ---------------------------------------------------------------- footprint analysis
@pnjit
def footprint_roughness(z, a, p_col, p_row, valid, span_di, span_half, out):
    """Largest absolute deviation of ``z`` from each pixel's fitted footprint plane.

    For every pixel ``(i, j)`` with ``valid[i, j]`` the plane is
    ``a[i, j] + p_col[i, j] * dj + p_row[i, j] * di`` (height per column / per row of
    offset) and the footprint is the set of offsets ``(di, dj)`` with
    ``di = span_di[k]`` and ``|dj| <= span_half[k]``. ``out[i, j]`` receives
    ``max |z[i+di, j+dj] - plane|`` (m), NaN where ``valid`` is 0. The caller guarantees
    that valid footprints lie inside the grid. Parallel over rows (``prange``).
    """
    n = z.shape[0]
    m = z.shape[1]
    nk = span_di.shape[0]
    for i in prange(n):
        for j in range(m):
            if valid[i, j] == 0:
                out[i, j] = np.nan
                continue
            a0 = a[i, j]
            pc = p_col[i, j]
            pr = p_row[i, j]
            worst = 0.0
            for k in range(nk):
                di = span_di[k]
                w = span_half[k]
                row = i + di
                base = a0 + pr * di
                for dj in range(-w, w + 1):
                    r = z[row, j + dj] - (base + pc * dj)
                    if r < 0.0:
                        r = -r
                    if r > worst:
                        worst = r
            out[i, j] = worst


@njit
def footprint_fit_point(grid, x0, y0, dx, dy, x, y, radius_m):
    """Least-squares plane and roughness over a disk footprint centred at any point.

    The footprint holds the pixels whose centres satisfy
    ``((xc-x)/dx)^2 + ((yc-y)/dy)^2 <= (radius_m/|dx|)^2 + 1e-6`` (the same membership
    test, in pixel units, as the gridded selector's disk). The plane
    ``z = c0 + gx (xc - x) + gy (yc - y)`` is fitted by solving the 3 x 3 normal
    equations (Cramer's rule, offsets relative to the footprint centre).

    Returns
    -------
    tuple of float
        ``(c0, gx, gy, roughness_m, n_pixels, complete)``: plane height at ``(x, y)`` (m),
        gradients dz/dx, dz/dy (dimensionless), largest ``|z - plane|`` (m), number of
        pixels used, and 1.0 if the whole footprint lies on valid (non-NaN) grid pixels
        else 0.0 (then the other values are NaN).
    """
    n = grid.shape[0]
    m = grid.shape[1]
    rpx = radius_m / abs(dx)
    lim = rpx * rpx + 1e-6
    fi = (y - y0) / dy
    fj = (x - x0) / dx
    ilo = int(math.floor(fi - rpx)) - 1
    ihi = int(math.ceil(fi + rpx)) + 1
    jlo = int(math.floor(fj - rpx)) - 1
    jhi = int(math.ceil(fj + rpx)) + 1
    s0 = 0.0
    su = 0.0
    sv = 0.0
    suu = 0.0
    svv = 0.0
    suv = 0.0
    sz = 0.0
    suz = 0.0
    svz = 0.0
    cnt = 0
    zref = 0.0  # first footprint height: fitting z - zref keeps the sums well conditioned
    complete = True
    for i in range(ilo, ihi + 1):
        ti = i - fi
        for j in range(jlo, jhi + 1):
            tj = j - fj
            if ti * ti + tj * tj > lim:
                continue
            if i < 0 or i >= n or j < 0 or j >= m:
                complete = False
                continue
            zz = grid[i, j]
            if math.isnan(zz):
                complete = False
                continue
            if cnt == 0:
                zref = zz
            zz -= zref
            u = tj * dx
            v = ti * dy
            s0 += 1.0
            su += u
            sv += v
            suu += u * u
            svv += v * v
            suv += u * v
            sz += zz
            suz += u * zz
            svz += v * zz
            cnt += 1
    if not complete or cnt < 3:
        return np.nan, np.nan, np.nan, np.nan, float(cnt), 0.0
    # Solve [[s0, su, sv], [su, suu, suv], [sv, suv, svv]] p = [sz, suz, svz].
    det = (s0 * (suu * svv - suv * suv) - su * (su * svv - suv * sv)
           + sv * (su * suv - suu * sv))
    if det == 0.0:
        return np.nan, np.nan, np.nan, np.nan, float(cnt), 0.0
    c0 = (sz * (suu * svv - suv * suv) - su * (suz * svv - suv * svz)
          + sv * (suz * suv - suu * svz)) / det
    gx = (s0 * (suz * svv - svz * suv) - sz * (su * svv - suv * sv)
          + sv * (su * svz - suz * sv)) / det
    gy = (s0 * (suu * svz - suv * suz) - su * (su * svz - suz * sv)
          + sz * (su * suv - suu * sv)) / det
    worst = 0.0
    for i in range(ilo, ihi + 1):
        ti = i - fi
        for j in range(jlo, jhi + 1):
            tj = j - fj
            if ti * ti + tj * tj > lim:
                continue
            r = grid[i, j] - zref - (c0 + gx * tj * dx + gy * ti * dy)
            if r < 0.0:
                r = -r
            if r > worst:
                worst = r
    return c0 + zref, gx, gy, worst, float(cnt), 1.0


@njit
def footprint_fit_points(grid, x0, y0, dx, dy, xs, ys, radius_m, out):
    """Batch :func:`footprint_fit_point`; ``out[k, :]`` gets the 6-tuple for point ``k``."""
    for k in range(xs.shape[0]):
        r = footprint_fit_point(grid, x0, y0, dx, dy, xs[k], ys[k], radius_m)
        for c in range(6):
            out[k, c] = r[c]

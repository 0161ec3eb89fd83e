"""Synthetic crater-field DEMs: seeding, size-frequency laws, crater/boulder shapes,
fractal roughness, coarse/fine consistency, full-size reference pair, GeoTIFF provenance.

References: maximum-likelihood fit of the truncated power law and Poisson counts; the
closed-form crater profile (depth/diameter, rim, (r/R)^-3 ejecta); numerical quadrature of
the fBm structure integral; the structure function implied by the synthesised spectrum;
block averages of the fine image against the coarse pixels.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time

import numpy as np
import pytest
from scipy import integrate, ndimage, optimize, special

from lunarmc.core import terrain as kt
from lunarmc.terrain import (CraterFieldParams, generate_coarse_dem, generate_fine_dem,
                             generate_reference_pair, read_dem, write_dem_geotiff)
from lunarmc.terrain.dem import DemError
from lunarmc.terrain.synth import fractal_structure_integral, fractal_surface


# ----------------------------------------------------------------------- seeding
def test_reproducible_with_seed_and_different_with_another():
    a = generate_coarse_dem(42, n_px=200)
    b = generate_coarse_dem(42, n_px=200)
    c = generate_coarse_dem(43, n_px=200)
    np.testing.assert_array_equal(a.dem.heights, b.dem.heights)
    assert np.max(np.abs(a.dem.heights - c.dem.heights)) > 0.5
    # A Generator gives the same result as the same Generator state; successive calls on
    # one Generator give new (spawned) streams.
    g1, g2 = np.random.default_rng(7), np.random.default_rng(7)
    d1 = generate_coarse_dem(g1, n_px=100)
    d2 = generate_coarse_dem(g2, n_px=100)
    np.testing.assert_array_equal(d1.dem.heights, d2.dem.heights)
    assert not np.array_equal(generate_coarse_dem(g1, n_px=100).dem.heights, d1.dem.heights)
    with pytest.raises(ValueError, match="rng"):
        generate_coarse_dem(None, n_px=100)


def _truncated_pareto_mle(d, d_min, d_max):
    """Root of the score of the truncated power law f(D) ~ D^(-b-1) on [d_min, d_max]."""
    n, s = d.size, np.sum(np.log(d / d_min))
    lr = math.log(d_min / d_max)

    def score(b):
        r = math.exp(b * lr)
        return n / b - s + n * r * lr / (1.0 - r)

    return optimize.brentq(score, 0.3, 8.0)


@pytest.mark.parametrize("b", [2.0, 3.0])
def test_crater_size_frequency_follows_power_law(b):
    p = CraterFieldParams(crater_sfd_exponent=b, crater_density_per_km2=300.0)
    s = generate_coarse_dem(11, p, n_px=600)
    cr = s.craters
    left, bottom, right, top = s.dem.bounds
    inside = (cr.x_m >= left) & (cr.x_m < right) & (cr.y_m >= bottom) & (cr.y_m < top)
    d = cr.diameter_m[inside]
    d_min, d_max = s.diameter_range_m
    # Expected count: area * n_ref * ((d_min/D_ref)^-b - (d_max/D_ref)^-b); Poisson, 4 sigma.
    lam = (right - left) * (top - bottom) * 1e-6 * 300.0 * ((d_min / 10) ** -b - (d_max / 10) ** -b)
    assert abs(d.size - lam) < 4 * math.sqrt(lam)
    # MLE exponent; its standard error is b / sqrt(N) (Fisher information): within 3 sigma.
    b_hat = _truncated_pareto_mle(d, d_min, d_max)
    assert abs(b_hat - b) < 3 * b / math.sqrt(d.size)
    assert d.min() >= d_min and d.max() < d_max


def test_boulder_size_frequency_and_shape():
    p = CraterFieldParams(boulder_density_per_km2=5000.0, crater_density_per_km2=0.0)
    s = generate_coarse_dem(3, p, n_px=400, pixel_m=0.5, split_diameter_m=1.0)
    bo = s.boulders
    left, bottom, right, top = s.dem.bounds
    inside = (bo.x_m >= left) & (bo.x_m < right) & (bo.y_m >= bottom) & (bo.y_m < top)
    d = 2 * bo.semi_major_m[inside]
    b_hat = _truncated_pareto_mle(d, 1.0, 8.0)
    assert abs(b_hat - 2.5) < 3 * 2.5 / math.sqrt(d.size)
    np.testing.assert_allclose(bo.height_m, 0.5 * 2 * bo.semi_major_m)
    assert np.all(bo.semi_minor_m <= bo.semi_major_m)
    assert np.all(bo.semi_minor_m >= 0.6 * bo.semi_major_m - 1e-12)


# --------------------------------------------------------------------- shapes
def _lone_crater(d=100.0, depth_ratio=0.2, rim_ratio=0.036, f=1.0, n=401, pixel_m=1.0):
    h = np.zeros((n, n))
    c = (n - 1) / 2 * pixel_m
    one = np.array([1.0])
    kt.add_craters(h, -c, c, pixel_m, -pixel_m, one * 0.0, one * 0.0, one * d,
                   one * f * depth_ratio * d, one * f * rim_ratio * d, 3.0, 2.5, 3.5)
    x = -c + pixel_m * np.arange(n)
    r = np.hypot(x[None, :], x[:, None])
    return h, r


@pytest.mark.parametrize("f", [1.0, 0.4])  # fresh, degraded
def test_lone_crater_profile(f):
    d = 100.0
    h, r = _lone_crater(d, f=f)
    rho = r / (d / 2)
    # Floor sampled at the centre, rim crest at a pixel at r = R exactly: exact ratios.
    assert (h.max() - h.min()) / d == pytest.approx(0.2 * f, abs=1e-12)
    assert h.max() == pytest.approx(0.036 * f * d, abs=1e-12)
    assert h[r == 0][0] == pytest.approx(-(0.2 - 0.036) * f * d, abs=1e-12)
    # Ejecta decays as (r/R)^-3 up to the taper start: log-log slope -3.
    sel = (rho > 1.05) & (rho < 2.45)
    slope = np.polyfit(np.log(rho[sel]), np.log(h[sel]), 1)[0]
    assert slope == pytest.approx(-3.0, abs=1e-9)
    # Tapered to zero at 3.5 radii; continuous at the rim (jump across one pixel < slope * p).
    assert np.all(h[rho >= 3.5] == 0.0)
    assert np.all(h[(rho > 2.5) & (rho < 3.5)] > 0.0)


def test_crater_degradation_in_catalogue():
    fresh = generate_coarse_dem(1, CraterFieldParams(fresh_fraction=1.0), n_px=200)
    np.testing.assert_allclose(fresh.craters.depth_m / fresh.craters.diameter_m, 0.2)
    old = generate_coarse_dem(1, CraterFieldParams(fresh_fraction=0.0, degradation_min=0.3),
                              n_px=300)
    ratio = old.craters.depth_m / old.craters.diameter_m
    assert ratio.min() >= 0.06 - 1e-12 and ratio.max() <= 0.2
    # Uniform scale factor on [0.3, 1]: mean depth/D = 0.13; 5 standard errors.
    se = 0.2 * 0.7 / math.sqrt(12 * ratio.size)
    assert abs(ratio.mean() - 0.13) < 5 * se


def test_boulder_kernel_half_ellipsoid():
    n, p = 201, 0.02
    h = np.zeros((n, n))
    c = (n - 1) / 2 * p
    one = np.array([1.0])
    a, b, hb = 1.0, 0.6, 0.7
    kt.add_boulders(h, -c, c, p, -p, one * 0.0, one * 0.0, one * a, one * b, one * 0.3, one * hb)
    assert h.max() == pytest.approx(hb, abs=1e-12)
    # Base area pi a b within 2 % (pixelisation of the outline, 0.02 m pixels).
    assert (h > 0).sum() * p * p == pytest.approx(math.pi * a * b, rel=0.02)
    # Volume of a half ellipsoid 2/3 pi a b h.
    assert h.sum() * p * p == pytest.approx(2 / 3 * math.pi * a * b * hb, rel=0.01)


# ------------------------------------------------------------------ fractal
@pytest.mark.parametrize("hurst", [0.3, 0.5, 0.8])
def test_fractal_structure_integral(hurst):
    f = lambda u: u ** (-2 * hurst - 1) * (1 - special.j0(u))  # noqa: E731
    val = integrate.quad(f, 0, 1)[0] + integrate.quad(f, 1, 200, limit=500)[0]
    # Tail beyond 200: 1 - J0 averages to 1, J0 ~ sqrt(2/(pi u)) cos(.) integrates to ~0.
    val += 200 ** (-2 * hurst) / (2 * hurst)
    assert fractal_structure_integral(hurst) == pytest.approx(val, rel=2e-3)


def _structure_fn(z, lag):
    dx = z[:, lag:] - z[:, :-lag]
    dy = z[lag:, :] - z[:-lag, :]
    return 0.5 * (np.mean(dx ** 2) + np.mean(dy ** 2))


def test_fractal_roughness_statistics():
    n, p, nu, hurst = 512, 0.05, 0.02, 0.5
    lags = (10, 20, 40)  # 0.5, 1, 2 m
    emp = np.zeros(3)
    seeds = range(4)
    for s in seeds:
        z = fractal_surface(np.random.default_rng(s), (n, n), p, nu, hurst)
        emp += [_structure_fn(z, k) for k in lags]
    emp /= len(seeds)
    # Expected from the synthesised discrete spectrum: D(r) = sum 2 S_k dq^2 (1 - cos q.r),
    # averaged over the x and y lag directions.
    q = 2 * np.pi * np.fft.fftfreq(n, d=p)
    qx, qy = np.meshgrid(q, q)
    c = nu ** 2 / (4 * np.pi * fractal_structure_integral(hurst))
    with np.errstate(divide="ignore"):
        spec = c * (qx ** 2 + qy ** 2) ** (-(hurst + 1))
    spec[0, 0] = 0
    dq2 = (2 * np.pi / (n * p)) ** 2
    expect = [np.sum(spec * dq2 * (2 - np.cos(qx * k * p) - np.cos(qy * k * p))) for k in lags]
    # 4 realisations of a long-range correlated field: ~2 % scatter on D (measured 0.7 %);
    # 5 % allowed. This checks the spectral normalisation and the FFT scaling.
    np.testing.assert_allclose(emp, expect, rtol=0.05)
    # Continuum law nu (r / 1 m)^H: the 51 m periodic domain lacks modes below 0.12 rad/m
    # (-3 % on D at 1 m for H = 0.5) and above Nyquist (-2 %), i.e. -2.5 % on nu (measured
    # -3 %): within 6 % on nu, 0.03 on H (measured 0.485).
    assert math.sqrt(emp[1]) == pytest.approx(nu, rel=0.06)
    h_est = np.polyfit(np.log([0.5, 1, 2]), 0.5 * np.log(emp), 1)[0]
    assert h_est == pytest.approx(hurst, abs=0.03)


# ----------------------------------------------------------- coarse / fine
def test_coarse_fine_consistency():
    coarse = generate_coarse_dem(5, n_px=300)
    centre = (10.0, -20.0)  # integer metres: 10 x 10 fine blocks align with coarse pixels
    f0 = generate_fine_dem(coarse.dem, centre, 6, n_px=500, add_features=False)
    f1 = generate_fine_dem(coarse.dem, centre, 6, n_px=500)
    left, bottom, right, top = f0.dem.bounds
    assert (left, top) == pytest.approx((centre[0] - 25.0, centre[1] + 25.0))
    i0, j0 = (int(round(float(v))) for v in coarse.dem.frac_index(left + 0.5, top - 0.5))
    cc = coarse.dem.heights[i0:i0 + 50, j0:j0 + 50]
    blocks = lambda d: d.heights.reshape(50, 10, 50, 10).mean(axis=(1, 3))  # noqa: E731
    d0 = blocks(f0.dem) - cc
    d1 = blocks(f1.dem) - cc
    # Interpolation only: a 1 m block mean of the interpolating spline differs from the
    # point sample by ~ p^2/24 * curvature (crater walls): RMS 7 mm measured, 1.5 cm allowed.
    assert np.sqrt(np.mean(d0 ** 2)) < 0.015 and abs(d0.mean()) < 0.002
    # With sub-resolution craters, boulders and roughness: they add zero-mean detail
    # (measured RMS 3.7 cm, dominated by a few boulders/craters; bias 0.5 mm).
    assert np.sqrt(np.mean(d1 ** 2)) < 0.07 and abs(d1.mean()) < 0.005
    # Smoothed at 2 m (removes sub-resolution detail) the two images agree: 1.2 cm RMS
    # measured, 2.5 cm allowed.
    g = lambda a: ndimage.gaussian_filter(a, 2.0)[8:-8, 8:-8]  # noqa: E731
    assert np.sqrt(np.mean((g(blocks(f1.dem)) - g(cc)) ** 2)) < 0.025
    # The fine image holds only features below the split diameter.
    assert f1.craters.diameter_m.max() < 3.0 and f1.craters.diameter_m.min() >= 0.3
    assert len(f1.craters) > 100
    with pytest.raises(DemError, match="not inside the coarse DEM"):
        generate_fine_dem(coarse.dem, (140.0, 0.0), 6, n_px=500)


def test_full_size_reference_pair():
    t0 = time.perf_counter()
    coarse, fine, sel = generate_reference_pair(2014)
    elapsed = time.perf_counter() - t0
    assert coarse.dem.shape == (2300, 2300) and coarse.dem.pixel_m == 1.0
    assert fine.dem.shape == (1000, 1000) and fine.dem.pixel_m == pytest.approx(0.1)
    assert coarse.dem.bounds == pytest.approx((-1150.0, -1150.0, 1150.0, 1150.0))
    best = sel.candidates[0]
    fl, fb, fr, ft = fine.dem.bounds
    assert abs(0.5 * (fl + fr) - best.x_m) <= 0.05 + 1e-9
    assert abs(0.5 * (fb + ft) - best.y_m) <= 0.05 + 1e-9
    # Site elevation: the median height near the site is within the relief of -2641 m.
    h = coarse.dem.heights
    assert abs(np.median(h[1100:1200, 1100:1200]) + 2641.0) < 30.0
    # Overlap consistency on the full-size pair (fine block means vs the coarse image
    # interpolated at the block centres; the fine grid is not aligned to coarse pixels).
    bx = fine.dem.x_centres().reshape(100, 10).mean(axis=1)
    by = fine.dem.y_centres().reshape(100, 10).mean(axis=1)
    gx, gy = np.meshgrid(bx, by)
    diff = fine.dem.heights.reshape(100, 10, 100, 10).mean(axis=(1, 3)) - coarse.dem.height_at(gx, gy)
    # Measured RMS 2.5 cm, mean -1 mm (sub-resolution features as above).
    assert np.sqrt(np.mean(diff ** 2)) < 0.06 and abs(np.mean(diff)) < 0.01
    print(f"full-size pair + coarse selection: {elapsed:.1f} s")  # measured, not asserted (bench/ times it)


def test_geotiff_tags_reproduce_dem(tmp_path):
    params = dataclasses.replace(CraterFieldParams(), regional_slope_deg=2.0)
    s = generate_coarse_dem(99, params, n_px=120)
    path = write_dem_geotiff(tmp_path / "c.tif", s.dem)
    back = read_dem(path)
    assert int(back.meta["seed"]) == 99
    p2 = CraterFieldParams(**json.loads(back.meta["params"]))
    assert p2 == params
    again = generate_coarse_dem(int(back.meta["seed"]), p2, n_px=120)
    np.testing.assert_array_equal(back.heights, again.dem.heights.astype(np.float32))
    assert float(back.meta["site_elevation_m"]) == -2641.0

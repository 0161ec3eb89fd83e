"""DE421 Chebyshev tables (lunarmc.ephemeris, lunarmc.core.ephem) against jplephem/DE421."""

from __future__ import annotations


import numpy as np
import pytest

from lunarmc.core.ephem import (
    BODY_EARTH,
    BODY_JUPITER,
    BODY_LIBRATION,
    BODY_SUN,
    cheb_position,
    cheb_state,
)
from lunarmc.ephemeris import (
    DE421_END_TDB_S,
    DE421_START_TDB_S,
    build_ephemeris_table,
    jplephem_positions,
)
from lunarmc.timescales import utc_to_tdb_s

T0 = utc_to_tdb_s("2013-12-01T00:00:00")
SPAN_S = 30 * 86400.0
POS_BODIES = (BODY_EARTH, BODY_SUN, BODY_JUPITER)


@pytest.fixture(scope="module")
def table30():
    return build_ephemeris_table(T0, T0 + SPAN_S)


@pytest.fixture(scope="module")
def times():
    rng = np.random.default_rng(20131214)
    return rng.uniform(T0, T0 + SPAN_S, 20000)


def test_layout_and_alignment(table30):
    coef, meta = table30.eph_coef, table30.eph_meta
    assert coef.dtype == np.float64 and coef.flags.c_contiguous
    assert coef.shape[0] == 4 and coef.shape[2] == 3 and coef.shape[3] == 13
    assert meta[1] == 4 * 86400.0 and int(meta[2]) == coef.shape[1]
    # padded outward to whole segments, aligned on DE421 4-day sets (jalpha + k*4 d)
    assert table30.t_start_tdb_s <= T0 and table30.t_end_tdb_s >= T0 + SPAN_S
    k = (table30.t_start_tdb_s - DE421_START_TDB_S) / meta[1]
    assert k == np.round(k)
    assert table30.t_end_tdb_s - (T0 + SPAN_S) < meta[1]
    assert "DE421" in table30.describe()


def test_positions_reproduce_de421_to_roundoff(table30, times):
    # The segments coincide with (or subdivide) every DE421 set, so the re-expansion is exact
    # up to float64 round-off: tolerance 1e-14 |r| (~45 ulp of the largest coordinate;
    # measured ~1e-15 |r|: Earth 6.0e-7 m, Sun 2.1e-4 m, Jupiter 8.5e-4 m).
    for b in POS_BODIES:
        ref = jplephem_positions(times, b, method="exact")
        got = table30.position(b, times)
        tol = 1e-14 * np.max(np.linalg.norm(ref, axis=-1))
        assert np.max(np.abs(got - ref)) < tol, b


def test_positions_vs_jplephem_itself(table30, times):
    # jplephem's own evaluation rounds its time argument ((tdb - jalpha) + tdb2 in days) to
    # 7.3e-12 d = 6.3e-7 s near 2013, so it differs from the exact value by up to
    # |v| * 6.3e-7 s (|v| = 1.1 km/s Earth, 31 km/s Sun, 18 km/s Jupiter wrt Moon): use
    # 2 x that bound; measured 3.8e-4 m, 1.1e-2 m, 6.5e-3 m.
    spacing_s = np.spacing((T0 - DE421_START_TDB_S) / 86400.0 + 40.0) * 86400.0
    for b in POS_BODIES:
        ref = jplephem_positions(times, b, method="jplephem")
        got = table30.position(b, times)
        vmax = np.max(np.linalg.norm(jplephem_positions(times, b, rates=True), axis=-1))
        assert np.max(np.abs(got - ref)) < 2.0 * vmax * spacing_s + 1e-6, b
    # The exact reference must itself agree with jplephem within the same bound
    # (validates its set indexing).
    d = jplephem_positions(times, BODY_SUN) - jplephem_positions(times, BODY_SUN, method="jplephem")
    assert np.max(np.abs(d)) < 2.0 * 3.2e4 * spacing_s


def test_librations_reproduce_de421(table30, times):
    # psi has grown to ~3700 rad by 2013 (float64 spacing 4.5e-13 rad): tolerance
    # 2e-15 * max(1, |angle|) -> 2e-15 rad for phi, theta and 7.5e-12 rad for psi
    # (measured 4.4e-16 rad and 2.7e-12 rad). jplephem's own evaluation (time rounded to
    # 6.3e-7 s, |rates| < 2.7e-6 rad/s) differs by < 2e-12 rad more.
    ref = jplephem_positions(times, BODY_LIBRATION)
    got = table30.position(BODY_LIBRATION, times)
    tol = 2e-15 * np.maximum(1.0, np.max(np.abs(ref), axis=0))
    assert np.all(np.max(np.abs(got - ref), axis=0) < tol)
    ref_jp = jplephem_positions(times, BODY_LIBRATION, method="jplephem")
    assert np.all(np.max(np.abs(got - ref_jp), axis=0) < tol + 2e-12)


def test_rates_vs_analytic_and_finite_difference(table30, times):
    t = times[:500]
    t = t[(t > T0 + 200) & (t < T0 + SPAN_S - 200)]
    h = 100.0
    for b in POS_BODIES + (BODY_LIBRATION,):
        st = table30.state(b, t)
        # analytic derivative of the DE421 sets (chebder). The value round-off (tolerance of
        # the value tests) is amplified at most (ncoef-1)^2 * 2/seg_len by d/dt (Markov's
        # inequality for degree-12 polynomials): Jupiter 8e-6 m/s (measured 1.4e-7 m/s).
        exact = jplephem_positions(t, b, rates=True)
        ref = jplephem_positions(t, b)
        if b == BODY_LIBRATION:
            val_tol = 2e-15 * np.maximum(1.0, np.max(np.abs(ref), axis=0))
        else:
            val_tol = 1e-14 * np.max(np.linalg.norm(ref, axis=-1))
        rate_tol = val_tol * 12**2 * 2.0 / table30.eph_meta[1]
        assert np.all(np.max(np.abs(st[:, 3:] - exact), axis=0) < rate_tol), b
        # central difference of jplephem itself, h = 100 s: truncation h^2/6 |jerk| with
        # |jerk| < |a| n_moon ~ 1e-2 m/s^2 * 2.7e-6 /s -> 5e-5 m/s, plus jplephem's time
        # rounding |v| 6.3e-7 s / (2h) < 1e-4 m/s: tolerance 2e-4 m/s (measured 7.4e-5);
        # librations 1e-13 rad/s (measured 1.1e-14).
        fd = (jplephem_positions(t + h, b, "jplephem") - jplephem_positions(t - h, b, "jplephem")) / (2 * h)
        tol = 1e-13 if b == BODY_LIBRATION else 2e-4
        assert np.max(np.abs(st[:, 3:] - fd)) < tol, b


def test_kernels_direct(table30, times):
    coef, meta = table30.eph_coef, table30.eph_meta
    for t in times[:20]:
        p = cheb_position(coef, meta, BODY_EARTH, t)
        s = cheb_state(coef, meta, BODY_EARTH, t)
        ref = jplephem_positions(np.array([t]), BODY_EARTH)[0]
        assert np.allclose(p, ref, rtol=0, atol=1e-5)
        assert np.allclose(s[:3], p, rtol=0, atol=1e-7)


def test_combination_against_independent_jplephem_path(table30, times):
    # Second, independent construction straight from jplephem's public API: geocentric Sun
    # = sun - earth with earth = emb - moon / (1 + EMRAT) (jplephem's earth_share), then
    # Sun wrt Moon = Sun_geo - moon_geo; Earth wrt Moon = -moon_geo. Tolerance: jplephem's
    # time rounding (see above) -> 2 x 3.2e4 m/s x 6.3e-7 s = 0.04 m.
    import warnings

    import de421

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from jplephem.ephem import Ephemeris

        eph = Ephemeris(de421)
    t = times[:300]
    d = t / 86400.0
    moon = eph.position("moon", 2451545.0, d).T * 1e3
    earth = (eph.position("earthmoon", 2451545.0, d).T - eph.position("moon", 2451545.0, d).T * eph.earth_share) * 1e3
    sun_geo = eph.position("sun", 2451545.0, d).T * 1e3 - earth
    jup_geo = eph.position("jupiter", 2451545.0, d).T * 1e3 - earth
    assert np.max(np.abs(table30.position(BODY_EARTH, t) + moon)) < 1e-3
    assert np.max(np.abs(table30.position(BODY_SUN, t) - (sun_geo - moon))) < 0.04
    assert np.max(np.abs(table30.position(BODY_JUPITER, t) - (jup_geo - moon))) < 0.04


def test_earth_moon_distance_range():
    # Weak sanity: perigee/apogee of the lunar orbit lie within 356,400 - 406,700 km; over
    # 2013 the distance must span most of that range and never leave it.
    tab = build_ephemeris_table(utc_to_tdb_s("2013-01-01"), utc_to_tdb_s("2014-01-01"))
    t = np.linspace(tab.span[0], tab.span[1], 20000)
    d_km = np.linalg.norm(tab.position(BODY_EARTH, t), axis=-1) / 1e3
    assert 356000.0 < d_km.min() < 360000.0 and 404000.0 < d_km.max() < 407000.0
    # Sun: 0.983 - 1.017 AU from the Earth, +/- 0.0026 AU for the Moon's offset
    au = 149597870700.0
    ds = np.linalg.norm(tab.position(BODY_SUN, t), axis=-1) / au
    assert 0.980 < ds.min() and ds.max() < 1.020


def test_sub_segments_and_ncoef():
    # seg_len = 4 d / 2 still aligned: still exact
    tab = build_ephemeris_table(T0, T0 + 3 * 86400.0, seg_len_s=2 * 86400.0)
    t = np.linspace(tab.span[0], tab.span[1], 1000)
    ref = jplephem_positions(t, BODY_EARTH)
    assert np.max(np.abs(tab.position(BODY_EARTH, t) - ref)) < 1e-14 * 4.1e8
    # fewer coefficients: an interpolation, visibly less accurate (must not be exact)
    tab8 = build_ephemeris_table(T0, T0 + 3 * 86400.0, ncoef=8)
    err8 = np.max(np.abs(tab8.position(BODY_EARTH, t) - ref))
    assert err8 > 1e-6


def test_build_is_cached():
    # the same span (in DE421 segments) reuses the fitted coefficients: built once per process
    # (build speed is measured in bench/, not asserted here)
    from lunarmc import ephemeris as E

    a = build_ephemeris_table(T0 + 1e6, T0 + 1e6 + 3 * 86400.0)
    hits = E._build.cache_info().hits
    b = build_ephemeris_table(T0 + 1e6, T0 + 1e6 + 3 * 86400.0)
    assert E._build.cache_info().hits == hits + 1
    t = T0 + 1e6 + np.linspace(0.0, 3 * 86400.0, 5)
    assert np.array_equal(a.position(BODY_EARTH, t), b.position(BODY_EARTH, t))


def test_errors():
    with pytest.raises(ValueError, match="1850"):
        build_ephemeris_table(utc_to_tdb_s("1850-01-01"), utc_to_tdb_s("1850-01-05"))
    with pytest.raises(ValueError, match="2060-01-05"):
        build_ephemeris_table(utc_to_tdb_s("2060-01-01"), utc_to_tdb_s("2060-01-05"))
    with pytest.raises(ValueError, match="before"):
        build_ephemeris_table(T0 + 10, T0)
    with pytest.raises(ValueError, match="seg_len_s"):
        build_ephemeris_table(T0, T0 + 10, seg_len_s=3 * 86400.0)
    with pytest.raises(ValueError, match="ncoef"):
        build_ephemeris_table(T0, T0 + 10, ncoef=1)
    tab = build_ephemeris_table(T0, T0 + 86400.0)
    with pytest.raises(ValueError, match="coverage"):
        tab.state(BODY_EARTH, T0 + 30 * 86400.0)
    with pytest.raises(ValueError, match="body"):
        tab.state(7, T0)
    assert DE421_START_TDB_S < 0 < DE421_END_TDB_S

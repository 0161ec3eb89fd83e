"""Composed force model (lunarmc.core.forces / lunarmc.forces) against an independent numpy
implementation of the same model, finite differences, and the config schema."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from lunarmc import constants as K
from lunarmc.core import forces as cf
from lunarmc.errors import InputError
from lunarmc.forces import (ForceModelConfig, accel_mci, accel_mci_numpy, force_model_describe,
                            make_work, needs_ephemeris, pack_force_model, with_anomaly)

T0 = 440294467.1834419  # 2013-12-14T12:00:00 UTC, TDB s past J2000
NONE = dict(earth=False, sun=False, jupiter=False, srp=False, earth_shadow=False)


@pytest.fixture(scope="module")
def table():
    from lunarmc.ephemeris import build_ephemeris_table

    return build_ephemeris_table(T0 - 86400.0, T0 + 3 * 86400.0)


@pytest.fixture(scope="module")
def field():
    from lunarmc.gravity.io import builtin_low_degree_field

    return builtin_low_degree_field()


@pytest.fixture(scope="module")
def mascons():
    # three point masses 50-100 km below the surface, GM ~ 1e-6 of the Moon (PA frame)
    dirs = np.array([[0.5, 0.6, 0.62], [-0.3, 0.9, 0.3], [0.8, -0.2, -0.56]])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    radii = K.R_MOON_SPHERE_M - np.array([50e3, 80e3, 100e3])
    gms = K.GM_MOON_M3PS2 * np.array([2e-6, 1e-6, 1.5e-6])
    return np.column_stack([dirs * radii[:, None], gms])


def _states(n, seed=11):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        r = (K.R_MOON_SPHERE_M + rng.uniform(10e3, 500e3)) * u
        v = rng.normal(size=3) * 1000.0
        t = T0 + rng.uniform(0.0, 2 * 86400.0)
        out.append((t, r, v))
    return out


TERMS = {
    "earth": dict(earth=True),
    "sun": dict(sun=True),
    "jupiter": dict(jupiter=True),
    "srp_moon_shadow": dict(srp=True),
    "srp_earth_shadow": dict(srp=True, earth_shadow=True),
    "relativity": dict(relativity=True),
    "tide": dict(tide=True),
    "drag": dict(drag=True, rho_scale_height_m=60e3),
    "mascons": dict(mascons=True),
}


@pytest.mark.parametrize("rotation", ["de421", "uniform", "none"])
def test_gravity_and_rotation_vs_numpy(rotation, table, field):
    # Degree-2 field (C20, C21, S21, C22, S22 of the built-in field) through the SH kernel
    # and the MCI<->PA rotation, against the numpy closed-form quadratic potential with
    # numpy-composed rotation matrices. Agreement at round-off of the total (~1e-16 of
    # 1.3 m/s^2); the degree-2 part alone is ~1e-4 m/s^2, so 1e-14 relative still tests it
    # to 1e-10 of itself.
    cfg = ForceModelConfig(rotation=rotation, w0_rad=0.7, **NONE)
    fa = pack_force_model(cfg, gravity_field=field, ephemeris_table=table, nmax=2)
    central = dataclasses.replace(cfg, nmax=0)
    fa0 = pack_force_model(central, gravity_field=field, ephemeris_table=table)
    for t, r, v in _states(20):
        a = accel_mci(t, r, v, fa)
        b = accel_mci_numpy(t, r, v, fa)
        assert np.linalg.norm(a - b) < 1e-14 * np.linalg.norm(a)
        nonc = a - accel_mci(t, r, v, fa0)
        assert np.linalg.norm(nonc) > 1e-6 * np.linalg.norm(a)  # the test sees the field
    # uniform rotation at W = 0 equals the non-rotating model
    fu = pack_force_model(dataclasses.replace(cfg, rotation="uniform", w0_rad=0.0),
                          gravity_field=field, nmax=2, ephemeris_table=table)
    fn = pack_force_model(dataclasses.replace(cfg, rotation="none"), gravity_field=field, nmax=2,
                          ephemeris_table=table)
    r, v = np.array([1.8e6, 0.4e6, 0.3e6]), np.array([0.0, 1600.0, 0.0])
    assert np.array_equal(accel_mci(0.0, r, v, fu), accel_mci(0.0, r, v, fn))


@pytest.mark.parametrize("term", list(TERMS))
def test_each_term_vs_numpy(term, table, field, mascons):
    # Each switch on its own: the term = accel(with) - accel(gravity only), numba vs the
    # independent numpy implementation. Bound 1e-9 of the term plus 2e-15 m/s^2 for the
    # cancellation of the 1.3 m/s^2 central term in the subtraction.
    base = ForceModelConfig(rotation="de421", **NONE)
    cfg = dataclasses.replace(base, **TERMS[term])
    kw = dict(gravity_field=field, ephemeris_table=table, nmax=2, mascons=mascons)
    fa = pack_force_model(cfg, **kw)
    fa0 = pack_force_model(base, **kw)
    n_nonzero = 0
    for t, r, v in _states(25):
        mass = 950.0
        term_nb = accel_mci(t, r, v, fa, mass) - accel_mci(t, r, v, fa0, mass)
        term_np = accel_mci_numpy(t, r, v, fa, mass) - accel_mci_numpy(t, r, v, fa0, mass)
        assert np.linalg.norm(term_nb - term_np) < 1e-9 * np.linalg.norm(term_np) + 2e-15
        n_nonzero += np.linalg.norm(term_np) > 0
    assert n_nonzero >= 10  # SRP: some states are in shadow, most are not


def test_all_terms_and_grad_acceleration(table, field, mascons):
    cfg = ForceModelConfig(relativity=True, tide=True, drag=True, mascons=True)
    fa = pack_force_model(cfg, gravity_field=field, ephemeris_table=table, nmax=2, mascons=mascons)
    work = make_work(fa)
    for t, r, v in _states(10):
        a = accel_mci(t, r, v, fa, 1100.0)
        b = accel_mci_numpy(t, r, v, fa, 1100.0)
        assert np.linalg.norm(a - b) < 1e-14 * np.linalg.norm(a)
        g = cf.accel_mci_grad(t, *r, *v, 1100.0, fa, work)
        assert np.linalg.norm(np.array(g[:3]) - a) < 1e-14 * np.linalg.norm(a)


def _grad_fd(fa, t, r, v, h=1.0):
    work = make_work(fa)
    J = np.empty((3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = h
        ap = np.array(cf.accel_mci(t, *(r + d), *v, 1000.0, fa, work))
        am = np.array(cf.accel_mci(t, *(r - d), *v, 1000.0, fa, work))
        J[:, j] = (ap - am) / (2 * h)
    return J


def test_gradient_vs_finite_differences(table, field, mascons):
    # Full model; the gradient holds SH, mascons, third bodies and tide, and neglects the
    # SRP, relativity and drag partials (< 1e-14 s^-2 against ~1e-6 s^-2). Central FD with
    # h = 1 m: truncation (h/r)^2 ~ 3e-13, round-off eps |a| / h ~ 3e-16 s^-2 ~ 3e-10 relative.
    n = min(field.nmax, 8)
    cfg = ForceModelConfig(relativity=True, tide=True, drag=True, mascons=True)
    fa = pack_force_model(cfg, gravity_field=field, ephemeris_table=table, nmax=n, mascons=mascons)
    work = make_work(fa)
    for t, r, v in _states(8, seed=5):
        g = cf.accel_mci_grad(t, *r, *v, 1000.0, fa, work)
        xx, xy, xz, yy, yz, zz = g[3:]
        G = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        J = _grad_fd(fa, t, r, v)
        assert np.max(np.abs(G - J)) < 1e-7 * np.max(np.abs(G))


def test_pack_errors(table, field):
    with pytest.raises(InputError, match="degree"):
        pack_force_model(ForceModelConfig(**NONE, rotation="none"), gravity_field=field,
                         nmax=field.nmax + 1)
    with pytest.raises(InputError, match="ephemeris"):
        pack_force_model(ForceModelConfig(), gravity_field=field)
    with pytest.raises(InputError, match="mascons"):
        pack_force_model(ForceModelConfig(mascons=True), gravity_field=field, ephemeris_table=table)
    with pytest.raises(InputError, match="mascons"):
        pack_force_model(ForceModelConfig(), gravity_field=field, ephemeris_table=table,
                         mascons=np.zeros((3, 3)))
    with pytest.raises(InputError, match="rotation"):
        ForceModelConfig(rotation="iau")
    with pytest.raises(InputError, match="area_m2"):
        ForceModelConfig(area_m2=-1.0)
    # a span builds the table on demand
    fa = pack_force_model(ForceModelConfig(), gravity_field=field, nmax=2,
                          t_span_tdb_s=(T0, T0 + 3600.0))
    assert fa.eph_meta[0] <= T0 and fa.eph_meta[0] + fa.eph_meta[1] * fa.eph_meta[2] >= T0 + 3600


def test_from_switches_default_config(field, table):
    import yaml

    cfg_path = Path(__file__).resolve().parents[1] / "config" / "default.yaml"
    if not cfg_path.exists():
        pytest.skip("config/default.yaml not present")
    forces = yaml.safe_load(cfg_path.read_text())["forces"]
    truth = ForceModelConfig.from_switches(forces["truth"], {"mass_kg": 2400.0, "area_m2": 8.0,
                                                            "cr": 1.3, "cd": 2.2})
    onboard = ForceModelConfig.from_switches(forces["onboard"])
    assert truth.sun and truth.srp and truth.rotation == "de421"
    assert not onboard.srp and needs_ephemeris(onboard)
    with pytest.raises(InputError, match="unknown key"):
        ForceModelConfig.from_switches({"earth": True, "moon": True})
    with pytest.raises(InputError, match="unknown field"):
        ForceModelConfig.from_switches({}, nmx=3)
    fa = pack_force_model(truth, gravity_field=field, ephemeris_table=table, nmax=2)
    d = force_model_describe(fa, gravity_field=field, ephemeris_table=table, config=truth)
    assert d["third_bodies"] == ["earth", "sun", "jupiter"]
    assert d["srp"]["area_m2"] == 8.0 and d["srp"]["cr"] == 1.3
    assert d["gravity"]["degree"] == 2 and d["rotation"] == "de421"
    assert d["relativity"] is bool(forces["truth"]["relativity"])
    assert d["ephemeris"] is not None
    import json

    json.dumps(d)  # serialisable
    d0 = force_model_describe(pack_force_model(ForceModelConfig(**NONE, rotation="none"),
                                               gravity_field=field, nmax=0))
    assert d0["ephemeris"] is None and d0["srp"] is None and d0["third_bodies"] == []


def test_srp_uses_mass_and_sun_distance(table, field):
    # SRP in the composed model scales as 1/m and, in full sun, has magnitude
    # P (AU/d)^2 Cr A/m with d from the ephemeris (checked against the numpy Sun position).
    cfg = ForceModelConfig(srp=True, earth=False, sun=False, jupiter=False, earth_shadow=False)
    base = dataclasses.replace(cfg, srp=False)
    fa = pack_force_model(cfg, gravity_field=field, ephemeris_table=table, nmax=0)
    fa0 = pack_force_model(base, gravity_field=field, ephemeris_table=table, nmax=0)
    t = T0 + 1000.0
    sun = table.position(1, t)
    r = -2.0e6 * sun / np.linalg.norm(sun)  # anti-Sun side ... in shadow
    r_lit = 2.0e6 * sun / np.linalg.norm(sun)  # sub-solar side: full sun
    v = np.zeros(3)
    assert np.linalg.norm(accel_mci(t, r, v, fa) - accel_mci(t, r, v, fa0)) == 0.0
    a1 = accel_mci(t, r_lit, v, fa, 1000.0) - accel_mci(t, r_lit, v, fa0, 1000.0)
    a2 = accel_mci(t, r_lit, v, fa, 2000.0) - accel_mci(t, r_lit, v, fa0, 2000.0)
    d = np.linalg.norm(r_lit - sun)
    expected = K.SRP_1AU_NPM2 * (K.AU_M / d) ** 2 * 1.3 * 8.0 / 1000.0
    # 1e-7: the subtraction of the 1.2 m/s^2 central term leaves ~2e-16 m/s^2 on 5e-8 m/s^2
    assert abs(np.linalg.norm(a1) / expected - 1) < 1e-7
    assert abs(np.linalg.norm(a2) / (expected / 2) - 1) < 1e-7
    assert math.isclose(float(a1 @ sun) / (np.linalg.norm(a1) * np.linalg.norm(sun)), -1.0,
                        abs_tol=1e-7)


# ---------------------------------------------------------------------------- per-run anomaly
def _anomaly_coefficients(n, seed=3, size=1e-6):
    rng = np.random.default_rng(seed)
    dC = np.tril(size * rng.standard_normal((n + 1, n + 1)))
    dS = np.tril(size * rng.standard_normal((n + 1, n + 1)))
    dS[:, 0] = 0.0
    return dC, dS


def test_anomaly_term_vs_numpy_and_folded_field(table, field, mascons):
    """The anomaly term (point masses + dC, dS) of with_anomaly: (a) degree <= 2 anomaly and
    mascons against the independent numpy closed form (1e-9 of the term + 2e-15 m/s^2, as
    the other terms); (b) a degree-8 anomaly equals the field with the anomaly folded into its
    coefficients (C + dC): same kernel, other composition; 1e-13 of the 1.3 m/s^2 total;
    (c) without anomaly the packed model is unchanged bit for bit, and the nominal
    arrays are shared, not copied."""
    base = ForceModelConfig(rotation="de421", **NONE)
    fa0 = pack_force_model(base, gravity_field=field, ephemeris_table=table, nmax=2)
    dC, dS = _anomaly_coefficients(2)
    fa = with_anomaly(fa0, mascons, dC, dS)
    assert fa.C is fa0.C and fa.flags[cf.F_ANOM_NMAX] == 2 and fa.flags[cf.F_MASCONS] == 1
    for t, r, v in _states(20):
        term_nb = accel_mci(t, r, v, fa) - accel_mci(t, r, v, fa0)
        term_np = accel_mci_numpy(t, r, v, fa) - accel_mci_numpy(t, r, v, fa0)
        assert np.linalg.norm(term_nb - term_np) < 1e-9 * np.linalg.norm(term_np) + 2e-15
        assert np.linalg.norm(term_np) > 1e-7
    # (b) folded into the coefficients, degree 8
    fa8 = pack_force_model(base, gravity_field=field, ephemeris_table=table, nmax=8)
    dC8, dS8 = _anomaly_coefficients(8, seed=4)
    folded = dataclasses.replace(field, C=field.C + dC8, S=field.S + dS8)
    fb = pack_force_model(base, gravity_field=folded, ephemeris_table=table, nmax=8)
    fan = with_anomaly(fa8, None, dC8, dS8)
    for t, r, v in _states(20, seed=8):
        a = accel_mci(t, r, v, fan)
        assert np.linalg.norm(a - accel_mci(t, r, v, fb)) < 1e-13 * np.linalg.norm(a)
    # (c) no anomaly: identical to the nominal model
    f_none = with_anomaly(fa8)
    assert f_none.flags[cf.F_ANOM_NMAX] == -1 and f_none.flags[cf.F_MASCONS] == 0
    for t, r, v in _states(5, seed=9):
        assert np.array_equal(accel_mci(t, r, v, f_none), accel_mci(t, r, v, fa8))
    # an anomaly above the nominal degree enlarges the recursion table and the work buffer
    dC20, dS20 = _anomaly_coefficients(20)
    f20 = with_anomaly(fa8, None, dC20, dS20)
    assert int(f20.sh_coef[0]) >= 23 and int(f20.flags[cf.F_WORK_SIZE]) > int(fa8.flags[cf.F_WORK_SIZE])
    d = force_model_describe(f20)
    assert d["anomaly_degree"] == 20 and force_model_describe(fa8)["anomaly_degree"] is None


def test_anomaly_gradient_vs_finite_differences(table, field, mascons):
    """accel_mci_grad holds the anomaly's gradient (mascons + a degree-20 dC, dS): against
    central differences of accel_mci, h = 1 m, 1e-7 of the largest entry (as the full model)."""
    cfg = ForceModelConfig(relativity=True, tide=True, drag=True)
    fa0 = pack_force_model(cfg, gravity_field=field, ephemeris_table=table, nmax=8)
    dC, dS = _anomaly_coefficients(20, size=1e-5)
    fa = with_anomaly(fa0, mascons, dC, dS)
    work = make_work(fa)
    for t, r, v in _states(6, seed=6):
        g = cf.accel_mci_grad(t, *r, *v, 1000.0, fa, work)
        assert np.linalg.norm(np.array(g[:3]) - accel_mci(t, r, v, fa)) < 1e-14 * np.linalg.norm(g[:3])
        xx, xy, xz, yy, yz, zz = g[3:]
        G = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        J = _grad_fd(fa, t, r, v)
        assert np.max(np.abs(G - J)) < 1e-7 * np.max(np.abs(G))
        # the anomaly's part of the gradient is seen (not below the tolerance)
        g0 = cf.accel_mci_grad(t, *r, *v, 1000.0, fa0, make_work(fa0))
        assert np.max(np.abs(np.array(g[3:]) - np.array(g0[3:]))) > 1e-4 * np.max(np.abs(G))


def test_with_anomaly_errors(table, field):
    fa0 = pack_force_model(ForceModelConfig(**NONE, rotation="none"), gravity_field=field, nmax=2)
    with pytest.raises(InputError, match="both dC and dS"):
        with_anomaly(fa0, None, np.zeros((3, 3)), None)
    with pytest.raises(InputError, match="square"):
        with_anomaly(fa0, None, np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(InputError, match="finite"):
        with_anomaly(fa0, None, np.full((3, 3), np.nan), np.zeros((3, 3)))
    with pytest.raises(InputError, match="mascons"):
        with_anomaly(fa0, np.zeros((2, 3)))

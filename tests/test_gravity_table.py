"""The corridor table of the truth SH field against the exact Pines sum (and the descents
flown with it against the exact model).

Reference: :func:`lunarmc.core.harmonics.sh_accel` (the exact sum, itself verified against
scipy's ``lpmv`` formula in ``test_gravity_harmonics.py``) at random points of the table's
box. Bound: the default grid (2 km along, 2 km across, 1 km in radius) reproduces the
non-central part of the LP165P degree-50 field to max 9.7e-11 m/s^2 over the box of the
default descent (20,000 random points, measured; |delta_a| up to 3.9e-3 m/s^2, so 2.5e-8
relative); the test allows 3e-10 m/s^2 (3x). With the built-in degree-8 field (no data
files) the error is smaller still. Rounding is not at stake (errors 1e-10 vs 1e-19).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from lunarmc.core import descent as kd
from lunarmc.core import forces as cf
from lunarmc.core import gravity_table as kg
from lunarmc.core.harmonics import sh_accel
from lunarmc.descent import gravity_table as pgt

from conftest import load_cfg

BOUND_MPS2 = 3e-10


@pytest.fixture(scope="module")
def table(def_setup):
    from lunarmc.descent.simulate import simulate

    res = simulate(def_setup, record=True)
    rows = res.rows
    fa = def_setup.truth.force_arrays
    gt = pgt.build_gravity_table(fa, rows[:, kd.R_T], rows[:, kd.R_X:kd.R_X + 3])
    return def_setup, fa, gt, rows


@numba.njit(cache=False)
def _errors(meta, grid, pts, fa, work):
    out = np.empty((pts.shape[0], 3))
    p = fa.params
    f = fa.flags
    for i in range(pts.shape[0]):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        ok, dx, dy, dz = kg.table_delta(x, y, z, meta, grid)
        ax, ay, az = sh_accel(x, y, z, p[cf.P_GM_MOON], p[cf.P_R_REF], fa.C, fa.S, f[cf.F_NMAX], f[cf.F_MMAX],
                              fa.sh_coef, work)
        r2 = x * x + y * y + z * z
        k = -meta[kg.M_GM] / (r2 * math.sqrt(r2))
        out[i, 0] = 1.0 if ok else 0.0
        out[i, 1] = math.sqrt((k * x + dx - ax) ** 2 + (k * y + dy - ay) ** 2 + (k * z + dz - az) ** 2)
        out[i, 2] = math.sqrt((ax - k * x) ** 2 + (ay - k * y) ** 2 + (az - k * z) ** 2)
    return out


def _box_points(gt, n, seed=1):
    meta, grid = gt.meta, gt.grid
    rng = np.random.default_rng(seed)
    q = meta[kg.M_Q0] + meta[kg.M_DQ] * rng.uniform(1, grid.shape[0] - 2, n)
    s = meta[kg.M_S0] + meta[kg.M_DS] * rng.uniform(1, grid.shape[1] - 2, n)
    r = meta[kg.M_R0] + meta[kg.M_DR] * rng.uniform(1, grid.shape[2] - 2, n)
    c = np.sqrt(1 - s * s) / np.sqrt(1 + q * q)
    e1, e2, en = meta[kg.M_E1:kg.M_E1 + 3], meta[kg.M_E2:kg.M_E2 + 3], meta[kg.M_EN:kg.M_EN + 3]
    d = c[:, None] * (e1[None] + q[:, None] * e2[None]) + s[:, None] * en[None]
    return r[:, None] * d


def test_table_error_bound_over_the_box(table):
    _, fa, gt, _ = table
    pts = _box_points(gt, 5000)
    e = _errors(gt.meta, gt.grid, pts, fa, np.empty(int(fa.flags[cf.F_WORK_SIZE])))
    assert e[:, 0].all()                       # every point of the box is tabulated
    assert e[:, 2].max() > 1e-5                # the non-central field is there (J2 alone ~4e-4 m/s^2)
    assert e[:, 1].max() <= BOUND_MPS2, e[:, 1].max()


def test_table_covers_the_nominal_flight(table):
    _, fa, gt, rows = table
    p = np.array([np.array(cf._rotation_if_needed(float(t), fa)).reshape(3, 3) @ r
                  for t, r in zip(rows[:, kd.R_T], rows[:, kd.R_X:kd.R_X + 3])])
    assert all(kg.table_delta(x, y, z, gt.meta, gt.grid)[0] for x, y, z in p)


def test_off_or_outside_is_bit_identical_to_accel_mci(table):
    setup, fa, gt, rows = table
    work = np.empty(int(fa.flags[cf.F_WORK_SIZE]))
    off = kg.GravityTable(gt.meta.copy(), gt.grid)
    off.meta[kg.M_ON] = 0.0
    t = float(rows[0, kd.R_T])
    x = rows[0, kd.R_X:kd.R_X + 7]
    far = x.copy()
    far[:3] *= 1.2                              # ~350 km up: outside the box
    for state, tab in ((x, off), (far, gt)):
        a = cf.accel_mci(t, *state[:6], state[6], fa, work)
        b = kg.accel_mci_table(t, *state[:6], state[6], fa, work, tab)
        assert a == b
    # inside: the table, close to the exact model
    a = np.array(cf.accel_mci(t, *x[:6], x[6], fa, work))
    b = np.array(kg.accel_mci_table(t, *x[:6], x[6], fa, work, gt))
    assert 0.0 < np.linalg.norm(a - b) <= BOUND_MPS2


def test_mascons_are_evaluated_exactly(table):
    """A per-run term of the packed model (point mascons) is not in the table: table + mascons
    minus table alone equals the exact model's mascon contribution (to rounding)."""
    _, fa, gt, rows = table
    work = np.empty(int(fa.flags[cf.F_WORK_SIZE]))
    t = float(rows[100, kd.R_T])
    x = rows[100, kd.R_X:kd.R_X + 7]
    flags = fa.flags.copy()
    flags[cf.F_MASCONS] = 1
    r = np.array(cf._rotation_if_needed(t, fa)).reshape(3, 3) @ x[:3]
    masc = np.array([[*(0.97 * r), 2e8], [*(0.99 * r + 3e4), -1e8]])     # two masses below the lander
    fm = fa._replace(flags=flags, mascons=masc)
    d_exact = np.subtract(cf.accel_mci(t, *x[:6], x[6], fm, work), cf.accel_mci(t, *x[:6], x[6], fa, work))
    d_table = np.subtract(kg.accel_mci_table(t, *x[:6], x[6], fm, work, gt),
                          kg.accel_mci_table(t, *x[:6], x[6], fa, work, gt))
    assert np.linalg.norm(d_exact) > 1e-6
    assert np.allclose(d_table, d_exact, rtol=1e-9, atol=1e-15)


def test_anomaly_coefficients_are_evaluated_exactly(table):
    """The per-run coefficient anomaly (dC, dS of :func:`lunarmc.forces.with_anomaly`) is not in
    the table either: table + anomaly minus table alone equals the exact model's anomaly
    contribution (to rounding; the two paths add the same anomaly term to different nominal
    fields)."""
    from lunarmc.forces import make_work, with_anomaly

    _, fa, gt, rows = table
    t = float(rows[100, kd.R_T])
    x = rows[100, kd.R_X:kd.R_X + 7]
    n = 20
    rng = np.random.default_rng(3)
    dC = np.tril(rng.normal(0.0, 1e-7, (n + 1, n + 1)))
    dS = np.tril(rng.normal(0.0, 1e-7, (n + 1, n + 1)))
    dC[:2] = 0.0
    dS[:2] = 0.0
    dS[:, 0] = 0.0
    fm = with_anomaly(fa, dC=dC, dS=dS)
    work = make_work(fm)
    d_exact = np.subtract(cf.accel_mci(t, *x[:6], x[6], fm, work), cf.accel_mci(t, *x[:6], x[6], fa, work))
    d_table = np.subtract(kg.accel_mci_table(t, *x[:6], x[6], fm, work, gt),
                          kg.accel_mci_table(t, *x[:6], x[6], fa, work, gt))
    assert np.linalg.norm(d_exact) > 1e-6
    assert np.allclose(d_table, d_exact, rtol=1e-9, atol=1e-15)


def test_table_path_knows_the_packed_force_model(def_setup):
    """The table path adds every lunar term of forces._gravity_pa but the SH sum (today: the
    per-run anomaly, mascons and dC/dS). If the packed model gains a field, flag or parameter (a new per-run gravity
    term), the Monte Carlo adapter flies without the table; this test then fails to say that
    core/gravity_table.gravity_pa_table must be taught the new term."""
    fa = def_setup.truth.force_arrays
    assert tuple(fa._fields) == kg.KNOWN_FORCE_FIELDS
    assert fa.flags.shape[0] == kg.KNOWN_N_FLAGS == cf.N_FLAGS
    assert fa.params.shape[0] == kg.KNOWN_N_PARAMS == cf.N_PARAMS


def test_settings_validation():
    from lunarmc.errors import ConfigError

    assert pgt.table_settings({}).enabled is True
    assert pgt.table_settings({"descent": {"truth_gravity_table": {"enabled": False}}}).enabled is False
    with pytest.raises(ConfigError, match="descent.truth_gravity_table.along_spacing_m"):
        pgt.table_settings({"descent": {"truth_gravity_table": {"along_spacing_m": 0}}})
    with pytest.raises(ConfigError, match="descent.truth_gravity_table.enabled"):
        pgt.table_settings({"descent": {"truth_gravity_table": {"enabled": "yes"}}})


@pytest.mark.slow
def test_monte_carlo_runs_with_the_table_match_the_exact_model():
    """Ten dispersed perfect-navigation descents with the table and with the exact sum: same
    statuses, landing points within 0.1 mm, fuel within 1e-5 kg, touchdown speeds within
    1e-5 m/s (the table's 1e-10 m/s^2 error propagates to <= 1.5e-5 m and 5.5e-8 m/s over
    550 s; measured on 30 runs: <= 2e-7 m, 4e-8 kg, 5e-9 m/s, against spreads of 2 mm for
    the landing point with perfect navigation, 3.6 kg for the fuel, 0.11 m/s)."""
    from lunarmc.descent import montecarlo as dmc
    from lunarmc.mc import runner
    from lunarmc.mc.seeding import seed_sequence_from_seed

    out = {}
    for on in (False, True):
        cfg = load_cfg("default.yaml", [f"descent.truth_gravity_table.enabled={'true' if on else 'false'}"])
        sc = runner.get_scenario(cfg, "descent_dispersed")
        scfg = runner.scenario_config(cfg, sc)
        dmc.cached_setup(scfg, terrain=None)
        ctx = dmc.prepare(scfg, sc)
        inputs, srcs, _ = runner.sample_runs(scfg, sc, list(range(10)))
        items = [(int(r["run_id"]), r, seed_sequence_from_seed(int(r["seed"])), srcs[k])
                 for k, r in enumerate(inputs.to_dict("records"))]
        out[on] = dmc.run_many(ctx, items)
        dmc.clear_cache()
    assert [r["status"] for r in out[True]] == [r["status"] for r in out[False]]
    tol = {"landing_east_m": 1e-4, "landing_north_m": 1e-4, "fuel_kg": 1e-5, "duration_s": 1e-4,
           "touchdown_vertical_speed_mps": 1e-5, "touchdown_horizontal_speed_mps": 1e-5}
    differs = False
    for a, b in zip(out[False], out[True]):
        for m, t in tol.items():
            x, y = a["metrics"][m], b["metrics"][m]
            if math.isnan(x):
                assert math.isnan(y)
                continue
            assert abs(x - y) <= t, (m, x, y)
            differs |= x != y
    assert differs            # the table was used (else this compares the exact model with itself)

"""Ground orbit determination of the rendezvous (lunarmc.navigation.orbit_determination)
in the Monte Carlo loop (lunarmc.rendezvous.montecarlo).

References: the SNC process noise against the numerical integral of white acceleration
noise through the double integrator; the linearised execution-error covariance against
a Monte Carlo of the exact (rotation) execution model; the filter's covariance against
its actual errors over seeded ensembles (NEES and 3-sigma containment, chi-square bounds)."""

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.stats import chi2

from lunarmc.config import load_config
from lunarmc.errors import ConfigError
from lunarmc.mc.samplers import sample_inputs
from lunarmc.mc.seeding import seed_sequence_from_seed
from lunarmc.navigation.orbit_determination import ODSettings, execution_covariance, snc_q
from lunarmc.rendezvous import montecarlo as M

N_RUNS = 20  # issue 5: NEES over >= 20 seeded runs
MISMATCHES = ("gravity_field_truncation", "third_body_earth", "third_body_sun", "third_body_jupiter", "srp",
              "relativity", "solid_tide", "exosphere_drag")


class _Sc:
    navigation = "filter"


@pytest.fixture(scope="module")
def setup():
    cfg = load_config("config/default.yaml")
    ctx = M.prepare(cfg, _Sc())
    srcs = M.sources(cfg)
    inputs = sample_inputs(srcs, list(range(N_RUNS)), 20201203, "rendezvous/od-test").to_dict("records")
    return ctx, srcs, inputs


def _ensemble(setup, mismatch_on: bool):
    """The runs with the default models, or (``mismatch_on`` False) with truth = onboard: every
    mismatch off and no per-run gravity anomaly (mascon draws zero, the coefficient source off)."""
    import dataclasses

    ctx, srcs, inputs = setup
    if not mismatch_on:
        srcs = [dataclasses.replace(s, enabled=False) if s.kind == "field" else s for s in srcs]
    out = []
    for row in inputs:
        row = dict(row)
        if not mismatch_on:
            row.update({m: False for m in MISMATCHES})
            row.update({c: 0.0 for c in row if c.startswith(("mascon_mass_scale.", "mascon_position."))})
        res = M.simulate_run(ctx, row, seed_sequence_from_seed(int(row["seed"])), srcs, navigation="filter",
                             keep_details=True)
        assert res["status"] == "ok", res["reason"]
        out.append(res)
    return out


def test_snc_q_matches_the_integral_of_white_noise():
    """Q = int_0^dt Phi(s) G q G^T Phi(s)^T ds with Phi = [[I, s I], [0, I]], G = [0; I]
    (scipy quad_vec, relative error < 1e-10)."""
    q, dt = 3.7e-7, 240.0

    def f(s):
        Phi = np.block([[np.eye(3), s * np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
        G = np.vstack([np.zeros((3, 3)), np.eye(3)])
        return (Phi @ G * q @ G.T @ Phi.T).ravel()

    ref, _ = integrate.quad_vec(f, 0.0, dt, epsrel=1e-12)
    assert np.allclose(snc_q(dt, q).ravel(), ref, rtol=1e-10, atol=0.0)


def test_execution_covariance_against_sampling():
    """Linearised covariance of dv_exec - dv_cmd against 200000 draws of the exact model
    (scipy Rotation.from_rotvec, independent of the adapter's Rodrigues formula, which is
    itself checked against it on a few draws): sampling error of a variance
    sqrt(2/N) = 0.3 %, linearisation error theta^2 ~ 1e-4: entries within 2 % of the
    largest."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(11)
    dv = np.array([-22.8, 7.9, 0.4])
    rows = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    s_s, s_b, s_p = 0.01, 0.02, np.array([0.5, 0.4, 0.3]) * math.pi / 180
    C = execution_covariance(dv, rows, s_s, s_b, s_p)
    n = 200000
    sc = rng.normal(0, s_s, n)
    bi = rng.normal(0, s_b, n)
    th = rng.normal(0, 1, (n, 3)) * s_p
    e = dv / np.linalg.norm(dv)
    mag = dv[None] * (1 + sc[:, None]) + bi[:, None] * e[None]
    d = Rotation.from_rotvec(th @ rows).apply(mag) - dv  # theta_mci = rows^T theta_rtn
    emp = np.cov(d.T)
    assert np.max(np.abs(emp - C)) < 0.02 * np.max(np.abs(C))
    for i in range(5):
        assert np.allclose(M._executed(dv, rows, sc[i], bi[i], th[i]), d[i] + dv, rtol=0, atol=1e-12)


def test_od_consistent_when_the_onboard_model_is_exact(setup):
    """Truth model = onboard model (every mismatch off): the only approximations left are
    the RK4 prediction (covered by the PSD floor) and the linearisation (handled by the
    re-linearised first passes), so the filter must be consistent: the ensemble mean
    NEES (6 dof) before each of maneuvers 2-4 inside the two-sided 95 % chi-square band
    of the mean, chi2(6 N) / N; the mean NIS per degree of freedom within 5 % of 1 (the
    innovation is dominated by R; a wrong noise level or Jacobian moves it by far more)."""
    runs = _ensemble(setup, mismatch_on=False)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * N_RUNS) / N_RUNS
    for m in ("m2", "m3", "m4"):
        ne = np.mean([r["metrics"][f"od_nees_before_{m}"] for r in runs])
        assert lo <= ne <= hi, (m, ne, lo, hi)
    nis = np.mean([r["metrics"]["od_nis_mean"] for r in runs])
    assert nis == pytest.approx(1.0, abs=0.05)
    # errors are metre-level (1 m / 1 mm/s tracking, exact dynamics)
    assert np.median([r["metrics"]["od_pos_err_m_before_m3"] for r in runs]) < 20.0


def test_od_bounds_its_error_with_the_mismatched_model(setup):
    """Default models (truth: degree-50 field, Sun, Jupiter, SRP, ...; onboard: degree 8
    and the Earth): the unmodelled acceleration is deterministic and correlated over
    revolutions, not white, so an SNC filter can only bound it (its PSD is set
    conservatively, scale 2 on the white-noise equivalent). The check is therefore
    one-sided: every RTN-independent component (MCI position and velocity) within 3 sigma
    in >= 95 % of the 6 x 20 x 3 cases, and the ensemble mean NEES below the upper 95 %
    chi-square bound of the mean (the filter is never overconfident)."""
    runs = _ensemble(setup, mismatch_on=True)
    hi = chi2.ppf(0.975, 6 * N_RUNS) / N_RUNS
    inside = []
    for m in ("m2", "m3", "m4"):
        ne = np.mean([r["metrics"][f"od_nees_before_{m}"] for r in runs])
        assert ne <= hi, (m, ne, hi)
        for r in runs:
            d = r["details"]["od"][m]
            e, P = np.array(d["err"]), np.array(d["P"])
            inside.append(np.abs(e) <= 3.0 * np.sqrt(np.diag(P)))
            # the reported 3-sigma scalar is 3 sqrt(trace P_rr)
            assert r["metrics"][f"od_pos_3sigma_m_before_{m}"] == pytest.approx(3 * math.sqrt(np.trace(P[:3, :3])))
    assert np.mean(inside) >= 0.95
    assert np.min(np.mean(inside, axis=0)) >= 0.9  # no component systematically outside
    # the mismatch is felt: the errors are tens to hundreds of metres, not metres
    assert np.median([r["metrics"]["od_pos_err_m_before_m3"] for r in runs]) > 20.0


def test_settings_parse_and_errors():
    s = ODSettings.from_params({"process_noise_psd_m2ps3": "auto", "cutoff_before_maneuver_s": 1200,
                                "estimate_biases": False, "relinearize_updates": 5, "range_sigma_m": 3.0})
    assert s.process_noise_psd_m2ps3 is None and s.cutoff_before_maneuver_s == 1200.0
    assert s.estimate_biases is False and s.relinearize_updates == 5
    assert ODSettings.from_params({"process_noise_psd_m2ps3": 1e-8}).process_noise_psd_m2ps3 == 1e-8
    for bad, key in (({"step_s": 0}, "step_s"), ({"estimate_biases": 1}, "estimate_biases"),
                     ({"process_noise_scale": -1.0}, "process_noise_scale"),
                     ({"relinearize_iterations": 1.5}, "relinearize_iterations")):
        with pytest.raises(ConfigError) as exc:
            ODSettings.from_params(bad)
        assert exc.value.path.endswith(f"orbit_determination.params.{key}")

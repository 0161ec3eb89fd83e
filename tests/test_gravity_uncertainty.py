"""The gravity field's own uncertainty (lunarmc.gravity.uncertainty).

References: the parameters' definition (Kaula's rule with its taper), chi-square bounds on
the degree variances recovered from draws, the addition theorem (RMS acceleration of an
isotropic coefficient perturbation) against draws through the packed kernel, a synthetic
coefficient file with formal sigmas, and the measured error of LP165P against GRAIL
GL0660B for the default model.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from lunarmc.errors import ConfigError
from lunarmc.gravity import builtin_low_degree_field, read_gravity_field
from lunarmc.gravity.uncertainty import (DEFAULT_PARAMS, CoefficientUncertainty, degree_accel_rms, degree_rms,
                                         error_degree_sigmas, kaula_sigmas)

DATA = Path(os.environ.get("LUNARMC_DATA_DIR", Path(__file__).resolve().parents[2] / "shared" / "data"))


def _synthetic_field(nmax=30, sigmas=False, seed=1):
    from lunarmc.gravity.io import GravityField

    rng = np.random.default_rng(seed)
    C = np.tril(1e-5 * rng.standard_normal((nmax + 1, nmax + 1)))
    S = np.tril(1e-5 * rng.standard_normal((nmax + 1, nmax + 1)))
    S[:, 0] = 0.0
    C[0, 0] = 1.0
    C[1] = S[1] = 0.0
    kw = {}
    if sigmas:
        n = np.arange(nmax + 1)[:, None] + np.zeros((1, nmax + 1))
        kw = {"sigma_C": np.tril(3e-7 / np.maximum(n, 1)), "sigma_S": np.tril(5e-7 / np.maximum(n, 1))}
    return GravityField("synthetic", 4.9e12, 1738e3, C, S, nmax, "test", **kw)


def test_defaults_match_the_error_source():
    from lunarmc.mc.dispersions import GRAVITY_COEFFICIENT_PARAMS, mission_error_sources

    assert GRAVITY_COEFFICIENT_PARAMS == DEFAULT_PARAMS
    src = next(s for s in mission_error_sources({}, "descent") if s.name == "gravity_coefficients")
    assert src.kind == "field" and src.group == "gravity_model" and src.columns == [] and src.params == DEFAULT_PARAMS


def test_kaula_sigmas_and_validation():
    s = kaula_sigmas(30, 2.5e-4, 0.5, 2, 30, 20.0, 3.5)
    n = np.arange(31.0)
    expected = np.where(n >= 2, 0.5 * 2.5e-4 / np.maximum(n, 1) ** 2 * np.minimum(1.0, (n / 20.0) ** 3.5), 0.0)
    assert np.allclose(s, expected, rtol=1e-15, atol=0)
    assert s[20] == 0.5 * 2.5e-4 / 400 and s[30] == 0.5 * 2.5e-4 / 900          # the plain rule from 20 up
    f = _synthetic_field(30)
    cu = CoefficientUncertainty.from_params({"degree_min": 5, "degree_max": 12, "taper_power": 0.0}, f)
    ds = cu.degree_sigmas()
    assert np.all(ds[:5] == 0.0) and np.all(ds[13:] == 0.0)
    assert np.allclose(ds[5:13], 0.5 * 2.5e-4 / np.arange(5, 13) ** 2, rtol=1e-14)
    assert cu.model == "kaula" and cu.active and np.all(cu.sigma_S[:, 0] == 0.0)
    for params, key in (({"kaula": 1}, "kaula"), ({"model": "formal"}, "model"), ({"kaula_k": 0.0}, "kaula_k"),
                        ({"degree_min": 1}, "degree_min"), ({"degree_max": 10, "degree_min": 12}, "degree_max"),
                        ({"taper_power": -1.0}, "taper_power"), ({"model": "sigmas"}, "model")):
        with pytest.raises(ConfigError, match=f"p.{key}"):
            CoefficientUncertainty.from_params(params, f, "p")
    # above the field's degree: cut, and said; nothing to perturb: inactive, said
    cut = CoefficientUncertainty.from_params({"degree_max": 60}, f)
    assert cut.degree_max == 30 and "cut" in cut.note
    none = CoefficientUncertainty.from_params({}, builtin_low_degree_field().truncated(1))
    assert not none.active and "no coefficient" in none.note


def test_degree_variance_recovered_from_draws():
    """400 draws of the default model on a degree-30 field: each degree's sample variance per
    coefficient, over k = 400 (2n + 1) values, against sigma_n^2 within 5 standard errors of
    a chi-square mean, sqrt(2 / k) (<= 3.2 %): a wrong scale, taper or a missing S/C block
    fails; sampling alone fails with probability ~1e-5 for the 29 degrees."""
    f = _synthetic_field(30)
    cu = CoefficientUncertainty.from_params({}, f)
    rng = np.random.default_rng(12)
    sums = np.zeros(31)
    counts = np.zeros(31)
    nd = 400
    for _ in range(nd):
        dC, dS = cu.draw(rng)
        assert np.all(np.triu(dC, 1) == 0.0) and np.all(dS[:, 0] == 0.0)
        for n in range(31):
            sums[n] += np.sum(dC[n, : n + 1] ** 2) + np.sum(dS[n, 1: n + 1] ** 2)
            counts[n] += 2 * n + 1
    sig = cu.degree_sigmas()
    for n in range(2, 31):
        k = counts[n]
        ratio = sums[n] / k / sig[n] ** 2
        assert abs(ratio - 1.0) < 5.0 * math.sqrt(2.0 / k), (n, ratio)
    assert np.all(sums[:2] == 0.0)
    # one draw per run: two draws from equal generators are equal, from different ones not
    a = cu.draw(np.random.default_rng(5))
    b = cu.draw(np.random.default_rng(5))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_file_sigmas_are_used_when_the_file_has_them(tmp_path):
    """A six-column ``n m C S sigma_C sigma_S`` table (read by the project's reader) carries
    sigmas: ``auto`` uses them (x sigma_scale) for degrees 2..degree_max, each coefficient's
    sample std over 2000 draws within 6 standard errors (sqrt(1/2000) ~ 2.2 %); without
    sigmas ``sigmas`` is an error naming the field."""
    f0 = _synthetic_field(6, sigmas=True)
    lines = ["# n m C S sigma_C sigma_S"]
    for n in range(7):
        for m in range(n + 1):
            lines.append(f"{n} {m} {float(f0.C[n, m])!r} {float(f0.S[n, m])!r} {float(f0.sigma_C[n, m])!r} "
                         f"{float(f0.sigma_S[n, m])!r}")
    path = tmp_path / "tiny_with_sigmas.txt"
    path.write_text("\n".join(lines) + "\n")
    f = read_gravity_field(path, format="nmcs", gm_m3ps2=4.9e12, r_ref_m=1738e3)
    assert f.has_sigmas
    cu = CoefficientUncertainty.from_params({"sigma_scale": 2.0, "degree_max": 5}, f)
    assert cu.model == "sigmas" and cu.degree_min == 2 and cu.degree_max == 5
    rng = np.random.default_rng(3)
    d = np.array([np.concatenate([x.ravel() for x in cu.draw(rng)]) for _ in range(2000)])
    sd = d.std(axis=0)
    want = np.concatenate([cu.sigma_C.ravel(), cu.sigma_S.ravel()])
    on = want > 0
    assert np.all(np.abs(sd[on] / want[on] - 1.0) < 6.0 * math.sqrt(0.5 / 2000))
    assert np.all(sd[~on] == 0.0)
    n = np.arange(6)[:, None] + np.zeros((1, 6))
    m = np.arange(6)[None, :] + np.zeros((6, 1))
    exp_C = np.where((m <= n) & (n >= 2), 2.0 * f.sigma_C[:6, :6], 0.0)
    assert np.array_equal(cu.sigma_C, exp_C)
    # kaula can still be asked for explicitly
    assert CoefficientUncertainty.from_params({"model": "kaula"}, f).model == "kaula"
    with pytest.raises(ConfigError, match="no formal sigmas"):
        CoefficientUncertainty.from_params({"model": "sigmas"}, _synthetic_field(6))


def test_rms_acceleration_formula_against_draws_through_the_kernel():
    """degree_accel_rms (addition theorem: E|da_n|^2 = (GM/r^2)^2 (R/r)^2n (2n+1)^2 (n+1) sigma_n^2)
    against 300 draws of the default model evaluated as the anomaly term of a packed model
    (with_anomaly; the anomaly's acceleration = the run's minus the nominal's) at 12 points at
    20 and 150 km: the mean-square estimate over 300 x 6 points per height has a relative
    standard error of ~3 % (dominated by the lowest perturbed degrees); tolerance 12 % on the
    RMS at each height."""
    from lunarmc.core import forces as cf
    from lunarmc.forces import ForceModelConfig, make_work, pack_force_model, with_anomaly
    from lunarmc.gravity.mascons import latlon_to_pa

    f = _synthetic_field(30)
    cu = CoefficientUncertainty.from_params({}, f)
    fa0 = pack_force_model(ForceModelConfig(earth=False, sun=False, jupiter=False, srp=False, earth_shadow=False,
                                            rotation="none"), gravity_field=f, nmax=8)
    w0 = make_work(fa0)
    rng = np.random.default_rng(21)
    for h in (20e3, 150e3):
        r = 1737.4e3 + h
        pts = latlon_to_pa(np.linspace(-70, 70, 6), np.linspace(-150, 170, 6), np.full(6, r))
        acc = []
        for _ in range(300):
            fa = with_anomaly(fa0, None, *cu.draw(rng))
            w = make_work(fa)
            for p in pts:
                acc.append(np.array(cf.accel_mci(0.0, *p, 0, 0, 0, 1000.0, fa, w))
                           - np.array(cf.accel_mci(0.0, *p, 0, 0, 0, 1000.0, fa0, w0)))
        mc = math.sqrt(np.mean(np.sum(np.array(acc) ** 2, axis=1)))
        an = cu.accel_rms_mps2(f.gm_m3ps2, f.r_ref_m, r)
        assert mc == pytest.approx(an, rel=0.12), h
        assert an == pytest.approx(float(np.sqrt(np.sum(degree_accel_rms(cu.degree_sigmas(), f.gm_m3ps2,
                                                                         f.r_ref_m, r) ** 2))), rel=1e-14)


@pytest.fixture(scope="module")
def measured():
    lp_path, gl_path = DATA / "LP165P.cof", DATA / "GL0660B_80x80_noheader.grv"
    if not (lp_path.is_file() and gl_path.is_file()):
        pytest.skip("LP165P / GL0660B not available")
    lp = read_gravity_field(lp_path, nmax=50)
    gl = read_gravity_field(gl_path, gm_m3ps2=4.90280030555540e12, r_ref_m=1738.0e3, nmax=50)
    return lp, error_degree_sigmas(lp, gl)


def test_measured_lp165p_error_degree_variance(measured):
    """LP165P - GL0660B per degree, as a fraction of the lunar Kaula rule 2.5e-4 / n^2 (the
    numbers quoted in lunarmc.gravity.uncertainty): < 0.5 % at degrees 2-5, 1-3 % at 8, 3-7 % at 10,
    35-65 % at 20, 45-75 % at 30, 60-100 % at 50."""
    lp, emp = measured
    frac = emp * np.arange(51.0) ** 2 / 2.5e-4
    assert np.all(frac[2:6] < 5e-3)
    assert 0.01 < frac[8] < 0.03 and 0.03 < frac[10] < 0.07
    assert 0.35 < frac[20] < 0.65 and 0.45 < frac[30] < 0.75 and 0.6 < frac[50] < 1.0
    assert degree_rms(lp.C, lp.S, 50)[20] > 1.5 * emp[20]       # the signal (1.8x) is larger than the error


def test_default_model_against_the_measured_lp165p_error(measured):
    """The default model (0.5 Kaula tapered below degree 20, degrees 2-30) against the measured
    LP165P error: per degree from 5 to 30 within a factor 2.5 (measured 0.63-2.46); the RMS
    acceleration (degree_accel_rms) at 15, 100 and 210 km height to degree 30 within 0.85-1.15 of
    the measured error's (measured 1.03-1.04), and with the same model to degree 50 against the
    measured to 50 within 0.8-1.15 (0.86-1.03). The convergence that sets degree 30: the
    measured error's acceleration RMS to 30 over that to 50 is 0.60-0.70 at 15 km, > 0.85 at
    100 km and > 0.95 at 210 km."""
    lp, emp = measured
    cu30 = CoefficientUncertainty.from_params({}, lp)
    cu50 = CoefficientUncertainty.from_params({"degree_max": 50}, lp)
    s30 = cu30.degree_sigmas()
    ratio = s30[5:31] / emp[5:31]
    assert np.all((ratio > 0.4) & (ratio < 2.5))
    gm, R = lp.gm_m3ps2, lp.r_ref_m
    conv = {}
    for h in (15e3, 100e3, 210e3):
        r = 1737.4e3 + h
        e = degree_accel_rms(emp, gm, R, r)
        e30, e50 = math.sqrt(np.sum(e[:31] ** 2)), math.sqrt(np.sum(e ** 2))
        assert 0.85 < cu30.accel_rms_mps2(gm, R, r) / e30 < 1.15, h
        assert 0.8 < cu50.accel_rms_mps2(gm, R, r) / e50 < 1.15, h
        conv[h] = e30 / e50
    assert 0.6 < conv[15e3] < 0.7 and conv[100e3] > 0.85 and conv[210e3] > 0.95

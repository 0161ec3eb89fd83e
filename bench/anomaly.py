"""Cost of the per-run truth gravity anomaly, and the degree-variance numbers behind its default.

A Monte Carlo run's truth gravity is the nominal truth field plus its anomaly
(:mod:`lunarmc.gravity.anomaly`): the dispersed-minus-nominal basin point mascons (2 x 6
point masses and their degree <= 8 compensation) and the coefficient perturbation
(``gravity_coefficients``, default degrees 16..30), one separate term of the packed model
evaluated by the field's own kernels (:func:`lunarmc.core.forces.anomaly_pa`).

Timed (one core, numba loop over ``accel_mci`` at points along a 15-100 km arc, the same
points for every case): the default truth of ``config/default.yaml`` (LP165P degree 50,
Earth/Sun/Jupiter, SRP, relativity, tide, drag, DE421 rotation) alone - the baseline, in
the same run - and with the anomaly variants: mascons only; coefficients to degree 20, 30,
50; mascons + coefficients to 30 (the default). Figures: ns per acceleration call and the
ratio to the baseline (the extra cost of the anomaly term is ``ratio - 1`` of the nominal
truth's acceleration).

Justification table (no timing): RMS acceleration of the default Kaula model
(:class:`lunarmc.gravity.uncertainty.CoefficientUncertainty`) and of the measured LP165P
error (LP165P - GRAIL GL0660B, :func:`lunarmc.gravity.uncertainty.error_degree_sigmas`; if
the files are in the data folder) at 15, 100 and 210 km height, summed to degree 20, 30, 50,
and the position response of a flight at 1.7 km/s per degree (acceleration x (wavelength /
(2 pi v))^2), the convergence that sets the default degree.

Self-check (exit code 1 if it fails): the RMS over 400 draws of the coefficient
perturbation's acceleration through the packed kernel agrees with the analytic
:func:`lunarmc.gravity.uncertainty.degree_accel_rms` within 12 % (the sampling error of an
RMS over 400 draws x 8 points is ~3 %), and the anomaly term with zero draws is absent
(the nominal arrays are returned).

Usage: ``.venv/bin/python bench/anomaly.py [--json FILE] [--quick]``
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
import _common  # noqa: E402


def _loop():
    import numba

    from lunarmc.core import forces as cf

    @numba.njit(cache=False)
    def loop(t0, pts, fa, work, reps):
        s = 0.0
        for _ in range(reps):
            for i in range(pts.shape[0]):
                a = cf.accel_mci(t0 + i, pts[i, 0], pts[i, 1], pts[i, 2], 0.0, 0.0, 0.0, 2400.0, fa, work)
                s += a[0] + a[1] + a[2]
        return s

    return loop


def main() -> int:
    ap = _common.base_parser(__doc__)
    args = ap.parse_args()
    repeats = args.repeats or (1 if args.quick else 5)
    import numpy as np

    from lunarmc.config import load_config
    from lunarmc.forces import make_work, with_anomaly
    from lunarmc.gravity.anomaly import truth_anomaly
    from lunarmc.gravity.uncertainty import (CoefficientUncertainty, degree_accel_rms, error_degree_sigmas)
    from lunarmc.mc.dispersions import mission_error_sources
    from lunarmc.mc.seeding import seed_sequence_from_seed
    from lunarmc.models import build_model, load_gravity
    from lunarmc.timescales import utc_to_tdb_s

    cfg = load_config(ROOT / "config" / "default.yaml")
    cfg["paths"]["data_dir"] = str(_common.DATA_DIR)
    t0 = float(utc_to_tdb_s(cfg["propagate"]["epoch_utc"]))
    built = build_model(cfg, "truth", t0, t0 + 86400.0)
    fa0 = built.force_arrays
    field = built.gravity_field
    srcs = mission_error_sources(cfg, "descent")
    an = truth_anomaly(cfg, srcs, "descent", field=field)
    out = {"benchmark": "anomaly", "quick": bool(args.quick), "truth_model": built.description.get("gravity"),
           "machine": _common.machine_info()}
    if field.nmax > 8:  # the basin fit, once, fresh (no cache): the fixed cost the first job pays
        import time

        import lunarmc.gravity.mascons as gm

        saved = dict(gm._FITS)
        gm._FITS.clear()
        t_fit = time.perf_counter()
        gm.cached_basin_fit(cfg, field, [str(d) for d in next(s for s in srcs if s.name == "mascon_mass_scale").dims],
                            use_cache=False)
        out["basin_fit_s"] = time.perf_counter() - t_fit
        gm._FITS.clear()
        gm._FITS.update(saved)
    ok = True
    if an.mascons is None:
        out["mascons"] = {"available": False, "note": (an.description.get("mascons") or {}).get("note")}
    # points: a 15..100 km arc over the nearside
    n_pts = 200 if args.quick else 2000
    lat = np.linspace(20.0, 50.0, n_pts)
    lon = np.linspace(-40.0, 20.0, n_pts)
    h = 15e3 + 85e3 * (0.5 + 0.5 * np.sin(np.linspace(0, 6.0, n_pts)))
    from lunarmc.gravity.mascons import latlon_to_pa

    pts = np.ascontiguousarray(latlon_to_pa(lat, lon, 1737.4e3 + h))  # PA ~ MCI for timing purposes
    rng = np.random.default_rng(5)
    cases = {"nominal": fa0}
    k = 6
    if an.mascons is not None:
        rows, dC8, dS8 = an.mascons.anomaly(0.2 * rng.standard_normal(k), 20e3 * rng.standard_normal((k, 3)))
        cases["mascons"] = with_anomaly(fa0, rows, dC8, dS8)
    for nd in (20, 30, 50):
        cu = CoefficientUncertainty.from_params({"degree_max": nd}, field)
        c, s = cu.draw(rng)
        cases[f"coefficients_deg{nd}"] = with_anomaly(fa0, None, c, s)
    if an.mascons is not None:
        cu = CoefficientUncertainty.from_params({}, field)
        c, s = cu.draw(rng)
        C = np.zeros_like(c)
        S = np.zeros_like(s)
        C[:9, :9] += dC8
        S[:9, :9] += dS8
        cases["default_mascons_and_deg30"] = with_anomaly(fa0, rows, C + c, S + s)
    loop = _loop()
    reps = 1 if args.quick else 5
    works = {name: make_work(fa) for name, fa in cases.items()}
    for name, fa in cases.items():
        loop(t0, pts[:4], fa, works[name], 1)  # compile / warm
    # interleaved rounds (every case once per round), best per case: a load change on a shared
    # machine hits all cases alike instead of biasing the ratios
    best = {name: math.inf for name in cases}
    for _ in range(max(3, repeats) if not args.quick else 2):
        for name, fa in cases.items():
            r = _common.time_call(lambda fa=fa, w=works[name]: loop(t0, pts, fa, w, reps), 1, warmup=0)
            best[name] = min(best[name], r["best_s"])
    timing = {name: {"ns_per_call": b / (reps * n_pts) * 1e9} for name, b in best.items()}
    base = timing["nominal"]["ns_per_call"]
    for name, v in timing.items():
        v["ratio_to_nominal"] = v["ns_per_call"] / base
        v["extra_ns_per_call"] = v["ns_per_call"] - base
    out["timing"] = timing
    # zero draws: no anomaly term
    if an.mascons is not None:
        z = an.apply(fa0, {"mascon_mass_scale": np.zeros(k), "mascon_position": np.zeros(3 * k)}, None, srcs)
        out["zero_draws_returns_nominal_arrays"] = z is fa0
        ok &= z is fa0

    # self-check: Monte Carlo RMS of the coefficient anomaly vs the analytic degree-variance formula
    from lunarmc.core import forces as cf

    cu = CoefficientUncertainty.from_params({}, field)
    chk = np.ascontiguousarray(latlon_to_pa(np.linspace(-60, 60, 8), np.linspace(-170, 170, 8),
                                            np.full(8, 1737.4e3 + 30e3)))
    nd = 100 if args.quick else 400
    acc = np.zeros((nd, 8, 3))
    gen = np.random.default_rng(seed_sequence_from_seed(11))
    fa_none = fa0._replace(flags=fa0.flags.copy())
    fa_none.flags[cf.F_EARTH] = fa_none.flags[cf.F_SUN] = fa_none.flags[cf.F_JUPITER] = 0
    fa_none.flags[cf.F_SRP] = fa_none.flags[cf.F_TIDE] = fa_none.flags[cf.F_RELATIVITY] = fa_none.flags[cf.F_DRAG] = 0
    fa_none.flags[cf.F_ROTATION] = cf.ROT_NONE
    w0 = make_work(fa_none)
    for i in range(nd):
        c, s = cu.draw(gen)
        fa = with_anomaly(fa_none, None, c, s)
        w = make_work(fa)
        for j in range(8):
            acc[i, j] = np.array(cf.accel_mci(t0, *chk[j], 0, 0, 0, 2400.0, fa, w)) - np.array(
                cf.accel_mci(t0, *chk[j], 0, 0, 0, 2400.0, fa_none, w0))
    mc_rms = float(np.sqrt(np.mean(np.sum(acc ** 2, axis=2))))
    an_rms = cu.accel_rms_mps2(field.gm_m3ps2, field.r_ref_m, 1737.4e3 + 30e3)
    out["self_check"] = {"draws": nd, "mc_rms_mps2_30km": mc_rms, "analytic_rms_mps2_30km": an_rms,
                         "ratio": mc_rms / an_rms, "tolerance": 0.12}
    ok &= abs(mc_rms / an_rms - 1.0) < 0.12

    # justification: degree-variance sums and the position response
    heights = (15e3, 100e3, 210e3)
    just = {"kaula_default": {}, "measured_lp165p_minus_gl0660b": None}
    sig_k = CoefficientUncertainty.from_params({"degree_max": 50}, field).degree_sigmas()
    gl_path = Path(_common.DATA_DIR) / "GL0660B_80x80_noheader.grv"
    sig_e = None
    if gl_path.is_file() and field.nmax >= 50:
        from lunarmc.gravity.io import read_gravity_field

        gl = read_gravity_field(gl_path, gm_m3ps2=4.90280030555540e12, r_ref_m=1738.0e3, nmax=50)
        lp, _ = load_gravity(cfg, "truth")
        sig_e = error_degree_sigmas(lp, gl, 50)
        just["measured_lp165p_minus_gl0660b"] = {}
    v = 1.7e3
    for hgt in heights:
        r = 1737.4e3 + hgt
        for key, sig in (("kaula_default", sig_k), ("measured_lp165p_minus_gl0660b", sig_e)):
            if sig is None:
                continue
            a = degree_accel_rms(sig, field.gm_m3ps2, field.r_ref_m, r)
            n = np.arange(a.size, dtype=float)
            pos = np.where(n > 0, a * (r / (np.maximum(n, 1.0) * v)) ** 2, 0.0)
            just[key][f"{hgt / 1e3:g}km"] = {
                "accel_rms_mps2_to_deg": {str(d): float(np.sqrt(np.sum(a[: d + 1] ** 2))) for d in (20, 30, 50)},
                "position_response_m_to_deg": {str(d): float(np.sqrt(np.sum(pos[: d + 1] ** 2))) for d in (20, 30, 50)},
            }
    out["degree_variance"] = just
    out["ok"] = bool(ok)
    rows = [[name, f"{v['ns_per_call']:.0f}", f"{v['ratio_to_nominal']:.2f}"] for name, v in timing.items()]
    print(_common.fmt_table(rows, ["case", "ns per accel call", "x nominal"]))
    if "basin_fit_s" in out:
        print(f"basin fit (fresh, no cache): {out['basin_fit_s']:.1f} s")
    print(f"self-check: MC RMS {mc_rms:.3e} vs analytic {an_rms:.3e} m/s^2 at 30 km (ratio {mc_rms / an_rms:.3f})")
    for key, d in just.items():
        if d:
            for hk, e in d.items():
                print(key, hk, {k2: f"{x:.2e}" for k2, x in e["accel_rms_mps2_to_deg"].items()},
                      {k2: f"{x:.2f}" for k2, x in e["position_response_m_to_deg"].items()})
    if args.json:
        _common.write_json(args.json, out)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

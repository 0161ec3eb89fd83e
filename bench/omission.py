"""Force-model ranking by omission on the default study: its figures, its cost, its self-checks.

For each mission, :func:`lunarmc.descent.omission.omission_rows` /
:func:`lunarmc.rendezvous.omission.omission_rows` on ``config/default.yaml`` (truth LP165P
degree 50 with every perturbation, onboard degree 8 with the Earth; the default synthetic
terrain) - what the study's ``omission`` jobs compute - timed (wall and process CPU time)
against a baseline measured in the same process: one closed-loop nominal run of the mission
with navigation in the loop (descent: the EKF, noise-free sensors; rendezvous: orbit
determination and re-planning), as the omission job flies ~10 of them. The setup (descent:
terrain, sites, aim point; rendezvous: nominal plan) is built before timing and reported as
``setup_s``.

Self-checks (exit status 1 if one fails; they are also in the JSON):

* ``rows``: every source has its rows for every metric, all ``computed`` except the
  rendezvous ``guidance_cycle`` (``not_applicable``);
* ``onboard_term_zero``: the closed-loop rows of ``third_body_earth`` (in the default onboard
  model) are exactly 0;
* ``order_vs_peak``: the open-loop order of the eight perturbations on the first metric and
  the order of their peak accelerations have a Spearman rank correlation >= 0.9;
* ``numerics_above_floor``: the open-loop ``integrator_step`` effect of the rendezvous is above
  3x its noise floor (the descent's is reported, it is at the floor's order: RK4 at the guidance
  step is exact to ~1e-7 m).

Usage::

    .venv/bin/python bench/omission.py [--json FILE] [--quick]

``--quick``: the small DEMs of ``bench/montecarlo.py`` and the truth at degree 20 (same JSON).
Output JSON: ``{"benchmark": "omission", "quick", "<mission>": {"setup_s", "wall_s", "cpu_s",
"baseline_s", "cpu_over_baseline", "rows": [...], "checks": {...}}, "machine"}``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
import _common  # noqa: E402

CONFIG = ROOT / "config" / "default.yaml"
FIRST_METRIC = {"descent": "touchdown_shift_m", "rendezvous": "aim_miss_m"}


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _checks(mission: str, df) -> dict:
    from scipy.stats import spearmanr

    from lunarmc.analysis import omission as om

    out = {}
    want = {(s, m) for s in om.SOURCES for m in df["metric"].unique()
            if ((df["metric"] == m) & (df["method"] == "omission_open_loop")).any()}
    have = {(s, m) for s, m in zip(df["source"], df["metric"])}
    bad = df[(df["status"] != "computed") & ~((df["source"] == "guidance_cycle") & (mission == "rendezvous"))]
    out["rows"] = bool(want <= have and bad.empty)
    e = df[(df["source"] == "third_body_earth") & (df["method"] == "omission_closed_loop")]
    out["onboard_term_zero"] = bool(len(e) and (e["effect"] == 0.0).all())
    g = df[(df["method"] == "omission_open_loop") & (df["metric"] == FIRST_METRIC[mission])
           & df["source"].isin(list(om.PERTURBATIONS))]
    rho = float(spearmanr(g["effect"].abs(), g["peak_accel_mps2"]).statistic)
    out["order_vs_peak_spearman"] = rho
    out["order_vs_peak"] = bool(rho >= 0.9)
    n = df[(df["method"] == "omission_open_loop") & (df["source"] == "integrator_step")]
    ratio = float((n["effect"].abs() / n["noise_floor"]).min())
    out["integrator_step_over_floor"] = ratio
    out["numerics_above_floor"] = bool(ratio > 3.0) if mission == "rendezvous" else True
    return out


def _print(mission: str, df) -> None:
    print(f"-- {mission}")
    for (meth, met), g in df.groupby(["method", "metric"], sort=False):
        cells = [f"{r.source} {r.effect:.3g}" if r.status == "computed" else f"{r.source} ({r.status})"
                 for r in g.sort_values("rank").itertuples()]
        print(f"  {meth} {met} [{g['unit'].iloc[0]}]: " + ", ".join(cells))


def run_descent(quick: bool) -> dict:
    from lunarmc.analysis import omission as om
    from lunarmc.config import load_config
    from lunarmc.descent import montecarlo as dmc
    from lunarmc.descent import omission as dom

    cfg = load_config(CONFIG, ["gravity.truth.degree=20"] if quick else [])
    terrain = "auto"
    if quick:
        import montecarlo as bm

        terrain = bm._small_terrain()
    ctx, setup_s, _ = _timed(lambda: dmc.prepare_context(cfg, "perfect", terrain=terrain))
    dom._fly(ctx, ctx.setup)  # warm-up (numba, navigation context)
    _, base_s, base_cpu = _timed(lambda: dom._fly(ctx, ctx.setup))
    (rows, info), wall, cpu = _timed(lambda: dom.omission_rows(cfg, ctx=ctx))
    df = om.omission_table(rows)
    return {"setup_s": setup_s, "wall_s": wall, "cpu_s": cpu, "baseline_s": base_cpu,
            "cpu_over_baseline": cpu / base_cpu, "info": info, "df": df}


def run_rendezvous(quick: bool) -> dict:
    from lunarmc.analysis import omission as om
    from lunarmc.config import load_config
    from lunarmc.rendezvous import montecarlo as rmc
    from lunarmc.rendezvous import omission as rom

    cfg = load_config(CONFIG, ["gravity.truth.degree=20"] if quick else [])
    srcs = rmc.sources(cfg)
    ctx, setup_s, _ = _timed(lambda: rmc.prepare_context(cfg, "filter", srcs))
    inp = om.nominal_inputs(srcs)
    ss = np.random.SeedSequence(0)
    rmc.simulate_run(ctx, inp, ss, srcs, navigation="filter")  # warm-up
    _, base_s, base_cpu = _timed(lambda: rmc.simulate_run(ctx, inp, ss, srcs, navigation="filter"))
    (rows, info), wall, cpu = _timed(lambda: rom.omission_rows(cfg))
    df = om.omission_table(rows)
    return {"setup_s": setup_s, "wall_s": wall, "cpu_s": cpu, "baseline_s": base_cpu,
            "cpu_over_baseline": cpu / base_cpu, "info": info, "df": df}


def main() -> int:
    ap = _common.base_parser(__doc__)
    args = ap.parse_args()
    out = {"benchmark": "omission", "quick": bool(args.quick)}
    ok = True
    for mission, fn in (("descent", run_descent), ("rendezvous", run_rendezvous)):
        res = fn(args.quick)
        df = res.pop("df")
        res["checks"] = _checks(mission, df)
        res["rows"] = df.to_dict("records")
        _print(mission, df)
        print(f"  job: {res['wall_s']:.1f} s wall, {res['cpu_s']:.1f} s CPU = {res['cpu_over_baseline']:.1f} x one "
              f"closed-loop nominal run ({res['baseline_s']:.2f} s CPU); setup {res['setup_s']:.1f} s; "
              f"checks {res['checks']}")
        ok &= all(v for k, v in res["checks"].items() if isinstance(v, bool))
        out[mission] = res
    out["machine"] = _common.machine_info()
    if args.json:
        _common.write_json(args.json, out)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

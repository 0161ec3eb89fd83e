"""Navigation benchmark: full powered descents per second with the filterpy EKF in the loop.

Cases (one core: the loop is single-threaded Python + numba kernels + filterpy):

* ``filter_reference``: ``config/reference_problem.yaml`` (point-mass Moon, no terrain);
* ``filter_default``: ``config/default.yaml`` (degree-50 truth field with third bodies,
  SRP, DE421 rotation; degree-8 onboard model), no terrain;
* ``filter_default_terrain``: the same with the synthetic DEM pair of
  :func:`lunarmc.descent.simulate.terrain_for_descent` (the altimeter ray-casts the DEMs);
* ``filter_default_table``: ``filter_default`` with the truth SH field from the corridor
  table (:mod:`lunarmc.descent.gravity_table`, as the Monte Carlo adapter flies it);
* ``perfect_default``: the kernel descent (:func:`lunarmc.descent.simulate.simulate`,
  perfect navigation) on the default config, the baseline the filter loop is compared
  with (``ratio_vs_perfect``).

Throughput counts successful descents only (``descents_per_second`` = runs with status ok
/ time; ``runs_per_second`` all runs); the script exits with status 1 if a case has a
failed run (the dispersions here are the spec's 1-sigma values: every run must land).

Each filter run starts from a dispersed state (ground OD error drawn from the spec's RTN
dispersion) with sensor biases drawn from their spec sigmas (seeded; the same draws in
every repeat) and records the navigation table (``record=True``), as the Monte Carlo
adapter does. Timed after a warm-up run (numba compile / cache load). Also reported: the
filterpy call counts per descent and micro-timings of one 16-state ``predict`` and one
5-measurement ``update``, which set the cost of the loop.

Target: at least 3 full descents per second on one core (``target`` in the JSON).

Usage::

    .venv/bin/python bench/navigation.py [--json FILE] [--quick] [--repeats N]

Output JSON: ``{"benchmark": "navigation", "cases": [{"name", "config", "terrain",
"descents_per_second", "seconds_per_descent", "seconds_per_descent_median", "n_runs",
"filter_calls_per_descent", "status_counts"}, ...], "micro": {...}, "target": {...},
"machine": {...}, "settings": {...}}``.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TARGET_DESCENTS_PER_S = 3.0


def _cfg(name):
    from lunarmc.config import load_schema, read_yaml, validate_config

    raw = read_yaml(ROOT / "config" / name)
    if "descent" in load_schema().get("properties", {}):
        return validate_config(raw)
    extra = {k: raw.pop(k) for k in ("descent", "terrain") if k in raw}
    cfg = validate_config(raw)
    cfg.update(extra)
    return cfg


def _draws(setup, n, seed):
    from lunarmc.frames import rtn_matrix
    from lunarmc.navigation.sensors import SensorErrors

    out = []
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        x0 = setup.x0.copy()
        R = rtn_matrix(x0[:3], x0[3:6])
        x0[:3] += R.T @ (np.array([100.0, 300.0, 100.0]) * rng.standard_normal(3))
        x0[3:6] += R.T @ (np.array([0.1, 0.3, 0.1]) * rng.standard_normal(3))
        out.append((x0, SensorErrors.sample(rng), int(rng.integers(2 ** 31))))
    return out


def _filter_case(name, setup, cfgname, terrain, n_runs, repeats, table=False):
    from lunarmc.navigation.descent import simulate_filtered

    kw = {}
    if table:
        from lunarmc.descent.gravity_table import build_gravity_table
        from lunarmc.descent.simulate import simulate
        from lunarmc.core import descent as kd

        rows = simulate(setup, record=True).rows
        kw["gravity_table"] = build_gravity_table(setup.truth.force_arrays, rows[:, kd.R_T],
                                                  rows[:, kd.R_X:kd.R_X + 3])
    draws = _draws(setup, n_runs, 11)
    simulate_filtered(setup, rng=np.random.default_rng(0), **kw)          # warm-up
    status = Counter()
    calls = []

    def batch():
        for x0, se, sd in draws:
            res, nav = simulate_filtered(setup, x0=x0, sensor_errors=se, rng=np.random.default_rng(sd), **kw)
            status[res.status] += 1
            c = res.navigation["counts"]
            calls.append(c["predict"] + c["update"])
        return None

    tm = _common.time_call(batch, repeats, warmup=0)
    per = tm["best_s"] / n_runs
    reps = max(1, int(repeats))
    ok_frac = status.get("ok", 0) / (n_runs * reps)
    return {"name": name, "kind": "filter", "config": cfgname, "terrain": terrain, "n_runs": n_runs,
            "table": bool(table), "seconds_per_descent": per,
            "seconds_per_descent_median": tm["median_s"] / n_runs,
            "runs_per_second": 1.0 / per, "descents_per_second": ok_frac / per,
            "filter_calls_per_descent": float(np.mean(calls)), "status_counts": dict(status),
            "all_ok": ok_frac == 1.0}


def _perfect_case(setup, cfgname, n_runs, repeats):
    from lunarmc.descent.simulate import simulate

    draws = _draws(setup, n_runs, 11)
    simulate(setup)

    def batch():
        for x0, _, _ in draws:
            simulate(setup, x0=x0)

    tm = _common.time_call(batch, repeats, warmup=0)
    per = tm["best_s"] / n_runs
    return {"name": "perfect_default", "kind": "perfect", "config": cfgname, "terrain": False,
            "n_runs": n_runs, "seconds_per_descent": per,
            "seconds_per_descent_median": tm["median_s"] / n_runs, "descents_per_second": 1.0 / per}


def _micro(repeats):
    from lunarmc.core import navigation as kn
    from lunarmc.navigation.descent import DescentEKF

    kf = DescentEKF()
    kf.x = np.zeros(kn.N_X)
    kf.P = np.eye(kn.N_X)
    F = np.eye(kn.N_X)
    Q = np.eye(kn.N_X) * 1e-6
    H = np.random.default_rng(1).standard_normal((5, kn.N_X))
    R = np.eye(5)
    z = np.zeros(5)
    h = np.zeros(5)
    n = 2000

    def pred():
        for _ in range(n):
            kf.F = F
            kf.Q = Q
            kf.x_next = kf.x
            kf.predict()

    def upd():
        for _ in range(n):
            kf.P = np.eye(kn.N_X)
            kf.update(z, lambda x: H, lambda x: h, R=R)

    tp = _common.time_call(pred, repeats)
    tu = _common.time_call(upd, repeats)
    return {"filterpy_predict_us": 1e6 * tp["best_s"] / n, "filterpy_update5_us": 1e6 * tu["best_s"] / n}


def main(argv=None) -> int:
    ap = _common.base_parser(__doc__.split("\n")[0])
    args = ap.parse_args(argv)
    repeats = args.repeats or (1 if args.quick else 3)
    n_runs = 3 if args.quick else 20
    from lunarmc.descent.simulate import build_setup

    cases = []
    t0 = time.perf_counter()
    ref = build_setup(_cfg("reference_problem.yaml"), terrain=None)
    cases.append(_filter_case("filter_reference", ref, "reference_problem.yaml", False, n_runs, repeats))
    dflt = build_setup(_cfg("default.yaml"), terrain=None)
    cases.append(_filter_case("filter_default", dflt, "default.yaml", False, n_runs, repeats))
    cases.append(_filter_case("filter_default_table", dflt, "default.yaml", False, n_runs, repeats, table=True))
    cases.append(_perfect_case(dflt, "default.yaml", n_runs, repeats))
    if not args.quick:
        terr = build_setup(_cfg("default.yaml"))
        cases.append(_filter_case("filter_default_terrain", terr, "default.yaml", True, n_runs, repeats))
    perfect = next(c for c in cases if c["kind"] == "perfect")
    for c in cases:
        if c["kind"] == "filter":
            c["ratio_vs_perfect"] = c["seconds_per_descent"] / perfect["seconds_per_descent"]
            c["meets_target"] = c["descents_per_second"] >= TARGET_DESCENTS_PER_S
    micro = _micro(repeats)
    rows = [[c["name"], c["config"], c["terrain"], c["descents_per_second"], 1e3 * c["seconds_per_descent"],
             c.get("ratio_vs_perfect")] for c in cases]
    print(_common.fmt_table(rows, ["case", "config", "terrain", "descents/s", "ms/descent", "x perfect"]))
    print(f"filterpy: predict {micro['filterpy_predict_us']:.1f} us, 5-measurement update "
          f"{micro['filterpy_update5_us']:.1f} us")
    out = {"benchmark": "navigation", "cases": cases, "micro": micro,
           "target": {"descents_per_second": TARGET_DESCENTS_PER_S,
                      "met": all(c.get("meets_target", True) for c in cases)},
           "machine": _common.machine_info(),
           "settings": {"quick": bool(args.quick), "repeats": repeats, "n_runs": n_runs,
                        "wall_s": time.perf_counter() - t0}}
    if args.json:
        _common.write_json(args.json, out)
    bad = [c["name"] for c in cases if c["kind"] == "filter" and not c["all_ok"]]
    if bad:
        print("GATE FAILED: runs that did not land: " + ", ".join(f"{c['name']} {c['status_counts']}" for c in cases
                                                             if c["name"] in bad), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Monte Carlo throughput: descent and rendezvous runs per second, one core and all cores.

Descent (Mission A): ``config/default.yaml`` - truth gravity LP165P at degree 50, Earth,
Sun and Jupiter, SRP with shadows, relativity, tide, drag, DE421 rotation (the onboard
model at degree 8) - with perfect navigation and the default dispersions of every error
source (``lunarmc.mc.dispersions.default_descent_sources``), sampled with
``lunarmc.mc.samplers.sample_inputs`` (random). Timed: the adapter's batch path
:func:`lunarmc.descent.montecarlo.run_many` over ``N`` runs (inputs -> kernel ->
metrics, events and the decimated series of every run), after a warm-up of two runs;
the setup (terrain, site selection, aim point) is built once beforehand and reported as
``setup_s``. The full benchmark uses the default synthetic terrain (2300 px coarse DEM);
``--quick`` uses a 400 px one (the per-run cost hardly depends on it: one footprint fit
at the touchdown point).

* ``one_core``: ``numba.set_num_threads(1)``, one process (the descent kernel is serial).
* ``all_cores``: ``os.cpu_count()`` forked worker processes (as the Snakemake chunk jobs
  run side by side), each running a contiguous slice of the runs; wall time of the whole
  batch (the pool is started and warm before timing; results are counted in the workers
  and not shipped back).
* ``kernel_nominal_s``: one undispersed :func:`lunarmc.descent.simulate.simulate` call
  without recording (the kernel alone), for the Python overhead of the adapter;
  ``stepwise_nominal_s`` the same flight stepped cycle by cycle from Python with a no-op
  observer (the path of ``lunarmc record --connect``), ``stepwise_over_kernel`` their ratio.

Rendezvous (Mission B, if :mod:`lunarmc.rendezvous.montecarlo` is importable): the same
config, the adapter's ``run_one`` per run (re-planning of maneuvers 2-4 in every run),
``navigation = perfect`` and ``filter`` (EKF ground orbit determination), one core and all
cores as above. If the module is absent the JSON says ``available: false`` with the reason.

Targets (issue 6): >= 20 descent runs/s and >= 2 rendezvous runs/s on one core.

Usage::

    .venv/bin/python bench/montecarlo.py [--json FILE] [--quick] [--runs N]
        [--rendezvous-runs N] [--workers W]

Output JSON: ``{"benchmark": "montecarlo", "quick", "descent": {"available", "config",
"truth_model", "setup_s", "prepare_s", "kernel_nominal_s", "stepwise_nominal_s",
"stepwise_over_kernel", "one_core": {"runs", "ok",
"seconds", "runs_per_second", "ms_per_run"}, "all_cores": {..., "workers", "speedup"},
"target_runs_per_second_one_core", "meets_target"}, "rendezvous": {"available",
"reason"?, "perfect": {"one_core", "all_cores"}, "filter": {...}, "one_core" (= perfect),
"target_runs_per_second_one_core", "meets_target"}, "machine", "settings"}``.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
import _common  # noqa: E402

CONFIG = ROOT / "config" / "default.yaml"
DESCENT_TARGET = 20.0
RENDEZVOUS_TARGET = 2.0

#: state inherited by forked workers
_STATE: dict = {}


def _small_terrain(seed: int = 3):
    from lunarmc.descent.simulate import DescentTerrain
    from lunarmc.terrain import generate_coarse_dem, generate_fine_dem, select_sites

    c = generate_coarse_dem(seed, n_px=400, pixel_m=1.0).dem
    cs = select_sites(c, n_candidates=8, nadir_xy_m=(0.0, 0.0))
    best = cs.candidates[0]
    f = generate_fine_dem(c, (best.x_m, best.y_m), seed + 1, n_px=300, pixel_m=0.1).dem
    fs = select_sites(f, n_candidates=8, nadir_xy_m=(best.x_m, best.y_m))
    return DescentTerrain(c, f, cs, fs, {"bench": "small synthetic DEMs (--quick)"})


def _items(sources, n, seed, key, offset=0):
    from lunarmc.mc.samplers import sample_inputs
    from lunarmc.mc.seeding import seed_sequence_from_seed

    inp = sample_inputs(sources, range(offset, offset + n), seed, key)
    return [(int(r["run_id"]), r, seed_sequence_from_seed(int(r["seed"])), sources) for r in inp.to_dict("records")]


def _run_items(kind, items):
    ctx = _STATE[f"{kind}_ctx"]
    mod = _STATE[f"{kind}_mod"]
    if hasattr(mod, "run_many"):
        res = mod.run_many(ctx, items)
    else:
        res = [mod.run_one(ctx, *it) for it in items]
    return len(res), sum(r.get("status") == "ok" for r in res)


def _worker(args):
    kind, lo, hi = args
    t0 = time.perf_counter()
    n, ok = _run_items(kind, _STATE[f"{kind}_items"][lo:hi])
    return n, ok, time.perf_counter() - t0


def _one_core(kind, items) -> dict:
    import numba

    numba.set_num_threads(1)
    t0 = time.perf_counter()
    n, ok = _run_items(kind, items)
    dt = time.perf_counter() - t0
    return {"runs": n, "ok": ok, "seconds": dt, "runs_per_second": n / dt, "ms_per_run": 1e3 * dt / n}


def _all_cores(kind, items, workers: int, one_core_rate: float) -> dict:
    _STATE[f"{kind}_items"] = items
    n = len(items)
    bounds = [(kind, n * k // workers, n * (k + 1) // workers) for k in range(workers)]
    ctx = mp.get_context("fork")
    with ctx.Pool(workers) as pool:
        pool.map(_noop, range(workers))                 # workers up before timing
        t0 = time.perf_counter()
        parts = pool.map(_worker, bounds, chunksize=1)
        dt = time.perf_counter() - t0
    runs = sum(p[0] for p in parts)
    rate = runs / dt
    return {"runs": runs, "ok": sum(p[1] for p in parts), "seconds": dt, "runs_per_second": rate,
            "ms_per_run": 1e3 * dt / runs, "workers": workers,
            "worker_seconds": [p[2] for p in parts],
            "speedup": rate / one_core_rate if one_core_rate > 0 else None}


def _noop(_):
    return 0


def _truth_summary(desc: dict) -> dict:
    g = desc.get("gravity", {})
    return {"gravity_degree": int(g.get("degree", 0)), "gravity_field": g.get("field"),
            "third_bodies": list(desc.get("third_bodies", [])), "srp": bool(desc.get("srp")),
            "relativity": bool(desc.get("relativity")), "tide": bool(desc.get("tide")),
            "drag": bool(desc.get("drag")), "rotation": desc.get("rotation"),
            "mascons": int(desc.get("mascons", 0) or 0)}


def bench_descent(cfg, n_runs: int, workers: int, quick: bool) -> dict:
    from lunarmc.descent import montecarlo as dmc
    from lunarmc.descent import simulate as sim
    from lunarmc.mc.runner import Scenario

    t0 = time.perf_counter()
    dmc.cached_setup(cfg, terrain=_small_terrain() if quick else "auto")
    setup_s = time.perf_counter() - t0
    sc = Scenario("bench", "descent", n_runs, "random", "perfect", 1, (), 64, 3.0, 0)
    ctx = dmc.prepare(cfg, sc)
    setup = ctx.setup
    t0 = time.perf_counter()
    items = _items(ctx.sources, n_runs, int(cfg["study"]["seed"]), sc.key)
    sampling_s = time.perf_counter() - t0
    _STATE.update(descent_ctx=ctx, descent_mod=dmc)
    _run_items("descent", _items(ctx.sources, 2, 1, "descent/warmup", offset=10**6))       # warm-up
    kern = _common.time_call(lambda: sim.simulate(setup, record=False), repeats=1 if quick else 5)
    from lunarmc.descent.live import DescentObserver

    obs = DescentObserver()  # no-op: the cost of stepping the kernel from Python (record --connect)
    sim.simulate(setup, record=False, observer=obs)
    step = _common.time_call(lambda: sim.simulate(setup, record=False, observer=obs), repeats=1 if quick else 5)
    one = _one_core("descent", items)
    one["runs_per_second_with_sampling"] = one["runs"] / (one["seconds"] + sampling_s)
    allc = _all_cores("descent", items, workers, one["runs_per_second"])
    terr = setup.terrain
    return {
        "available": True, "config": str(CONFIG.relative_to(ROOT)), "navigation": "perfect",
        "truth_model": _truth_summary(setup.models["truth"]),
        "onboard_gravity_degree": int(setup.models["onboard"].get("gravity", {}).get("degree", 0)),
        "terrain": {"coarse_px": list(terr.coarse.shape), "fine_px": list(terr.fine.shape)} if terr else None,
        "setup_s": setup_s, "prepare_s": ctx.prepare_s, "sampling_s": sampling_s,
        "kernel_nominal_s": kern["best_s"], "nominal_status": kern["result"].status,
        "stepwise_nominal_s": step["best_s"], "stepwise_over_kernel": step["best_s"] / kern["best_s"],
        "one_core": one, "all_cores": allc,
        "target_runs_per_second_one_core": DESCENT_TARGET,
        "meets_target": one["runs_per_second"] >= DESCENT_TARGET,
    }


def bench_rendezvous(cfg, n_runs: int, n_filter: int, workers: int) -> dict:
    try:
        rmc = importlib.import_module("lunarmc.rendezvous.montecarlo")
    except Exception as exc:  # absent or broken: say so
        return {"available": False, "reason": f"lunarmc.rendezvous.montecarlo not available ({type(exc).__name__}: {exc})",
                "target_runs_per_second_one_core": RENDEZVOUS_TARGET, "meets_target": None}
    from lunarmc.mc.runner import Scenario

    out = {"available": True, "config": str(CONFIG.relative_to(ROOT)),
           "target_runs_per_second_one_core": RENDEZVOUS_TARGET}
    for nav, n in (("perfect", n_runs), ("filter", n_filter)):
        sc = Scenario(f"bench_{nav}", "rendezvous", n, "random", nav, 1, (), 64, 3.0, 0)
        t0 = time.perf_counter()
        ctx = rmc.prepare(cfg, sc)
        prep = time.perf_counter() - t0
        srcs = rmc.sources(cfg)
        items = _items(srcs, n, int(cfg["study"]["seed"]), sc.key)
        _STATE.update(rendezvous_ctx=ctx, rendezvous_mod=rmc)
        _run_items("rendezvous", _items(srcs, 1, 1, "rendezvous/warmup", offset=10**6))
        one = _one_core("rendezvous", items)
        allc = _all_cores("rendezvous", items, workers, one["runs_per_second"])
        out[nav] = {"prepare_s": prep, "one_core": one, "all_cores": allc}
    out["one_core"] = out["perfect"]["one_core"]
    out["all_cores"] = out["perfect"]["all_cores"]
    out["meets_target"] = min(out["perfect"]["one_core"]["runs_per_second"],
                              out["filter"]["one_core"]["runs_per_second"]) >= RENDEZVOUS_TARGET
    return out


def main(argv=None) -> int:
    ap = _common.base_parser(__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=None, help="descent runs timed (default 400, --quick 6)")
    ap.add_argument("--rendezvous-runs", type=int, default=None,
                    help="rendezvous runs per navigation mode (default 40 perfect / 10 filter, --quick 2 / 1)")
    ap.add_argument("--workers", type=int, default=None, help="processes of the all-cores case (default: cpu count)")
    args = ap.parse_args(argv)
    from lunarmc.config import load_config

    quick = bool(args.quick)
    workers = max(1, int(args.workers or os.cpu_count() or 1))
    n_d = int(args.runs or (6 if quick else 400))
    n_r = int(args.rendezvous_runs or (2 if quick else 40))
    n_rf = max(1, n_r // 4) if args.rendezvous_runs else (1 if quick else 10)
    n_d = max(n_d, workers)
    n_r = max(n_r, workers)
    n_rf = max(n_rf, workers)
    cfg = load_config(CONFIG)
    t_start = time.perf_counter()
    d = bench_descent(cfg, n_d, workers, quick)
    r = bench_rendezvous(cfg, n_r, n_rf, workers)
    data = {"benchmark": "montecarlo", "quick": quick, "descent": d, "rendezvous": r,
            "machine": _common.machine_info(),
            "settings": {"descent_runs": n_d, "rendezvous_runs": n_r, "rendezvous_filter_runs": n_rf,
                         "workers": workers, "wall_s": time.perf_counter() - t_start}}
    rows = [["descent", "perfect", d["one_core"]["runs_per_second"], d["all_cores"]["runs_per_second"],
             d["all_cores"]["speedup"], DESCENT_TARGET, d["meets_target"]]]
    if r["available"]:
        for nav in ("perfect", "filter"):
            rows.append(["rendezvous", nav, r[nav]["one_core"]["runs_per_second"],
                         r[nav]["all_cores"]["runs_per_second"], r[nav]["all_cores"]["speedup"],
                         RENDEZVOUS_TARGET, r[nav]["one_core"]["runs_per_second"] >= RENDEZVOUS_TARGET])
    else:
        rows.append(["rendezvous", "-", None, None, None, RENDEZVOUS_TARGET, r["reason"]])
    print(_common.fmt_table(rows, ["mission", "navigation", "runs/s 1 core", f"runs/s {workers} proc",
                                   "speedup", "target 1 core", "meets"]))
    if args.json:
        _common.write_json(args.json, data)
    return 0


if __name__ == "__main__":
    sys.exit(main())

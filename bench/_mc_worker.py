"""Worker of ``bench/montecarlo.py``: runs of one study's scenarios in THIS process, on one core.

Not a benchmark itself (``run_all.py`` skips files starting with ``_``). It imports
``lunarmc`` from ``sys.path`` as set by the caller (``PYTHONPATH``): the working tree, or a
baseline tree extracted from git, so that the same runs are timed and hashed with today's
code and with the baseline in one benchmark run. It uses only the runner's API that both
have (``lunarmc.mc.runner``: ``get_scenario``, ``scenario_config``, ``sample_runs``,
``mission_adapter``; the adapter's ``prepare`` / ``run_many`` / ``run_one``), the way a chunk
job (:func:`lunarmc.mc.runner.run_runs`) calls them.

Usage (JSON request on stdin, JSON result on stdout)::

    {"config": PATH, "overrides": ["a.b=v", ...], "quick_terrain": bool,
     "cases": [{"scenario": NAME, "runs": N}, ...], "series_runs": 20}

Per case: ``runs``, ``ok``, ``seconds`` (the runs only: the setup, ``prepare`` and a warm-up
run are outside), ``ok_runs_per_second`` (successful runs / seconds), ``runs_per_second``,
``hash`` (SHA-256 of every run's id, status, reason and metrics, floats by their exact
``float.hex``), ``metrics`` (run id -> metric -> value, for comparisons) and ``statuses``.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import os
import sys
import time


def _small_terrain(seed: int = 3):
    from lunarmc.descent.simulate import DescentTerrain
    from lunarmc.terrain import generate_coarse_dem, generate_fine_dem, select_sites

    c = generate_coarse_dem(seed, n_px=400, pixel_m=1.0).dem
    cs = select_sites(c, n_candidates=8, nadir_xy_m=(0.0, 0.0))
    best = cs.candidates[0]
    f = generate_fine_dem(c, (best.x_m, best.y_m), seed + 1, n_px=300, pixel_m=0.1).dem
    fs = select_sites(f, n_candidates=8, nadir_xy_m=(best.x_m, best.y_m))
    return DescentTerrain(c, f, cs, fs, {"bench": "small synthetic DEMs (--quick)"})


def _value(v):
    if isinstance(v, bool):
        return "b1" if v else "b0"
    try:
        x = float(v)
    except (TypeError, ValueError):
        return repr(v)
    return "nan" if math.isnan(x) else x.hex()


def run_hash(rows) -> str:
    """SHA-256 of ``(run_id, status, reason, metrics)`` rows (metrics sorted by name)."""
    h = hashlib.sha256()
    for rid, status, reason, metrics in rows:
        h.update(f"{rid}|{status}|{reason}|".encode())
        for k in sorted(metrics):
            h.update(f"{k}={_value(metrics[k])};".encode())
        h.update(b"\n")
    return h.hexdigest()


def _plain(v):
    if isinstance(v, bool):
        return v
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _run_case(cfg, name, n, series_runs, quick_terrain):
    import numpy as np  # noqa: F401
    from lunarmc.mc import runner
    from lunarmc.mc.seeding import seed_sequence_from_seed

    sc = runner.get_scenario(cfg, name)
    scfg = runner.scenario_config(cfg, sc)
    adapter = runner.mission_adapter(sc.mission)
    if sc.mission == "descent":
        from lunarmc.descent import montecarlo as dmc

        t0 = time.perf_counter()
        dmc.cached_setup(scfg, terrain=_small_terrain() if quick_terrain else "auto")
        setup_s = time.perf_counter() - t0
    else:
        setup_s = 0.0
    t0 = time.perf_counter()
    ctx = adapter.prepare(scfg, sc)
    prepare_s = time.perf_counter() - t0

    def items_of(ids):
        inputs, run_sources, _ = runner.sample_runs(scfg, sc, ids)
        return [(int(r["run_id"]), r, seed_sequence_from_seed(int(r["seed"])), run_sources[k])
                for k, r in enumerate(inputs.to_dict("records"))]

    impl = adapter.impl
    takes = adapter.has_batch and "series_runs" in inspect.signature(impl.run_many).parameters

    def fly(items):
        if adapter.has_batch:
            if takes:
                return impl.run_many(ctx, items, series_runs=series_runs)
            return impl.run_many(ctx, items)
        return [adapter.run_one(ctx, *it) for it in items]

    warm = items_of([n])                      # one run past the timed ones: numba, caches
    fly(warm)
    items = items_of(list(range(n)))
    t0 = time.perf_counter()
    res = fly(items)
    dt = time.perf_counter() - t0
    rows = [(it[0], r.get("status"), r.get("reason", ""), r.get("metrics") or {}) for it, r in zip(items, res)]
    ok = sum(r[1] == "ok" for r in rows)
    statuses = {}
    for r in rows:
        statuses[r[1]] = statuses.get(r[1], 0) + 1
    return {"scenario": name, "mission": sc.mission, "navigation": sc.navigation, "runs": n, "ok": ok,
            "seconds": dt, "ok_runs_per_second": ok / dt, "runs_per_second": n / dt, "setup_s": setup_s,
            "prepare_s": prepare_s, "hash": run_hash(rows), "statuses": statuses,
            "metrics": {str(r[0]): {k: _plain(v) for k, v in r[3].items()} for r in rows},
            "status_by_run": {str(r[0]): r[1] for r in rows}}


def main() -> int:
    req = json.loads(sys.stdin.read())
    import numba

    numba.set_num_threads(1)
    from lunarmc.config import load_config

    cfg = load_config(req["config"], list(req.get("overrides") or []))
    from lunarmc.config import resolve_path

    gfile = resolve_path(cfg, (cfg.get("gravity") or {}).get("truth", {}).get("file"))
    out = {"lunarmc": os.path.dirname(__import__("lunarmc").__file__), "cases": [],
           "truth_gravity_file": None if gfile is None else str(gfile),
           "truth_gravity_file_found": bool(gfile is not None and gfile.is_file())}
    for case in req["cases"]:
        out["cases"].append(_run_case(cfg, case["scenario"], int(case["runs"]), req.get("series_runs"),
                                      bool(req.get("quick_terrain"))))
    sys.stdout.write("\n@@RESULT@@" + json.dumps(out) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

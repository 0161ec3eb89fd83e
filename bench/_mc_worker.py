"""Worker of ``bench/montecarlo.py``: Monte Carlo runs of one code version, on one core.

Not a benchmark itself (``run_all.py`` skips files starting with ``_``). It imports
``lunarmc`` from ``sys.path`` as set by the caller (``PYTHONPATH``): the working tree, or a
baseline tree extracted from git, so that the same runs are timed and hashed with today's
code and with the baseline in one benchmark run. It uses only the runner's API that both
have (``lunarmc.mc.runner``: ``get_scenario``, ``scenario_config``, ``sample_runs``,
``mission_adapter``; the adapter's ``prepare`` / ``run_many`` / ``run_one``), the way a chunk
job (:func:`lunarmc.mc.runner.run_runs`) calls them.

Protocol: one JSON request per line on stdin, one JSON reply per line on stdout (after the
marker ``@@``), so that the caller can interleave blocks of runs of several workers and
machine-load changes hit every code version alike:

* ``{"cmd": "setup", "config": PATH, "overrides": [...], "quick_terrain": bool,
  "series_runs": 20, "scenarios": [NAME, ...]}`` -> ``{"setup_s": {...}, "lunarmc": DIR,
  "truth_gravity_file": PATH, "truth_gravity_file_found": bool}`` (setups, ``prepare`` and
  one warm-up run per scenario: numba compiled or loaded, caches filled);
* ``{"cmd": "run", "scenario": NAME, "ids": [...]}`` -> ``{"seconds": s, "rows": [[id,
  status, reason, {metric: value}], ...]}`` (``seconds``: the runs only);
* ``{"cmd": "quit"}``.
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
    if v is None:
        return "none"
    try:
        x = float(v)
    except (TypeError, ValueError):
        return repr(v)
    return "nan" if math.isnan(x) else x.hex()


def run_hash(rows) -> str:
    """SHA-256 of ``(run_id, status, reason, metrics)`` rows (metrics sorted by name, floats
    by ``float.hex``: bit for bit)."""
    h = hashlib.sha256()
    for rid, status, reason, metrics in sorted(rows, key=lambda r: int(r[0])):
        h.update(f"{rid}|{status}|{reason}|".encode())
        for k in sorted(metrics):
            h.update(f"{k}={_value(metrics[k])};".encode())
        h.update(b"\n")
    return h.hexdigest()


def _plain(v):
    """A metric value as JSON keeps it exactly: floats as ``float.hex`` strings."""
    if isinstance(v, bool):
        return v
    try:
        return float(v).hex()
    except (TypeError, ValueError):
        return None


class _Worker:
    def __init__(self):
        self.cases = {}

    def setup(self, req):
        import numba

        numba.set_num_threads(1)
        from lunarmc.config import load_config, resolve_path
        from lunarmc.mc import runner
        from lunarmc.mc.seeding import seed_sequence_from_seed

        cfg = load_config(req["config"], list(req.get("overrides") or []))
        self.series_runs = req.get("series_runs")
        gfile = resolve_path(cfg, (cfg.get("gravity") or {}).get("truth", {}).get("file"))
        setup_s = {}
        for name in req["scenarios"]:
            t0 = time.perf_counter()
            sc = runner.get_scenario(cfg, name)
            scfg = runner.scenario_config(cfg, sc)
            adapter = runner.mission_adapter(sc.mission)
            if sc.mission == "descent":
                from lunarmc.descent import montecarlo as dmc

                dmc.cached_setup(scfg, terrain=_small_terrain() if req.get("quick_terrain") else "auto")
            ctx = adapter.prepare(scfg, sc)

            def items_of(ids, scfg=scfg, sc=sc):
                inputs, run_sources, _ = runner.sample_runs(scfg, sc, list(ids))
                return [(int(r["run_id"]), r, seed_sequence_from_seed(int(r["seed"])), run_sources[k])
                        for k, r in enumerate(inputs.to_dict("records"))]

            impl = adapter.impl
            takes = adapter.has_batch and "series_runs" in inspect.signature(impl.run_many).parameters

            def fly(items, adapter=adapter, impl=impl, ctx=ctx, takes=takes):
                if adapter.has_batch:
                    if takes:
                        return impl.run_many(ctx, items, series_runs=self.series_runs)
                    return impl.run_many(ctx, items)
                return [adapter.run_one(ctx, *it) for it in items]

            fly(items_of([10 ** 6]))                  # warm-up: a run outside the timed ones
            self.cases[name] = (items_of, fly)
            setup_s[name] = time.perf_counter() - t0
        return {"setup_s": setup_s, "lunarmc": os.path.dirname(__import__("lunarmc").__file__),
                "truth_gravity_file": None if gfile is None else str(gfile),
                "truth_gravity_file_found": bool(gfile is not None and gfile.is_file())}

    def run(self, req):
        items_of, fly = self.cases[req["scenario"]]
        items = items_of(req["ids"])          # sampling is outside the timing
        t0 = time.perf_counter()
        res = fly(items)
        dt = time.perf_counter() - t0
        rows = [[it[0], r.get("status"), r.get("reason", ""), {k: _plain(v) for k, v in (r.get("metrics") or {}).items()}]
                for it, r in zip(items, res)]
        return {"seconds": dt, "rows": rows}


def main() -> int:
    w = _Worker()
    for line in sys.stdin:
        req = json.loads(line)
        cmd = req.get("cmd")
        if cmd == "quit":
            break
        out = w.setup(req) if cmd == "setup" else w.run(req)
        sys.stdout.write("@@" + json.dumps(out) + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())

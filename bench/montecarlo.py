"""Monte Carlo throughput on one core, against a baseline measured in the same run, with
correctness gates.

The three cases of issue 15 (part 3), each a scenario of ``config/default.yaml`` (truth:
LP165P degree 50, Earth, Sun, Jupiter, SRP with shadows, relativity, tide, drag, DE421
rotation; onboard degree 8):

* ``descent_perfect`` - ``descent_dispersed`` (perfect navigation, the kernel batch path);
* ``descent_filter`` - ``descent_filter`` (the filterpy EKF in the loop);
* ``rendezvous_replan`` - ``rendezvous_replan`` (orbit determination and re-planning of
  maneuvers 2-4).

Each is flown, run for run, by three code versions, each in its own long-lived process on
one core (``bench/_mc_worker.py``: the chunk job's adapter calls, ``numba.set_num_threads(1)``,
setup, ``prepare`` and a warm-up run outside the timing); the runs go in blocks (20 / 5 / 2
runs), the versions taking turns block by block (one process computing at a time), so that
changes of the machine's load hit every version alike:

* ``baseline`` - the code before this work (git revision ``BASELINE_REV``, extracted with
  ``git archive`` into ``results/bench/baseline-<rev>/`` and imported from there; its numba
  cache stays there, so only the first benchmark run compiles it);
* ``exact`` - today's code with the corridor gravity table off
  (``descent.truth_gravity_table.enabled=false``): the model of the baseline;
* ``default`` - today's code as configured (table on by default).

Throughput is **successful runs per second** (``ok_runs_per_second``: runs with status ok /
wall time), so a change that makes runs fail early cannot raise it. ``speedup`` is
``default`` over ``baseline``.

Correctness gates (the script exits with status 1 if any fails; the JSON says which):

* ``identical``: the ``exact`` runs table (every run's status, reason and metrics, floats
  bit for bit: SHA-256 of ``float.hex``) equals the baseline's, and for the rendezvous the
  ``default`` one too (its model is unchanged);
* ``approximation`` (descents): the ``default`` runs have the ``exact`` runs' statuses, and
  every metric of :data:`TABLE_TOLERANCES` differs from the exact one by at most
  ``max(TABLE_TOLERANCES[m], REL_SPREAD * spread)`` (the absolute part from the table's
  error bound, the relative part 0.1 % of the metric's spread over the runs; see there);
* ``ok_count``: the ``default`` code has as many successful runs as the baseline.

Usage::

    .venv/bin/python bench/montecarlo.py [--json FILE] [--quick] [--descent-runs N]
        [--filter-runs N] [--rendezvous-runs N] [--baseline REV | --no-baseline]

``--quick``: small synthetic DEMs (400 px / 300 px; the per-run cost hardly depends on
them) and a few runs. Default runs: 200 / 100 / 40. Targets (issue 15, one core): 100
descents/s with perfect navigation, 20 with the filter, 8 rendezvous/s; ``meets_target``
in the JSON (not a gate: timings depend on the machine's load, recorded in ``machine``).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tarfile
import time
from io import BytesIO
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
import _common  # noqa: E402

CONFIG = "config/default.yaml"
#: The code before the speed work of issue 15 part 3 (the branch point of ``wp-speed``).
BASELINE_REV = "900e9cb"
TARGETS = {"descent_perfect": 100.0, "descent_filter": 20.0, "rendezvous_replan": 8.0}
SCENARIOS = {"descent_perfect": "descent_dispersed", "descent_filter": "descent_filter",
             "rendezvous_replan": "rendezvous_replan"}
#: Largest allowed |table - exact| per metric: ``max(TABLE_TOLERANCES[m], REL_SPREAD * std)``
#: with ``std`` the metric's spread over the runs. The table's acceleration error is <= 1e-10
#: m/s^2 (tests/test_gravity_table.py): over a 550 s descent <= 0.5 * 1e-10 * 550^2 =
#: 1.5e-5 m of position and 5.5e-8 m/s of velocity, hence the absolute part (1e-4 m, 1e-5
#: m/s, 1e-5 kg, 1e-4 s; perfect-navigation runs measured <= 2e-7 m, 4e-8 kg). In the closed
#: loop with the filter, discrete decisions (a Newton iteration of the braking guidance in a
#: cycle or not, residual vs tolerance; the event root-finding tolerance) turn such a change
#: into a small but discrete one (measured on 100 runs: fuel 3.8e-5 kg, duration 5e-5 s,
#: landing point 3e-6 m), bounded by the relative part: 0.1 % of the spread over the runs,
#: 100x below the sampling error of a 100-run statistic (~10 % of the spread).
TABLE_TOLERANCES = {
    "landing_east_m": 1e-4, "landing_north_m": 1e-4, "landing_error_m": 1e-4,
    "fuel_kg": 1e-5, "duration_s": 1e-4, "touchdown_vertical_speed_mps": 1e-5,
    "touchdown_horizontal_speed_mps": 1e-5, "hover_position_error_m": 1e-4,
    "braking_end_height_error_m": 1e-4, "braking_end_speed_error_mps": 1e-5,
}
REL_SPREAD = 1e-3


# ----------------------------------------------------------------------- code versions
def baseline_tree(rev: str, root: Path = ROOT) -> Path:
    """The source tree of git revision ``rev`` under ``results/bench/baseline-<rev>/`` (made
    with ``git archive`` the first time)."""
    full = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=root, capture_output=True,
                          text=True)
    if full.returncode != 0:
        raise RuntimeError(f"baseline revision {rev!r} not found in {root} ({full.stderr.strip()})")
    sha = full.stdout.strip()
    dest = root / "results" / "bench" / f"baseline-{sha[:12]}"
    stamp = dest / ".complete"
    if not stamp.exists():
        arc = subprocess.run(["git", "archive", "--format=tar", sha, "src", "config", "workflow/schemas"],
                             cwd=root, capture_output=True)
        if arc.returncode != 0:
            raise RuntimeError(f"git archive {sha} failed: {arc.stderr.decode()[-500:]}")
        dest.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=BytesIO(arc.stdout)) as tf:
            tf.extractall(dest)
        stamp.write_text(sha + "\n")
    return dest


class Worker:
    """A ``bench/_mc_worker.py`` process with ``lunarmc`` imported from ``tree/src``."""

    def __init__(self, tree: Path, label: str, log_dir: Path):
        env = dict(os.environ)
        env["PYTHONPATH"] = str(tree / "src") + os.pathsep + env.get("PYTHONPATH", "")
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        env.setdefault("OMP_NUM_THREADS", "1")
        env["NUMBA_NUM_THREADS"] = "1"
        if "LUNARMC_DATA_DIR" not in env and _common.DATA_DIR.is_dir():
            env["LUNARMC_DATA_DIR"] = str(_common.DATA_DIR)
        self.tree, self.label = tree, label
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log = open(log_dir / f"worker-{label}.log", "w")
        self.p = subprocess.Popen([sys.executable, str(HERE / "_mc_worker.py")], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=self.log, text=True, env=env, cwd=str(ROOT))

    def send(self, req: dict) -> None:
        self.p.stdin.write(json.dumps(req) + "\n")
        self.p.stdin.flush()

    def reply(self) -> dict:
        for line in self.p.stdout:
            if line.startswith("@@"):
                return json.loads(line[2:])
        self.log.flush()
        raise RuntimeError(f"worker {self.label} ended (exit {self.p.wait()}), see {self.log.name}")

    def call(self, req: dict) -> dict:
        self.send(req)
        return self.reply()

    def close(self) -> None:
        try:
            self.send({"cmd": "quit"})
            self.p.wait(timeout=60)
        except Exception:  # noqa: BLE001 - a worker that is gone already
            self.p.kill()
        self.log.close()


def _blocks(n: int, size: int) -> list:
    return [list(range(i, min(n, i + size))) for i in range(0, n, size)]


# ------------------------------------------------------------------------------ checks
def _num(v):
    if v is None or isinstance(v, bool):
        return None if v is None else float(v)
    return float.fromhex(v) if isinstance(v, str) else float(v)


def compare_metrics(a: dict, b: dict, tolerances: dict, rel_spread: float = None) -> dict:
    """Largest |a - b| per metric over the runs (NaN in both: equal), the spread (std) of
    ``a`` over the runs, and the tolerance ``max(tolerances[m], rel_spread * std)``."""
    rel = REL_SPREAD if rel_spread is None else rel_spread
    out = {}
    for m, tol in tolerances.items():
        diffs, vals = [], []
        for rid, ma in a.items():
            x, y = _num(ma.get(m)), _num(b.get(rid, {}).get(m))
            if x is None and y is None or (x is not None and y is not None and math.isnan(x) and math.isnan(y)):
                continue
            if x is None or y is None or math.isnan(x) or math.isnan(y):
                diffs.append(math.inf)
                continue
            diffs.append(abs(x - y))
            vals.append(x)
        mx = max(diffs) if diffs else 0.0
        n = len(vals)
        mean = sum(vals) / n if n else 0.0
        std = math.sqrt(sum((v - mean) ** 2 for v in vals) / n) if n else 0.0
        t = max(tol, rel * std)
        out[m] = {"max_abs_diff": mx, "tolerance": t, "tolerance_abs": tol, "std_over_runs": std, "ok": mx <= t}
    return out


def gates(case: str, res: dict) -> dict:
    """Correctness gates of one case from the ``baseline`` / ``exact`` / ``default`` results."""
    base, exact, dflt = res.get("baseline"), res.get("exact"), res["default"]
    g = {}
    if base is not None:
        g["identical"] = {"ok": exact["hash"] == base["hash"], "exact_hash": exact["hash"],
                          "baseline_hash": base["hash"]}
        if case == "rendezvous_replan":
            g["identical"]["ok"] = g["identical"]["ok"] and dflt["hash"] == base["hash"]
        g["ok_count"] = {"ok": dflt["ok"] >= base["ok"], "default_ok": dflt["ok"], "baseline_ok": base["ok"]}
    if case != "rendezvous_replan":
        cmp = compare_metrics(exact["metrics"], dflt["metrics"], TABLE_TOLERANCES)
        same_status = exact["status_by_run"] == dflt["status_by_run"]
        g["approximation"] = {"ok": same_status and all(v["ok"] for v in cmp.values()),
                              "same_statuses": same_status, "metrics": cmp}
    return g


def _case_summary(name: str, res: dict) -> dict:
    d = res["default"]
    b = res.get("baseline")
    out = {"scenario": SCENARIOS[name], "runs": d["runs"],
           "ok_runs_per_second": {k: v["ok_runs_per_second"] for k, v in res.items()},
           "ok": {k: v["ok"] for k, v in res.items()}, "statuses": {k: v["statuses"] for k, v in res.items()},
           "seconds": {k: v["seconds"] for k, v in res.items()},
           "target_ok_runs_per_second": TARGETS[name],
           "meets_target": d["ok_runs_per_second"] >= TARGETS[name]}
    if b is not None and b["ok_runs_per_second"] > 0:
        out["speedup"] = d["ok_runs_per_second"] / b["ok_runs_per_second"]
        out["speedup_exact"] = res["exact"]["ok_runs_per_second"] / b["ok_runs_per_second"]
    out["gates"] = gates(name, res)
    out["gates_ok"] = all(v["ok"] for v in out["gates"].values())
    return out


def _result(rows: list, seconds: float) -> dict:
    from _mc_worker import run_hash

    ok = sum(r[1] == "ok" for r in rows)
    statuses = {}
    for r in rows:
        statuses[r[1]] = statuses.get(r[1], 0) + 1
    return {"runs": len(rows), "ok": ok, "seconds": seconds, "ok_runs_per_second": ok / seconds,
            "runs_per_second": len(rows) / seconds, "hash": run_hash(rows), "statuses": statuses,
            "metrics": {str(r[0]): r[3] for r in rows}, "status_by_run": {str(r[0]): r[1] for r in rows}}


def main(argv=None) -> int:
    ap = _common.base_parser(__doc__.split("\n\n")[0])
    ap.add_argument("--descent-runs", type=int, default=None, help="perfect-navigation descents (200; --quick 30)")
    ap.add_argument("--filter-runs", type=int, default=None, help="filter descents (100; --quick 6)")
    ap.add_argument("--rendezvous-runs", type=int, default=None, help="rendezvous runs (40; --quick 3)")
    ap.add_argument("--baseline", default=BASELINE_REV, help=f"git revision of the baseline (default {BASELINE_REV})")
    ap.add_argument("--no-baseline", action="store_true", help="skip the baseline (no speedup, no identity gate)")
    args = ap.parse_args(argv)
    quick = bool(args.quick)
    n = {"descent_perfect": int(args.descent_runs or (30 if quick else 200)),
         "descent_filter": int(args.filter_runs or (6 if quick else 100)),
         "rendezvous_replan": int(args.rendezvous_runs or (3 if quick else 40))}
    block = {"descent_perfect": 20, "descent_filter": 5, "rendezvous_replan": 2}
    t_start = time.perf_counter()
    trees = {"exact": ROOT, "default": ROOT}
    if not args.no_baseline:
        trees = {"baseline": baseline_tree(args.baseline), **trees}
    over = {"baseline": [], "exact": ["descent.truth_gravity_table.enabled=false"], "default": []}
    cases_of = {v: ["descent_perfect", "descent_filter"] + ([] if v == "exact" else ["rendezvous_replan"])
                for v in trees}
    log_dir = ROOT / "results" / "bench" / "logs"
    workers = {v: Worker(t, v, log_dir) for v, t in trees.items()}
    try:
        # setups (not timed) side by side, then the timed blocks one at a time, the versions
        # taking turns, so that changes of the machine's load hit every version alike
        for v, w in workers.items():
            w.send({"cmd": "setup", "config": str(trees[v] / CONFIG), "overrides": over[v], "quick_terrain": quick,
                    "series_runs": 20, "scenarios": [SCENARIOS[c] for c in cases_of[v]]})
        info = {}
        for v, w in workers.items():
            info[v] = w.reply()
            want = str((trees[v] / "src" / "lunarmc").resolve())
            if str(Path(info[v]["lunarmc"]).resolve()) != want:
                raise RuntimeError(f"worker {v} imported lunarmc from {info[v]['lunarmc']}, not {want}")
            if not info[v]["truth_gravity_file_found"]:
                print(f"warning: {v}: truth gravity file {info[v]['truth_gravity_file']} not found (built-in field; "
                      "set LUNARMC_DATA_DIR)", file=sys.stderr)
            print(f"== {v}: set up ({trees[v]})", flush=True)
        acc = {c: {v: ([], 0.0) for v in trees if c in cases_of[v]} for c in n}
        for c in n:
            for k, ids in enumerate(_blocks(n[c], block[c])):
                order = [v for v in trees if c in cases_of[v]]
                order = order[k % len(order):] + order[:k % len(order)]
                for v in order:
                    r = workers[v].call({"cmd": "run", "scenario": SCENARIOS[c], "ids": ids})
                    rows, sec = acc[c][v]
                    acc[c][v] = (rows + r["rows"], sec + r["seconds"])
            print(f"== {c}: {n[c]} runs per version", flush=True)
    finally:
        for w in workers.values():
            w.close()
    results = {c: {v: _result(*acc[c][v]) for v in acc[c]} for c in n}
    results["rendezvous_replan"]["exact"] = results["rendezvous_replan"]["default"]
    summary = {k: _case_summary(k, v) for k, v in results.items()}
    ok = all(s["gates_ok"] for s in summary.values())
    rows = []
    for k, s in summary.items():
        r = s["ok_runs_per_second"]
        rows.append([k, s["runs"], r.get("baseline"), r["exact"], r["default"], s.get("speedup"),
                     s["target_ok_runs_per_second"], s["meets_target"], "ok" if s["gates_ok"] else "FAILED"])
    print(_common.fmt_table(rows, ["case", "runs", "baseline ok/s", "exact ok/s", "default ok/s", "speedup",
                                   "target", "meets", "gates"]))
    for k, s in summary.items():
        for gname, gv in s["gates"].items():
            if not gv["ok"]:
                print(f"GATE FAILED: {k} {gname}: {json.dumps(gv)[:2000]}", file=sys.stderr)
    data = {"benchmark": "montecarlo", "quick": quick, "config": CONFIG,
            "baseline_rev": None if args.no_baseline else args.baseline, "cases": summary, "gates_ok": ok,
            "raw": {k: {v: {kk: vv for kk, vv in r.items() if kk not in ("metrics", "status_by_run")}
                        for v, r in res.items()} for k, res in results.items()},
            "workers": info, "machine": _common.machine_info(),
            "settings": {"runs": n, "block": block, "wall_s": time.perf_counter() - t_start}}
    if args.json:
        _common.write_json(args.json, data)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

"""Subcommand definitions: each parses arguments and calls one package function."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from lunarmc.cli import command


def _out_dir(value: str) -> str:
    """argparse type of ``--out DIR``: an existing file there is an error (exit 2) before any work."""
    import argparse

    p = Path(value)
    if p.exists() and not p.is_dir():
        raise argparse.ArgumentTypeError(f"{value!r} is an existing file, expected a folder for the outputs")
    return value


def _out_file(value: str) -> str:
    """argparse type of ``--out FILE``: an existing folder there is an error (exit 2)."""
    import argparse

    if Path(value).is_dir():
        raise argparse.ArgumentTypeError(f"{value!r} is a folder, expected a file name")
    return value


def _probability(value: str) -> float:
    """argparse type of a probability strictly between 0 and 1."""
    import argparse
    import math

    try:
        v = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability in (0, 1), got {value!r}") from None
    if not (math.isfinite(v) and 0.0 < v < 1.0):
        raise argparse.ArgumentTypeError(f"expected a probability in (0, 1), got {value}")
    return v


@command("config", "show", help="print the validated config (defaults filled in) as JSON")
def _config_show_args(p):
    pass


@_config_show_args.register
def _config_show(args, cfg):
    json.dump(cfg, sys.stdout, indent=2, default=str)
    sys.stdout.write("\n")


@command("config", "validate", help="validate a config; exit 2 naming the bad field")
def _config_validate_args(p):
    pass


@_config_validate_args.register
def _config_validate(args, cfg):
    print(f"ok: {args.config or '(defaults)'}")


@command("propagate", help="propagate the configured initial state; writes final_state.json and trajectory.parquet")
def _propagate_args(p):
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir, help="output folder")


@_propagate_args.register
def _propagate(args, cfg):
    from lunarmc.propagation import run_propagate

    s = run_propagate(cfg, Path(args.out))
    print(f"propagated {s['t_s']:.0f} s ({s['n_steps']} steps, {s['method']}): final r_mci_m = "
          f"[{', '.join(f'{x:.3f}' for x in s['r_mci_m'])}] -> {args.out}")


@command("verify", help="check the dynamics core against independent references; writes propagation_checks.*")
def _verify_args(p):
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir, help="output folder")


@_verify_args.register
def _verify(args, cfg):
    from lunarmc.verification import run_verify

    df = run_verify(cfg, Path(args.out))
    for r in df.itertuples():
        print(f"{'PASS' if r.passed else 'FAIL'} {r.check}: {r.quantity} = {r.value:.3g} {r.unit} (tol {r.tolerance:g})")
    return 0 if df["passed"].all() else 1


def _mc_common(p):
    p.add_argument("--scenario", required=True, help="scenario name (montecarlo.scenarios[].name)")


@command("mc", "chunk", help="run one chunk of a Monte Carlo scenario")
def _mc_chunk_args(p):
    _mc_common(p)
    p.add_argument("--chunk", type=int, required=True, help="chunk index, 0-based")
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir,
                   help="folder for runs_<chunk>.parquet and events_<chunk>.parquet")
    p.add_argument("--series-root", metavar="DIR", help="root of the hive-partitioned time-series dataset")
    p.add_argument("--no-progress", action="store_true")


@_mc_chunk_args.register
def _mc_chunk(args, cfg):
    from lunarmc.mc.runner import run_chunk

    t = run_chunk(cfg, args.scenario, args.chunk, Path(args.out),
                  series_root=Path(args.series_root) if args.series_root else None, progress=not args.no_progress)
    n_fail = int((t["status"] != "ok").sum()) if len(t) else 0
    print(f"{args.scenario} chunk {args.chunk}: {len(t)} runs, {n_fail} failed")


@command("mc", "gather", help="gather a scenario's chunk tables into runs.parquet and events.parquet")
def _mc_gather_args(p):
    _mc_common(p)
    p.add_argument("--chunk-dir", required=True, metavar="DIR")
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)


@_mc_gather_args.register
def _mc_gather(args, cfg):
    from lunarmc.mc.runner import gather

    runs = gather(cfg, args.scenario, Path(args.chunk_dir), Path(args.out))
    print(f"{args.scenario}: {len(runs)} runs, {int((runs['status'] != 'ok').sum())} failed -> {args.out}")


@command("mc", "stats", help="statistics table of a scenario from its runs table")
def _mc_stats_args(p):
    _mc_common(p)
    p.add_argument("--runs", required=True, metavar="FILE")
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)


@_mc_stats_args.register
def _mc_stats(args, cfg):
    from lunarmc.mc.runner import scenario_stats

    s = scenario_stats(cfg, args.scenario, Path(args.runs), Path(args.out))
    print(f"{args.scenario}: {len(s)} statistics -> {args.out}")


@command("mc", "rerun", help="re-run one Monte Carlo run from its id and seed")
def _mc_rerun_args(p):
    p.add_argument("--mission", required=True, choices=["descent", "rendezvous", "ishigami", "linear"])
    p.add_argument("--run", type=int, required=True, help="run id")
    p.add_argument("--scenario", help="scenario name (default: the first of the mission)")
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)


@_mc_rerun_args.register
def _mc_rerun(args, cfg):
    from lunarmc.mc.runner import rerun

    doc = rerun(cfg, args.mission, args.run, Path(args.out), scenario=args.scenario)
    r = doc["run"]
    print(f"{doc['scenario']} run {r['run_id']} (seed {r['seed']}): {r['status']} {r['reason']}".rstrip())


@command("mc", "runcount", help="runs needed to demonstrate a success probability at a confidence")
def _mc_runcount_args(p):
    p.add_argument("--p", type=_probability, help="success probability in (0, 1) (default montecarlo.success_probability)")
    p.add_argument("--confidence", type=_probability, help="confidence in (0, 1) (default montecarlo.confidence)")


@_mc_runcount_args.register
def _mc_runcount(args, cfg):
    from lunarmc.mc.runcount import run_count_table

    p = args.p if args.p is not None else cfg["montecarlo"]["success_probability"]
    c = args.confidence if args.confidence is not None else cfg["montecarlo"]["confidence"]
    print(run_count_table(p, c).to_string(index=False))


@command("rendezvous", "plan", help="four-impulse rendezvous plan; writes DIR/plan.json")
def _rv_plan_args(p):
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)
    p.add_argument("--navigation", choices=["perfect", "filter"], default="perfect",
                   help="with 'filter', orbit determination from tracking before maneuvers 2-4 and re-planning")


@_rv_plan_args.register
def _rv_plan(args, cfg):
    from lunarmc.rendezvous import run_plan

    if args.navigation == "filter":
        from lunarmc.navigation.rendezvous import run_plan_navigated

        plan = run_plan_navigated(cfg, Path(args.out))
    else:
        plan = run_plan(cfg, Path(args.out))
    dvs = ", ".join(f"{m['dv_mps']:.3f}" for m in plan["maneuvers"])
    w = plan["windows"]
    windows = ("tracking windows respected" if w["ok"] else "tracking windows VIOLATED") if w["enabled"] \
        else "tracking windows not checked (rendezvous.windows.enabled: false)"
    print(f"plan {plan['status']} ({plan['strategy']}): dv = [{dvs}] m/s, total {plan['total_dv_mps']:.3f} m/s, "
          f"converged={plan['converged']} in {plan['iterations']} iterations, {windows} -> {args.out}/plan.json")


@command("rendezvous", "map", help="total delta-v over (u1, u3, u4) with windows ignored; writes DIR/dv_map.parquet")
def _rv_map_args(p):
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)


@_rv_map_args.register
def _rv_map(args, cfg):
    from lunarmc.rendezvous import run_map

    s = run_map(cfg, Path(args.out))
    print(f"dv map -> {args.out}/dv_map.parquet")


@command("rank", help="rank the error sources from the Monte Carlo tables; writes DIR/ranking.{parquet,csv}")
def _rank_args(p):
    p.add_argument("--mc-dir", metavar="DIR", help="folder holding <mission>/<scenario>/runs.parquet (default results/<study>/mc)")
    p.add_argument("--omission", nargs="*", default=[], metavar="FILE",
                   help="omission tables (lunarmc omission) whose rows go into the ranking table")
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)


@_rank_args.register
def _rank(args, cfg):
    from lunarmc.analysis.study import run_rank

    mc_dir = Path(args.mc_dir) if args.mc_dir else Path(cfg["paths"]["results_dir"]) / cfg["study"]["name"] / "mc"
    df = run_rank(cfg, mc_dir, Path(args.out), omission=[Path(p) for p in args.omission])
    top = df[df["rank"] == 1] if len(df) else df
    for r in top.itertuples():
        print(f"{r.mission}/{r.scenario} {r.metric} [{r.method}]: {r.source} (index {r.index:.3g}, effect {r.effect:.3g})")


@command("omission", help="force-model ranking by omission of one mission; writes DIR/omission_<mission>.parquet")
def _omission_args(p):
    p.add_argument("--mission", required=True, choices=["descent", "rendezvous"])
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)


@_omission_args.register
def _omission(args, cfg):
    from lunarmc.analysis.omission import run_omission

    df = run_omission(cfg, args.mission, Path(args.out))
    for (method, metric), g in df.groupby(["method", "metric"], sort=False):
        top = g[g["status"] == "computed"].sort_values("rank").head(4)
        order = ", ".join(f"{r.source} {r.effect:.3g} {r.unit}" for r in top.itertuples())
        print(f"{args.mission} {method} {metric}: {order}")
    print(f"-> {Path(args.out) / f'omission_{args.mission}.parquet'}")


@command("descent", "nominal", help="nominal six-phase descent; writes summary.json, trajectory.parquet, hazard maps")
def _descent_nominal_args(p):
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)
    p.add_argument("--navigation", choices=["perfect", "filter"], default="perfect",
                   help="with 'filter', guidance flies on the onboard filter's estimate (writes navigation.parquet)")


@_descent_nominal_args.register
def _descent_nominal(args, cfg):
    from lunarmc.descent.simulate import run_nominal

    s = run_nominal(cfg, Path(args.out), navigation=args.navigation)
    td = s["touchdown"]
    print(f"descent {s.get('status', 'ok')}: fuel {s['fuel_kg']:.2f} kg (optimum {s.get('optimal_reference_fuel_kg')}), "
          f"{s['duration_s']:.1f} s, touchdown {td['vertical_speed_mps']:.2f} m/s vertical, "
          f"{td['distance_to_site_m']:.2f} m from the site, safe={td['safe']} -> {args.out}")


@command("record", help="write a Rerun recording (.rrd) of a descent or rendezvous, or stream it to a viewer")
def _record_args(p):
    p.add_argument("--mission", required=True, choices=["descent", "rendezvous"])
    p.add_argument("--run", type=int, help="Monte Carlo run id (re-simulated from its seed); default: the nominal")
    p.add_argument("--scenario", help="Monte Carlo scenario of --run (default: the first of the mission)")
    p.add_argument("--nominal-dir", metavar="DIR", help="reuse a 'descent nominal' output folder instead of re-flying")
    p.add_argument("--out", metavar="FILE.rrd", type=_out_file, help="recording file to write")
    p.add_argument("--connect", nargs="?", const=True, default=None, metavar="URL",
                   help="stream live to a running viewer (default rerun+http://127.0.0.1:9876/proxy)")
    p.add_argument("--pace", type=float, default=0.0, metavar="X",
                   help="with --connect: fly at most X mission seconds per wall-clock second (0: as fast as it "
                        "computes)")


@_record_args.register
def _record(args, cfg):
    from lunarmc.errors import InputError
    from lunarmc.recording.cli import record

    if args.out is None and args.connect is None:
        raise InputError("record: give --out FILE.rrd, --connect [URL], or both")
    if args.pace < 0:
        raise InputError(f"record --pace: expected a factor >= 0, got {args.pace}")
    info = record(cfg, args.mission, run=args.run, scenario=args.scenario, out=args.out, connect=args.connect,
                  nominal_dir=args.nominal_dir, pace=args.pace)
    status = f", {info['status']}" if info.get("status") else ""
    print(f"recorded {args.mission} ({info['what']}{status}) -> {', '.join(str(x) for x in (args.out, info.get('url')) if x)}")


@command("terrain", help="write the study's two DEMs (2.4 km and 100 m views), hazard maps and sites")
def _terrain_args(p):
    p.add_argument("--out", required=True, metavar="DIR", type=_out_dir)


@_terrain_args.register
def _terrain(args, cfg):
    from lunarmc.terrain.study import run_terrain

    doc = run_terrain(cfg, Path(args.out))
    best = (doc["coarse_candidates"] or [{}])[0]
    print(f"terrain: {doc['description'].get('coarse')}; best coarse site {best} -> {args.out}")


@command("record-study", help="Rerun recording of a descent Monte Carlo scenario (landing cloud, ellipses, worst cases)")
def _record_study_args(p):
    p.add_argument("--scenario", required=True)
    p.add_argument("--mc-dir", required=True, metavar="DIR", help="results/<study>/mc")
    p.add_argument("--terrain-dir", metavar="DIR", help="results/<study>/terrain (DEM and hazard map)")
    p.add_argument("--out", required=True, metavar="FILE.rrd", type=_out_file)


@_record_study_args.register
def _record_study(args, cfg):
    from lunarmc.recording.cli import record_descent_study

    info = record_descent_study(cfg, args.scenario, Path(args.mc_dir), args.out,
                                Path(args.terrain_dir) if args.terrain_dir else None)
    print(f"recorded {info['runs']} runs, worst cases {', '.join(info['worst'])} -> {args.out}")


@command("report", help="Markdown report of a study (report.md, figures/, tables/) from its results folder")
def _report_args(p):
    p.add_argument("--results", metavar="DIR", help="results/<study> (default from the config)")
    p.add_argument("--out", metavar="DIR", type=_out_dir, help="output folder (default: the results folder)")


@_report_args.register
def _report(args, cfg):
    from lunarmc.analysis.report import run_report

    res = Path(args.results) if args.results else Path(cfg["paths"]["results_dir"]) / cfg["study"]["name"]
    out = Path(args.out) if args.out else res
    m = run_report(cfg, res, out)
    for kind in ("landing", "aim", "histograms", "ranking", "navigation"):  # every report() folder exists
        (out / "figures" / kind).mkdir(parents=True, exist_ok=True)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    print(f"report: {m['report']} ({len(m['figures'])} figures, {len(m['tables'])} tables, "
          f"{len(m['missing'])} parts not available)")

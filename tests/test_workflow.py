"""The Snakemake DAG: dry-runs locally and with the SLURM profile; lint findings are only the
documented one (no conda envs: the virtualenv built from the lock file runs every rule)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))


def _work(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    (work / "config").symlink_to(ROOT / "config")
    return work


def _dry(tmp_path, *extra):
    return subprocess.run([SNAKEMAKE, "-s", str(ROOT / "Snakefile"), "--directory", str(_work(tmp_path)), "-n",
                           "--cores", "2", *extra], capture_output=True, text=True)


def test_default_study_dry_runs_with_every_stage(tmp_path):
    res = _dry(tmp_path)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    for rule in ("resolved_config", "verify_propagation", "propagate", "terrain", "descent_nominal",
                 "rendezvous_plan", "rendezvous_map", "record_descent_nominal"):
        assert re.search(rf"^{rule}\s+\d+$", res.stdout, re.M), rule


def test_slurm_profile_dry_runs(tmp_path):
    res = _dry(tmp_path, "--workflow-profile", str(ROOT / "workflow" / "profiles" / "slurm"))
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "descent_nominal" in res.stdout


def test_toy_study_dag_scatters_chunks(tmp_path):
    res = _dry(tmp_path, "--configfile", str(ROOT / "config" / "test" / "toy_study.yaml"))
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    # 3 + 3 + 3 + 2 chunk jobs (scenario chunks override the default count)
    assert re.search(r"^mc_chunk\s+11$", res.stdout, re.M), res.stdout[-2000:]
    assert re.search(r"^mc_gather\s+4$", res.stdout, re.M)
    # the force-model ranking by omission of the rendezvous (omission.missions of the toy study)
    assert re.search(r"^omission\s+1$", res.stdout, re.M), res.stdout[-2000:]


def test_lint_has_only_the_documented_finding():
    res = subprocess.run([SNAKEMAKE, "--lint", "--directory", str(ROOT)], capture_output=True, text=True, cwd=ROOT)
    findings = set(re.findall(r"^\s+\* (.+?):\s*$", res.stdout + res.stderr, re.M))
    assert findings <= {"Specify a conda environment or container for each rule."}, findings


def test_toy_study_end_to_end_with_snakemake_report(tmp_path):
    """A tiny study runs through the whole DAG (chunks, gather, statistics, ranking, report) and
    `snakemake --report` builds the HTML report; every figure and table report.md names exists."""
    import os

    from lunarmc.analysis.report import check_report

    work = _work(tmp_path)
    base = [SNAKEMAKE, "-s", str(ROOT / "Snakefile"), "--directory", str(work)]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    toy = str(ROOT / "config" / "test" / "toy_study.yaml")
    res = subprocess.run(base + ["--cores", "2", "--configfile", toy], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    md = work / "results" / "toy" / "report.md"
    assert md.is_file()
    assert check_report(md)  # raises naming any missing figure or table
    text = md.read_text()
    for section in ("Statistics", "Ranking", "Provenance"):
        assert section.lower() in text.lower(), section
    # the omission rows reach ranking.csv and the report's force-model table
    import pandas as pd

    rank = pd.read_csv(work / "results" / "toy" / "ranking" / "ranking.csv")
    om_rows = rank[rank["method"].isin(["omission_open_loop", "omission_closed_loop"])]
    assert set(om_rows["mission"]) == {"rendezvous"} and len(om_rows["source"].unique()) == 10
    assert "### Force-model ranking by omission" in text and "force_model_rendezvous.svg" in text
    html = work / "results" / "toy" / "report.html"
    res = subprocess.run(base + ["--configfile", toy, "--report", str(html)], capture_output=True, text=True, env=env)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    assert html.is_file() and html.stat().st_size > 10_000
    # --- incremental re-runs on the finished study: a job re-runs when the config sections it
    # reads change, not whenever the (single, resolved) config file is rewritten
    import yaml

    def planned(cfg_doc):
        f = tmp_path / "changed.yaml"
        f.write_text(yaml.safe_dump(cfg_doc))
        r = subprocess.run(base + ["-n", "--cores", "2", "--configfile", str(f)], capture_output=True, text=True,
                           env=env)
        assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
        return _job_counts(r.stdout)

    doc = yaml.safe_load(Path(toy).read_text())
    assert planned(doc) == {}  # nothing to do for the unchanged config
    other = dict(doc, descent={"site": {"lat_deg": 44.0}})  # a section no toy job reads
    assert set(planned(other)) == {"resolved_config", "rank", "report_md", "all"}
    other = dict(doc, rendezvous={"windows": {"elevation_mask_deg": 7.5}})  # read by the rendezvous omission
    assert planned(other) == {"resolved_config": 1, "group_config": 1, "omission": 1, "rank": 1, "report_md": 1,
                              "all": 1}
    scs = [dict(s) for s in doc["montecarlo"]["scenarios"]]
    scs[3]["runs"] = 40  # linear_mc only
    jobs = planned(dict(doc, montecarlo=dict(doc["montecarlo"], scenarios=scs)))
    assert jobs == {"resolved_config": 1, "group_config": 1, "mc_chunk": 2, "mc_gather": 1, "mc_statistics": 1,
                    "rank": 1, "report_md": 1, "all": 1}, jobs


def _job_counts(dry_run_stdout: str) -> dict:
    """Rule -> job count of the 'Job stats' table of a dry run ({} if nothing to do)."""
    if "Job stats:" not in dry_run_stdout:
        return {}
    table = dry_run_stdout.split("Job stats:", 1)[1]
    counts = {}
    for line in table.splitlines()[3:]:
        m = re.match(r"^(\w+)\s+(\d+)$", line.strip())
        if not m:
            break
        if m.group(1) != "total":
            counts[m.group(1)] = int(m.group(2))
    return counts

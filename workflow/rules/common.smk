# Config resolution and validation (once, before any job) and helpers shared by every rule file.
import os
import shlex
import sys

from snakemake.utils import min_version, validate

min_version("9.0")

try:
    from lunarmc.config import workflow_config as _workflow_config
    from lunarmc.errors import InputError as _InputError
except ImportError as _exc:  # all jobs run the package: say so before any of them
    raise ImportError(f"lunarmc is not importable by the Python running Snakemake ({sys.executable}); "
                      "`make study` builds the virtualenv and runs Snakemake from it") from _exc

# The study config is read by lunarmc, not merged by Snakemake: the one --configfile (default
# config/default.yaml), strictly (duplicate keys, unknown keys, an empty file are errors), with
# the --config key=value entries merged on, then validated with the schema and every semantic
# check of the package (lunarmc.config.workflow_config). The DAG therefore resolves exactly what
# `lunarmc config show --config FILE` gives. A bad config stops here, before any job, with the
# package's one-line message (exit status 1, Snakemake's for a workflow error).
try:
    _resolved, LUNARMC_CONFIG_FILE = _workflow_config(workflow.config_settings.configfiles,
                                                      workflow.config_settings.config)
except _InputError as _exc:
    raise WorkflowError(f"lunarmc: error: {_exc}") from None
config.clear()
config.update(_resolved)

validate(config, "../schemas/config.schema.yaml")

STUDY = config["study"]["name"]
MISSIONS_ON = set(config["study"]["missions"])
RESULTS = f"{config['paths']['results_dir']}/{STUDY}"
LOGS = f"{RESULTS}/logs"
BENCH = f"{RESULTS}/benchmarks"
RESOLVED_CONFIG = f"{RESULTS}/config.yaml"

# Lint note (kept on purpose): `snakemake --lint` asks for a conda env or container per rule.
# lunarmc rules run in the project's virtualenv, which `make` builds from the exact versions
# of .ci/constraints.txt; no conda is available on the target machines, so an untested env
# file would only pretend to pin what the lock file already pins.
# The CLI run with the interpreter Snakemake itself runs on (the project's virtualenv),
# so rules work whether or not .venv/bin is on PATH.
LUNARMC = f"{shlex.quote(sys.executable)} -m lunarmc"

_TARGETS = []


def register_target(*paths):
    """Rule files add their final outputs here; `rule all` requests them."""
    _TARGETS.extend(paths)


def all_outputs():
    return _TARGETS




# ---- Which part of the config a job reads (incremental re-runs)
# A job reads the config from the copy of its group, `results/<study>/config/<group>.yaml` (the
# whole resolved config). A group's copy is rewritten only when the config sections its jobs
# read change (a fingerprint param), so changing a rendezvous setting re-runs the rendezvous
# jobs, the ranking and the report, not the descent Monte Carlo; changing one scenario re-runs
# that scenario alone. The sections are the package's (lunarmc.config.MISSION_SECTIONS, also
# the descent setup's cache key); tests/test_workflow.py checks the re-runs on a finished
# study. Jobs reading everything (ranking, report) read RESOLVED_CONFIG, rewritten whenever
# anything changes.
from lunarmc.config import MISSION_SECTIONS, config_hash as _config_hash, sections as _sections

CONFIG_DIR = f"{RESULTS}/config"
MC_COMMON_SECTIONS = ("montecarlo.chunks", "montecarlo.confidence", "montecarlo.success_probability")


def config_fingerprint(*paths, extra=None):
    """Short hash of the config values at ``paths`` (dotted) and ``extra``."""
    return _config_hash({**_sections(config, paths), "extra": extra})[:16]


def group_fingerprint(group):
    """Fingerprint of what the jobs of a config group read.

    ``verification``/``descent``/``rendezvous``: the mission's sections; ``record_<mission>``:
    those and all of `montecarlo` (recordings re-fly scenario runs); ``omission_<mission>``: the
    mission's sections, its error sources and `omission`; ``scenario_<name>``: the
    scenario's mission sections, the shared Monte Carlo settings, the mission's error
    sources and the scenario entry. Anything else: the whole config.
    """
    if group in MISSION_SECTIONS:
        return config_fingerprint(*MISSION_SECTIONS[group])
    if group.startswith("record_") and group[7:] in MISSION_SECTIONS:
        return config_fingerprint(*MISSION_SECTIONS[group[7:]], "montecarlo")
    if group.startswith("omission_") and group[9:] in MISSION_SECTIONS:
        m = group[9:]
        return config_fingerprint(*MISSION_SECTIONS[m], f"montecarlo.{m}", "omission")
    if group.startswith("scenario_") and group[9:] in SCENARIOS:
        sc = SCENARIOS[group[9:]]
        m = sc["mission"]
        if m in MISSION_SECTIONS:
            return config_fingerprint(*MISSION_SECTIONS[m], *MC_COMMON_SECTIONS, f"montecarlo.{m}", extra=sc)
    return config_fingerprint(extra=config)


def group_config(group):
    """The config file the jobs of ``group`` read."""
    return f"{CONFIG_DIR}/{group}.yaml"


def scenario_config(wildcards):
    return group_config(f"scenario_{wildcards.scenario}")


# ---- Monte Carlo scenarios (used by montecarlo.smk, ranking.smk, report.smk)
MC = f"{RESULTS}/mc"
SCENARIOS = {s["name"]: s for s in config["montecarlo"]["scenarios"]}
# missions of the force-model ranking by omission (ranking.smk; `omission.missions`, default study.missions)
from lunarmc.analysis.omission import omission_missions as _omission_missions

OMISSION_MISSIONS = _omission_missions(config)


wildcard_constraints:
    scenario="[A-Za-z0-9_-]+",
    chunk=r"\d+",
    mission="[a-z]+",
    cfg_group="[A-Za-z0-9_-]+",


def scenario_chunks(name):
    return SCENARIOS[name]["chunks"] or config["montecarlo"]["chunks"]


def scenario_dir(name):
    """Folder of a scenario's tables: results/<study>/mc/<mission>/<scenario>."""
    return f"{MC}/{SCENARIOS[name]['mission']}/{name}"


def chunk_files(wildcards, kind):
    n = scenario_chunks(wildcards.scenario)
    return [f"{MC}/{wildcards.mission}/{wildcards.scenario}/chunks/{kind}_{k}.parquet" for k in range(n)]


def series_dirs(wildcards):
    sc = SCENARIOS[wildcards.scenario]
    n = scenario_chunks(wildcards.scenario)
    return [f"{MC}/series/mission={sc['mission']}/scenario={wildcards.scenario}/chunk={k}" for k in range(n)]


def terrain_files(wildcards=None, mission="descent"):
    """The DEM files a descent job reads (none for other missions)."""
    if mission != "descent":
        return {}
    return {"coarse": f"{RESULTS}/terrain/dem_2400m.tif", "fine": f"{RESULTS}/terrain/dem_100m.tif"}


def terrain_sets(input):
    """--set overrides pointing a descent job at the study's DEM files."""
    if "coarse" not in input.keys():
        return ""
    return f"--set terrain.coarse_dem={input.coarse} --set terrain.fine_dem={input.fine}"


# ---- report inputs (report.smk)
REPORT_KINDS = {"landing": "png", "aim": "svg", "histograms": "svg", "ranking": "svg", "navigation": "svg"}


def report_inputs(wildcards):
    files = {"config": RESOLVED_CONFIG, "verification": f"{RESULTS}/verification/propagation_checks.csv"}
    if "descent" in MISSIONS_ON:
        files["descent"] = f"{RESULTS}/descent/nominal/summary.json"
        files["terrain"] = f"{RESULTS}/terrain/dem_2400m.tif"
    if "rendezvous" in MISSIONS_ON:
        files["plan"] = f"{RESULTS}/rendezvous/plan/plan.json"
        files["map"] = f"{RESULTS}/rendezvous/map/dv_map.parquet"
    for i, name in enumerate(SCENARIOS):
        files[f"stats_{i}"] = f"{scenario_dir(name)}/statistics.csv"
    if SCENARIOS or OMISSION_MISSIONS:
        files["ranking"] = f"{RESULTS}/ranking/ranking.csv"
    return files

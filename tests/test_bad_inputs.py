"""Every bad input gets a clear answer (issue 12, part 2): one table of bad inputs.

Each row runs one command (the CLI in-process, or Snakemake / a killed process as a
subprocess) on a bad input and asserts

* the exit code (2 for the CLI, argparse's 2 for bad arguments, Snakemake's 1 for a workflow
  error; 0 for the few rows where the input is legal and must be handled, e.g. an empty chunk),
* that the message names the culprit (the dotted config field, the file, the argument) and
  what was expected, on one line, without a traceback,
* that no output is left looking complete: the command's output folder holds nothing (or not
  the marker file of a complete output set, see :mod:`lunarmc.io`).

``issue`` is the item of issue 12 a row reproduces (``""``: a case that already worked).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from lunarmc.cli import main

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
REF = str(ROOT / "config" / "reference_problem.yaml")
DEFAULT = str(ROOT / "config" / "default.yaml")

TOY_YAML = """\
study: {name: toy, seed: 7, missions: []}
gravity: {truth: {file: null}, onboard: {file: null}}
propagate: {duration_s: 600.0, n_out: 11}
montecarlo:
  chunks: 2
  scenarios:
    - {name: linear_mc, mission: linear, runs: 6, sampler: lhs}
    - {name: ishigami_mc, mission: ishigami, runs: 4}
    - {name: many_chunks, mission: linear, runs: 3, chunks: 5}
"""


# ---------------------------------------------------------------------------------------- files
def cof_text(nmax: int = 50) -> str:
    """A complete GMAT .cof file to degree ``nmax`` (coefficients ~ Kaula's rule, fixed seed)."""
    rng = np.random.default_rng(1)
    lines = ["COMMENT   synthetic field of the bad-input tests",
             f"POTFIELD{nmax:3d}{nmax:3d}  0 4.90280105600000e+12 1.73800000000000e+06 1.00000000000000e+00"]
    for n in range(2, nmax + 1):
        for m in range(n + 1):
            c, s = rng.normal(0.0, 2.5e-4 / n**2, 2)
            lines.append(f"RECOEF  {n:3d}{m:3d}   {c:21.14e}" + ("" if m == 0 else f"{s:21.14e}"))
    return "\n".join(lines + ["END"]) + "\n"


def write_dem(path: Path, pixel_m: float = 1.0, n: int = 200, centre=(0.0, 0.0), crs="lunar", nodata_all=False):
    """A flat DEM GeoTIFF around the default site; ``crs``: "lunar" (the local site map), another
    CRS, or None (none in the file); ``nodata_all``: every pixel nodata."""
    from lunarmc.terrain.dem import make_local_dem, write_dem_geotiff

    rng = np.random.default_rng(2)
    h = rng.normal(0.0, 0.01, (n, n)) - 2641.0
    dem = make_local_dem(h, pixel_m, centre, 44.12, -19.51)
    if crs != "lunar" or nodata_all:
        import rasterio

        profile = dict(driver="GTiff", width=n, height=n, count=1, dtype="float32", transform=dem.transform,
                       nodata=-9999.0, crs=dem.crs if crs == "lunar" else crs)
        data = np.full((n, n), -9999.0, np.float32) if nodata_all else h.astype(np.float32)
        with rasterio.open(path, "w", **profile) as dst:
            dst.write(data, 1)
        return path
    write_dem_geotiff(path, dem)
    return path


@dataclass
class Workspace:
    """Inputs shared by the rows (built once)."""

    root: Path
    toy: Path
    paths: dict = field(default_factory=dict)

    def fmt(self, s: str, d: Path) -> str:
        """``{name}`` of the row folder ``d``, the configs and the workspace paths filled in (other
        braces, e.g. YAML flow mappings, are left alone)."""
        import re

        values = {"d": str(d), "toy": str(self.toy), "ref": REF, "default": DEFAULT, **self.paths}
        return re.sub(r"\{(\w+)\}", lambda m: values.get(m.group(1), m.group(0)), s)


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    from lunarmc.config import load_config
    from lunarmc.mc import runner

    root = tmp_path_factory.mktemp("bad_inputs")
    toy = root / "toy.yaml"
    toy.write_text(TOY_YAML)
    w = Workspace(root, toy)
    cfg = load_config(toy)
    # chunk tables of linear_mc (and variants), gathered runs tables
    for name, c in (("chunks", cfg), ("chunks_seed8", load_config(toy, ["study.seed=8"])),
                    ("chunks_cfg", load_config(toy, ["toy={linear: {offset_m: 1.0}}"]))):
        for k in range(2):
            runner.run_chunk(c, "linear_mc", k, root / name, progress=False)
        w.paths[name] = str(root / name)
    runner.gather(cfg, "linear_mc", root / "chunks", root / "linear")
    for k in range(2):
        runner.run_chunk(cfg, "ishigami_mc", k, root / "ish_chunks", progress=False)
    runner.gather(cfg, "ishigami_mc", root / "ish_chunks", root / "ishigami")
    w.paths["runs_linear"] = str(root / "linear" / "runs.parquet")
    w.paths["runs_ishigami"] = str(root / "ishigami" / "runs.parquet")
    # a chunk folder whose chunk 1 is a copy of chunk 0 (run ids 0,1,2,0,1,2)
    dup = root / "chunks_dup"
    shutil.copytree(root / "chunks", dup)
    shutil.copy(dup / "runs_0.parquet", dup / "runs_1.parquet")
    shutil.copy(dup / "events_0.parquet", dup / "events_1.parquet")
    w.paths["chunks_dup"] = str(dup)
    # a chunk 1 whose rows are chunk 0's twice, with chunk 1's own metadata
    from lunarmc import tables

    rows = root / "chunks_rows"
    shutil.copytree(root / "chunks", rows)
    t0, _ = tables.read_table(rows / "runs_0.parquet")
    _, m1 = tables.read_table(rows / "runs_1.parquet")
    twice = t0.iloc[[0, 0, 1]].reset_index(drop=True)
    tables.write_table(twice, rows / "runs_1.parquet", units=m1["units"],
                       metadata={k: m1[k] for k in ("config", "base_seed", "mission", "scenario", "chunk", "chunks",
                                                    "sampler", "navigation", "inputs", "metrics")})
    w.paths["chunks_rows"] = str(rows)
    # a truncated chunk (a kill mid-write of a non-atomic writer)
    trunc = root / "chunks_trunc"
    shutil.copytree(root / "chunks", trunc)
    data = (trunc / "runs_1.parquet").read_bytes()
    (trunc / "runs_1.parquet").write_bytes(data[: len(data) // 2])
    w.paths["chunks_trunc"] = str(trunc)
    w.paths["trunc_parquet"] = str(trunc / "runs_1.parquet")
    # a chunk folder missing chunk 1
    miss = root / "chunks_missing"
    shutil.copytree(root / "chunks", miss)
    (miss / "runs_1.parquet").unlink()
    w.paths["chunks_missing"] = str(miss)
    # gravity files: complete degree-50 field, cut at 300 lines, cut mid-line, a folder
    full = cof_text(50)
    (root / "g50.cof").write_text(full)
    lines = full.splitlines()
    (root / "g300.cof").write_text("\n".join(lines[:300]) + "\n")
    (root / "gmid.cof").write_text("\n".join(lines[:40]) + "\n" + lines[40][:30])
    (root / "gbad.cof").write_text("\n".join(lines[:20] + [lines[20][:20] + "x.xx" + lines[20][24:]] + lines[21:]))
    (root / "gdir.cof").mkdir()
    (root / "nohdr.txt").write_text("2 0 -9.0e-05 0.0\n2 1 1.0e-09 1.0e-09\n2 2 3.4e-05 1.6e-08\n")
    (root / "unnorm.cof").write_text(full.replace("1.00000000000000e+00\n", "0.00000000000000e+00\n", 1))
    (root / "binary.bin").write_bytes(bytes(range(256)) * 8)
    for k in ("g50", "g300", "gmid", "gbad", "gdir", "nohdr", "unnorm", "binary"):
        w.paths[k] = str(next(root.glob(f"{k}.*")))
    # DEMs
    write_dem(root / "dem100.tif", pixel_m=100.0, n=50)
    write_dem(root / "dem_far.tif", pixel_m=1.0, n=100, centre=(5000.0, 0.0))
    write_dem(root / "dem_earth.tif", pixel_m=1.0, n=100, crs="EPSG:4326")
    write_dem(root / "dem_nocrs.tif", pixel_m=1.0, n=100, crs=None)
    write_dem(root / "dem_nodata.tif", pixel_m=1.0, n=100, nodata_all=True)
    (root / "dem_text.tif").write_text("not a raster\n")
    for k in ("dem100", "dem_far", "dem_earth", "dem_nocrs", "dem_nodata", "dem_text"):
        w.paths[k] = str(root / f"{k}.tif")
    # a rendezvous config whose configured maneuver 1 violates its tracking window
    (root / "rv_window.yaml").write_text(
        "study: {name: rv, missions: [rendezvous]}\n"
        "rendezvous:\n  model: two_body\n  optimize: false\n  compare_classical: false\n"
        "  finite: {enabled: false}\n  maneuvers:\n    - {rev: 4, u_deg: 60.0}\n    - {rev: 9, u_deg: null}\n"
        "    - {rev: 15, u_deg: 105.0}\n    - {rev: 22, u_deg: 290.0}\n")
    w.paths["rv_window"] = str(root / "rv_window.yaml")
    return w


# ------------------------------------------------------------------------------------------ rows
@dataclass(frozen=True)
class Row:
    """One bad input.

    ``argv``: the CLI arguments (``{d}`` = the row's folder; ``{toy}``, ``{ref}``, ``{default}``
    and the workspace paths are filled in), or a callable ``(ws, d) -> (code, stderr)`` for the
    subprocess rows. ``files``: ``{name: text}`` written into ``{d}`` first. ``names``: what the
    message must contain. ``absent``: paths that must not exist afterwards (default: the row's
    output folder ``{d}/out`` holds no file). ``present``: paths that must exist (legal rows).
    """

    id: str
    argv: tuple | Callable
    names: tuple = ()
    code: int = 2
    files: dict = field(default_factory=dict)
    absent: tuple | None = None
    present: tuple = ()
    check: Callable | None = None
    slow: bool = False
    issue: str = ""


def V(*sets, config="{toy}"):
    """``config validate`` with ``--set`` overrides."""
    out = ["config", "validate", "--config", config]
    for s in sets:
        out += ["--set", s]
    return tuple(out)


def C(name, text):
    """``config validate`` of a config file ``{d}/name`` holding ``text`` (Row keywords)."""
    return {"argv": ("config", "validate", "--config", f"{{d}}/{name}"), "files": {name: text}}


SCEN = "montecarlo.scenarios=[{name: s, mission: linear, runs: 4, overrides: [%s]}]"

ROWS = [
    # ---- config files
    Row("config_missing", ("config", "validate", "--config", "{d}/nope.yaml"), ("nope.yaml", "does not exist")),
    Row("config_is_folder", ("config", "validate", "--config", "{d}"), ("is a folder", "expected a YAML file"),
        issue="12"),
    Row("config_binary", ("config", "validate", "--config", "{binary}"), ("binary.bin", "not a text file"),
        issue="11"),
    Row("config_empty", **C("e.yaml", ""), names=("e.yaml", "is empty"), issue="9"),
    Row("config_not_yaml", **C("b.yaml", "study: [unclosed\n"), names=("b.yaml", "not valid YAML", "line")),
    Row("config_top_level_list", **C("l.yaml", "- 1\n- 2\n"), names=("l.yaml", "mapping at the top level")),
    Row("config_top_level_scalar", **C("s.yaml", "42\n"), names=("s.yaml", "mapping at the top level")),
    Row("config_duplicate_top_key", **C("d.yaml", "study: {name: a}\nstudy: {name: b}\n"),
        names=("d.yaml", "duplicate key 'study'", "line 2"), issue="9"),
    Row("config_duplicate_nested_key", **C("d.yaml", "gravity:\n  truth:\n    degree: 8\n    degree: 20\n"),
        names=("d.yaml", "duplicate key 'degree'"), issue="9"),
    Row("config_nul_bytes", **C("n.yaml", "study: {name: a}\n\x00\n"), names=("n.yaml", "NUL")),
    # ---- unknown keys at every level
    Row("unknown_top_key", V("nonsense=1"), ("'nonsense'", "unknown key")),
    Row("unknown_key_gravity", V("gravity.truth.degre=3"), ("'gravity.truth.degre'", "unknown key")),
    Row("unknown_key_forces", V("forces.truth.sunn=true"), ("'forces.truth.sunn'",)),
    Row("unknown_key_descent", V("descent.vehicle.thrust_n=1"), ("'descent.vehicle.thrust_n'",)),
    Row("unknown_key_rendezvous", V("rendezvous.windows.margin=1"), ("'rendezvous.windows.margin'",)),
    Row("unknown_key_toy", V("toy.ishigami.c=1"), ("'toy.ishigami.c'", "unknown key"), issue="9"),
    Row("unknown_toy_mission", V("toy.quadratic={a: 1}"), ("'toy.quadratic'", "unknown key"), issue="9"),
    Row("unknown_toy_coefficient", V("toy.linear.coefficients_y={d: 1}"), ("'toy.linear.coefficients_y.d'",),
        issue="9"),
    Row("unknown_key_scenario", V("montecarlo.scenarios=[{name: s, mission: linear, run: 4}]"),
        ("'montecarlo.scenarios.0.run'",)),
    Row("scenario_override_unknown_key", V(SCEN % "gravity.truth.degre=3"),
        ("'montecarlo.scenarios.0.overrides'", "scenario 's'", "gravity.truth.degre", "unknown key"), issue="14"),
    # ---- wrong types, out of range, non-finite
    Row("type_degree", V("gravity.truth.degree=abc"), ("'gravity.truth.degree'", "not of type 'integer'")),
    Row("type_bool", V("forces.truth.earth=3"), ("'forces.truth.earth'", "boolean")),
    Row("enum_rotation", V("forces.onboard.rotation=iau"), ("'forces.onboard.rotation'", "de421")),
    Row("negative_step", V("propagate.dt_s=-1"), ("'propagate.dt_s'", "minimum")),
    Row("nan_step", V("propagate.dt_s=.nan"), ("'propagate.dt_s'", "finite")),
    Row("inf_duration", V("propagate.duration_s=.inf"), ("'propagate.duration_s'", "finite"), issue="11"),
    Row("minus_inf_mass", V("spacecraft.mass_kg=-.inf"), ("'spacecraft.mass_kg'", "finite")),
    Row("inf_inside_list", V("propagate.initial={type: state, r_mci_m: [1.9e6, 0, .inf], v_mci_mps: [0, 1600, 0]}"),
        ("'propagate.initial.r_mci_m.2'", "finite")),
    Row("study_name_dotdot", V("study.name=.."), ("'study.name'", "does not match"), issue="5"),
    Row("study_name_slash", V("study.name=a/b"), ("'study.name'", "does not match"), issue="5"),
    Row("study_name_hidden", V("study.name=.x"), ("'study.name'",), issue="5"),
    Row("chunks_zero", V("montecarlo.chunks=0"), ("'montecarlo.chunks'", "minimum of 1")),
    Row("confidence_one", V("montecarlo.confidence=1.0"), ("'montecarlo.confidence'",)),
    Row("scenario_no_mission", V("montecarlo.scenarios=[{name: s}]"), ("'montecarlo.scenarios.0.mission'",
                                                                        "required")),
    Row("scenario_bad_mission", V("montecarlo.scenarios=[{name: s, mission: mars}]"),
        ("'montecarlo.scenarios.0.mission'",)),
    Row("scenario_names_repeat", V("montecarlo.scenarios=[{name: s, mission: linear}, {name: s, mission: linear}]"),
        ("'montecarlo.scenarios'", "unique")),
    Row("scenario_override_syntax", V(SCEN % "gravity.truth.degree"),
        ("'montecarlo.scenarios.0.overrides'", "scenario 's'", "dotted.key=value"), issue="14"),
    Row("scenario_override_bad_value", V(SCEN % "'gravity.truth.degree=-1'"),
        ("'montecarlo.scenarios.0.overrides'", "scenario 's'", "gravity.truth.degree"), issue="14"),
    Row("scenario_override_infeasible", V(SCEN % "descent.vehicle.thrust_min_n=9000"),
        ("'montecarlo.scenarios.0.overrides'", "scenario 's'", "descent.vehicle.thrust_min_n"), issue="14"),
    Row("error_source_unknown", V("montecarlo.descent.error_source_overrides={nope: {enabled: false}}"),
        ("montecarlo.descent.error_source_overrides.nope",)),
    Row("error_source_bad_sigma", V("montecarlo.descent.error_sources=[{name: x, group: g, distribution: normal, "
                                    "params: {sigma: -1}, unit: m}]"), ("montecarlo.descent.error_sources",)),
    # ---- semantic checks at validation (before any job)
    Row("thrust_min_above_max", V("descent.vehicle.thrust_min_n=8000"),
        ("'descent.vehicle.thrust_min_n'", "below thrust_max_n"), issue="10"),
    Row("propellant_above_mass", V("descent.vehicle.propellant_kg=2500"),
        ("'descent.vehicle.propellant_kg'", "below the mass"), issue="10"),
    Row("hover_heights_out_of_order", V("descent.phases.fine_hover_height_m=150"),
        ("'descent.phases.fine_hover_height_m'", "coarse_hover_height_m", "decrease"), issue="10"),
    Row("slow_end_above_fine_hover", V("descent.phases.slow_end_height_m=40"),
        ("'descent.phases.slow_end_height_m'",), issue="10"),
    Row("apoapsis_below_periapsis", V("descent.orbit.apoapsis_height_m=10000"),
        ("'descent.orbit.apoapsis_height_m'", "periapsis"), issue="10"),
    Row("periapsis_below_braking_end", V("descent.orbit.periapsis_height_m=-500"),
        ("'descent.orbit.periapsis_height_m'", "braking end"), issue="10"),
    Row("thrust_to_weight_below_one", V("descent.vehicle.thrust_max_n=3500"),
        ("'descent.vehicle.thrust_max_n'", "thrust-to-weight", "weight at ignition"), issue="15"),
    Row("thrust_min_above_dry_weight", V("descent.vehicle.thrust_min_n=2000"),
        ("'descent.vehicle.thrust_min_n'", "dry lander"), issue="10"),
    Row("exhaust_velocity_1", V("descent.vehicle.exhaust_velocity_mps=1"),
        ("'descent.vehicle.propellant_kg'", "delta-v budget", "exhaust velocity 1 m/s", "exhaust_velocity_mps"),
        issue="15"),
    Row("propellant_too_small", V("descent.vehicle.propellant_kg=600"),
        ("'descent.vehicle.propellant_kg'", "delta-v budget", "600 kg"), issue="15"),
    Row("state_without_vectors", V("propagate.initial.type=state"), ("'propagate.initial'", "r_mci_m")),
    Row("step_longer_than_duration", V("propagate.duration_s=5"), ("'propagate.dt_s'", "longer")),
    Row("rendezvous_maneuvers_out_of_order", V("rendezvous.maneuvers=[{rev: 9, u_deg: 270}, {rev: 4}, "
                                               "{rev: 15, u_deg: 105}, {rev: 22, u_deg: 290}]"),
        ("'rendezvous.maneuvers.1.rev'", "out of order")),
    Row("rendezvous_impossible_aim_time", V("rendezvous.aim.time_after_insertion_h=10"),
        ("'rendezvous.aim.time_after_insertion_h'", "impossible aim time")),
    Row("rendezvous_window_reversed", V("rendezvous.windows.ranges_deg={'1': [200, 100]}"),
        ("'rendezvous.windows.ranges_deg.1'", "lo < hi")),
    # ---- --set syntax
    Row("set_without_equals", V("gravity.truth.degree"), ("dotted.key=value",)),
    Row("set_empty_key", V("=1"), ("non-empty dotted path",)),
    Row("set_bad_yaml", V("gravity.truth.degree=[unclosed"), ("'gravity.truth.degree'", "not valid YAML")),
    Row("set_subkey_of_scalar", V("study.name.sub=1"), ("'study.name'", "not a mapping")),
    Row("set_list_index_out_of_range", V("montecarlo.scenarios.3.runs=1"), ("'montecarlo.scenarios.3'",
                                                                            "no list item")),
    # ---- command-line arguments
    Row("runcount_p_above_one", ("mc", "runcount", "--config", "{toy}", "--p", "1.5"),
        ("--p", "probability in (0, 1)", "1.5"), issue="11"),
    Row("runcount_p_nan", ("mc", "runcount", "--config", "{toy}", "--p", "nan"), ("--p", "probability")),
    Row("runcount_confidence_zero", ("mc", "runcount", "--config", "{toy}", "--confidence", "0"),
        ("--confidence", "probability")),
    Row("out_is_a_file", ("propagate", "--config", "{toy}", "--out", "{d}/f"), ("--out", "existing file"),
        files={"f": "x"}, absent=(), issue="11"),
    Row("chunk_out_is_a_file", ("mc", "chunk", "--config", "{toy}", "--scenario", "linear_mc", "--chunk", "0",
                                "--out", "{d}/f"), ("--out", "existing file"), files={"f": "x"}, absent=(),
        issue="11"),
    Row("record_out_is_a_folder", ("record", "--config", "{toy}", "--mission", "descent", "--out", "{d}"),
        ("--out", "is a folder")),
    Row("record_nothing_to_do", ("record", "--config", "{toy}", "--mission", "descent"), ("--out", "--connect")),
    Row("record_negative_pace", ("record", "--config", "{toy}", "--mission", "descent", "--connect", "--pace",
                                 "-1"), ("--pace",)),
    Row("unknown_scenario", ("mc", "chunk", "--config", "{toy}", "--scenario", "nope", "--chunk", "0",
                             "--out", "{d}/out"), ("'nope'", "linear_mc")),
    Row("chunk_index_outside", ("mc", "chunk", "--config", "{toy}", "--scenario", "linear_mc", "--chunk", "5",
                                "--out", "{d}/out"), ("montecarlo.chunks", "outside 0..1")),
    Row("chunk_index_not_int", ("mc", "chunk", "--config", "{toy}", "--scenario", "linear_mc", "--chunk", "a",
                                "--out", "{d}/out"), ("--chunk", "invalid int")),
    Row("rerun_run_outside", ("mc", "rerun", "--config", "{toy}", "--mission", "linear", "--run", "99",
                              "--out", "{d}/out"), ("run 99", "outside 0..5")),
    Row("rerun_mission_without_scenario", ("mc", "rerun", "--config", "{toy}", "--mission", "rendezvous", "--run",
                                           "0", "--out", "{d}/out"), ("no scenario of mission 'rendezvous'",)),
    Row("rerun_unknown_mission", ("mc", "rerun", "--config", "{toy}", "--mission", "mars", "--run", "0",
                                  "--out", "{d}/out"), ("--mission", "invalid choice")),
    Row("unknown_subcommand", ("mc", "explode", "--config", "{toy}"), ("invalid choice", "explode")),
    Row("missing_required_argument", ("mc", "chunk", "--config", "{toy}", "--scenario", "linear_mc", "--out",
                                      "{d}/out"), ("--chunk", "required")),
    # ---- tables given to mc gather / mc stats / rank
    Row("stats_on_yaml", ("mc", "stats", "--config", "{toy}", "--scenario", "linear_mc", "--runs", "{toy}",
                          "--out", "{d}/out"), ("toy.yaml", "not a readable Parquet table"), issue="11"),
    Row("stats_on_truncated_parquet", ("mc", "stats", "--config", "{toy}", "--scenario", "linear_mc", "--runs",
                                       "{trunc_parquet}", "--out", "{d}/out"),
        ("runs_1.parquet", "not a readable Parquet table"), issue="11"),
    Row("stats_runs_missing", ("mc", "stats", "--config", "{toy}", "--scenario", "linear_mc", "--runs",
                               "{d}/none.parquet", "--out", "{d}/out"), ("none.parquet", "does not exist")),
    Row("stats_runs_folder", ("mc", "stats", "--config", "{toy}", "--scenario", "linear_mc", "--runs", "{d}",
                              "--out", "{d}/out"), ("is a folder", "Parquet")),
    Row("stats_on_other_scenario", ("mc", "stats", "--config", "{toy}", "--scenario", "linear_mc", "--runs",
                                    "{runs_ishigami}", "--out", "{d}/out"),
        ("--runs", "scenario 'ishigami_mc'", "expected scenario 'linear_mc'"), issue="3"),
    Row("stats_other_seed", ("mc", "stats", "--config", "{toy}", "--set", "study.seed=8", "--scenario",
                             "linear_mc", "--runs", "{runs_linear}", "--out", "{d}/out"),
        ("--runs", "base seed 7", "study.seed is 8"), issue="3"),
    Row("gather_truncated_chunk", ("mc", "gather", "--config", "{toy}", "--scenario", "linear_mc", "--chunk-dir",
                                   "{chunks_trunc}", "--out", "{d}/out"),
        ("runs_1.parquet", "not a readable Parquet table"), issue="11"),
    Row("gather_duplicated_chunk", ("mc", "gather", "--config", "{toy}", "--scenario", "linear_mc", "--chunk-dir",
                                    "{chunks_dup}", "--out", "{d}/out"),
        ("runs_1.parquet", "chunk 0 of 2", "expected chunk 1"), issue="2"),
    Row("gather_repeated_run_ids", ("mc", "gather", "--config", "{toy}", "--scenario", "linear_mc", "--chunk-dir",
                                    "{chunks_rows}", "--out", "{d}/out"),
        ("runs_1.parquet", "repeated run ids 0", "missing 3"), issue="2"),
    Row("gather_other_seed", ("mc", "gather", "--config", "{toy}", "--scenario", "linear_mc", "--chunk-dir",
                              "{chunks_seed8}", "--out", "{d}/out"),
        ("runs_0.parquet", "base seed 8", "study.seed is 7"), issue="2"),
    Row("gather_other_config", ("mc", "gather", "--config", "{toy}", "--scenario", "linear_mc", "--chunk-dir",
                                "{chunks_cfg}", "--out", "{d}/out"),
        ("runs_0.parquet", "different config"), issue="2"),
    Row("gather_missing_chunk", ("mc", "gather", "--config", "{toy}", "--scenario", "linear_mc", "--chunk-dir",
                                 "{chunks_missing}", "--out", "{d}/out"), ("runs_1.parquet", "does not exist")),
    Row("gather_other_scenario", ("mc", "gather", "--config", "{toy}", "--scenario", "ishigami_mc", "--chunk-dir",
                                  "{chunks}", "--out", "{d}/out"),
        ("runs_0.parquet", "scenario 'linear_mc'", "expected scenario 'ishigami_mc'"), issue="2"),
    Row("rank_without_runs", ("rank", "--config", "{toy}", "--mc-dir", "{d}/mc", "--out", "{d}/out"),
        ("runs table of scenario 'linear_mc'", "not found")),
    Row("empty_chunk_is_legal", ("mc", "chunk", "--config", "{toy}", "--scenario", "many_chunks", "--chunk", "4",
                                 "--out", "{d}/out"), code=0, absent=(),
        present=("{d}/out/runs_4.parquet", "{d}/out/events_4.parquet"), issue="13",
        check=lambda ws, d: _empty_chunk_then_gather(ws, d)),
    # ---- data files: gravity
    Row("gravity_cut_mid_line", ("propagate", "--config", "{toy}", "--set", "gravity.truth.file={gmid}", "--set",
                                 "gravity.truth.degree=6", "--out", "{d}/out"),
        ("'gravity.truth.file'", "gmid.cof", "line 41", "truncated RECOEF row"), issue="1"),
    Row("gravity_cut_at_300_lines_degree_50", ("propagate", "--config", "{toy}", "--set",
                                               "gravity.truth.file={g300}", "--set", "gravity.truth.degree=50",
                                               "--out", "{d}/out"),
        ("'gravity.truth.file'", "g300.cof", "missing, first n=24 m=1"), issue="1"),
    Row("gravity_cut_at_300_lines_full_degree", ("propagate", "--config", "{toy}", "--set",
                                                 "gravity.onboard.file={g300}", "--set", "gravity.onboard.degree=30",
                                                 "--set", "propagate.model=onboard", "--out", "{d}/out"),
        ("'gravity.onboard.file'", "g300.cof", "missing"), issue="1"),
    Row("gravity_unparsable_row", ("propagate", "--config", "{toy}", "--set", "gravity.truth.file={gbad}", "--set",
                                   "gravity.truth.degree=8", "--out", "{d}/out"), ("gbad.cof", "line 21")),
    Row("gravity_file_is_folder", ("propagate", "--config", "{toy}", "--set", "gravity.truth.file={gdir}",
                                   "--out", "{d}/out"), ("'gravity.truth.file'", "gdir.cof", "is a folder"),
        issue="12"),
    Row("gravity_missing_with_error_policy", ("propagate", "--config", "{toy}", "--set",
                                              "gravity.truth.file={d}/none.cof", "--set",
                                              "gravity.truth.missing_file=error", "--out", "{d}/out"),
        ("'gravity.truth.file'", "none.cof", "does not exist")),
    Row("gravity_degree_above_file", ("propagate", "--config", "{toy}", "--set", "gravity.truth.file={g50}",
                                      "--set", "gravity.truth.degree=60", "--out", "{d}/out"),
        ("'gravity.truth.degree'", "above the field's degree 50")),
    Row("gravity_table_without_gm", ("propagate", "--config", "{toy}", "--set", "gravity.truth.file={nohdr}",
                                     "--set", "gravity.truth.degree=2", "--out", "{d}/out"),
        ("nohdr.txt", "gm_m3ps2")),
    Row("gravity_unnormalised", ("propagate", "--config", "{toy}", "--set", "gravity.truth.file={unnorm}",
                                 "--out", "{d}/out"), ("unnorm.cof", "unnormalised")),
    Row("gravity_binary_file", ("propagate", "--config", "{toy}", "--set", "gravity.truth.file={binary}",
                                "--set", "gravity.truth.format=gmat_cof", "--out", "{d}/out"),
        ("'gravity.truth.file'", "binary.bin")),
    # ---- data files: DEMs (lunarmc terrain)
    Row("dem_100m_pixels", ("terrain", "--config", "{toy}", "--set", "terrain.coarse_dem={dem100}", "--out",
                            "{d}/out"), ("dem100.tif", "pixels of 100 m cannot resolve", "4.8 m"), issue="7"),
    Row("dem_missing", ("terrain", "--config", "{toy}", "--set", "terrain.coarse_dem={d}/none.tif", "--out",
                        "{d}/out"), ("none.tif",)),
    Row("dem_not_a_raster", ("terrain", "--config", "{toy}", "--set", "terrain.coarse_dem={dem_text}", "--out",
                             "{d}/out"), ("dem_text.tif", "cannot open as a raster")),
    Row("dem_earth_crs", ("terrain", "--config", "{toy}", "--set", "terrain.coarse_dem={dem_earth}", "--out",
                          "{d}/out"), ("dem_earth.tif", "lunar")),
    Row("dem_without_crs", ("terrain", "--config", "{toy}", "--set", "terrain.coarse_dem={dem_nocrs}", "--out",
                            "{d}/out"), ("dem_nocrs.tif", "no CRS")),
    Row("dem_all_nodata", ("terrain", "--config", "{toy}", "--set", "terrain.coarse_dem={dem_nodata}", "--out",
                           "{d}/out"), ("dem_nodata.tif", "no valid pixels")),
    Row("dem_not_covering_site", ("terrain", "--config", "{toy}", "--set", "terrain.coarse_dem={dem_far}", "--out",
                                  "{d}/out"), ("dem_far.tif",)),
    # ---- mission feasibility and status
    Row("rendezvous_plan_violates_windows", ("rendezvous", "plan", "--config", "{rv_window}", "--out", "{d}/out"),
        ("'rendezvous.maneuvers.0.u_deg'", "violates the tracking windows", "maneuver 1", "after AOS"),
        slow=True, issue="6"),
    Row("descent_thrust_4500", ("descent", "nominal", "--config", "{ref}", "--set",
                                "descent.vehicle.thrust_max_n=4500", "--out", "{d}/out"),
        ("design thrust 4275 N", "thrust-to-weight 1.09", "descent.vehicle.thrust_max_n", "end conditions"),
        slow=True, issue="15"),
]


# ------------------------------------------------------------------ rows run as subprocesses
def _snakemake(ws, d, *args, target=()):
    work = d / "work"
    work.mkdir(exist_ok=True)
    if not (work / "config").exists():
        (work / "config").symlink_to(ROOT / "config")
    res = subprocess.run([SNAKEMAKE, "-s", str(ROOT / "Snakefile"), "--directory", str(work), *target, "-n",
                          "--cores", "1", *args], capture_output=True, text=True,
                         env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    return res.returncode, res.stdout + res.stderr


def _smk_file(text):
    def run(ws, d):
        (d / "c.yaml").write_text(text)
        return _snakemake(ws, d, "--configfile", str(d / "c.yaml"))
    return run


def _smk_two_files(ws, d):
    (d / "a.yaml").write_text("study: {name: a}\n")
    return _snakemake(ws, d, "--configfile", str(ws.toy), str(d / "a.yaml"))


def _smk_cli_config(ws, d):
    return _snakemake(ws, d, "--configfile", str(ws.toy), "--config", "montecarlo={chunks: 0}")


def _smk_two_keys(ws, d):
    """A study config of two keys plans only what it says (not the default's six scenarios)."""
    (d / "c.yaml").write_text("study: {name: two, missions: []}\ngravity: {truth: {file: null}}\n")
    code, out = _snakemake(ws, d, "--configfile", str(d / "c.yaml"))
    assert "mc_chunk" not in out and "results/two/verification" in out, out[-2000:]
    return code, out


def _smk_same_config_as_cli(ws, d):
    """The DAG's resolved config of the toy study equals `lunarmc config show` of the same file."""
    import yaml

    work = d / "work"
    work.mkdir()
    (work / "config").symlink_to(ROOT / "config")
    toy = str(ROOT / "config" / "test" / "toy_study.yaml")
    res = subprocess.run([SNAKEMAKE, "-s", str(ROOT / "Snakefile"), "--directory", str(work), "results/toy/config.yaml",
                          "--cores", "1", "--configfile", toy], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    dag = yaml.safe_load((work / "results" / "toy" / "config.yaml").read_text())
    cli = subprocess.run([sys.executable, "-m", "lunarmc", "config", "show", "--config", toy], capture_output=True,
                         text=True, check=True)
    assert dag == json.loads(cli.stdout)
    assert dag["gravity"]["truth"]["degree"] == 8  # the toy study's own (no merge onto default.yaml's 50)
    return 0, ""


KILL_SCRIPT = r"""
import os, signal, sys
from lunarmc import tables
orig = tables.write_table
def write_then_die(df, path, *a, **k):
    out = orig(df, path, *a, **k)
    if str(path).endswith("trajectory.parquet"):
        # a half-written temporary of the next file, as a kill mid-write leaves it
        open(os.path.join(os.path.dirname(str(path)), ".final_state.json.999-deadbeef.tmp.json"), "w").write("{")
        os.kill(os.getpid(), signal.SIGKILL)
    return out
tables.write_table = write_then_die
from lunarmc.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _killed_propagate(ws, d):
    """A propagate killed between its two files leaves no final_state.json beside the new trajectory;
    the next run removes the orphan temporary and completes the set (issue item 8)."""
    out = d / "out"
    args = ["propagate", "--config", str(ws.toy), "--out", str(out)]
    assert main(args) == 0
    old_traj = (out / "trajectory.parquet").stat().st_mtime_ns
    res = subprocess.run([sys.executable, "-c", KILL_SCRIPT, *args, "--set", "propagate.n_out=21"],
                         capture_output=True, text=True)
    assert res.returncode == -9, res.stderr[-2000:]
    assert not (out / "final_state.json").exists()  # the old marker went before the first new file
    assert (out / "trajectory.parquet").stat().st_mtime_ns != old_traj
    assert list(out.glob(".final_state.json.*.tmp*"))
    assert main(args) == 0
    assert (out / "final_state.json").is_file() and not list(out.glob(".*tmp*"))
    return 0, ""


SUBPROCESS_ROWS = [
    Row("snakemake_duplicate_key", _smk_file("study: {name: a}\nstudy: {name: b}\n"), ("duplicate key 'study'",
                                                                                        "c.yaml"), code=1,
        slow=True, issue="9"),
    Row("snakemake_empty_config", _smk_file(""), ("Config file",), code=1, slow=True, issue="9"),
    Row("snakemake_unknown_toy_key", _smk_file("toy: {ishigami: {c: 1}}\n"), ("'toy.ishigami.c'",), code=1,
        slow=True, issue="9"),
    Row("snakemake_thrust_bounds", _smk_file("descent: {vehicle: {thrust_min_n: 8000}}\n"),
        ("'descent.vehicle.thrust_min_n'",), code=1, slow=True, issue="10"),
    Row("snakemake_scenario_override", _smk_file("montecarlo: {scenarios: [{name: s, mission: linear, "
                                                 "overrides: ['gravity.truth.degre=3']}]}\n"),
        ("scenario 's'", "gravity.truth.degre"), code=1, slow=True, issue="14"),
    Row("snakemake_study_name_dotdot", _smk_file("study: {name: '..'}\n"), ("'study.name'",), code=1, slow=True,
        issue="5"),
    Row("snakemake_two_configfiles", _smk_two_files, ("one --configfile",), code=1, slow=True, issue="4"),
    Row("snakemake_cli_config_override", _smk_cli_config, ("'montecarlo.chunks'",), code=1, slow=True),
    Row("snakemake_two_key_config", _smk_two_keys, (), code=0, slow=True, issue="4"),
    Row("snakemake_resolves_like_cli", _smk_same_config_as_cli, (), code=0, slow=True, issue="4"),
    Row("killed_command_leaves_no_marker", _killed_propagate, (), code=0, slow=True, issue="8"),
]


def _empty_chunk_then_gather(ws, d):
    """More chunks (5) than runs (3): chunks 3 and 4 are empty tables with the columns, and gather
    makes runs 0..2 once each (issue item 13)."""
    from lunarmc import tables
    from lunarmc.config import load_config
    from lunarmc.mc import runner

    t, meta = tables.read_table(d / "out" / "runs_4.parquet")
    assert len(t) == 0 and {"run_id", "seed", "status", "y", "z", "a"} <= set(t.columns)
    cfg = load_config(ws.toy)
    for k in range(4):
        runner.run_chunk(cfg, "many_chunks", k, d / "out", progress=False)
    runs = runner.gather(cfg, "many_chunks", d / "out", d / "gathered")
    assert runs["run_id"].tolist() == [0, 1, 2]


ALL = ROWS + SUBPROCESS_ROWS


def _params():
    return [pytest.param(r, id=r.id, marks=[pytest.mark.slow] if r.slow else []) for r in ALL]


def test_the_table_covers_the_issue():
    """81 or more rows; every item 1-15 of the issue reproduced by at least one row; ids unique."""
    assert len(ALL) >= 81, len(ALL)
    assert len({r.id for r in ALL}) == len(ALL)
    items = {r.issue for r in ALL if r.issue}
    assert items >= {str(i) for i in range(1, 16)}, sorted(set(map(str, range(1, 16))) - items)


@pytest.mark.parametrize("row", _params())
def test_bad_input(row: Row, ws, tmp_path, capsys):
    d = tmp_path
    for name, text in row.files.items():
        (d / name).write_text(text)
    if callable(row.argv):
        code, err = row.argv(ws, d)
    else:
        argv = [ws.fmt(a, d) for a in row.argv]
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code
        err = capsys.readouterr().err
    assert code == row.code, f"exit {code}, expected {row.code}: {err[-2000:]}"
    assert "Traceback" not in err, err[-3000:]
    for name in row.names:
        assert ws.fmt(name, d) in err, f"{name!r} not in the message: {err[-2000:]}"
    if row.code == 2 and not callable(row.argv):
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("usage:", " "))]
        assert len(lines) == 1, err  # one line naming the culprit
    absent = row.absent if row.absent is not None else (("{d}/out",) if row.code != 0 else ())
    for p in absent:
        p = Path(ws.fmt(p, d))
        assert not p.exists() or (p.is_dir() and not any(f.is_file() for f in p.rglob("*"))), \
            f"{p} left behind: {sorted(map(str, p.rglob('*'))) if p.is_dir() else p}"
    for p in row.present:
        assert Path(ws.fmt(p, d)).exists(), p
    if row.check is not None:
        row.check(ws, d)


# ------------------------------------------------------------------ the checks behind some rows
def test_delta_v_bound_of_the_default_vehicle():
    """The figures README quotes: the default vehicle's ideal delta-v budget (2940 ln(2400 / 1100)
    = 2293.7 m/s) and the descent's lower bound (1775.9 m/s: the angular-momentum part is the
    vis-viva periapsis speed less the surface's angular momentum at the fast-adjustment end over
    r_p; the vertical part the free-fall speed over 2396 m). Reference values computed by hand
    from the formulas' inputs; 0.1 m/s is the rounding of the quoted figures."""
    import math

    from lunarmc.config import load_config
    from lunarmc.descent.checks import descent_delta_v_need
    from lunarmc.descent.geometry import orbit_speeds

    cfg = load_config(DEFAULT)
    R, gm = cfg["constants"]["r_moon_sphere_m"], cfg["constants"]["gm_moon_m3ps2"]
    rs = R - 2641.0
    need = descent_delta_v_need(gm, R + 15e3, R + 100e3, rs, 2400.0, 4.0, 0.1)
    vp = orbit_speeds(gm, R + 15e3, R + 100e3)[0]  # the descent's own vis-viva (independent code)
    assert need["periapsis_speed_mps"] == pytest.approx(vp, rel=1e-12)
    omega = 2 * math.pi / (27.3217 * 86400.0)
    r2 = rs + 2400.0
    assert need["braking_mps"] == pytest.approx(vp - r2 * (omega * r2 + 0.1) / (R + 15e3), abs=1e-9)
    assert need["vertical_mps"] == pytest.approx(math.sqrt(2 * (gm / r2**2 - omega**2 * r2) * 2396.0), abs=1e-9)
    assert need["need_mps"] == pytest.approx(1775.9, abs=0.1)
    assert 2940.0 * math.log(2400.0 / 1100.0) == pytest.approx(2293.7, abs=0.1)


@pytest.mark.slow
def test_delta_v_bound_is_below_a_flown_descent_and_a_crash_leaves_no_summary(tmp_path, monkeypatch):
    """(a) The validation bound is a necessary condition: the reference problem's closed-loop
    descent (landing, status ok) uses more delta-v than the bound says any descent needs.
    (b) ``descent nominal`` dying after its trajectory (issue item 8; an exception raised where
    a kill would strike) leaves no summary.json: the old one is gone before the first new file,
    and the orphan temporary of an earlier kill is removed."""
    import math

    import lunarmc.io as lio
    from lunarmc.config import load_config
    from lunarmc.descent import simulate as sim
    from lunarmc.descent.checks import descent_delta_v_need

    cfg = load_config(REF, ["descent.output.figures=false", "descent.optimal.enabled=false"])
    setup = sim.build_setup(cfg, terrain=None)
    res = sim.simulate(setup)
    assert res.status == "ok"
    v = cfg["descent"]["vehicle"]
    used = v["exhaust_velocity_mps"] * math.log(v["mass_kg"] / (v["mass_kg"] - res.fuel_kg))
    R = cfg["constants"]["r_moon_sphere_m"]
    need = descent_delta_v_need(cfg["constants"]["gm_moon_m3ps2"], R + 15e3, R + 100e3, R - 2641.0, 2400.0, 4.0)
    assert need["need_mps"] < used, (need, used)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}\n')
    (out / "sites.png").write_text("old figure of another run")
    (out / ".summary.json.123-0123abcd.tmp.json").write_text("{")

    def killed(path, data):
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(lio, "write_json", killed)
    with pytest.raises(KeyboardInterrupt):
        sim.run_nominal(cfg, out, terrain=None)
    assert (out / "trajectory.parquet").is_file()
    assert not (out / "summary.json").exists() and not (out / "sites.png").exists()
    assert not list(out.glob(".*tmp*"))

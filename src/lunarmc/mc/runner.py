"""Monte Carlo execution: scenarios, chunks, runs, and the tables they write.

A **scenario** (``montecarlo.scenarios[i]`` of the config) names a mission, a run count,
a sampler and a navigation mode. Its runs ``0 .. runs-1`` are split into contiguous
**chunks**; a chunk job samples the inputs of its runs (:func:`lunarmc.mc.samplers.sample_inputs`:
each run's inputs depend only on the base seed, ``<mission>/<scenario>`` and the run id),
simulates them through the mission's adapter, and writes only its own files. A run that
raises or fails becomes a row with ``status = failed`` and a ``reason``; the chunk goes on.

Mission adapters (``MISSIONS``) expose::

    METRICS: dict[str, str]                       # outcome metric -> unit
    sources(cfg) -> list[ErrorSource]             # the mission's error sources
    prepare(cfg, scenario) -> context             # once per chunk (models, terrain, plan)
    run_one(context, run_id, inputs, run_ss, sources) -> dict
        # {"status": "ok"|"failed", "reason": str, "metrics": {...},
        #  "series": DataFrame | None, "events": list[dict]}
    run_many(context, items) -> list[dict]         # optional batch path (items as run_one args)

A ``run_many`` that takes ``series_runs`` is told which series the chunk keeps (those of
runs ``< series_runs`` and of failed runs, :func:`run_chunk`): it may leave ``series`` None
for the others (building a run's series DataFrame is ~10 % of a perfect-navigation descent);
every other output is the same.
"""

from __future__ import annotations

import importlib
import logging
import math
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from lunarmc.errors import ConfigError, InputError

log = logging.getLogger(__name__)

#: mission name -> module implementing the adapter interface above
MISSIONS = {
    "descent": "lunarmc.descent.montecarlo",
    "rendezvous": "lunarmc.rendezvous.montecarlo",
    "ishigami": "lunarmc.mc.toy:ishigami",
    "linear": "lunarmc.mc.toy:linear",
}

STATUS_COLUMNS = ("scenario", "mission", "run_id", "seed", "status", "reason")


def _n_params(func) -> int:
    import inspect

    return len(inspect.signature(func).parameters)


class _Adapter:
    """Uniform view of a mission adapter (modules, and the toy missions of :mod:`lunarmc.mc.toy`)."""

    def __init__(self, name: str, impl):
        self.name = name
        self.impl = impl
        self.METRICS = dict(impl.METRICS)
        self.STATISTICS = dict(getattr(impl, "STATISTICS", {}))
        self.has_batch = hasattr(impl, "run_many")
        import inspect

        params = inspect.signature(impl.run_one).parameters
        self._run_one_takes_sources = len(params) >= 5
        self._run_one_takes_observer = "observer" in params
        self._run_many_takes_series_runs = self.has_batch and "series_runs" in inspect.signature(impl.run_many).parameters

    def sources(self, cfg):
        if hasattr(self.impl, "sources"):
            return self.impl.sources(cfg)
        from lunarmc.mc.dispersions import parse_error_sources

        return parse_error_sources(self.impl.default_sources(), f"montecarlo.{self.name}.error_sources")

    def prepare(self, cfg, sc):
        return self.impl.prepare(cfg, sc) if _n_params(self.impl.prepare) >= 2 else self.impl.prepare(cfg)

    def run_one(self, context, run_id, inputs, run_ss, sources, observer=None):
        if observer is not None:  # (run_runs checked _run_one_takes_observer)
            return self.impl.run_one(context, run_id, inputs, run_ss, sources, observer=observer)
        if self._run_one_takes_sources:
            return self.impl.run_one(context, run_id, inputs, run_ss, sources)
        return self.impl.run_one(context, run_id, inputs, run_ss)

    def run_many(self, context, items, progress=None, series_runs=None):
        if series_runs is not None and self._run_many_takes_series_runs:
            return self.impl.run_many(context, items, progress=progress, series_runs=series_runs)
        return self.impl.run_many(context, items, progress=progress)


def mission_adapter(name: str) -> _Adapter:
    """Import the adapter of mission ``name``."""
    if name not in MISSIONS:
        raise ConfigError("montecarlo.scenarios.mission", f"unknown mission {name!r} (expected one of {', '.join(MISSIONS)})")
    target = MISSIONS[name]
    mod_name, _, attr = target.partition(":")
    mod = importlib.import_module(mod_name)
    return _Adapter(name, getattr(mod, "TOY_MISSIONS")[attr] if attr else mod)


@dataclass(frozen=True)
class Scenario:
    """One Monte Carlo scenario of a study (a validated ``montecarlo.scenarios`` item)."""

    name: str
    mission: str
    runs: int
    sampler: str
    navigation: str
    chunks: int
    overrides: tuple
    saltelli_n_base: int
    oat_k_sigma: float
    series_runs: int

    @property
    def key(self) -> str:
        """Seed key of the scenario: runs of different missions never share streams."""
        return f"{self.mission}/{self.name}"


def scenarios(cfg: Mapping) -> list[Scenario]:
    """The configured scenarios (defaults filled by the schema)."""
    mc = cfg["montecarlo"]
    out = []
    for i, s in enumerate(mc.get("scenarios") or []):
        out.append(Scenario(
            name=s["name"], mission=s["mission"], runs=int(s["runs"]), sampler=s.get("sampler", "random"),
            navigation=s.get("navigation", "perfect"), chunks=int(s.get("chunks") or mc["chunks"]),
            overrides=tuple(s.get("overrides") or ()), saltelli_n_base=int(s.get("saltelli_n_base", 64)),
            oat_k_sigma=float(s.get("oat_k_sigma", 3.0)), series_runs=int(s.get("series_runs", 20)),
        ))
    return out


def get_scenario(cfg: Mapping, name: str) -> Scenario:
    for s in scenarios(cfg):
        if s.name == name:
            return s
    raise ConfigError("montecarlo.scenarios", f"no scenario named {name!r} (have: {', '.join(s.name for s in scenarios(cfg))})")


def scenario_config(cfg: Mapping, sc: Scenario) -> dict:
    """The study config with the scenario's overrides applied (validated again)."""
    import copy

    from lunarmc.config import apply_overrides, validate_config

    if not sc.overrides:
        return copy.deepcopy(dict(cfg))
    c = apply_overrides(copy.deepcopy(dict(cfg)), sc.overrides)
    return validate_config(c)


def scenario_sources(cfg: Mapping, sc: Scenario):
    return mission_adapter(sc.mission).sources(cfg)


def oat_cases(cfg: Mapping, sc: Scenario):
    from lunarmc.mc.samplers import one_at_a_time_cases

    return one_at_a_time_cases(scenario_sources(cfg, sc), k_sigma=sc.oat_k_sigma)


def total_runs(cfg: Mapping, sc: Scenario) -> int:
    """Number of runs of a scenario (Saltelli and one-at-a-time designs fix their own count)."""
    from lunarmc.mc.samplers import saltelli_run_count

    if sc.sampler == "saltelli":
        return saltelli_run_count(scenario_sources(cfg, sc), sc.saltelli_n_base)
    if sc.sampler == "oat":
        return len(oat_cases(cfg, sc))
    return sc.runs


def chunk_run_ids(n_runs: int, n_chunks: int, chunk: int) -> np.ndarray:
    """Run ids of chunk ``chunk`` (0-based) of ``n_chunks`` contiguous chunks."""
    if n_chunks < 1:
        raise ConfigError("montecarlo.chunks", f"chunk count must be >= 1, got {n_chunks}")
    if not 0 <= chunk < n_chunks:
        raise ConfigError("montecarlo.chunks", f"chunk {chunk} is outside 0..{n_chunks - 1}")
    return np.array_split(np.arange(n_runs, dtype=np.int64), n_chunks)[chunk]


def sample_runs(cfg: Mapping, sc: Scenario, run_ids: Sequence[int]) -> tuple[pd.DataFrame, list, list]:
    """Inputs of the given runs (one row each) and, per run, the source list it runs with."""
    from lunarmc.mc.samplers import sample_inputs

    base_seed = int(cfg["study"]["seed"])
    sources = scenario_sources(cfg, sc)
    if sc.sampler == "oat":
        cases = oat_cases(cfg, sc)
        parts = []
        for rid in run_ids:
            case = cases[int(rid)]
            df = sample_inputs(case.sources, [int(rid)], base_seed, sc.key, method="random")
            df.insert(2, "case", case.label)
            parts.append(df)
        if parts:
            inputs = pd.concat(parts, ignore_index=True)
        else:  # an empty chunk: the columns and dtypes of the design, no rows
            inputs = sample_inputs(cases[0].sources if cases else sources, [], base_seed, sc.key, method="random")
            inputs.insert(2, "case", pd.Series([], dtype=str))
        return inputs, [cases[int(r)].sources for r in run_ids], sources
    design = None
    if sc.sampler in ("lhs", "sobol"):
        design = total_runs(cfg, sc)
    elif sc.sampler == "saltelli":
        design = sc.saltelli_n_base
    inputs = sample_inputs(sources, run_ids, base_seed, sc.key, method=sc.sampler, design_size=design)
    return inputs, [sources] * len(inputs), sources


def _progress(total: int, desc: str):
    try:
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, file=sys.stderr, mininterval=2.0, unit="run", dynamic_ncols=False, ncols=100)
    except ImportError:  # pragma: no cover
        return None


def _failed(reason: str) -> dict:
    return {"status": "failed", "reason": reason, "metrics": {}, "series": None, "events": []}


def run_runs(cfg: Mapping, sc: Scenario, run_ids: Sequence[int], progress: bool = True,
             observer=None, series_runs: int | None = None) -> tuple[pd.DataFrame, list, list]:
    """Simulate runs; returns (runs table, per-run results, metric units).

    ``series_runs``: the caller keeps only the series of runs ``< series_runs`` and of failed
    runs (passed to a ``run_many`` that accepts it, which may then skip the other series);
    None (default): every run's series.

    ``observer``: passed to the mission's ``run_one`` (one by one, no batch path), which tells
    it of each run as it flies (``lunarmc record --connect``); the results are the same (a
    run that raises is a failed row, as without an observer).
    """
    from lunarmc.mc.seeding import seed_sequence_from_seed
    from lunarmc.mc.samplers import inputs_by_source

    scfg = scenario_config(cfg, sc)
    adapter = mission_adapter(sc.mission)
    inputs, run_sources, all_sources = sample_runs(scfg, sc, run_ids)
    t0 = time.perf_counter()
    context = adapter.prepare(scfg, sc)
    log.info("prepared %s in %.2f s", sc.key, time.perf_counter() - t0)
    items = []
    for k, row in enumerate(inputs.to_dict("records")):
        rss = seed_sequence_from_seed(int(row["seed"]))
        items.append((int(row["run_id"]), row, rss, run_sources[k]))
    bar = _progress(len(items), f"{sc.key}") if progress else None
    results: list[dict] = []
    if observer is not None and not adapter._run_one_takes_observer:
        raise InputError(f"mission {sc.mission!r} cannot report a run while it flies (no observer support)")
    if adapter.has_batch and observer is None:
        try:
            results = list(adapter.run_many(context, items, progress=bar, series_runs=series_runs))
        except Exception as exc:  # the batch path failed as a whole: fall back to one by one
            log.warning("batch path of %s failed (%s); running one by one", sc.mission, exc)
            results = []
    if not results:
        for rid, row, rss, srcs in items:
            try:
                res = adapter.run_one(context, rid, row, rss, srcs, observer=observer)
            except Exception as exc:  # recorded, the chunk goes on
                tb = traceback.extract_tb(exc.__traceback__)[-1]
                res = _failed(f"exception: {type(exc).__name__}: {exc} ({Path(tb.filename).name}:{tb.lineno})")
            results.append(res)
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    metric_units = dict(adapter.METRICS)
    rows = []
    for (rid, row, _rss, _srcs), res in zip(items, results):
        out = {"scenario": sc.name, "mission": sc.mission, "run_id": rid, "seed": int(row["seed"]),
               "status": res.get("status", "failed"), "reason": res.get("reason", "")}
        for c, v in row.items():
            if c not in ("run_id", "seed"):
                out[c] = v
        metrics = res.get("metrics") or {}
        for m in metric_units:
            out[m] = float(metrics.get(m, math.nan)) if not isinstance(metrics.get(m), (bool, np.bool_)) else bool(metrics[m])
        rows.append(out)
    if rows:
        table = pd.DataFrame(rows)
    else:  # an empty chunk (more chunks than runs): the columns of the table, no rows
        table = pd.DataFrame({"scenario": pd.Series([], dtype=str), "mission": pd.Series([], dtype=str),
                              "run_id": pd.Series([], dtype="int64"), "seed": pd.Series([], dtype="int64"),
                              "status": pd.Series([], dtype=str), "reason": pd.Series([], dtype=str)})
        for c in inputs.columns:
            if c not in ("run_id", "seed"):
                table[c] = inputs[c]
        for m in metric_units:
            table[m] = pd.Series([], dtype="float64")
    table.attrs["input_units"] = dict(inputs.attrs.get("units", {}))
    table.attrs["metric_units"] = metric_units
    return table, results, metric_units


def _table_metadata(cfg, sc, table, metric_units, extra=None) -> tuple[dict, dict]:
    units = {"run_id": "1", "seed": "1", "scenario": "", "mission": "", "status": "", "reason": "", "case": ""}
    units.update(table.attrs.get("input_units", {}))
    units.update(metric_units)
    inputs = [c for c in table.columns if c not in STATUS_COLUMNS and c not in metric_units and c != "case"]
    meta = {"config": cfg, "base_seed": int(cfg["study"]["seed"]), "mission": sc.mission, "scenario": sc.name,
            "sampler": sc.sampler, "navigation": sc.navigation, "inputs": inputs, "metrics": list(metric_units)}
    meta.update(extra or {})
    return {c: units.get(c, "") for c in table.columns}, meta


def run_chunk(cfg: Mapping, scenario: str, chunk: int, out_dir: Path, series_root: Path | None = None,
              progress: bool = True) -> pd.DataFrame:
    """Run one chunk of a scenario and write ``runs_<chunk>.parquet`` and ``events_<chunk>.parquet``
    into ``out_dir`` (and the chunk's time-series partition under ``series_root``).

    A chunk may be empty (more chunks than runs): its tables have the columns and no rows.
    The runs table is written last (the marker of a complete chunk, :func:`lunarmc.io.begin_outputs`).
    """
    from lunarmc import tables
    from lunarmc.io import begin_outputs, remove_orphans

    sc = get_scenario(cfg, scenario)
    n = total_runs(cfg, sc)
    ids = chunk_run_ids(n, sc.chunks, chunk)
    table, results, metric_units = run_runs(cfg, sc, ids, progress=progress, series_runs=sc.series_runs)
    units, meta = _table_metadata(cfg, sc, table, metric_units, {"chunk": chunk, "chunks": sc.chunks})
    events = []
    series = []
    for rid, res in zip(table["run_id"], results):
        for ev in res.get("events") or []:
            events.append({"scenario": sc.name, "run_id": int(rid), **ev})
        s = res.get("series")
        if s is not None and (rid < sc.series_runs or res.get("status") != "ok"):
            s = s.copy()
            s.insert(0, "run_id", int(rid))
            series.append(s)
    ev_df = pd.DataFrame(events) if events else pd.DataFrame({"scenario": pd.Series([], dtype=str),
                                                               "run_id": pd.Series([], dtype="int64"),
                                                               "t_s": pd.Series([], dtype=float),
                                                               "event": pd.Series([], dtype=str)})
    out_dir = begin_outputs(out_dir, [f"events_{chunk}.parquet"], marker=f"runs_{chunk}.parquet")
    tables.write_table(ev_df, out_dir / f"events_{chunk}.parquet", metadata=meta)
    if series_root is not None:
        remove_orphans([tables.partition_dir(series_root, sc.mission, sc.name, chunk) / "part-0.parquet"])
        if series:
            sdf = pd.concat(series, ignore_index=True)
            sunits = dict(series[0].attrs.get("units", {}))
        else:
            sdf = pd.DataFrame({"run_id": pd.Series([], dtype="int64"), "t_s": pd.Series([], dtype=float)})
            sunits = {}
        tables.write_dataset_partition(sdf, series_root, sc.mission, sc.name, chunk, units=sunits, metadata=meta)
    # the runs table last: once it exists, the chunk's other files do too
    tables.write_table(table, out_dir / f"runs_{chunk}.parquet", units=units, metadata=meta)
    return table


def _check_table_identity(path: Path, meta: Mapping, df: pd.DataFrame, cfg: Mapping, sc: Scenario,
                          want_hash: str, what: str) -> None:
    """The table at ``path`` must be of scenario ``sc``, made with ``cfg`` (its config hash and
    base seed); raises :class:`InputError` naming the file and what differs."""
    if meta.get("scenario") != sc.name or meta.get("mission") != sc.mission:
        raise InputError(f"{what} {str(path)!r}: table of scenario {meta.get('scenario')!r} (mission "
                         f"{meta.get('mission')!r}), expected scenario {sc.name!r} (mission {sc.mission!r})")
    if "scenario" in df.columns and len(df) and set(map(str, df["scenario"].unique())) != {sc.name}:
        others = sorted(set(map(str, df["scenario"].unique())) - {sc.name})
        raise InputError(f"{what} {str(path)!r}: holds runs of scenario(s) {', '.join(others)}, expected only {sc.name!r}")
    seed = int(cfg["study"]["seed"])
    if meta.get("base_seed") != seed:
        raise InputError(f"{what} {str(path)!r}: made with base seed {meta.get('base_seed')!r}, the config's "
                         f"study.seed is {seed}")
    if meta.get("config_hash") != want_hash:
        raise InputError(f"{what} {str(path)!r}: made with a different config (config_hash "
                         f"{str(meta.get('config_hash'))[:12]}..., this config's {want_hash[:12]}...); give the "
                         "config (and --set overrides) the chunks were run with")


def _check_run_ids(path: Path, df: pd.DataFrame, expected: np.ndarray, what: str) -> None:
    if "run_id" not in df.columns:
        raise InputError(f"{what} {str(path)!r}: no run_id column (not a runs table)")
    got = df["run_id"].to_numpy(dtype=np.int64)
    if len(got) == len(expected) and np.array_equal(np.sort(got), expected):
        return
    uniq, counts = np.unique(got, return_counts=True)
    dup = uniq[counts > 1]
    missing = np.setdiff1d(expected, got)
    extra = np.setdiff1d(got, expected)
    parts = []
    if len(dup):
        parts.append(f"repeated run ids {', '.join(map(str, dup[:5]))}{' ...' if len(dup) > 5 else ''}")
    if len(missing):
        parts.append(f"missing {', '.join(map(str, missing[:5]))}{' ...' if len(missing) > 5 else ''}")
    if len(extra):
        parts.append(f"unexpected {', '.join(map(str, extra[:5]))}{' ...' if len(extra) > 5 else ''}")
    span = f"{expected[0]}..{expected[-1]}" if len(expected) else "none"
    raise InputError(f"{what} {str(path)!r}: run ids are not the expected {len(expected)} ({span}) once each: "
                     + "; ".join(parts))


def gather(cfg: Mapping, scenario: str, chunk_dir: Path, out_dir: Path) -> pd.DataFrame:
    """Concatenate a scenario's chunk tables into ``runs.parquet`` and ``events.parquet``.

    Each chunk ``k`` must be chunk ``k`` of this scenario, made with this config (its
    ``config_hash`` and base seed), and hold exactly the run ids of that chunk once each,
    so the gathered table holds runs ``0 .. n-1`` of the scenario once each; anything else
    is an :class:`InputError` naming the chunk file. ``events.parquet`` is written first,
    ``runs.parquet`` last (the marker of a complete output).
    """
    from lunarmc import tables
    from lunarmc.io import begin_outputs

    sc = get_scenario(cfg, scenario)
    n = total_runs(cfg, sc)
    want_hash = tables.config_hash(cfg)
    chunk_dir = Path(chunk_dir)
    parts, ev_parts, units, meta = [], [], {}, {}
    for k in range(sc.chunks):
        path = chunk_dir / f"runs_{k}.parquet"
        df, m = tables.read_table(path)
        _check_table_identity(path, m, df, cfg, sc, want_hash, "chunk")
        if m.get("chunk") != k or m.get("chunks") != sc.chunks:
            raise InputError(f"chunk {str(path)!r}: is chunk {m.get('chunk')!r} of {m.get('chunks')!r}, expected "
                             f"chunk {k} of {sc.chunks}")
        _check_run_ids(path, df, chunk_run_ids(n, sc.chunks, k), "chunk")
        if len(df) or not parts:
            parts.append(df)
        units.update(m.get("units", {}))
        meta = m
        ev_path = chunk_dir / f"events_{k}.parquet"
        ev, em = tables.read_table(ev_path)
        _check_table_identity(ev_path, em, ev, cfg, sc, want_hash, "chunk events")
        if len(ev) and "run_id" in ev.columns and not set(ev["run_id"].astype("int64")) <= set(df["run_id"]):
            raise InputError(f"chunk events {str(ev_path)!r}: events of runs that are not in {path.name}")
        if len(ev):
            ev_parts.append(ev)
    if len(parts) > 1:
        parts = [p for p in parts if len(p)]
    runs = pd.concat(parts, ignore_index=True).sort_values("run_id", kind="stable").reset_index(drop=True)
    extra = {k: meta[k] for k in ("inputs", "metrics", "sampler", "navigation") if k in meta}
    md = {"config": cfg, "base_seed": int(cfg["study"]["seed"]), "mission": sc.mission, "scenario": sc.name,
          "chunks": sc.chunks, **extra}
    out_dir = begin_outputs(out_dir, ["events.parquet"], marker="runs.parquet")
    events = (pd.concat(ev_parts, ignore_index=True).sort_values(["run_id", "t_s"], kind="stable")
              if ev_parts else pd.DataFrame({"scenario": pd.Series([], dtype=str), "run_id": pd.Series([], dtype="int64"),
                                             "t_s": pd.Series([], dtype=float), "event": pd.Series([], dtype=str)}))
    tables.write_table(events, out_dir / "events.parquet", metadata=md)
    tables.write_table(runs, out_dir / "runs.parquet", units={c: units.get(c, "") for c in runs.columns}, metadata=md)
    return runs


def rerun(cfg: Mapping, mission: str, run_id: int, out_dir: Path, scenario: str | None = None) -> dict:
    """Re-run one Monte Carlo run from its id (and hence its seed); writes ``run.parquet``, ``series.parquet``
    (when the run has a time series) and ``run.json`` last."""
    from lunarmc import tables
    from lunarmc.io import begin_outputs, write_json

    cands = [s for s in scenarios(cfg) if s.mission == mission and (scenario is None or s.name == scenario)]
    if not cands:
        raise ConfigError("montecarlo.scenarios", f"no scenario of mission {mission!r}"
                          + (f" named {scenario!r}" if scenario else ""))
    sc = cands[0]
    n = total_runs(cfg, sc)
    if not 0 <= run_id < n:
        raise ConfigError("run", f"run {run_id} is outside 0..{n - 1} of scenario {sc.name!r}")
    table, results, metric_units = run_runs(cfg, sc, [run_id], progress=False)
    row = table.iloc[0].to_dict()
    res = results[0]
    doc = {"scenario": sc.name, "mission": mission, "run": {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()},
           "events": res.get("events") or []}
    out_dir = begin_outputs(out_dir, ["run.parquet"], marker="run.json", optional=["series.parquet"])
    units, meta = _table_metadata(cfg, sc, table, metric_units)
    tables.write_table(table, out_dir / "run.parquet", units=units, metadata=meta)
    if res.get("series") is not None:
        s = res["series"]
        tables.write_table(s, out_dir / "series.parquet", units=dict(s.attrs.get("units", {})), metadata=meta)
    write_json(out_dir / "run.json", doc)
    return doc


def scenario_stats(cfg: Mapping, scenario: str, runs_path: Path, out_dir: Path) -> pd.DataFrame:
    """Statistics table of a scenario (``statistics.parquet`` and ``.csv``) from its runs table.

    The adapter's ``STATISTICS`` says which columns are success flags and 2-D dispersions
    (``{"success": [...], "ellipses": {name: (x, y)}}``); every metric is summarised. The runs
    table must be this scenario's, made with this config, holding runs ``0 .. n-1`` once each
    (:class:`InputError` naming ``--runs`` otherwise). ``statistics.csv`` is written last.
    """
    from lunarmc import tables
    from lunarmc.analysis.statistics import scenario_statistics
    from lunarmc.io import begin_outputs, write_csv
    from lunarmc.mc.runcount import run_count_table

    sc = get_scenario(cfg, scenario)
    adapter = mission_adapter(sc.mission)
    runs_path = Path(runs_path)
    runs, meta = tables.read_table(runs_path)
    _check_table_identity(runs_path, meta, runs, cfg, sc, tables.config_hash(cfg), "--runs")
    _check_run_ids(runs_path, runs, np.arange(total_runs(cfg, sc), dtype=np.int64), "--runs")
    spec = getattr(adapter, "STATISTICS", {})
    success = [c for c in spec.get("success", ()) if c in runs.columns]
    metrics = {m: u for m, u in adapter.METRICS.items() if m not in success and m in runs.columns}
    for c in success:  # success flags are stored as floats (NaN for failed runs): back to bool
        runs[c] = runs[c].fillna(0).astype(bool)
    conf = float(cfg["montecarlo"]["confidence"])
    stats = scenario_statistics(runs, sc.name, metrics=metrics, success=success,
                                ellipses=spec.get("ellipses"), units=meta.get("units", {}), confidence=conf)
    md = {"config": cfg, "base_seed": int(cfg["study"]["seed"]), "mission": sc.mission, "scenario": sc.name}
    rc = run_count_table(float(cfg["montecarlo"]["success_probability"]), conf, n_planned=len(runs))
    out_dir = begin_outputs(out_dir, ["statistics.parquet", "run_count.csv"], marker="statistics.csv")
    tables.write_table(stats, out_dir / "statistics.parquet", metadata=md)
    write_csv(rc, out_dir / "run_count.csv")
    write_csv(stats, out_dir / "statistics.csv")
    return stats

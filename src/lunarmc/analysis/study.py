"""``lunarmc rank``: the error-source ranking of a study from its Monte Carlo tables.

Per mission, every scenario contributes what its design allows:

* ``random`` / ``lhs`` / ``sobol`` scenarios: given-data indices (delta moment-independent
  and RBD-FAST) on the plain sample - a ranking with every study at no extra runs;
* ``saltelli`` scenarios: first-order and total Sobol' indices with bootstrap intervals;
* ``oat`` scenarios: one-at-a-time effects (each source at +/- k sigma, each mismatch on).

The table has the columns of :data:`lunarmc.analysis.ranking.RANKING_COLUMNS` plus
``mission`` and ``scenario``; figures (tornado plots, index bars) go next to it. The rows of
the force-model ranking by omission (:mod:`lunarmc.analysis.omission`, computed by
``lunarmc omission`` per mission) are appended with their own columns (``unit``,
``peak_accel_mps2``, ``status``, ``noise_floor``, ...; empty on the other rows).
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import pandas as pd


def _metrics(adapter) -> dict:
    spec = getattr(adapter.impl, "RANKING_METRICS", None)
    keep = list(spec) if spec else list(adapter.METRICS)
    return {m: adapter.METRICS[m] for m in keep}


def rank_scenario(cfg: Mapping, sc, runs: pd.DataFrame, fig_dir: Path | None = None) -> pd.DataFrame:
    """Ranking rows of one scenario (empty if its design gives no ranking)."""
    from lunarmc.analysis import figures, ranking
    from lunarmc.mc.runner import mission_adapter, oat_cases, scenario_sources
    from lunarmc.mc.samplers import saltelli_problem

    adapter = mission_adapter(sc.mission)
    sources = scenario_sources(cfg, sc)
    metrics = {m: u for m, u in _metrics(adapter).items() if m in runs.columns}
    numeric = {m: u for m, u in metrics.items() if pd.api.types.is_numeric_dtype(runs[m]) and runs[m].dtype != bool}
    seed = int(cfg["study"]["seed"])
    ok = runs["status"].eq("ok")
    parts = []
    # metrics undefined for this scenario (e.g. OD errors with perfect navigation) carry no ranking
    numeric = {m: u for m, u in numeric.items() if runs.loc[ok, m].notna().any()}
    if sc.sampler == "oat":
        table = runs.copy()
        nominal = table["case"].eq("nominal") & ok
        numeric = {m: u for m, u in numeric.items() if table.loc[nominal, m].notna().all()}
        oat = ranking.one_at_a_time(table, oat_cases(cfg, sc), list(numeric))
        parts.append(ranking.ranking_table(oat=oat, sources=sources, metric_units=numeric))
        if fig_dir is not None:
            for m, u in numeric.items():
                figures.tornado_plot(oat, m, fig_dir / f"tornado_{sc.name}_{m}.svg", unit=u)
    elif sc.sampler == "saltelli":
        problem = saltelli_problem(sources)
        Y = runs.sort_values("run_id")[["run_id", *numeric]].copy()
        Y.loc[~ok.to_numpy(), list(numeric)] = float("nan")
        sob = ranking.sobol_indices(problem, Y, seed=seed, metrics=list(numeric))
        parts.append(ranking.ranking_table(sobol=sob, sources=sources, metric_units=numeric))
        if fig_dir is not None:
            for m in numeric:
                figures.index_bars(sob, m, fig_dir / f"sobol_{sc.name}_{m}.svg")
    else:
        gd = []
        X = runs.copy()
        for m in numeric:
            y = X[m].where(ok)
            for method in ("delta", "rbd_fast"):
                gd.append(ranking.given_data_indices(X, y, method=method, seed=seed, metric=m, sources=sources,
                                                     group_by="source"))
        if gd:
            parts.append(ranking.ranking_table(given_data=gd, sources=sources, metric_units=numeric))
            if fig_dir is not None:
                for m in numeric:
                    d = pd.concat([g for g in gd if len(g) and (g.get("metric") == m).all()], ignore_index=True)
                    if len(d):
                        figures.index_bars(d, m, fig_dir / f"given_data_{sc.name}_{m}.svg")
    if not parts:
        return pd.DataFrame()
    out = pd.concat(parts, ignore_index=True)
    out.insert(0, "scenario", sc.name)
    out.insert(0, "mission", sc.mission)
    return out


def run_rank(cfg: Mapping, mc_dir: Path, out_dir: Path, omission=()) -> pd.DataFrame:
    """Rank the error sources of every scenario from ``mc_dir/<mission>/<scenario>/runs.parquet``;
    append the rows of the omission tables ``omission`` (paths, :func:`force_model_rows`)."""
    from lunarmc import tables
    from lunarmc.mc.runner import scenarios

    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    parts = []
    for sc in scenarios(cfg):
        path = Path(mc_dir) / sc.mission / sc.name / "runs.parquet"
        if not path.is_file():
            raise FileNotFoundError(f"runs table of scenario {sc.name!r} not found: {path}")
        runs, _ = tables.read_table(path)
        r = rank_scenario(cfg, sc, runs, fig_dir)
        if len(r):
            parts.append(r)
    forces = force_model_rows(omission)
    if len(forces):
        parts.append(forces)
    df = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(
        columns=["mission", "scenario", "source", "group", "metric", "effect", "index", "index_lower",
                 "index_upper", "interval", "rank", "method"])
    md = {"config": cfg, "base_seed": int(cfg["study"]["seed"]), "kind": "ranking"}
    tables.write_table(df, out_dir / "ranking.parquet", metadata=md)
    df.to_csv(out_dir / "ranking.csv", index=False)
    return df


def force_model_rows(paths) -> pd.DataFrame:
    """The force-model ranking by omission (methods ``omission_open_loop`` / ``omission_closed_loop``):
    the tables ``lunarmc omission`` wrote (``omission_<mission>.parquet``), concatenated
    (:func:`lunarmc.analysis.omission.read_omission`); empty for no paths."""
    from lunarmc.analysis.omission import COLUMNS, read_omission

    parts = [read_omission(p) for p in paths]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=COLUMNS)

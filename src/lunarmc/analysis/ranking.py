"""Error-source ranking: one-at-a-time effects, Sobol' indices, given-data indices.

Methods (each gives rows of the tidy ranking table, :func:`ranking_table`):

``oat`` (:func:`one_at_a_time`)
    each error-source component alone at ``nominal +/- k sigma`` and each model mismatch
    (process, navigation source) alone switched on, all others nominal
    (:func:`lunarmc.mc.samplers.one_at_a_time_cases`); effect = outcome - nominal outcome,
    in the metric's unit.
``sobol_S1``, ``sobol_ST`` (:func:`sobol_indices`)
    first-order and total Sobol' indices from the Saltelli design
    (:func:`lunarmc.mc.samplers.saltelli_design`), ``SALib.analyze.sobol`` (Saltelli et al.
    2010 estimators), with SALib's bootstrap confidence intervals ``index +/- z sd``.
``delta``, ``rbd_fast`` (:func:`given_data_indices`)
    from the plain Monte Carlo sample of the study, no extra runs: Borgonovo's moment-
    independent delta (Plischke, Borgonovo & Smith 2013, EJOR 226, 536-550: the estimator of
    ``SALib.analyze.delta.calc_delta``, :func:`plischke_delta`) with the bias-reduced
    bootstrap of that paper, and
    RBD-FAST first-order indices (``SALib.analyze.rbd_fast``; Tarantola et al. 2006,
    Plischke 2010, bias correction Tissot & Prieur 2012).

Names: input columns are ``<source>.<dim>`` (vector sources) or ``<source>`` (scalar
sources, mismatch switches); a source belongs to the ranking group
:attr:`lunarmc.mc.dispersions.ErrorSource.group`. Pass the sources to map columns to
sources and groups; without them a column's source is the text before its first dot and
the group equals the source.

Grouped given-data indices. The delta index and the first-order index of a group of inputs
are not functions of the component indices, and a principal-component projection would
follow the input variances, not the output's sensitivity. The group value reported here
is therefore a *lower bound* from the components, named in the row's ``note``:

* ``max`` (delta always; RBD-FAST when the group holds correlated ``mvnormal``
  components): both delta and the closed first-order index are monotone, adding inputs to
  the conditioning set never lowers them (Borgonovo 2007, property 4; Var E[Y|X_G] >=
  Var E[Y|X_i] for i in G), so ``index(G) >= max_i index(i)``;
* ``sum`` (RBD-FAST with mutually independent components, the default for non-``mvnormal``
  sources): the closed index of the group ``S_G^c = sum_i S_i + (interactions within G)
  >= sum_i S_i``.

The interval of a ``max`` row is that of the component attaining the maximum, of a ``sum``
row the sum of the component bounds (conservative). The variance-based Saltelli design gives
exact group indices (SALib ``groups``) and is the reference when group values matter.

Failed runs. ``NaN`` outcomes are failed runs (the caller sets metrics of runs whose
``status`` is not ``ok`` to NaN): given-data methods drop them (``n_dropped``); the Sobol'
estimator drops every Saltelli block (``A``, ``AB_i``, ``B`` rows of one base sample)
holding one, which keeps the estimator consistent over the remaining blocks (the indices
then describe the successful runs).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.stats import norm

from lunarmc.mc.dispersions import ErrorSource, parse_error_sources
from lunarmc.tables import write_table

__all__ = [
    "RANKING_COLUMNS", "OAT_COLUMNS", "SOBOL_COLUMNS", "GIVEN_DATA_COLUMNS", "METHODS",
    "column_sources", "one_at_a_time", "plischke_delta", "delta_classes", "sobol_indices", "given_data_indices",
    "ranking_table", "write_ranking",
]

#: Columns of the ranking table, in order.
RANKING_COLUMNS = ["source", "group", "metric", "effect", "index", "index_lower", "index_upper",
                   "interval", "rank", "method"]
#: Columns of :func:`one_at_a_time`'s table.
OAT_COLUMNS = ["case", "source", "group", "column", "direction", "k_sigma", "input_value", "metric", "unit",
               "nominal", "outcome", "effect", "half_range", "pair_sign", "status", "rank"]
#: Columns of :func:`sobol_indices`'s table.
SOBOL_COLUMNS = ["name", "metric", "S1", "S1_conf", "S1_lower", "S1_upper", "ST", "ST_conf", "ST_lower",
                 "ST_upper", "conf_level", "n_base", "n_dropped", "note"]
#: Columns of :func:`given_data_indices`'s table.
GIVEN_DATA_COLUMNS = ["name", "metric", "method", "index", "conf", "index_lower", "index_upper", "n",
                      "n_dropped", "members", "note"]
#: Method labels of the ranking table.
METHODS = ("oat", "sobol_S1", "sobol_ST", "delta", "rbd_fast")
#: Group marker in the ``source`` column of rows that rank a whole group.
ALL_SOURCES = "*"

_NON_INPUTS = {"run_id", "seed", "case", "status", "reason", "scenario", "chunk", "mission"}
_K_RE = re.compile(r":[+-]([0-9.eE+-]+)sigma$")
NAN = float("nan")


# ============================================================================ helpers
def _as_sources(sources) -> list[ErrorSource] | None:
    if sources is None:
        return None
    sources = list(sources)
    if all(isinstance(s, ErrorSource) for s in sources):
        return sources
    if all(isinstance(s, Mapping) for s in sources):
        return parse_error_sources(sources, "sources")
    raise ValueError("sources must be ErrorSource objects or error-source mappings")


def column_sources(columns: Iterable[str], sources: Sequence[ErrorSource] | Sequence[Mapping] | None = None
                   ) -> dict[str, tuple[str, str]]:
    """Source and ranking group of input columns.

    Parameters
    ----------
    columns : iterable of str
        Input-column names (``<source>.<dim>`` or ``<source>``).
    sources : sequence of ErrorSource or of error-source mappings, optional
        The study's sources. Without them the source is the text before the first dot
        and the group equals the source.

    Returns
    -------
    dict
        column -> (source name, group name).

    Raises
    ------
    ValueError
        if ``sources`` is given and a column belongs to none of them.
    """
    srcs = _as_sources(sources)
    out: dict[str, tuple[str, str]] = {}
    if srcs is None:
        for c in columns:
            s = str(c).split(".", 1)[0]
            out[c] = (s, s)
        return out
    lookup = {c: (s.name, s.group) for s in srcs for c in (s.columns or s.component_names)}
    for c in columns:
        if c not in lookup:
            raise ValueError(f"input column {c!r} belongs to no error source (known columns: {', '.join(lookup)})")
        out[c] = lookup[c]
    return out


def _name_map(names: Iterable[str], sources) -> dict[str, tuple[str, str]]:
    """Index name (source, column or group) -> (source column value, group)."""
    srcs = _as_sources(sources)
    out = {}
    if srcs is None:
        for n in names:
            out[n] = (n, str(n).split(".", 1)[0])
        return out
    by_source = {s.name: s.group for s in srcs}
    by_column = {c: s.group for s in srcs for c in (s.columns or s.component_names)}
    groups = {s.group for s in srcs}
    for n in names:
        if n in by_source:
            out[n] = (n, by_source[n])
        elif n in by_column:
            out[n] = (n, by_column[n])
        elif n in groups:
            out[n] = (ALL_SOURCES, n)
        else:
            raise ValueError(f"index name {n!r} is no source, input column or group of the given sources")
    return out


def _metric_units(metrics, df: pd.DataFrame | None = None) -> dict[str, str]:
    if isinstance(metrics, str):
        metrics = [metrics]
    if isinstance(metrics, Mapping):
        return {str(k): str(v) for k, v in metrics.items()}
    units = dict(df.attrs.get("units", {})) if df is not None else {}
    out = {str(m): str(units.get(m, "")) for m in metrics}
    if not out:
        raise ValueError("no metric given")
    return out


def _salib_seed(seed) -> int | None:
    """A positive int for SALib (its sobol.analyze ignores a seed of 0)."""
    if seed is None:
        return None
    return int(np.random.SeedSequence(int(seed)).generate_state(1, np.uint32)[0]) | 1


@contextmanager
def _sandbox():
    """Keep SALib from changing numpy's global RNG and the warning filters; collect warnings."""
    state = np.random.get_state()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield caught
        finally:
            np.random.set_state(state)


def _fmt_interval(lo: float, hi: float) -> str:
    if math.isfinite(lo) and math.isfinite(hi):
        return f"[{lo:.4g}, {hi:.4g}]"
    return ""


def _rank(values: pd.Series) -> pd.Series:
    """1 = largest; ties share the smallest rank; NaN ranked last."""
    return values.rank(ascending=False, method="min", na_option="bottom").astype("int64")


# ============================================================================ one at a time
def one_at_a_time(results_df: pd.DataFrame, cases: Sequence, metrics: Sequence[str] | Mapping[str, str],
                  baseline_case: str = "nominal", case_col: str = "case") -> pd.DataFrame:
    """Effects of the one-at-a-time cases on every metric.

    Parameters
    ----------
    results_df : pandas.DataFrame
        One row per case: ``case_col`` holding the :class:`lunarmc.mc.samplers.OATCase`
        labels, the metric columns and optionally ``status`` (rows not ``ok`` give NaN
        effects).
    cases : sequence of OATCase
        From :func:`lunarmc.mc.samplers.one_at_a_time_cases` (baseline included).
    metrics : sequence of str or mapping metric -> unit
        Metrics to evaluate; units from the mapping, else from ``results_df.attrs["units"]``.
    baseline_case : str
        Label of the nominal case.
    case_col : str
        Name of the case-label column.

    Returns
    -------
    pandas.DataFrame
        :data:`OAT_COLUMNS`, one row per (non-baseline case, metric): ``effect = outcome -
        nominal`` (metric unit); for a +/- k sigma pair ``half_range = (y(+k) - y(-k)) / 2``
        and ``pair_sign`` its sign (NaN for switched-on cases); ``k_sigma`` from the label;
        ``direction`` +1/-1 (0 = switched on); ``input_value`` the input at the case (SI);
        ``rank`` per metric by ``|effect|`` (1 = largest, NaN last). Sorted by metric and rank.

    Raises
    ------
    ValueError
        for missing columns, missing or duplicated cases, or a failed baseline.
    """
    units = _metric_units(metrics, results_df)
    for col in [case_col, *units]:
        if col not in results_df.columns:
            raise ValueError(f"one_at_a_time: results table lacks column {col!r}")
    labels = results_df[case_col].astype(str)
    dup = labels[labels.duplicated()].unique().tolist()
    if dup:
        raise ValueError(f"one_at_a_time: cases appear more than once: {', '.join(dup)}")
    cases = list(cases)
    known = {c.label for c in cases}
    if baseline_case not in known:
        raise ValueError(f"one_at_a_time: baseline case {baseline_case!r} is not among the cases")
    missing = sorted(known - set(labels))
    if missing:
        raise ValueError(f"one_at_a_time: results lack the cases {', '.join(missing)}")
    table = results_df.assign(**{case_col: labels}).set_index(case_col)
    status = table["status"].astype(str) if "status" in table.columns else pd.Series("ok", index=table.index)
    base_ok = status[baseline_case] == "ok"
    nominal = {m: float(table.at[baseline_case, m]) for m in units}
    bad = [m for m, v in nominal.items() if not math.isfinite(v)]
    if not base_ok or bad:
        raise ValueError(f"one_at_a_time: the baseline case {baseline_case!r} failed or has no value for "
                         f"{', '.join(bad) or 'its metrics'}: no effect can be computed")

    rows = []
    for case in cases:
        if case.label == baseline_case:
            continue
        st = status[case.label]
        km = _K_RE.search(case.label)
        for m, unit in units.items():
            y = float(table.at[case.label, m]) if st == "ok" else NAN
            rows.append({
                "case": case.label, "source": case.source, "group": case.group, "column": case.column,
                "direction": int(case.direction), "k_sigma": float(km.group(1)) if km and case.direction else NAN,
                "input_value": NAN if case.value is None else float(case.value), "metric": m, "unit": unit,
                "nominal": nominal[m], "outcome": y, "effect": y - nominal[m], "status": st,
            })
    df = pd.DataFrame(rows, columns=[c for c in OAT_COLUMNS if c not in ("half_range", "pair_sign", "rank")])
    df["half_range"] = NAN
    df["pair_sign"] = NAN
    if not df.empty:
        pairs = df[df["direction"] != 0]
        for (col, m), grp in pairs.groupby(["column", "metric"], sort=False):
            plus = grp.loc[grp["direction"] > 0, "outcome"]
            minus = grp.loc[grp["direction"] < 0, "outcome"]
            if len(plus) == 1 and len(minus) == 1:
                hr = 0.5 * (float(plus.iloc[0]) - float(minus.iloc[0]))
                df.loc[grp.index, "half_range"] = hr
                df.loc[grp.index, "pair_sign"] = float(np.sign(hr)) if math.isfinite(hr) else NAN
        df["rank"] = df.groupby("metric")["effect"].transform(lambda e: _rank(e.abs()))
        df["rank"] = df["rank"].astype("int64")
        df = df.sort_values(["metric", "rank", "case"], kind="mergesort").reset_index(drop=True)
    else:
        df["rank"] = pd.Series(dtype="int64")
    return df[OAT_COLUMNS]


# ============================================================================ Sobol'
def _metric_arrays(Y, metrics) -> dict[str, np.ndarray]:
    if isinstance(Y, pd.DataFrame):
        df = Y
        if "run_id" in df.columns:
            df = df.sort_values("run_id", kind="mergesort")
            if not np.array_equal(df["run_id"].to_numpy(), np.arange(len(df))):
                raise ValueError("sobol_indices: run_id must be 0 .. n-1 (the whole Saltelli design)")
        names = list(metrics) if metrics is not None else [
            c for c in df.columns if c not in _NON_INPUTS and pd.api.types.is_numeric_dtype(df[c])]
        missing = [m for m in names if m not in df.columns]
        if missing:
            raise ValueError(f"outcome table lacks metric columns {', '.join(missing)}")
        return {m: df[m].to_numpy(dtype=float) for m in names}
    if isinstance(Y, Mapping):
        return {str(k): np.asarray(v, dtype=float) for k, v in Y.items()}
    arr = np.asarray(Y, dtype=float)
    if isinstance(metrics, str):
        metrics = [metrics]
    if arr.ndim == 1:
        names = list(metrics) if metrics is not None else ["y"]
        if len(names) != 1:
            raise ValueError("a 1-D outcome array needs exactly one metric name")
        return {names[0]: arr}
    if arr.ndim == 2:
        names = list(metrics) if metrics is not None else [f"y{j}" for j in range(arr.shape[1])]
        if len(names) != arr.shape[1]:
            raise ValueError(f"outcome array has {arr.shape[1]} columns but {len(names)} metric names")
        return {n: arr[:, j] for j, n in enumerate(names)}
    raise ValueError(f"outcomes must be 1-D or 2-D, got shape {arr.shape}")


def sobol_indices(problem: Mapping, Y, calc_second_order: bool = False, num_resamples: int = 100,
                  conf_level: float = 0.95, seed: int | None = 0,
                  metrics: Sequence[str] | str | None = None) -> pd.DataFrame:
    """First-order and total Sobol' indices with bootstrap intervals (``SALib.analyze.sobol``).

    Parameters
    ----------
    problem : mapping
        SALib problem of the design (:func:`lunarmc.mc.samplers.saltelli_design`); with
        ``groups``, indices are per group (source or ranking group).
    Y : ndarray (n,) or (n, k), mapping metric -> (n,), or pandas.DataFrame
        Outcomes in design order (row ``i`` = run ``i``; a DataFrame with ``run_id`` is
        sorted by it and must hold the whole design). NaN = failed run, see the module
        docstring.
    calc_second_order : bool
        As used for the design (the lunarmc design uses False). Second-order indices, if
        computed, are in ``df.attrs["S2"][metric]`` (a DataFrame).
    num_resamples : int
        Bootstrap resamples.
    conf_level : float
        Confidence level of the intervals ``index +/- z sd``.
    seed : int or None
        Bootstrap seed (deterministic by default).
    metrics : str or sequence of str, optional
        Metric names (columns of a DataFrame; names of the columns of an array).

    Returns
    -------
    pandas.DataFrame
        :data:`SOBOL_COLUMNS`, one row per (name, metric); indices dimensionless;
        ``n_base`` the base samples used, ``n_dropped`` the blocks dropped for failed runs.
    """
    from SALib.analyze import sobol as salib_sobol

    if not (0.0 < conf_level < 1.0):
        raise ValueError(f"conf_level must be in (0, 1), got {conf_level!r}")
    if "names" not in problem or "num_vars" not in problem:
        raise ValueError("sobol_indices: problem needs 'num_vars' and 'names' (a SALib problem)")
    groups = problem.get("groups")
    # SALib's order of the indices: unique group names in order of appearance, else the names
    names = [str(n) for n in (pd.unique(pd.Series(list(groups))) if groups else problem["names"])]
    d = len(names)
    step = 2 * d + 2 if calc_second_order else d + 2
    rows, s2 = [], {}
    z = float(norm.ppf(0.5 + conf_level / 2.0))
    for metric, y in _metric_arrays(Y, metrics).items():
        if y.ndim != 1 or y.size == 0 or y.size % step:
            raise ValueError(f"sobol_indices: metric {metric!r} has {y.size} values, not a multiple of "
                             f"{step} (= {'2D+2' if calc_second_order else 'D+2'} with D = {d})")
        blocks = y.reshape(-1, step)
        keep = np.all(np.isfinite(blocks), axis=1)
        n_drop = int((~keep).sum())
        yk = blocks[keep].ravel()
        base = dict(metric=metric, conf_level=conf_level, n_base=int(keep.sum()), n_dropped=n_drop)
        drop_note = f"{n_drop} Saltelli blocks with failed runs dropped; " if n_drop else ""
        if keep.sum() < 2:
            for n in names:
                rows.append({**base, "name": n, **{k: NAN for k in ("S1", "S1_conf", "ST", "ST_conf")},
                             "note": drop_note + "fewer than 2 complete blocks: no index"})
            continue
        if np.ptp(yk) == 0.0:
            for n in names:
                rows.append({**base, "name": n, "S1": 0.0, "S1_conf": 0.0, "ST": 0.0, "ST_conf": 0.0,
                             "note": drop_note + "constant output: every index 0"})
            continue
        with _sandbox() as caught:
            res = salib_sobol.analyze(dict(problem), yk, calc_second_order=calc_second_order,
                                      num_resamples=int(num_resamples), conf_level=conf_level,
                                      seed=_salib_seed(seed))
        wnote = "; ".join(sorted({str(w.message) for w in caught}))
        for j, n in enumerate(names):
            rows.append({**base, "name": n, "S1": float(res["S1"][j]), "S1_conf": float(res["S1_conf"][j]),
                         "ST": float(res["ST"][j]), "ST_conf": float(res["ST_conf"][j]),
                         "note": (drop_note + wnote).strip("; ")})
        if calc_second_order:
            s2[metric] = pd.DataFrame(res["S2"], index=names, columns=names)
    df = pd.DataFrame(rows)
    for k in ("S1", "ST"):
        df[f"{k}_lower"] = df[k] - df[f"{k}_conf"]
        df[f"{k}_upper"] = df[k] + df[f"{k}_conf"]
    df = df[SOBOL_COLUMNS]
    df.attrs["z"] = z
    if s2:
        df.attrs["S2"] = s2
    return df


# ============================================================================ given data
def _kde_silverman(data: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """1-D Gaussian KDE with Silverman's bandwidth on ``grid``; the same estimate as
    ``scipy.stats.gaussian_kde(data, bw_method="silverman")(grid)`` (bandwidth
    ``sd(data, ddof=1) (3 n / 4)^(-1/5)``) without its BLAS calls."""
    n = data.size
    h = float(np.std(data, ddof=1)) * (0.75 * n) ** -0.2
    u = (grid[:, None] - data[None, :]) / h
    return np.exp(-0.5 * u * u).sum(axis=1) / (n * h * math.sqrt(2.0 * math.pi))


def plischke_delta(x: np.ndarray, y: np.ndarray, m: np.ndarray, ygrid: np.ndarray) -> float:
    """Borgonovo's delta by Plischke, Borgonovo & Smith (2013), eq. 26.

    ``d = sum_j n_j / (2 n) int |f_Y - f_{Y|X in class j}| dy`` over classes ``j`` of equal
    size in the ranks of ``x`` (edges ``m`` in rank units), densities by Gaussian KDE on
    ``ygrid`` (trapezoid rule). Classes whose outputs are all equal are skipped. The same
    computation as ``SALib.analyze.delta.calc_delta`` (checked in the tests), written with
    numpy only: scipy's ``gaussian_kde`` calls BLAS, and multi-threaded OpenBLAS on a busy
    machine made it ~40 times slower.

    Parameters
    ----------
    x, y : ndarray, shape (n,)
        Input and output sample.
    m : ndarray
        Class edges in rank units (``linspace(0, n, M + 1)``).
    ygrid : ndarray
        Output grid of the densities.
    """
    n = y.size
    fy = _kde_silverman(y, ygrid)
    order = np.argsort(x, kind="stable")  # rank r (1-based, ordinal) -> order[r - 1]
    d_hat = 0.0
    for j in range(len(m) - 1):
        lo, hi = int(np.floor(m[j])), int(np.floor(m[j + 1]))
        ix = order[lo:hi]
        if ix.size == 0:
            continue
        yc = y[ix]
        if np.ptp(yc) == 0.0:
            continue
        d_hat += ix.size / (2.0 * n) * float(np.trapezoid(np.abs(fy - _kde_silverman(yc, ygrid)), ygrid))
    return d_hat


def delta_classes(n: int) -> np.ndarray:
    """Class edges (rank units) of the delta estimator for ``n`` runs, as SALib chooses them:
    ``M = min(ceil(n^(2 / (7 + tanh((1500 - n) / 500)))), 48)`` classes."""
    exp = 2.0 / (7.0 + np.tanh((1500.0 - n) / 500.0))
    m_cls = int(np.round(min(int(np.ceil(n**exp)), 48)))
    return np.linspace(0, n, m_cls + 1)


def _delta_index(x: np.ndarray, y: np.ndarray, num_resamples: int, z: float, rng: np.random.Generator
                 ) -> tuple[float, float]:
    """Bias-reduced delta and its half-width (Plischke et al. 2013, eq. 30).

    ``d_b = 2 d_hat - d*_b`` over bootstrap resamples ``b`` (with replacement);
    index = mean(d_b), half-width ``z sd(d_b)``. Classes and output grid (100 points
    from min to max of ``y``) as in SALib.
    """
    n = y.size
    m = delta_classes(n)
    ygrid = np.linspace(y.min(), y.max(), 100)
    d_hat = plischke_delta(x, y, m, ygrid)
    boot = np.array([plischke_delta(x[r], y[r], m, ygrid) for r in rng.integers(n, size=(int(num_resamples), n))])
    d = 2.0 * d_hat - boot
    return float(d.mean()), float(z * d.std(ddof=1))


def _rbd_fast(X: np.ndarray, y: np.ndarray, names, M: int, num_resamples: int, conf_level: float,
              seed) -> tuple[np.ndarray, np.ndarray]:
    from SALib.analyze import rbd_fast

    problem = {"num_vars": len(names), "names": list(names),
               "bounds": [[float(X[:, j].min()), float(X[:, j].max())] for j in range(len(names))]}
    res = rbd_fast.analyze(problem, X, y, M=int(M), num_resamples=int(num_resamples), conf_level=conf_level,
                           seed=_salib_seed(seed))
    return np.asarray(res["S1"], dtype=float), np.asarray(res["S1_conf"], dtype=float)


def given_data_indices(X_df: pd.DataFrame, y, method: str = "delta", seed: int | None = 0, *,
                       metric: str | None = None, sources=None, columns: Sequence[str] | None = None,
                       group_by: str = "column", aggregate: str | None = None, num_resamples: int = 100,
                       conf_level: float = 0.95, M: int = 10, min_runs: int | None = None) -> pd.DataFrame:
    """Given-data sensitivity indices on a plain Monte Carlo sample (no extra runs).

    Parameters
    ----------
    X_df : pandas.DataFrame
        Inputs of the runs (the runs table or :func:`lunarmc.mc.samplers.sample_inputs`).
    y : array-like (n,), pandas.Series, str, sequence of str, or pandas.DataFrame
        Outcome per row of ``X_df``: an array/Series (named by ``metric``), the name(s) of
        metric column(s) of ``X_df``, or a DataFrame of metric columns. NaN = failed run,
        dropped and counted.
    method : {"delta", "rbd_fast"}
        Moment-independent delta (:func:`plischke_delta`, SALib's ``calc_delta``
        estimator, with the bias-reduced bootstrap of Plischke et al. 2013 drawn from our own
        generator: SALib 1.6's ``delta.analyze`` computes three bootstrap variants at three
        times the cost and reseeds numpy's global RNG) or RBD-FAST first-order index
        (``SALib.analyze.rbd_fast``). Cost of delta: ``num_resamples + 1`` estimates per
        column, each two KDE passes over ``n`` runs on 100 grid points.
    seed : int or None
        Bootstrap seed (numpy ``default_rng``); deterministic by default.
    metric : str, optional
        Name of an array/Series outcome (default its Series name or ``"y"``).
    sources : sequence of ErrorSource or mappings, optional
        To select the input columns (every ``bias`` source's columns) and map them to
        sources and groups.
    columns : sequence of str, optional
        Input columns to analyse (default: from ``sources``, else every float or bool column
        except run bookkeeping and the metrics; pass ``columns`` or ``sources`` when ``X_df``
        holds other float columns).
    group_by : {"column", "source", "group"}
        Level of the reported indices; grouped values are lower bounds from the components
        (module docstring).
    aggregate : {"max", "sum"}, optional
        Group aggregation (default ``max`` for delta; ``sum`` for RBD-FAST unless the group
        holds an ``mvnormal`` source, then ``max``).
    num_resamples : int
        Bootstrap resamples.
    conf_level : float
        Confidence level of ``index +/- z sd``.
    M : int
        RBD-FAST interference parameter (harmonics).
    min_runs : int, optional
        Fewer valid runs give NaN indices with a note (default: 50 for delta, ``4 M`` and
        at least 50 for RBD-FAST).

    Returns
    -------
    pandas.DataFrame
        :data:`GIVEN_DATA_COLUMNS`, one row per (name, metric). A constant input (e.g. a
        disabled source, a fixed mismatch switch) gets index 0 with interval [0, 0] and a
        note: it did not vary in the sample, so it explains none of the output's spread. A
        constant output gives 0 for every input. ``members`` lists the columns of a group.

    Raises
    ------
    ValueError
        for an unknown method/level, misaligned ``y``, or missing columns.
    """
    if method not in ("delta", "rbd_fast"):
        raise ValueError(f"given_data_indices: method must be 'delta' or 'rbd_fast', got {method!r}")
    if group_by not in ("column", "source", "group"):
        raise ValueError(f"given_data_indices: group_by must be 'column', 'source' or 'group', got {group_by!r}")
    if aggregate not in (None, "max", "sum"):
        raise ValueError(f"given_data_indices: aggregate must be 'max' or 'sum', got {aggregate!r}")
    if not (0.0 < conf_level < 1.0):
        raise ValueError(f"conf_level must be in (0, 1), got {conf_level!r}")
    if int(num_resamples) < 2:
        raise ValueError(f"num_resamples must be >= 2, got {num_resamples!r}")
    srcs = _as_sources(sources)

    # outcomes
    if isinstance(y, str) or (isinstance(y, (list, tuple)) and y and all(isinstance(v, str) for v in y)):
        ycols = [y] if isinstance(y, str) else list(y)
        missing = [c for c in ycols if c not in X_df.columns]
        if missing:
            raise ValueError(f"given_data_indices: table lacks metric columns {', '.join(missing)}")
        outcomes = {c: X_df[c].to_numpy(dtype=float) for c in ycols}
    elif isinstance(y, pd.DataFrame):
        outcomes = {str(c): y[c].to_numpy(dtype=float) for c in y.columns}
        ycols = []
    else:
        name = metric or (str(y.name) if isinstance(y, pd.Series) and y.name is not None else "y")
        outcomes = {name: np.asarray(y, dtype=float)}
        ycols = []
    for k, v in outcomes.items():
        if v.ndim != 1 or v.size != len(X_df):
            raise ValueError(f"given_data_indices: outcome {k!r} has shape {v.shape}, expected ({len(X_df)},)")

    # inputs
    if columns is not None:
        cols = list(columns)
    elif srcs is not None:
        cols = [c for s in srcs if s.kind == "bias" for c in s.columns if c in X_df.columns]
    else:
        cols = [c for c in X_df.columns if c not in _NON_INPUTS and c not in ycols
                and (pd.api.types.is_float_dtype(X_df[c]) or pd.api.types.is_bool_dtype(X_df[c]))]
    missing = [c for c in cols if c not in X_df.columns]
    if missing:
        raise ValueError(f"given_data_indices: table lacks input columns {', '.join(missing)}")
    if not cols:
        raise ValueError("given_data_indices: no input column to analyse")
    X_all = X_df[cols].to_numpy(dtype=float)
    colmap = column_sources(cols, srcs)
    mv = {s.name for s in srcs if s.distribution == "mvnormal"} if srcs is not None else set()
    if min_runs is None:
        min_runs = 50 if method == "delta" else max(50, 4 * int(M))
    z = float(norm.ppf(0.5 + conf_level / 2.0))

    rows = []
    for mname, yv in outcomes.items():
        ok = np.isfinite(yv) & np.all(np.isfinite(X_all), axis=1)
        n, n_drop = int(ok.sum()), int((~ok).sum())
        X, yy = X_all[ok], yv[ok]
        drop_note = f"{n_drop} rows with failed runs or missing values dropped; " if n_drop else ""
        comp = {c: [NAN, NAN, ""] for c in cols}  # index, half-width, note
        if n < min_runs:
            for c in cols:
                comp[c][2] = f"only {n} valid runs (< {min_runs}): no index"
        elif np.ptp(yy) == 0.0:
            for c in cols:
                comp[c] = [0.0, 0.0, "constant output: index 0"]
        else:
            const = [c for j, c in enumerate(cols) if np.ptp(X[:, j]) == 0.0]
            for c in const:
                comp[c] = [0.0, 0.0, "constant input (not varied in the sample): index 0"]
            var = [j for j, c in enumerate(cols) if c not in const]
            with _sandbox() as caught:
                if method == "delta":
                    rng = np.random.default_rng(seed)
                    for j in var:
                        comp[cols[j]][:2] = _delta_index(X[:, j], yy, num_resamples, z, rng)
                elif var:
                    s1, conf = _rbd_fast(X[:, var], yy, [cols[j] for j in var], M, num_resamples, conf_level, seed)
                    for k, j in enumerate(var):
                        comp[cols[j]][:2] = [float(s1[k]), float(conf[k])]
            wnote = "; ".join(sorted({str(w.message).strip() for w in caught}))
            if wnote:
                for j in var:
                    comp[cols[j]][2] = wnote

        # levels
        if group_by == "column":
            members = {c: [c] for c in cols}
        else:
            members = {}
            for c in cols:
                key = colmap[c][0] if group_by == "source" else colmap[c][1]
                members.setdefault(key, []).append(c)
        for key, mem in members.items():
            idx = np.array([comp[c][0] for c in mem])
            half = np.array([comp[c][1] for c in mem])
            notes = [f"{c}: {comp[c][2]}" if len(mem) > 1 else comp[c][2] for c in mem if comp[c][2]]
            if len(mem) == 1:
                val, lo, hi, agg_note = idx[0], idx[0] - half[0], idx[0] + half[0], ""
            else:
                agg = aggregate or ("max" if method == "delta" or any(colmap[c][0] in mv for c in mem) else "sum")
                if np.all(np.isnan(idx)):
                    val = lo = hi = NAN
                elif agg == "max":
                    k = int(np.nanargmax(idx))
                    val, lo, hi = idx[k], idx[k] - half[k], idx[k] + half[k]
                else:
                    val = float(np.nansum(idx))
                    lo, hi = float(np.nansum(idx - half)), float(np.nansum(idx + half))
                agg_note = f"{agg} over {len(mem)} components (lower bound of the group index)"
            rows.append({
                "name": key, "metric": mname, "method": method, "index": float(val), "conf": float(0.5 * (hi - lo)),
                "index_lower": float(lo), "index_upper": float(hi), "n": n, "n_dropped": n_drop,
                "members": ",".join(mem), "note": "; ".join(x for x in [drop_note.strip("; "), agg_note, *notes] if x),
            })
    df = pd.DataFrame(rows, columns=GIVEN_DATA_COLUMNS)
    df.attrs["group_by"] = group_by
    return df


# ============================================================================ table
def _oat_rows(oat: pd.DataFrame, level: str, sources) -> list[dict]:
    if level not in ("column", "source", "group"):
        raise ValueError(f"ranking_table: level must be 'column', 'source' or 'group', got {level!r}")
    rows = []
    df = oat.copy()
    if level == "column":
        df["_key"] = df["column"].where(df["column"].notna(), df["source"])
    elif level == "source":
        df["_key"] = df["source"]
    else:
        df["_key"] = df["group"]
    for (key, metric), grp in df.groupby(["_key", "metric"], sort=False):
        eff = grp["effect"].to_numpy(dtype=float)
        e = eff[int(np.nanargmax(np.abs(eff)))] if np.any(np.isfinite(eff)) else NAN
        src = ALL_SOURCES if level == "group" else key
        rows.append({"source": src, "group": grp["group"].iloc[0], "metric": metric, "effect": float(e),
                     "index": NAN, "index_lower": NAN, "index_upper": NAN, "interval": "", "method": "oat"})
    return rows


def ranking_table(oat: pd.DataFrame | None = None, sobol: pd.DataFrame | None = None,
                  given_data: pd.DataFrame | Sequence[pd.DataFrame] | None = None, sources=None,
                  level: str = "source", metric_units: Mapping[str, str] | None = None) -> pd.DataFrame:
    """One tidy ranking table from every method.

    Parameters
    ----------
    oat : pandas.DataFrame, optional
        :func:`one_at_a_time` output; aggregated to ``level``: the row's ``effect`` is the
        signed effect of largest magnitude over the source's components and directions (the
        longest tornado bar), metric unit.
    sobol : pandas.DataFrame, optional
        :func:`sobol_indices` output; rows ``sobol_S1`` and ``sobol_ST``.
    given_data : pandas.DataFrame or sequence of them, optional
        :func:`given_data_indices` outputs; method ``delta`` / ``rbd_fast``.
    sources : sequence of ErrorSource or mappings, optional
        Maps index names (source, column or group, in that priority) to ``source`` and
        ``group``; a group-level row has ``source`` ``"*"``. Without sources: source =
        name, group = the name's text before the first dot.
    level : {"source", "column", "group"}
        Aggregation level of the one-at-a-time rows.
    metric_units : mapping, optional
        Metric -> unit, stored in ``df.attrs["metric_units"]`` (default: the ``unit`` column
        of ``oat``).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`RANKING_COLUMNS`: ``effect`` in the metric's unit (NaN for index
        methods), ``index`` with ``index_lower``/``index_upper`` (dimensionless; NaN for
        ``oat``), ``interval`` as text, ``rank`` within (metric, method):
        1 = most important, by ``|effect|`` for ``oat`` and by ``index``
        otherwise, ties sharing the smaller rank, NaN last. Sorted by metric, method, rank.
        ``df.attrs``: ``metric_units``, ``notes`` (the notes of the index rows).
    """
    rows: list[dict] = []
    notes: list[str] = []
    units = dict(metric_units or {})
    if oat is not None and len(oat):
        rows += _oat_rows(oat, level, sources)
        if "unit" in oat.columns:
            for m, u in oat.groupby("metric")["unit"].first().items():
                units.setdefault(m, u)
    if sobol is not None and len(sobol):
        nm = _name_map(sobol["name"].unique(), sources)
        for r in sobol.itertuples(index=False):
            src, grp = nm[r.name]
            for k in ("S1", "ST"):
                lo, hi = float(getattr(r, f"{k}_lower")), float(getattr(r, f"{k}_upper"))
                rows.append({"source": src, "group": grp, "metric": r.metric, "effect": NAN,
                             "index": float(getattr(r, k)), "index_lower": lo, "index_upper": hi,
                             "interval": _fmt_interval(lo, hi), "method": f"sobol_{k}"})
            if r.note:
                notes.append(f"sobol {r.metric} {r.name}: {r.note}")
    if given_data is not None:
        gds = [given_data] if isinstance(given_data, pd.DataFrame) else list(given_data)
        for gd in gds:
            if not len(gd):
                continue
            nm = _name_map(gd["name"].unique(), sources)
            for r in gd.itertuples(index=False):
                src, grp = nm[r.name]
                lo, hi = float(r.index_lower), float(r.index_upper)
                rows.append({"source": src, "group": grp, "metric": r.metric, "effect": NAN,
                             "index": float(r.index), "index_lower": lo, "index_upper": hi,
                             "interval": _fmt_interval(lo, hi), "method": r.method})
                if r.note:
                    notes.append(f"{r.method} {r.metric} {r.name}: {r.note}")
    df = pd.DataFrame(rows, columns=[c for c in RANKING_COLUMNS if c != "rank"])
    if df.empty:
        df["rank"] = pd.Series(dtype="int64")
    else:
        score = np.where(df["method"] == "oat", df["effect"].abs(), df["index"])
        df["_score"] = score
        df["rank"] = df.groupby(["metric", "method"])["_score"].transform(_rank).astype("int64")
        order = {m: i for i, m in enumerate(METHODS)}
        df["_m"] = df["method"].map(lambda m: order.get(m, len(order)))
        df = df.sort_values(["metric", "_m", "rank", "source"], kind="mergesort").drop(columns=["_score", "_m"])
    df = df[RANKING_COLUMNS].reset_index(drop=True)
    df["group"] = df["group"].astype(str)
    df.attrs["metric_units"] = units
    df.attrs["notes"] = notes
    return df


def write_ranking(df: pd.DataFrame, out_dir: str | os.PathLike, metric_units: Mapping[str, str] | None = None,
                  metadata: Mapping | None = None) -> tuple[Path, Path]:
    """Write ``out_dir/ranking.parquet`` (with units and provenance) and ``out_dir/ranking.csv``.

    Parameters
    ----------
    df : pandas.DataFrame
        :func:`ranking_table` output (exactly :data:`RANKING_COLUMNS`).
    out_dir : path-like
        Output folder (created).
    metric_units : mapping, optional
        Metric -> unit (default ``df.attrs["metric_units"]``); stored in the schema metadata
        ``lunarmc.metric_units``, since ``effect`` takes each row's metric unit.
    metadata : mapping, optional
        Extra provenance for :func:`lunarmc.tables.write_table` (config, base_seed, ...).

    Returns
    -------
    (pathlib.Path, pathlib.Path)
        The Parquet and CSV files.
    """
    if list(df.columns) != RANKING_COLUMNS:
        raise ValueError(f"write_ranking: expected columns {RANKING_COLUMNS}, got {list(df.columns)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mu = dict(metric_units if metric_units is not None else df.attrs.get("metric_units", {}))
    units = {"effect": "unit of the row's metric (lunarmc.metric_units)", "index": "1", "index_lower": "1",
             "index_upper": "1", "rank": "1"}
    desc = {
        "source": "error source (input column at column level, '*' = the whole group)",
        "group": "ranking group of the source",
        "metric": "outcome metric",
        "effect": "oat: signed largest one-at-a-time effect",
        "index": "sensitivity index of the method (dimensionless)",
        "index_lower": "lower end of the bootstrap confidence interval",
        "index_upper": "upper end of the bootstrap confidence interval",
        "interval": "interval as text",
        "rank": "rank within (metric, method), 1 = most important",
        "method": "oat, sobol_S1, sobol_ST, delta or rbd_fast",
    }
    meta = {"metric_units": mu, "ranking_notes": list(df.attrs.get("notes", [])), **dict(metadata or {})}
    pq_path = write_table(df.reset_index(drop=True), out / "ranking.parquet", units=units, metadata=meta,
                          descriptions=desc)
    csv_path = out / "ranking.csv"
    tmp = out / f".ranking.csv.{os.getpid()}.tmp"
    try:
        df.to_csv(tmp, index=False)
        os.replace(tmp, csv_path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return pq_path, csv_path

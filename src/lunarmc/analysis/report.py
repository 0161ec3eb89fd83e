"""The statistical report of a study: a Markdown summary, its figures and its tables.

:func:`build_report` reads what a study wrote under ``results/<study>/`` and writes

* ``report.md``: the scenario and its configuration, the nominal results of both missions,
  the statistics tables per Monte Carlo scenario, the dispersion figures, the error-source
  ranking, the navigation consistency, run counts and failures with their reasons, and the
  provenance (sections :data:`SECTIONS`, in that order);
* figures (matplotlib, Agg) in one sub-folder per kind (:data:`FIGURE_KINDS`) of ``fig_dir``,
  so that a Snakemake rule can mark each folder ``report()`` with its own caption
  (``workflow/report/report_<kind>.rst``);
* the report's own tables as CSV in ``tables/`` next to ``report.md``.

Inputs (every one optional; a missing one is *stated* in the report, never left out
silently; :func:`build_report` lists the statements in its manifest):

``config.yaml``
    the resolved config (the ``cfg`` passed in is the authority; the file is linked).
``verification/propagation_checks.csv``
    checks of the dynamics core.
``descent/nominal/``
    ``summary.json`` (phases, fuel, optimum and gap, touchdown, sites, models),
    ``hazard_2400m.tif`` (bands ``slope_deg, roughness_m, clearance_m, safe`` on the coarse
    DEM's local map: x east, y north of the nominal site, m), optionally ``dem_2400m.tif``
    (heights, m; the hillshade under the landing cloud; without it the slope band is
    shaded instead and the report says so), ``navigation.parquet`` (``t_s``, ``err_*``,
    ``sigma_*``, ``nees``, ``nis_*``), ``trajectory.png``, ``sites.png``.
``rendezvous/plan/plan.json``, ``rendezvous/map/dv_map_summary.json`` and its PNGs.
``mc/<mission>/<scenario>/``
    ``runs.parquet`` (schema metadata ``metrics``, ``inputs``, ``units``, ``config_hash``),
    ``statistics.csv`` (:mod:`lunarmc.analysis.statistics`), ``run_count.csv``.
``mc/series/mission=<m>/scenario=<s>/chunk=<c>/part-0.parquet``
    per-run time series; those with ``nees`` / ``nis_*`` columns feed the navigation
    consistency.
``ranking/ranking.csv`` and ``ranking/figures/*.svg`` (:mod:`lunarmc.analysis.study`).

Navigation consistency (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4): at up to
:data:`NAV_EPOCHS` epochs spread over the time span, each run contributes its sample
nearest the epoch; with ``N`` runs the ensemble mean of NEES (NIS) times ``N`` is
chi-square with ``N * dof`` degrees of freedom for a consistent filter, so the two-sided
band of the mean is ``chi2.ppf([a/2, 1-a/2], N dof) / N`` (``a = 1 - confidence``); every
sample is also tested against the single-sample bounds ``chi2.ppf([a/2, 1-a/2], dof)``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import re
import shutil
from dataclasses import dataclass, field
from importlib import metadata as _md
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence
from urllib.parse import quote, unquote

import numpy as np
import pandas as pd

from lunarmc.io import write_csv, write_text

__all__ = ["SECTIONS", "FIGURE_KINDS", "build_report", "run_report", "check_report", "nees_consistency",
           "failure_counts", "reason_category"]

#: Top-level sections of ``report.md``, in order (each heading is ``## <n>. <title>``).
SECTIONS = ("Scenario and configuration", "Nominal results", "Monte Carlo statistics", "Dispersions",
            "Error-source ranking", "Navigation consistency", "Run counts and failures", "Provenance")
#: Figure kinds; each has its own sub-folder of ``fig_dir`` and caption ``report_<kind>.rst``.
FIGURE_KINDS = ("landing", "aim", "histograms", "ranking", "navigation")
#: Preferred ranking methods for the one-line "top of the ranking" per mission and metric.
TOP_METHODS = ("sobol_ST", "sobol_S1", "delta", "rbd_fast", "oat")
#: Samplers whose runs are a random sample of the dispersions (dispersion figures drawn).
SAMPLE_SAMPLERS = ("random", "lhs", "sobol")
#: Maximum number of epochs of the ensemble NEES/NIS test.
NAV_EPOCHS = 50
#: Largest raster side drawn under the landing cloud, pixels (the DEM is decimated to it).
MAX_RASTER_PX = 700
#: Key metrics of the dispersion histograms per mission (others: every numeric metric, at most 6).
HISTOGRAM_METRICS = {
    "descent": ("fuel_kg", "touchdown_vertical_speed_mps", "touchdown_horizontal_speed_mps", "landing_error_m"),
    "rendezvous": ("total_dv_mps", "aim_miss_m", "aim_along_m", "aim_time_s"),
}
#: Plain-language names of known metrics (axis labels; the unit comes from the runs table).
METRIC_LABELS = {
    "fuel_kg": "fuel used", "fuel_margin_kg": "fuel margin", "duration_s": "descent duration",
    "touchdown_vertical_speed_mps": "touchdown vertical speed",
    "touchdown_horizontal_speed_mps": "touchdown horizontal speed",
    "landing_east_m": "landing point east", "landing_north_m": "landing point north",
    "landing_error_m": "landing error from the chosen site", "touchdown_slope_deg": "touchdown slope",
    "touchdown_roughness_m": "touchdown roughness", "nav_pos_err_m_touchdown": "navigation position error at touchdown",
    "nav_3sigma_m": "navigation 3-sigma position", "total_dv_mps": "total delta-v", "aim_miss_m": "aim-point miss",
    "aim_along_m": "aim miss along-track", "aim_radial_m": "aim miss radial", "aim_cross_m": "aim miss cross-track",
    "aim_time_s": "aim time error", "dv1_mps": "delta-v 1", "dv2_mps": "delta-v 2", "dv3_mps": "delta-v 3",
    "dv4_mps": "delta-v 4",
}
#: Default degrees of freedom of NIS columns ``nis_<name>`` (a ``nis_<name>_dof`` column overrides):
#: slant-range altimeter 1, Doppler velocimeter velocity 3 (*assumption*, stated in the report).
NIS_DOF = {"alt": 1, "vel": 3}
#: Degrees of freedom of NEES metrics of a runs table per mission (rendezvous OD: position+velocity).
NEES_METRIC_DOF = {"rendezvous": 6}
#: Packages whose versions the provenance lists.
VERSION_PACKAGES = ("numpy", "scipy", "numba", "pandas", "pyarrow", "matplotlib", "SALib", "filterpy", "rasterio",
                    "pyproj", "jplephem", "snakemake", "duckdb", "rerun-sdk", "PyYAML", "jsonschema")

_LINK_RE = re.compile(r"!?\[[^\]]*\]\(\s*(<[^>]+>|[^)\s]+)(?:\s+\"[^\"]*\")?\s*\)")
NAN = float("nan")


# ============================================================================ formatting
def _isnum(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _fmt(x, digits: int = 4) -> str:
    """A cell: ``n/a`` for None/NaN, ``yes``/``no`` for bools, ``digits`` significant digits."""
    if x is None:
        return "n/a"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if _isnum(x):
        v = float(x)
        if not math.isfinite(v):
            return "n/a" if math.isnan(v) else ("inf" if v > 0 else "-inf")
        if v != 0.0 and (abs(v) >= 10 ** (digits + 2) or abs(v) < 1e-3):
            return f"{v:.{max(digits - 1, 1)}e}"
        s = f"{v:.{digits}g}"
        if "e" in s:  # %g switched to exponent for a large value: print it plainly
            s = f"{v:.0f}"
        return s
    return str(x)


def _ci(value, lower, upper, digits: int = 4) -> str:
    v = _fmt(value, digits)
    lo, hi = _fmt(lower, digits), _fmt(upper, digits)
    if lo == "n/a" and hi == "n/a":
        return v
    return f"{v} [{lo}, {hi}]"


def _cell(x) -> str:
    s = _fmt(x) if not isinstance(x, str) else x
    return s.replace("|", "\\|").replace("\n", " ")


def _code(name) -> str:
    return f"`{name}`"


def _get(d, *keys, default=None):
    for k in keys:
        if not isinstance(d, Mapping) or k not in d:
            return default
        d = d[k]
    return d


def _diff(a, b) -> float:
    return float(a) - float(b) if _isnum(a) and _isnum(b) else NAN


def _value_rows(rows) -> list:
    """``(quantity, value, unit)`` rows with numbers at 6 significant digits."""
    return [[a, b if isinstance(b, str) else _fmt(b, 6), c] for a, b, c in rows]


def _pct(x) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{100.0 * float(x):.1f} %"


# ============================================================================ document
@dataclass
class _Doc:
    """Markdown lines being written and the manifest of what they name."""

    out_md: Path
    fig_dir: Path
    table_dir: Path
    lines: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    linked_figures: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    missing: list = field(default_factory=list)
    sections: dict = field(default_factory=dict)
    _section: str = ""

    def rel(self, path: Path) -> str:
        rel = os.path.relpath(os.path.abspath(path), os.path.abspath(self.out_md.parent)).replace(os.sep, "/")
        return quote(rel, safe="/._-=+~")

    def section(self, n: int, title: str):
        self._section = title
        self.sections[title] = {"missing": []}
        self.lines += ["", f"## {n}. {title}", ""]

    def sub(self, title: str, level: int = 3):
        self.lines += ["", f"{'#' * level} {title}", ""]

    def p(self, text: str):
        self.lines += [text, ""]

    def bullets(self, items: Iterable[str]):
        self.lines += [f"- {i}" for i in items] + [""]

    def table(self, header: Sequence[str], rows: Sequence[Sequence], csv_name: str | None = None,
              caption: str = "") -> Path | None:
        """An inline Markdown table; with ``csv_name`` also written to ``tables/`` and linked."""
        self.lines.append("| " + " | ".join(_cell(h) for h in header) + " |")
        self.lines.append("|" + "|".join("---" for _ in header) + "|")
        for r in rows:
            self.lines.append("| " + " | ".join(_cell(c) for c in r) + " |")
        self.lines.append("")
        if csv_name is None:
            return None
        path = self.table_dir / csv_name
        write_csv(pd.DataFrame([[c.replace("`", "") if isinstance(c, str) else c for c in r] for r in rows],
                               columns=[h.replace("`", "") for h in header]), path)
        self.link_table(path, caption or csv_name, note="as CSV")
        return path

    def link_table(self, path: Path, caption: str, note: str = ""):
        self.tables.append({"path": str(path), "caption": caption, "section": self._section})
        self.lines += [f"Table: [{caption}]({self.rel(path)}){(' (' + note + ')') if note else ''}", ""]

    def figure(self, path: Path, caption: str, kind: str | None):
        """Embed a figure; ``kind`` None = a figure produced upstream (linked, not owned)."""
        entry = {"path": str(path), "caption": caption, "section": self._section}
        if kind is None:
            self.linked_figures.append(entry)
        else:
            entry["kind"] = kind
            self.figures.append(entry)
        self.lines += [f"![{caption}]({self.rel(path)})", "", f"*{caption}*", ""]

    def state_missing(self, text: str):
        """A part of the report that cannot be filled: said in the text and in the manifest."""
        self.missing.append({"section": self._section, "text": text})
        if self._section in self.sections:
            self.sections[self._section]["missing"].append(text)
        self.lines += [f"> **Not available:** {text}", ""]


# ============================================================================ inputs
def _read_json(path: Path):
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read JSON ({exc})") from exc


def _scenarios(cfg: Mapping) -> list:
    from lunarmc.mc.runner import scenarios

    return scenarios(cfg) if isinstance(cfg.get("montecarlo"), Mapping) else []


def _planned_runs(cfg, sc) -> int | None:
    if sc.sampler in SAMPLE_SAMPLERS:
        return int(sc.runs)
    try:  # design samplers fix their own count from the mission's sources
        from lunarmc.mc.runner import total_runs

        return int(total_runs(cfg, sc))
    except Exception:  # the adapter is not importable: the count is unknown
        return None


@dataclass
class _ScenarioData:
    sc: Any
    folder: Path
    runs: pd.DataFrame | None = None
    meta: dict = field(default_factory=dict)
    stats: pd.DataFrame | None = None
    run_count: pd.DataFrame | None = None
    planned: int | None = None

    @property
    def units(self) -> dict:
        return dict(self.meta.get("units") or {})

    def metrics(self) -> list[str]:
        from lunarmc.mc.runner import STATUS_COLUMNS

        if self.runs is None:
            return []
        m = self.meta.get("metrics")
        if m:
            return [c for c in m if c in self.runs.columns]
        inputs = set(self.meta.get("inputs") or ())
        return [c for c in self.runs.columns if c not in STATUS_COLUMNS and c not in inputs and c != "case"]

    def numeric_metrics(self) -> list[str]:
        out = []
        for c in self.metrics():
            s = self.runs[c]
            if pd.api.types.is_bool_dtype(s) or not pd.api.types.is_numeric_dtype(s):
                continue
            out.append(c)
        return out


def _load_scenario(cfg, results_dir: Path, sc) -> _ScenarioData:
    from lunarmc import tables

    d = _ScenarioData(sc=sc, folder=results_dir / "mc" / sc.mission / sc.name, planned=_planned_runs(cfg, sc))
    p = d.folder / "runs.parquet"
    if p.is_file():
        d.runs, d.meta = tables.read_table(p)
    if (d.folder / "statistics.csv").is_file():
        d.stats = pd.read_csv(d.folder / "statistics.csv")
    if (d.folder / "run_count.csv").is_file():
        d.run_count = pd.read_csv(d.folder / "run_count.csv")
    return d


def reason_category(reason) -> str:
    """The failure category of a ``reason`` string: the text before the first ``':'``
    (``'fuel_exhausted: propellant ran out'`` -> ``'fuel_exhausted'``); ``'(none given)'`` if empty."""
    s = "" if reason is None or (isinstance(reason, float) and math.isnan(reason)) else str(reason).strip()
    if not s:
        return "(none given)"
    return s.split(":", 1)[0].strip() or "(none given)"


def failure_counts(runs: pd.DataFrame) -> pd.DataFrame:
    """Failed runs of a runs table counted by :func:`reason_category`.

    Returns
    -------
    pandas.DataFrame
        Columns ``reason, count, share, example`` (``share`` of all runs; ``example``: the
        first full reason of that category), sorted by decreasing count then reason.
    """
    if "status" not in runs.columns:
        raise ValueError("failure_counts: the runs table has no 'status' column")
    failed = runs[runs["status"].astype(str) != "ok"]
    cols = ["reason", "count", "share", "example"]
    if failed.empty:
        return pd.DataFrame(columns=cols)
    reasons = failed["reason"] if "reason" in failed.columns else pd.Series([""] * len(failed), index=failed.index)
    cat = reasons.map(reason_category)
    rows = []
    for c, g in reasons.groupby(cat, sort=True):
        rows.append({"reason": c, "count": int(len(g)), "share": len(g) / len(runs),
                     "example": str(g.iloc[0])[:160]})
    return pd.DataFrame(rows, columns=cols).sort_values(["count", "reason"], ascending=[False, True],
                                                        kind="stable").reset_index(drop=True)


# ============================================================================ navigation
def nees_consistency(samples: pd.DataFrame, dof: float, confidence: float = 0.95,
                     n_epochs: int = NAV_EPOCHS) -> dict:
    """Chi-square consistency test of NEES or NIS samples over an ensemble of runs.

    Parameters
    ----------
    samples : pandas.DataFrame
        Columns ``run_id``, ``t_s`` (s since the run's start) and ``value`` (NEES or NIS,
        dimensionless); non-finite values are dropped.
    dof : float
        Degrees of freedom (state dimension for NEES, measurement dimension for NIS).
    confidence : float
        Two-sided level of the bands.
    n_epochs : int
        Maximum number of test epochs (evenly spread over the time span).

    Returns
    -------
    dict
        ``runs``, ``samples``, ``dof``, ``mean`` (over all samples), ``sample_bounds``
        (single-sample two-sided chi-square bounds), ``fraction_in_bounds`` (of the samples;
        ``confidence`` for a consistent filter), ``epochs`` (DataFrame ``t_s, n_runs, mean,
        lower, upper, inside``: ensemble mean of the runs' samples nearest each epoch and its
        band ``chi2.ppf([a/2, 1-a/2], n dof) / n``), ``fraction_epochs_in_band``, and
        ``verdict``: ``consistent`` (not significantly fewer epochs inside the band than
        ``confidence`` of them: count >= ``binom.ppf(0.01, epochs, confidence)``, e.g. 44 of 50),
        ``optimistic`` (the median ensemble mean above the band: covariance too small),
        ``pessimistic`` (below: covariance too large), ``inconclusive`` otherwise or
        ``no data``.
    """
    from scipy import stats

    if not (0.0 < confidence < 1.0):
        raise ValueError(f"nees_consistency: confidence must be in (0, 1), got {confidence!r}")
    if not (dof > 0):
        raise ValueError(f"nees_consistency: dof must be > 0, got {dof!r}")
    missing = {"run_id", "t_s", "value"} - set(samples.columns)
    if missing:
        raise ValueError(f"nees_consistency: samples lack columns {sorted(missing)}")
    s = samples[["run_id", "t_s", "value"]].copy()
    s = s[np.isfinite(s["value"].to_numpy(float)) & np.isfinite(s["t_s"].to_numpy(float))]
    a = 1.0 - confidence
    lo1, hi1 = float(stats.chi2.ppf(a / 2, dof)), float(stats.chi2.ppf(1 - a / 2, dof))
    out = {"runs": int(s["run_id"].nunique()), "samples": int(len(s)), "dof": float(dof), "confidence": confidence,
           "sample_bounds": (lo1, hi1), "mean": NAN, "fraction_in_bounds": NAN, "fraction_epochs_in_band": NAN,
           "epochs": pd.DataFrame(columns=["t_s", "n_runs", "mean", "lower", "upper", "inside"]),
           "verdict": "no data"}
    if s.empty:
        return out
    v = s["value"].to_numpy(float)
    out["mean"] = float(v.mean())
    out["fraction_in_bounds"] = float(np.mean((v >= lo1) & (v <= hi1)))
    t_lo, t_hi = float(s["t_s"].min()), float(s["t_s"].max())
    uniq = np.unique(s["t_s"].to_numpy(float))
    if uniq.size <= n_epochs:
        epochs, half = uniq, np.inf
        if uniq.size > 1:
            half = 0.5 * float(np.min(np.diff(uniq)))
    else:
        epochs = np.linspace(t_lo, t_hi, int(n_epochs))
        half = 0.5 * (t_hi - t_lo) / (int(n_epochs) - 1)
    rows = []
    for rid, g in s.groupby("run_id", sort=False):
        g = g.sort_values("t_s")
        tt, vv = g["t_s"].to_numpy(float), g["value"].to_numpy(float)
        j = np.clip(np.searchsorted(tt, epochs), 0, tt.size - 1)
        jm = np.clip(j - 1, 0, tt.size - 1)
        pick = np.where(np.abs(tt[jm] - epochs) <= np.abs(tt[j] - epochs), jm, j)
        near = np.abs(tt[pick] - epochs) <= half + 1e-9
        for k in np.nonzero(near)[0]:
            rows.append((k, vv[pick[k]]))
    if not rows:
        return out
    ep = pd.DataFrame(rows, columns=["k", "value"]).groupby("k")["value"].agg(["count", "mean"])
    n = ep["count"].to_numpy(float)
    lower = stats.chi2.ppf(a / 2, n * dof) / n
    upper = stats.chi2.ppf(1 - a / 2, n * dof) / n
    m = ep["mean"].to_numpy(float)
    inside = (m >= lower) & (m <= upper)
    out["epochs"] = pd.DataFrame({"t_s": epochs[ep.index.to_numpy()], "n_runs": n.astype(int), "mean": m,
                                  "lower": lower, "upper": upper, "inside": inside})
    frac = float(inside.mean())
    out["fraction_epochs_in_band"] = frac
    med_ratio = float(np.median((m - lower) / (upper - lower)))
    # consistent unless significantly fewer epochs than `confidence` are inside (one-sided binomial, 1 %)
    k_min = int(stats.binom.ppf(0.01, inside.size, confidence))
    out["epochs_inside_required"] = k_min
    if int(inside.sum()) >= k_min:
        out["verdict"] = "consistent"
    elif med_ratio > 1.0:
        out["verdict"] = "optimistic (covariance too small)"
    elif med_ratio < 0.0:
        out["verdict"] = "pessimistic (covariance too large)"
    else:
        out["verdict"] = "inconclusive"
    return out


def _nav_sources(results_dir: Path, cfg) -> list[dict]:
    """Navigation samples: the nominal descent's navigation.parquet and the series datasets."""
    import pyarrow.parquet as pq

    out = []
    p = results_dir / "descent" / "nominal" / "navigation.parquet"
    if p.is_file():
        df = pq.read_table(p).to_pandas()
        if "run_id" not in df.columns:
            df.insert(0, "run_id", 0)
        out.append({"name": "descent nominal", "path": p, "df": df, "runs": 1})
    root = results_dir / "mc" / "series"
    for sc in _scenarios(cfg):
        folder = root / f"mission={sc.mission}" / f"scenario={sc.name}"
        parts = []
        for f in sorted(folder.glob("chunk=*/*.parquet")):
            if f.name.startswith("."):
                continue
            names = pq.read_schema(f).names
            want = [c for c in names
                    if c in ("run_id", "t_s", "nees", "nees_dof") or c.startswith(("nis", "err_", "sigma_"))]
            pairs = any(c.startswith("err_") and "sigma_" + c[4:] in names for c in names)
            if "nees" in names or any(c.startswith("nis") for c in names) or pairs:
                parts.append(pq.read_table(f, columns=want).to_pandas())
        if parts:
            df = pd.concat(parts, ignore_index=True)
            nav_cols = [c for c in df.columns if c == "nees" or c.startswith(("nis", "err_"))]
            df = df[df[nav_cols].notna().any(axis=1)] if nav_cols else df
            if len(df):
                out.append({"name": f"scenario {sc.name} ({sc.mission})", "path": folder, "df": df,
                            "runs": int(df["run_id"].nunique()) if "run_id" in df else 1})
    return out


def _err_sigma_pairs(df: pd.DataFrame) -> list[tuple[str, str, str]]:
    pairs = []
    for c in df.columns:
        if c.startswith("err_") and ("sigma_" + c[4:]) in df.columns:
            unit = next((u for suf, u in (("_mps2", "m/s^2"), ("_mps", "m/s"), ("_m", "m"), ("_rad", "rad"))
                         if c.endswith(suf)), "1")
            pairs.append((c, "sigma_" + c[4:], unit))
    return pairs


def _nav_quantities(df: pd.DataFrame) -> list[tuple[str, float, str]]:
    """(column, dof, how the dof was found) of the NEES/NIS columns of a navigation table."""
    out = []
    if "nees" in df.columns:
        if "nees_dof" in df.columns and df["nees_dof"].notna().any():
            out.append(("nees", float(df["nees_dof"].dropna().iloc[0]), "column nees_dof"))
        else:
            n = len(_err_sigma_pairs(df))
            out.append(("nees", float(n) if n else NAN, f"number of err_*/sigma_* columns ({n})"))
    for c in df.columns:
        if c.startswith("nis") and not c.endswith("_dof"):
            key = c[4:] if c.startswith("nis_") else ""
            if f"{c}_dof" in df.columns and df[f"{c}_dof"].notna().any():
                out.append((c, float(df[f"{c}_dof"].dropna().iloc[0]), f"column {c}_dof"))
            elif key in NIS_DOF:
                out.append((c, float(NIS_DOF[key]), f"assumed {NIS_DOF[key]} ({key} measurement dimension)"))
            else:
                out.append((c, 1.0, "assumed 1 (scalar measurement)"))
    return out


# ============================================================================ figures
def _fig(figsize):
    from lunarmc.analysis.figures import _figure

    return _figure(figsize)


def _save(fig, path: Path) -> Path:
    from lunarmc.analysis.figures import _save as save

    return save(fig, Path(path))


def _nav_figure(src: dict, results: list, path: Path, confidence: float) -> Path:
    fig = _fig((8.5, 2.9 * len(results) + 0.6))
    axes = np.atleast_1d(fig.subplots(len(results), 1, squeeze=False)[:, 0])
    df = src["df"]
    for ax, (col, res) in zip(axes, results):
        v = df[col].to_numpy(float)
        t = df["t_s"].to_numpy(float) if "t_s" in df.columns else np.arange(v.size, dtype=float)
        ok = np.isfinite(v) & np.isfinite(t)
        idx = np.nonzero(ok)[0]
        if idx.size > 20000:
            idx = idx[:: int(math.ceil(idx.size / 20000))]
        floor = 1e-4
        ax.scatter(t[idx], np.maximum(v[idx], floor), s=3, color="tab:gray", alpha=0.3, edgecolors="none",
                   label=f"samples ({res['samples']}, {res['runs']} runs)")
        ep = res["epochs"]
        if len(ep):
            ax.fill_between(ep["t_s"], ep["lower"], ep["upper"], color="tab:green", alpha=0.25,
                            label=f"{100 * confidence:g} % band of the ensemble mean")
            ax.plot(ep["t_s"], np.maximum(ep["mean"], floor), "o-", ms=3, color="tab:blue", label="ensemble mean")
        lo1, hi1 = res["sample_bounds"]
        ax.axhline(res["dof"], color="k", lw=0.8, ls="--", label=f"expected value (dof {res['dof']:g})")
        ax.axhline(max(lo1, floor), color="tab:red", lw=0.7, ls=":",
                   label=f"single-sample {100 * confidence:g} % bounds")
        ax.axhline(hi1, color="tab:red", lw=0.7, ls=":")
        ax.set_yscale("log")
        ax.set_xlabel("time since the start of the run [s]")
        ax.set_ylabel(f"{col} [1]")
        ax.set_title(f"{col}: {res['verdict']}, {_pct(res['fraction_in_bounds'])} of samples inside the bounds",
                     fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"navigation consistency: {src['name']}")
    return _save(fig, path)


def _envelope_figure(src: dict, pairs, path: Path) -> tuple[Path, list]:
    df = src["df"]
    n = len(pairs)
    ncol = 3 if n > 3 else n
    nrow = int(math.ceil(n / ncol))
    fig = _fig((4.0 * ncol, 3.0 * nrow + 0.6))
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    rows = []
    t_all = df["t_s"].to_numpy(float)
    for ax, (ec, sc, unit) in zip(axes, pairs):
        e, s = df[ec].to_numpy(float), df[sc].to_numpy(float)
        ok = np.isfinite(e) & np.isfinite(s) & np.isfinite(t_all)
        t, e, s = t_all[ok], e[ok], s[ok]
        rows.append([ec, unit, int(ok.sum()), float(np.mean(np.abs(e) <= 3.0 * s)) if ok.any() else NAN])
        if not ok.any():
            continue
        idx = np.arange(t.size)
        if idx.size > 20000:
            idx = idx[:: int(math.ceil(idx.size / 20000))]
        ax.scatter(t[idx], e[idx], s=3, color="tab:gray", alpha=0.3, edgecolors="none",
                   label="error (estimate - truth)")
        edges = np.linspace(t.min(), t.max(), 41) if t.max() > t.min() else np.array([t.min() - 0.5, t.max() + 0.5])
        k = np.clip(np.digitize(t, edges) - 1, 0, edges.size - 2)
        centres, sig3, emp3 = [], [], []
        for b in range(edges.size - 1):
            sel = k == b
            if sel.sum() >= 1:
                centres.append(0.5 * (edges[b] + edges[b + 1]))
                sig3.append(3.0 * float(np.median(s[sel])))
                emp3.append(3.0 * float(np.std(e[sel], ddof=1)) if sel.sum() >= 3 else NAN)
        centres, sig3, emp3 = map(np.asarray, (centres, sig3, emp3))
        ax.plot(centres, sig3, color="tab:red", lw=1.2, label="filter +/- 3 sigma (median)")
        ax.plot(centres, -sig3, color="tab:red", lw=1.2)
        ax.plot(centres, emp3, color="tab:blue", lw=1.0, ls="--", label="+/- 3 x actual error std")
        ax.plot(centres, -emp3, color="tab:blue", lw=1.0, ls="--")
        ax.set_xlabel("time since the start of the run [s]")
        ax.set_ylabel(f"{ec} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="upper right")
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(f"navigation error against the filter's 3-sigma envelope: {src['name']}")
    return _save(fig, path), rows


def _slope_scale() -> tuple[float, str]:
    """Slope shown black in the slope shading (twice the default limit, deg) and its legend text."""
    from lunarmc.terrain.hazard import MAX_SLOPE_DEG

    top = 2.0 * MAX_SLOPE_DEG
    return top, f"white 0 deg, black >= {top:g} deg"


def _terrain(results_dir: Path) -> tuple[dict | None, str]:
    """The coarse terrain under the landing cloud: shading, hazard mask, extent; or (None, reason)."""
    import rasterio

    folder = results_dir / "descent" / "nominal"
    hz_path = folder / "hazard_2400m.tif"
    if not hz_path.is_file():
        return None, f"no hazard map ({hz_path} not found)"
    with rasterio.open(hz_path) as src:
        desc = list(src.descriptions)
        b = src.bounds
        pixel = abs(float(src.transform.a))

        def band(name, default_index):
            i = desc.index(name) + 1 if name in desc else default_index
            a = src.read(i, masked=True).astype(np.float64)
            return a.filled(np.nan)

        slope = band("slope_deg", 1)
        safe = band("safe", 4)
        shape = slope.shape
    terrain = {"extent": (float(b.left), float(b.right), float(b.bottom), float(b.top)), "pixel_m": pixel,
               "hazard": ~(safe == 1.0), "slope": slope, "heights": None, "hazard_path": hz_path, "dem_path": None}
    dem_path = folder / "dem_2400m.tif"
    note = ""
    if dem_path.is_file():
        with rasterio.open(dem_path) as src:
            h = src.read(1, masked=True).astype(np.float64).filled(np.nan)
        if h.shape == shape:
            terrain["heights"], terrain["dem_path"] = h, dem_path
        else:
            note = f"{dem_path.name} has shape {h.shape}, the hazard map {shape}: slope shading used instead"
    else:
        note = (f"no DEM heights file ({dem_path} not found): the background is the footprint slope "
                f"({_slope_scale()[1]}) instead of a hillshade")
    return terrain, note


def _background(terrain: dict, bbox=None, max_px: int = MAX_RASTER_PX):
    """(shade, hazard, extent) of the terrain inside ``bbox`` (west, east, south, north), decimated."""
    from lunarmc.analysis.figures import hillshade

    west, east, south, north = terrain["extent"]
    px = terrain["pixel_m"]
    rows, cols = terrain["hazard"].shape
    if bbox is None:
        c0, c1, r0, r1 = 0, cols, 0, rows
    else:
        x0, x1, y0, y1 = max(bbox[0], west), min(bbox[1], east), max(bbox[2], south), min(bbox[3], north)
        if x1 - x0 < 2 * px or y1 - y0 < 2 * px:
            return None
        c0, c1 = int(math.floor((x0 - west) / px)), int(math.ceil((x1 - west) / px))
        r0, r1 = int(math.floor((north - y1) / px)), int(math.ceil((north - y0) / px))
        c0, r0 = max(c0, 0), max(r0, 0)
        c1, r1 = min(c1, cols), min(r1, rows)
    stride = max(1, int(math.ceil(max(r1 - r0, c1 - c0) / max_px)))
    if terrain["heights"] is not None:
        shade = hillshade(terrain["heights"][r0:r1, c0:c1], px)[::stride, ::stride]
    else:
        # fixed scale (same grey in every view): black at twice the default slope limit
        sl = terrain["slope"][r0:r1, c0:c1]
        shade = (1.0 - 0.85 * np.clip(sl / _slope_scale()[0], 0.0, 1.0))[::stride, ::stride]
    hz = terrain["hazard"][r0:r1, c0:c1][::stride, ::stride]
    ext = (west + c0 * px, west + c1 * px, north - r1 * px, north - r0 * px)
    return shade, hz, ext


# ============================================================================ sections
def _model_row(role: str, d: Mapping) -> list:
    if not isinstance(d, Mapping):
        return [role, str(d), "", "", "", "", "", ""]
    g = d.get("gravity") or {}
    grav = (f"{g.get('field', '?')} degree {g.get('degree', '?')}x{g.get('order', '?')}" if g else "n/a")
    srp = d.get("srp")
    tide = d.get("tide")
    drag = d.get("drag")
    return [role, grav, _fmt(d.get("mascons", 0)), ", ".join(d.get("third_bodies") or []) or "none",
            "on" if srp else "off", "on" if d.get("relativity") else "off",
            f"k2 = {tide.get('k2')}" if isinstance(tide, Mapping) else "off",
            "on" if drag else "off", str(d.get("rotation", "n/a"))]


def _section_config(doc: _Doc, cfg: Mapping, results_dir: Path, summary, plan, cfg_hash: str):
    doc.section(1, SECTIONS[0])
    study = cfg.get("study") or {}
    mc = cfg.get("montecarlo") or {}
    doc.table(["item", "value"], [
        ["study", study.get("name", "n/a")], ["base seed", study.get("seed", "n/a")],
        ["config hash (SHA-256 of the canonical JSON)", cfg_hash],
        ["confidence of all intervals", mc.get("confidence", "n/a")],
        ["success probability to demonstrate", mc.get("success_probability", "n/a")],
        ["results folder", str(results_dir)],
    ])
    cfg_file = results_dir / "config.yaml"
    if cfg_file.is_file():
        doc.link_table(cfg_file, "resolved configuration (config.yaml)")
    else:
        doc.state_missing(f"the resolved configuration file {cfg_file} was not found (the configuration below is "
                          "the one passed to the report)")
    doc.sub("Monte Carlo scenarios")
    scs = _scenarios(cfg)
    if scs:
        doc.table(["scenario", "mission", "sampler", "runs planned", "navigation", "chunks", "overrides"],
                  [[_code(s.name), s.mission, s.sampler, _fmt(_planned_runs(cfg, s)), s.navigation, s.chunks,
                    "; ".join(s.overrides) or "none"] for s in scs], csv_name="scenarios.csv",
                  caption="Monte Carlo scenarios")
    else:
        doc.state_missing("the configuration has no Monte Carlo scenario (montecarlo.scenarios is empty)")
    missions = {s.mission for s in scs}
    for m, label in (("descent", "Mission A (descent)"), ("rendezvous", "Mission B (rendezvous)")):
        if m not in missions:
            doc.state_missing(f"{label} is not part of this study's Monte Carlo (no scenario of mission '{m}')")
    doc.sub("Models used")
    rows = []
    if isinstance(summary, Mapping) and isinstance(summary.get("models"), Mapping):
        md = summary["models"]
        for role in ("truth", "onboard"):
            if role in md:
                rows.append(_model_row(f"descent {role}", md[role]))
    if isinstance(plan, Mapping) and isinstance(_get(plan, "models", "planning"), Mapping):
        rows.append(_model_row("rendezvous planning", plan["models"]["planning"]))
    if rows:
        doc.table(["model", "gravity field", "mascons", "third bodies", "SRP", "relativity", "solid tide", "drag",
                   "Moon rotation"], rows, csv_name="models.csv", caption="force models")
        extra = []
        md = summary.get("models") if isinstance(summary, Mapping) else None
        if isinstance(md, Mapping):
            if md.get("onboard_guidance_model"):
                extra.append(f"descent guidance model: {md['onboard_guidance_model']}")
            terr = md.get("terrain")
            if isinstance(terr, Mapping):
                extra.append(f"terrain: coarse {terr.get('coarse', 'n/a')}; fine {terr.get('fine', 'n/a')}"
                             + (f" (seed {terr['seed']})" if "seed" in terr else ""))
            eph = _get(md, "truth", "ephemeris")
            if eph:
                extra.append(f"ephemeris: {str(eph).split(';')[0]}")
        if isinstance(plan, Mapping) and _get(plan, "models", "jacobian"):
            extra.append(f"rendezvous Jacobian: {plan['models']['jacobian']}")
        if extra:
            doc.bullets(extra)
    if not isinstance(summary, Mapping):
        doc.state_missing("the descent models: descent/nominal/summary.json was not found")
    if not isinstance(plan, Mapping):
        doc.state_missing("the rendezvous models: rendezvous/plan/plan.json was not found")
    _gravity_anomaly_paragraph(doc, cfg, {s.mission for s in scs})
    try:
        import yaml

        text = yaml.safe_dump(json.loads(json.dumps(cfg, default=str)), sort_keys=False, width=110)
        doc.lines += ["<details><summary>Full resolved configuration</summary>", "", "```yaml",
                      *text.rstrip().splitlines(), "```", "", "</details>", ""]
    except Exception:  # pragma: no cover - yaml always installed
        pass


def _gravity_anomaly_paragraph(doc: _Doc, cfg: Mapping, missions):
    """The Monte Carlo truth's per-run gravity anomaly (lunarmc.gravity.anomaly): the fitted basin
    mascons (from the study's content-keyed fit cache) and the coefficient model."""
    t = (cfg.get("forces") or {}).get("truth") or {}
    doc.sub("Monte Carlo truth gravity anomaly")
    if not (t.get("mascons") or t.get("gravity_uncertainty")):
        doc.p("Off (`forces.truth.mascons` and `forces.truth.gravity_uncertainty` are false): every run's truth "
                 "gravity is the nominal field.")
        return
    mission = next((m for m in ("descent", "rendezvous") if m in missions), None)
    if mission is None:
        doc.p("No descent or rendezvous scenario: no run carries the anomaly.")
        return
    try:
        import warnings

        from lunarmc.gravity.anomaly import truth_anomaly
        from lunarmc.mc.dispersions import mission_error_sources

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            an = truth_anomaly(cfg, mission_error_sources(cfg, mission), mission)
    except Exception as exc:  # noqa: BLE001 - the report states what it cannot show
        doc.state_missing(f"the gravity anomaly model ({type(exc).__name__}: {exc})")
        return
    doc.p("Each dispersed run adds a zero-mean anomaly to the nominal truth field, as a separate term of its force "
             "model (the nominal truth and the onboard models are unchanged): the dispersion of basin point mascons "
             "fitted to the truth field's basin signal above degree L (mass x (1 + `mascon_mass_scale`), position + "
             "`mascon_position`, dispersed minus nominal, minus its degree <= L part so that the Moon's GM, centre of "
             "mass and long wavelengths stay), and a draw of `gravity_coefficients` (the field's coefficient "
             "uncertainty).")
    md = an.description.get("mascons") or {}
    if an.mascons is not None:
        fit = an.mascons.fit
        s = fit.summary
        doc.table(["basin", "centre lat, lon [deg]", "fitted lat, lon [deg]", "depth [km]", "GM [m^3/s^2]",
                   "basin signal RMS before -> after [mGal]", "held-out grid [mGal]"],
                  [[b["name"], f"{b['centre_lat_deg']:.1f}, {b['centre_lon_deg']:.1f}",
                    f"{b['lat_deg']:.2f}, {b['lon_deg']:.2f}", f"{b['depth_m'] / 1e3:.0f}", f"{b['gm_m3ps2']:.3g}",
                    f"{b['rms_signal_mps2'] * 1e5:.0f} -> {b['rms_residual_mps2'] * 1e5:.0f}",
                    f"{b['rms_check_signal_mps2'] * 1e5:.0f} -> {b['rms_check_residual_mps2'] * 1e5:.0f}"]
                   for b in fit.basins], csv_name="gravity_anomaly_mascons.csv",
                  caption=fit.mascons.source)
        doc.p(f"Basin signal RMS {s['rms_signal_mps2'] * 1e5:.0f} -> {s['rms_residual_mps2'] * 1e5:.0f} mGal on "
                 f"the fit grid ({s['reduction'] * 100:.0f} % explained), {s['rms_check_signal_mps2'] * 1e5:.0f} -> "
                 f"{s['rms_check_residual_mps2'] * 1e5:.0f} mGal on the held-out grid at "
                 f"{s['check_altitude_m'] / 1e3:g} km ({s['check_reduction'] * 100:.0f} %).")
    elif md:
        doc.p(f"Mascon dispersion: {md.get('note', 'off')}.")
    cd = an.description.get("coefficients") or {}
    if cd:
        rms = cd.get("accel_rms_mps2") or {}
        p = cd.get("params") or {}
        model = (f"file sigmas x {p.get('sigma_scale')}" if cd.get("model") == "sigmas" else
                 f"{p.get('kaula_scale')} x {p.get('kaula_k')} / n^2 x min(1, (n / {p.get('taper_degree')})^"
                 f"{p.get('taper_power')})")
        text = (f"Coefficient uncertainty: {model}, degrees {cd.get('degree_min')}-{cd.get('degree_max')}"
                + (f"; expected RMS acceleration {', '.join(f'{v * 1e5:.1f} mGal at {k[:-2]} km' for k, v in rms.items())}"
                   if rms else "") + (f" ({cd['note']})" if cd.get("note") else "") + ".")
        doc.p(text)


def _section_nominal(doc: _Doc, results_dir: Path, summary, plan, conf):
    doc.section(2, SECTIONS[1])
    nd = results_dir / "descent" / "nominal"
    doc.sub("Mission A: powered descent (nominal)")
    if not isinstance(summary, Mapping):
        doc.state_missing(f"the nominal descent was not found ({nd / 'summary.json'}; run `lunarmc descent nominal`)")
    else:
        td = summary.get("touchdown") or {}
        rows = [
            ["status", summary.get("status"), ""], ["failed phase", summary.get("fail_phase") or "none", ""],
            ["navigation", summary.get("navigation", "n/a"), ""],
            ["fuel used", summary.get("fuel_kg"), "kg"], ["duration", summary.get("duration_s"), "s"],
            ["fuel margin", summary.get("fuel_margin_kg"), "kg"],
            ["fuel-optimal reference (open loop)", summary.get("optimal_reference_fuel_kg"), "kg"],
            ["gap to the optimum", summary.get("gap_to_optimum_percent"), "%"],
            ["closed loop in the onboard (point-mass) model", summary.get("closed_loop_same_model_fuel_kg"), "kg"],
            ["gap to the optimum, same model", summary.get("gap_same_model_percent"), "%"],
            ["touchdown vertical speed", td.get("vertical_speed_mps"), "m/s"],
            ["touchdown horizontal speed", td.get("horizontal_speed_mps"), "m/s"],
            ["touchdown east / north of the nominal site", f"{_fmt(td.get('x_m'))} / {_fmt(td.get('y_m'))}", "m"],
            ["distance to the selected site", td.get("distance_to_site_m"), "m"],
            ["distance to the nominal site", td.get("distance_to_nominal_site_m"), "m"],
            ["touchdown slope", td.get("slope_deg"), "deg"], ["touchdown roughness", td.get("roughness_m"), "m"],
            ["safe landing", td.get("safe"), ""],
            ["ignition / touchdown (UTC)",
             f"{summary.get('ignition_utc', 'n/a')} / {summary.get('touchdown_utc', 'n/a')}", ""],
        ]
        doc.table(["quantity", "value", "unit"], _value_rows(rows),
                  csv_name="descent_nominal.csv", caption="nominal descent")
        phases = summary.get("phases") or []
        if phases:
            doc.table(["phase", "start [s]", "end [s]", "duration [s]", "end height [m]", "speed [m/s]",
                       "horizontal [m/s]", "vertical [m/s]", "mass [kg]", "fuel [kg]", "mean thrust [N]",
                       "end condition met"],
                      [[p.get("name"), p.get("t_start_s"), p.get("t_end_s"),
                        _diff(p.get("t_end_s"), p.get("t_start_s")), p.get("height_m"), p.get("speed_mps"),
                        p.get("horizontal_speed_mps"), p.get("vertical_speed_mps"), p.get("mass_kg"), p.get("fuel_kg"),
                        p.get("thrust_mean_n"), p.get("terminal_condition_met")] for p in phases],
                      csv_name="descent_phases.csv", caption="descent phases (state at the end of each phase)")
        else:
            doc.state_missing("the descent phases (summary.json has no 'phases')")
        sites = summary.get("sites") or {}
        srows = []
        for k in ("coarse", "fine"):
            s = sites.get(k)
            if isinstance(s, Mapping):
                srows.append([k, s.get("x_m"), s.get("y_m"), s.get("slope_deg"), s.get("roughness_m"),
                              s.get("clearance_m"), s.get("diversion_m"), s.get("fuel_cost_kg")])
        if srows:
            doc.table(["selected site", "east [m]", "north [m]", "slope [deg]", "roughness [m]", "clearance [m]",
                       "diversion [m]", "fuel cost [kg]"], srows)
        for name, cap in (("trajectory.png", "nominal descent: height, speeds, mass, thrust per phase"),
                          ("sites.png", "DEMs, hazard maps and the landing sites chosen")):
            if (nd / name).is_file():
                doc.figure(nd / name, cap, None)
            else:
                doc.state_missing(f"figure {nd / name} not found")
    doc.sub("Mission B: rendezvous phasing (nominal plan)")
    pp = results_dir / "rendezvous" / "plan" / "plan.json"
    if not isinstance(plan, Mapping):
        doc.state_missing(f"the nominal rendezvous plan was not found ({pp}; run `lunarmc rendezvous plan`)")
    else:
        mans = plan.get("maneuvers") or []
        if mans:
            rows = []
            for m in mans:
                dv = list(m.get("dv_rtn_mps") or [NAN, NAN, NAN]) + [NAN] * 3
                rows.append([m.get("index"), m.get("rev"), m.get("u_deg"), m.get("time_utc"), dv[0], dv[1], dv[2],
                             m.get("dv_mps"), m.get("finite_dv_mps"), m.get("burn_s"), m.get("aos_margin_min"),
                             m.get("los_margin_min")])
            doc.table(["maneuver", "rev", "u [deg]", "time (UTC)", "dv R [m/s]", "dv T [m/s]", "dv N [m/s]",
                       "|dv| [m/s]", "finite-burn |dv| [m/s]", "burn [s]", "AOS margin [min]", "LOS margin [min]"],
                      rows, csv_name="rendezvous_maneuvers.csv", caption="rendezvous maneuvers")
        else:
            doc.state_missing("the maneuvers (plan.json has no 'maneuvers')")
        am = plan.get("aim_miss") or {}
        fb = plan.get("finite_burns") or {}
        win = plan.get("windows") or {}
        comp = plan.get("comparison") or {}
        rows = [["total delta-v (impulsive)", plan.get("total_dv_mps"), "m/s"], ["cost J", plan.get("J_mps"), "m/s"],
                ["aim-point miss (position)", am.get("position_m"), "m"],
                ["aim miss along / radial / cross",
                 " / ".join(_fmt(1e3 * am[k]) if _isnum(am.get(k)) else "n/a"
                            for k in ("along_km", "radial_km", "cross_km")), "m"],
                ["aim time error", am.get("time_s"), "s"],
                ["total delta-v with finite burns", fb.get("total_dv_mps"), "m/s"],
                ["finite-burn loss", fb.get("loss_total_dv_mps"), "m/s"],
                ["aim miss with finite burns", _get(fb, "aim_miss", "position_m"), "m"],
                ["converged (by)", f"{_fmt(plan.get('converged'))} ({plan.get('converged_by', 'n/a')})", ""],
                ["iterations", plan.get("iterations"), ""],
                ["tracking windows respected", win.get("ok"), ""],
                ["window violations", len(win.get("violations") or []), ""],
                ["aim time (UTC)", plan.get("aim_time_utc", "n/a"), ""]]
        at = plan.get("aim_tracking") or {}
        if at:
            lo, hi = (at.get("window_min") or [None, None])[:2]
            rows += [["aim tracking pass AOS / LOS (UTC)", f"{at.get('aos_utc', 'n/a')} / {at.get('los_utc', 'n/a')}", ""],
                     [f"aim time after AOS (required {_fmt(lo)}-{_fmt(hi)}, nominal 74)", at.get("minutes_after_aos"),
                      "min"],
                     ["aim time inside its window", at.get("in_window"), ""]]
        if comp:
            rows.append([f"comparison: {comp.get('strategy', '?')} strategy J", comp.get("J_mps"), "m/s"])
        if not fb:
            doc.state_missing("the finite-burn re-convergence (plan.json has no 'finite_burns')")
        doc.table(["quantity", "value", "unit"], _value_rows(rows),
                  csv_name="rendezvous_nominal.csv", caption="nominal rendezvous plan")
    md_dir = results_dir / "rendezvous" / "map"
    ms = md_dir / "dv_map_summary.json"
    if ms.is_file():
        s = _read_json(ms)
        opt = s.get("unconstrained_optimum_model") or {}
        doc.p(f"Delta-v map over (u1, u3, u4), windows ignored: {_fmt(s.get('grid_points'))} grid points at "
              f"{_fmt(s.get('step_deg'))} deg; unconstrained optimum J = {_fmt(opt.get('J_model_mps'), 6)} m/s at u = "
              f"{', '.join(_fmt(u) for u in (opt.get('u_deg') or [])) or 'n/a'} deg (planning model); "
              f"{len(s.get('near_optimal') or [])} near-optimal points.")
        for name in ("dv_map_J_vs_u1.png", "dv_map_J_u3_u4.png"):
            if (md_dir / name).is_file():
                doc.figure(md_dir / name, f"delta-v map: {name[7:-4].replace('_', ' ')}", None)
    else:
        doc.state_missing(f"the delta-v map summary was not found ({ms})")
    doc.sub("Verification of the dynamics core")
    vc = results_dir / "verification" / "propagation_checks.csv"
    if vc.is_file():
        v = pd.read_csv(vc)
        passed = v["passed"].astype(str).str.lower().isin(["true", "1"]) if "passed" in v else pd.Series([], dtype=bool)
        doc.p(f"{int(passed.sum())} of {len(v)} checks passed.")
        cols = [c for c in ("check", "quantity", "value", "tolerance", "unit", "passed") if c in v.columns]
        doc.table(cols, v[cols].values.tolist())
        doc.link_table(vc, "propagation checks (propagation_checks.csv)")
    else:
        doc.state_missing(f"the verification table was not found ({vc})")


def _stats_tables(doc: _Doc, d: _ScenarioData, conf: float):
    st = d.stats
    pct = ["p01", "p05", "p50", "p95", "p99"]
    metrics = list(dict.fromkeys(st.loc[st["statistic"] == "mean", "metric"]))
    rows = []
    for m in metrics:
        g = st[st["metric"] == m].set_index("statistic")

        def val(k, g=g):
            return _fmt(g.loc[k, "value"], 5) if k in g.index else "n/a"

        def ci(k, g=g):
            return _ci(g.loc[k, "value"], g.loc[k, "lower"], g.loc[k, "upper"], 5) if k in g.index else "n/a"

        unit = g["unit"].dropna().iloc[0] if g["unit"].notna().any() else ""
        n = int(g["n"].max()) if "n" in g else 0
        rows.append([_code(m), unit, n, ci("mean"), ci("std")] + [val(k) for k in pct] + [val("min"), val("max")])
    if rows:
        doc.p(f"Metric statistics over the runs with status ok ({100 * conf:g} % intervals: Student-t for the mean, "
              "chi-square for the standard deviation):")
        doc.table(["metric", "unit", "n", "mean [CI]", "std [CI]", "p1", "p5", "p50", "p95", "p99", "min", "max"], rows)
    prob = st[st["statistic"] == "probability"]
    if len(prob):
        doc.p(f"Success probabilities (every run counts; a failed run is a failure), Clopper-Pearson "
              f"{100 * conf:g} % intervals:")
        doc.table(["criterion", "successes / runs", "probability", "Clopper-Pearson interval"],
                  [[_code(r.metric), f"{int(round(r.value * r.n)) if math.isfinite(r.value) else 'n/a'} / {int(r.n)}",
                    _fmt(r.value), f"[{_fmt(r.lower)}, {_fmt(r.upper)}]"] for r in prob.itertuples()])
    ell = list(dict.fromkeys(st.loc[st["statistic"] == "centre_x", "metric"]))
    erows = []
    for e in ell:
        g = st[st["metric"] == e].set_index("statistic")["value"]
        u = st[(st["metric"] == e) & (st["statistic"] == "centre_x")]["unit"].iloc[0]
        tag = next((s[6:] for s in g.index if s.startswith("scale_")), "99")
        n = int(st[(st["metric"] == e)]["n"].max())
        erows.append([_code(e), u if isinstance(u, str) else "", n,
                      f"({_fmt(g.get('centre_x'))}, {_fmt(g.get('centre_y'))})",
                      f"{_fmt(g.get('semi_major_3sigma'))} / {_fmt(g.get('semi_minor_3sigma'))}",
                      g.get("orientation_deg", NAN), _pct(g.get("coverage_3sigma", NAN)),
                      g.get(f"scale_{tag}", NAN),
                      f"{_fmt(g.get(f'semi_major_{tag}'))} / {_fmt(g.get(f'semi_minor_{tag}'))}",
                      _pct(g.get(f"coverage_{tag}", NAN))])
    if erows:
        doc.p("Dispersion ellipses (3-sigma of the sample covariance, and the covariance ellipse scaled to hold 99 % "
              "of the runs; orientation of the major axis from +x towards +y):")
        doc.table(["ellipse", "unit", "n", "centre (x, y)", "3-sigma semi-axes", "orientation [deg]",
                   "inside 3-sigma", "99 % scale k", "99 % semi-axes", "inside 99 %"], erows)


def _section_statistics(doc: _Doc, data: list[_ScenarioData], conf: float):
    doc.section(3, SECTIONS[2])
    if not data:
        doc.state_missing("no Monte Carlo scenario in this study")
        return
    for d in data:
        sc = d.sc
        doc.sub(f"Scenario `{sc.name}` (mission {sc.mission}, sampler {sc.sampler})")
        if sc.sampler not in SAMPLE_SAMPLERS:
            doc.p(f"*Design scenario ({sc.sampler}): its runs are a design for the ranking, not a random sample of the "
                  "dispersions; the statistics below describe the design points only.*")
        if d.runs is None:
            doc.state_missing(f"the runs table of scenario {sc.name} was not found ({d.folder / 'runs.parquet'})")
        if d.stats is None:
            doc.state_missing(f"the statistics table of scenario {sc.name} was not found "
                              f"({d.folder / 'statistics.csv'})")
            continue
        _stats_tables(doc, d, conf)
        doc.link_table(d.folder / "statistics.csv", f"statistics of {sc.name} (statistics.csv)")


def _bbox(points: np.ndarray, ellipses, pad: float = 0.15, min_span: float = 0.0):
    allp = [points] + [e.boundary() for e in ellipses]
    p = np.vstack([a for a in allp if len(a)])
    x0, x1 = float(np.min(p[:, 0])), float(np.max(p[:, 0]))
    y0, y1 = float(np.min(p[:, 1])), float(np.max(p[:, 1]))
    span = max(max(x1 - x0, y1 - y0) * (1 + 2 * pad), min_span, 1e-9)
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    return (cx - span / 2, cx + span / 2, cy - span / 2, cy + span / 2)


def _section_dispersions(doc: _Doc, data: list[_ScenarioData], results_dir: Path, conf: float):
    from lunarmc.analysis import figures
    from lunarmc.analysis.statistics import covariance_ellipse, empirical_ellipse

    doc.section(4, SECTIONS[3])
    doc.sub("Landing-point cloud over the terrain")
    descent = [d for d in data if d.sc.mission == "descent"]
    if not descent:
        doc.state_missing("no descent scenario in this study: no landing-point cloud")
    terrain, note = (None, "")
    if descent:
        terrain, note = _terrain(results_dir)
        if terrain is None:
            doc.state_missing(f"the terrain background: {note}; the cloud is drawn without it")
        elif note:
            doc.state_missing(f"the DEM hillshade: {note}")
    for d in descent:
        sc = d.sc
        if sc.sampler not in SAMPLE_SAMPLERS:
            doc.p(f"Scenario `{sc.name}` is a design scenario ({sc.sampler}): no landing cloud drawn for it.")
            continue
        if d.runs is None or not {"landing_east_m", "landing_north_m"} <= set(d.runs.columns):
            doc.state_missing(f"the landing points of scenario {sc.name} (runs table missing or without "
                              "landing_east_m / landing_north_m)")
            continue
        ok = d.runs["status"].eq("ok") if "status" in d.runs else pd.Series(True, index=d.runs.index)
        x = d.runs.loc[ok, "landing_east_m"].to_numpy(float)
        y = d.runs.loc[ok, "landing_north_m"].to_numpy(float)
        fin = np.isfinite(x) & np.isfinite(y)
        if fin.sum() < 3:
            doc.state_missing(f"the landing cloud of scenario {sc.name}: fewer than 3 landed runs")
            continue
        e3 = covariance_ellipse(x[fin], y[fin], 3.0)
        e99 = empirical_ellipse(x[fin], y[fin], 0.99)
        ells = {f"3-sigma covariance ellipse ({100 * e3.coverage:.1f} % of runs)": e3,
                f"empirical 99 % ellipse (k = {e99.scale:.2f}, {100 * e99.coverage:.1f} % of runs)": e99}
        unit = d.units.get("landing_east_m", "m") or "m"
        labels = dict(xlabel=f"east of the nominal site [{unit}]", ylabel=f"north of the nominal site [{unit}]")
        shade_txt = ("hillshade of the coarse DEM" if terrain is not None and terrain["heights"] is not None
                     else f"footprint slope of the coarse DEM ({_slope_scale()[1]})")
        # zoom: the cloud and its ellipses, at least 3 DEM pixels wide (the terrain stays readable)
        min_span = 3.0 * terrain["pixel_m"] if terrain is not None else 0.0
        views = [("", _bbox(np.column_stack([x[fin], y[fin]]), [e3, e99], min_span=min_span), "zoom on the cloud")]
        if terrain is not None:
            views.append(("_overview", None, "the whole coarse DEM"))
        for suffix, bbox, what in views:
            path = doc.fig_dir / "landing" / f"landing_{sc.name}{suffix}.png"
            bg = _background(terrain, bbox) if terrain is not None else None
            kw = {}
            if bg is not None:
                kw = {"background": (bg[0], bg[2]), "hazard": bg[1]}
            figures.scatter_ellipse(x[fin], y[fin], ells, path, **kw, **labels,
                                    title=f"{sc.name}: {int(fin.sum())} landing points, {what}",
                                    points_label="touchdown points")
            cap = (f"Landing points of scenario {sc.name} ({int(fin.sum())} runs with status ok) with the 3-sigma and "
                   f"empirical 99 % ellipses, {what}"
                   + (f", over the {shade_txt} with unsafe touchdown points in red (hazard map)" if bg is not None
                      else ", no terrain background (see above)"))
            doc.figure(path, cap, "landing")
    doc.sub("Aim-point miss of the rendezvous")
    rdv = [d for d in data if d.sc.mission == "rendezvous"]
    if not rdv:
        doc.state_missing("no rendezvous scenario in this study: no aim-point miss cloud")
    for d in rdv:
        sc = d.sc
        if sc.sampler not in SAMPLE_SAMPLERS:
            doc.p(f"Scenario `{sc.name}` is a design scenario ({sc.sampler}): no aim-miss cloud drawn for it.")
            continue
        if d.runs is None or not {"aim_along_m", "aim_radial_m"} <= set(d.runs.columns):
            doc.state_missing(f"the aim-point misses of scenario {sc.name} (runs table missing or without "
                              "aim_along_m / aim_radial_m)")
            continue
        ok = d.runs["status"].eq("ok") if "status" in d.runs else pd.Series(True, index=d.runs.index)
        x = d.runs.loc[ok, "aim_along_m"].to_numpy(dtype=float, na_value=np.nan)
        y = d.runs.loc[ok, "aim_radial_m"].to_numpy(dtype=float, na_value=np.nan)
        fin = np.isfinite(x) & np.isfinite(y)
        if fin.sum() < 3:
            doc.state_missing(f"the aim-miss cloud of scenario {sc.name}: fewer than 3 runs with an aim miss")
            continue
        e3 = covariance_ellipse(x[fin], y[fin], 3.0)
        e99 = empirical_ellipse(x[fin], y[fin], 0.99)
        ells = {f"3-sigma covariance ellipse ({100 * e3.coverage:.1f} % of runs)": e3,
                f"empirical 99 % ellipse (k = {e99.scale:.2f}, {100 * e99.coverage:.1f} % of runs)": e99}
        u = d.units.get("aim_along_m", "m") or "m"
        path = doc.fig_dir / "aim" / f"aim_miss_{sc.name}.svg"
        figures.scatter_ellipse(x[fin], y[fin], ells, path, xlabel=f"along-track miss (achieved - aim) [{u}]",
                                ylabel=f"radial miss (achieved - aim) [{u}]", points_label="runs",
                                title=f"{sc.name}: aim-point miss of {int(fin.sum())} runs")
        doc.figure(path, f"Aim-point miss of scenario {sc.name} (along-track, radial) with the 3-sigma and "
                         "empirical 99 % ellipses", "aim")
    doc.sub("Histograms and cumulative distributions")
    any_hist = False
    for d in data:
        sc = d.sc
        if sc.sampler not in SAMPLE_SAMPLERS:
            doc.p(f"Scenario `{sc.name}` is a design scenario ({sc.sampler}): no histograms drawn for it.")
            continue
        if d.runs is None:
            doc.state_missing(f"histograms of scenario {sc.name}: runs table not found")
            continue
        numeric = d.numeric_metrics()
        want = HISTOGRAM_METRICS.get(sc.mission)
        chosen = [m for m in want if m in numeric] if want else numeric[:6]
        if want:
            absent = [m for m in want if m not in numeric]
            if absent:
                doc.state_missing(f"histograms of {', '.join(absent)} in scenario {sc.name}: not in its runs table")
        ok = d.runs["status"].eq("ok") if "status" in d.runs else pd.Series(True, index=d.runs.index)
        for m in chosen:
            v = d.runs.loc[ok, m].to_numpy(dtype=float, na_value=np.nan)
            if not np.isfinite(v).any():
                doc.state_missing(f"histogram of {m} in scenario {sc.name}: no finite value")
                continue
            unit = d.units.get(m) or "1"
            label = f"{METRIC_LABELS.get(m, m)} [{unit}]"
            path = doc.fig_dir / "histograms" / f"hist_{sc.name}_{m}.svg"
            figures.histogram_cdf(v, label, path, title=f"{sc.name}: {label}, {int(np.isfinite(v).sum())} runs")
            doc.figure(path, f"Histogram and empirical CDF of {m} ({unit}) in scenario {sc.name}", "histograms")
            any_hist = True
    if not any_hist:
        doc.state_missing("no histogram could be drawn (no sampled scenario with a runs table)")


def _section_ranking(doc: _Doc, results_dir: Path, data: list[_ScenarioData]):
    doc.section(5, SECTIONS[4])
    rdir = results_dir / "ranking"
    csv = rdir / "ranking.csv"
    if not csv.is_file():
        doc.state_missing(f"the ranking table was not found ({csv}; run `lunarmc rank`)")
        return
    r = pd.read_csv(csv)
    need = {"mission", "scenario", "source", "metric", "method", "rank"}
    if not need <= set(r.columns):
        doc.state_missing(f"the ranking table {csv} lacks the columns {sorted(need - set(r.columns))}")
        doc.link_table(csv, "ranking table (ranking.csv)")
        return
    units = {}
    for d in data:
        for m, u in d.units.items():
            units.setdefault((d.sc.name, m), u)
    if r.empty:
        doc.state_missing("the ranking table is empty (no scenario whose design gives a ranking)")
    else:
        doc.p("Top sources per metric and method (rank 1 = most important): one-at-a-time effects (`oat`, change of "
              "the metric from nominal at +/- k sigma or with the mismatch switched on, in the metric's unit), "
              "Sobol' indices (`sobol_S1`, `sobol_ST`, bootstrap intervals), given-data indices (`delta`, "
              "`rbd_fast`) and the force-model ranking by omission (`omission_open_loop`, `omission_closed_loop`, "
              "below).")
        rows = []
        keys = ["mission", "scenario", "metric", "method"]
        for key, g in r.groupby(keys, sort=False):
            g = g.sort_values("rank", kind="stable").head(3)
            cells = []
            for t in g.to_dict("records"):
                cells.append(_rank_cell(t, units.get((key[1], key[2]), "")))
            cells += [""] * (3 - len(cells))
            rows.append([key[0], _code(key[1]), _code(key[2]), key[3], *cells])
        doc.table(["mission", "scenario", "metric", "method", "1st", "2nd", "3rd"], rows,
                  csv_name="ranking_top.csv", caption="top-3 error sources per metric and method")
        top = []
        for (mission, metric), g in r.groupby(["mission", "metric"], sort=False):
            meth = next((mm for mm in TOP_METHODS if (g["method"] == mm).any()), None)
            if meth is None:
                continue
            t = g[g["method"] == meth].sort_values("rank", kind="stable").iloc[0].to_dict()
            top.append([mission, _code(metric), t["source"], t.get("group", ""), meth,
                        _rank_cell(t, units.get((t.get("scenario"), metric), "")).split(" (", 1)[-1].rstrip(")")])
        if top:
            doc.p("Top of the ranking per mission and metric (first-ranked source of the preferred method: total "
                  "Sobol' index, else delta, RBD-FAST, one-at-a-time):")
            doc.table(["mission", "metric", "top source", "group", "method", "value"], top,
                      csv_name="ranking_summary.csv", caption="top of the ranking per mission and metric")
        missions = set(r["mission"]) if "mission" in r else set()
        in_study = {d.sc.mission for d in data}
        for m, label in (("descent", "Mission A (descent)"), ("rendezvous", "Mission B (rendezvous)")):
            if m not in missions:
                why = ("although the study has scenarios of it" if m in in_study
                       else "(not part of this study's Monte Carlo)")
                doc.state_missing(f"no ranking for {label} {why}")
        with_rows = set(r["scenario"]) if "scenario" in r else set()
        for d in data:
            if d.sc.name not in with_rows:
                doc.state_missing(f"no ranking rows for scenario {d.sc.name}")
    doc.link_table(csv, "full ranking table (ranking.csv)")
    figs = sorted((rdir / "figures").glob("*.svg")) + sorted((rdir / "figures").glob("*.png"))
    if not figs:
        doc.state_missing(f"no ranking figure in {rdir / 'figures'}")
    for f in figs:
        dst = doc.fig_dir / "ranking" / f.name
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(f, dst)
        kind = ("tornado plot (one-at-a-time)" if f.stem.startswith("tornado") else
                "Sobol' indices with bootstrap intervals" if f.stem.startswith("sobol") else
                "given-data indices with intervals" if f.stem.startswith("given_data") else "ranking figure")
        doc.figure(dst, f"{kind}: {f.stem}", "ranking")


#: Metrics of the force-model table per mission: (method, metric) columns, the first the ordering one.
FORCE_MODEL_COLUMNS = {
    "descent": (("omission_open_loop", "touchdown_shift_m"), ("omission_open_loop", "braking_end_position_m"),
                ("omission_closed_loop", "landing_error_m"), ("omission_closed_loop", "touchdown_vertical_speed_mps"),
                ("omission_closed_loop", "fuel_kg")),
    "rendezvous": (("omission_open_loop", "aim_miss_m"), ("omission_open_loop", "aim_along_m"),
                   ("omission_closed_loop", "aim_miss_m"), ("omission_closed_loop", "total_dv_mps")),
}


def _effect_cell(r: Mapping) -> str:
    """An omission effect to the digits its noise floor leaves (3 at most; ``< floor`` below it)."""
    st = str(r.get("status", "computed"))
    if st != "computed":
        return st.replace("_", " ")
    e = float(r.get("effect", NAN))
    if not math.isfinite(e):
        return "n/a"
    if e == 0.0:  # two identical runs: the onboard model has the term
        return "0 (onboard has it)" if "identical" in str(r.get("note", "")) else "0"
    fl = float(r.get("noise_floor", NAN)) if _isnum(r.get("noise_floor")) else NAN
    if math.isfinite(fl) and fl > 0.0:
        if abs(e) <= fl:
            return f"< {_fmt(fl, 1)} (floor)"
        return _fmt(e, int(max(1, min(3, math.floor(math.log10(abs(e) / fl))))))
    return _fmt(e, 3)


def _order_sentence(t: pd.DataFrame, method: str, metric: str) -> str:
    """Compare the order of |effect| with the order of the peak accelerations (perturbations only)."""
    from scipy.stats import spearmanr

    g = t[(t["method"] == method) & (t["metric"] == metric) & (t["status"] == "computed")
          & t["peak_accel_mps2"].notna() & (t["group"] != "numerics")]
    g = g[np.isfinite(g["effect"].astype(float)) & (g["peak_accel_mps2"].astype(float) > 0)]
    if len(g) < 3:
        return ""
    eff = g["effect"].abs().astype(float).to_numpy()
    acc = g["peak_accel_mps2"].astype(float).to_numpy()
    rho = float(spearmanr(eff, acc).statistic)
    r_e = pd.Series(eff, index=g["source"]).rank(ascending=False, method="min")
    r_a = pd.Series(acc, index=g["source"]).rank(ascending=False, method="min")
    moved = [f"`{s}` (peak acceleration rank {int(r_a[s])}, effect rank {int(r_e[s])})" for s in g["source"]
             if r_a[s] != r_e[s]]
    head = (f"By peak acceleration along the nominal (third bodies by their tidal term, direct minus indirect, "
            f"the part that acts on a Moon-centred trajectory) the order is "
            f"{', '.join(f'`{x}`' for x in r_a.sort_values(kind='stable').index)}; the {method.replace('_', ' ')} "
            f"effect on `{metric}` orders them {', '.join(f'`{x}`' for x in r_e.sort_values(kind='stable').index)} "
            f"(Spearman rank correlation {rho:.2f}).")
    if not moved:
        return head + " The two orders agree: over this trajectory the size of a term's acceleration sets its effect."
    return (head + " They differ for " + "; ".join(moved) + ": an effect is the acceleration integrated through the "
            "dynamics, so its direction and persistence count (an along-track or secular term accumulates "
            "quadratically with time, a mostly radial or periodic one largely averages out), not only its peak.")


def _section_force_model(doc: _Doc, results_dir: Path, cfg: Mapping):
    """Subsection of the ranking: the force-model ranking by omission (its table, bar charts and
    the comparison with the peak accelerations)."""
    from lunarmc.analysis.figures import omission_bars
    from lunarmc.analysis.omission import omission_missions

    doc.sub("Force-model ranking by omission")
    missions = omission_missions(cfg)
    csv = results_dir / "ranking" / "ranking.csv"
    r = pd.read_csv(csv) if csv.is_file() else pd.DataFrame()
    om_rows = r[r["method"].isin(["omission_open_loop", "omission_closed_loop"])] if "method" in r else r
    if not missions:
        doc.p("Not computed for this study (`omission.missions` and `study.missions` are empty).")
        return
    doc.p("Each perturbation of the truth model left out, and the numerical error of the solution (truth "
          "integrator and guidance cycle at their configured steps against 10x finer), measured by propagation "
          "(rows `omission_open_loop` / `omission_closed_loop` of ranking.csv). **Open loop**: the nominal "
          "flight's commands (descent: thrust per guidance step as flown; rendezvous: the finite burns as flown) "
          "replayed without the term, guidance frozen: the effect on the trajectory (size of the difference). "
          "**Closed loop**: guidance, navigation and re-planning running, metric with the onboard model as "
          "configured minus metric with the term added to it: what the mission feels (signed; exactly 0 for a "
          "term the onboard model has). Effects in the metric's unit, to the digits their noise floor leaves.")
    for m in missions:
        label = "Mission A (descent)" if m == "descent" else "Mission B (rendezvous)"
        t = om_rows[om_rows["mission"] == m] if len(om_rows) else om_rows
        if not len(t):
            doc.state_missing(f"no omission rows for {label} in {csv} (run `lunarmc omission --mission {m}` "
                              "and `lunarmc rank --omission ...`)")
            continue
        cols = [c for c in FORCE_MODEL_COLUMNS[m] if ((t["method"] == c[0]) & (t["metric"] == c[1])).any()]
        if not cols:
            doc.state_missing(f"the omission rows of {label} lack the metrics {FORCE_MODEL_COLUMNS[m]}")
            continue
        key = t[(t["method"] == cols[0][0]) & (t["metric"] == cols[0][1])]
        order = key.assign(_a=key["effect"].abs()).sort_values("_a", ascending=False, na_position="last")
        head = ["source", "group", "peak accel [m/s^2]"]
        for meth, met in cols:
            u = t.loc[(t["method"] == meth) & (t["metric"] == met), "unit"].dropna()
            head.append(f"{meth.replace('omission_', '').replace('_', ' ')} `{met}` [{u.iloc[0] if len(u) else ''}]")
        rows = []
        for src in order["source"]:
            rr = [_code(src), str(order.loc[order["source"] == src, "group"].iloc[0])]
            pk = t.loc[t["source"] == src, "peak_accel_mps2"].dropna()
            rr.append(_fmt(float(pk.iloc[0]), 2) if len(pk) else "")
            for meth, met in cols:
                x = t[(t["source"] == src) & (t["method"] == meth) & (t["metric"] == met)]
                rr.append(_effect_cell(x.iloc[0].to_dict()) if len(x) else "")
            rows.append(rr)
        doc.p(f"{label}, sources in the order of the first column:")
        doc.table(head, rows, csv_name=f"force_model_{m}.csv", caption=f"force-model ranking by omission, {m}")
        notes = sorted({str(n) for n in t.get("note", pd.Series(dtype=str)).dropna() if str(n) and str(n) != "nan"})
        if notes:
            doc.p("Notes: " + "; ".join(notes) + ".")
        sent = _order_sentence(t, *cols[0])
        if sent:
            doc.p(sent)
        fig = doc.fig_dir / "ranking" / f"force_model_{m}.svg"
        omission_bars(t, [c for c in cols if c[0] == "omission_open_loop"][:1]
                      + [c for c in cols if c[0] == "omission_closed_loop"][:1], fig,
                      title=f"{label}: force-model ranking by omission")
        doc.figure(fig, f"force-model ranking by omission, {label}: |effect| (log scale; red ticks: noise floor) "
                        "and peak acceleration of each term", "ranking")


def _rank_cell(t: Mapping, unit: str) -> str:
    """``source (index [lo, hi])`` for index methods, ``source (effect unit)`` for effects."""
    idx = t.get("index")
    if _isnum(idx) and math.isfinite(float(idx)):
        return f"{t['source']} ({_ci(idx, t.get('index_lower'), t.get('index_upper'), 3)})"
    unit = unit or (t.get("unit") if isinstance(t.get("unit"), str) else "")
    eff = f"{_fmt(t.get('effect'), 3)} {unit}".strip()
    return f"{t['source']} ({eff})"


def _section_navigation(doc: _Doc, results_dir: Path, cfg, data: list[_ScenarioData], conf: float):
    from scipy import stats

    doc.section(6, SECTIONS[5])
    sources = _nav_sources(results_dir, cfg)
    rows = []
    doc.p(f"NEES and NIS against chi-square bounds at {100 * conf:g} %: per sample (single-sample bounds) and as the "
          "ensemble mean over the runs at up to "
          f"{NAV_EPOCHS} epochs (band chi2(N dof)/N for N runs); the filter's 3-sigma envelope against the actual "
          "error where the series carry err_* and sigma_* columns.")
    for i, src in enumerate(sources):
        df = src["df"]
        quants = _nav_quantities(df)
        if not any(q[0] == "nees" or q[0].startswith("nis") for q in quants):
            doc.state_missing(f"NEES/NIS of {src['name']}: its series have no nees/nis column (only the 3-sigma "
                              "envelope of the errors is shown)")
        results = []
        for col, dof, how in quants:
            if not math.isfinite(dof) or dof <= 0:
                doc.state_missing(f"{col} of {src['name']}: degrees of freedom unknown ({how})")
                continue
            smp = pd.DataFrame({"run_id": df["run_id"] if "run_id" in df else 0,
                                "t_s": df["t_s"] if "t_s" in df else np.arange(len(df), dtype=float),
                                "value": df[col]})
            res = nees_consistency(smp, dof, conf)
            if res["samples"] == 0:
                continue
            results.append((col, res))
            rows.append([src["name"], col, _fmt(dof), how, res["runs"], res["samples"], res["mean"],
                         _pct(res["fraction_in_bounds"]), _pct(res["fraction_epochs_in_band"]), res["verdict"]])
        if results:
            slug = re.sub(r"[^A-Za-z0-9_-]+", "_", src["name"]).strip("_")
            path = doc.fig_dir / "navigation" / f"nees_nis_{slug}.svg"
            _nav_figure(src, results, path, conf)
            doc.figure(path, f"NEES/NIS of {src['name']} against the chi-square bands", "navigation")
        pairs = _err_sigma_pairs(df)
        if pairs and "t_s" in df:
            slug = re.sub(r"[^A-Za-z0-9_-]+", "_", src["name"]).strip("_")
            path = doc.fig_dir / "navigation" / f"envelope_{slug}.svg"
            path, erows = _envelope_figure(src, pairs, path)
            doc.figure(path, f"navigation error of {src['name']} against the filter's 3-sigma envelope", "navigation")
            doc.table(["error component", "unit", "samples", "inside +/- 3 sigma (expected 99.7 %)"],
                      [[_code(a), b, c, _pct(dd)] for a, b, c, dd in erows])
    # per-run NEES metrics of the runs tables (e.g. rendezvous OD before each maneuver)
    a = 1.0 - conf
    for d in data:
        dof = NEES_METRIC_DOF.get(d.sc.mission)
        if d.runs is None or dof is None:
            continue
        ok = d.runs["status"].eq("ok") if "status" in d.runs else pd.Series(True, index=d.runs.index)
        for m in [c for c in d.numeric_metrics() if "nees" in c]:
            v = d.runs.loc[ok, m].to_numpy(dtype=float, na_value=np.nan)
            v = v[np.isfinite(v)]
            if v.size == 0:
                continue
            n = v.size
            lo, hi = stats.chi2.ppf(a / 2, n * dof) / n, stats.chi2.ppf(1 - a / 2, n * dof) / n
            lo1, hi1 = stats.chi2.ppf(a / 2, dof), stats.chi2.ppf(1 - a / 2, dof)
            mean = float(v.mean())
            verdict = ("consistent" if lo <= mean <= hi else "optimistic (covariance too small)" if mean > hi
                       else "pessimistic (covariance too large)")
            rows.append([f"scenario {d.sc.name} ({d.sc.mission}) runs", m, _fmt(dof), "position + velocity", n, n,
                         mean, _pct(float(np.mean((v >= lo1) & (v <= hi1)))),
                         f"mean in [{_fmt(lo)}, {_fmt(hi)}]: {'yes' if lo <= mean <= hi else 'no'}", verdict])
    if rows:
        doc.table(["source", "quantity", "dof", "dof from", "runs", "samples", "mean", "samples inside bounds",
                   "epochs with mean in band", "verdict"], rows, csv_name="navigation_consistency.csv",
                  caption="navigation consistency")
    else:
        doc.state_missing("no navigation consistency data in this study (no descent/nominal/navigation.parquet, "
                          "no series with nees/nis columns, no NEES metric in a runs table)")


def _section_runs(doc: _Doc, data: list[_ScenarioData], cfg, conf: float):
    from lunarmc.mc.runcount import (demonstrated_success_probability, runs_for_success_probability,
                                     zero_failure_runs)

    doc.section(7, SECTIONS[6])
    if not data:
        doc.state_missing("no Monte Carlo scenario in this study")
        return
    p = float((cfg.get("montecarlo") or {}).get("success_probability", 0.99))
    n0 = zero_failure_runs(p, conf)
    doc.p(f"To demonstrate a success probability of at least {p:g} at {100 * conf:g} % confidence with no failure, "
          f"{n0} runs are needed (zero-failure binomial bound, p^n <= 1 - C); with k failures, the runs needed grow "
          "as in the table of each scenario (run_count.csv).")
    summary, fails, counts = [], [], []
    for d in data:
        sc = d.sc
        if d.runs is None:
            doc.state_missing(f"run counts of scenario {sc.name}: runs table not found")
            summary.append([_code(sc.name), sc.mission, sc.sampler, _fmt(d.planned), "n/a", "n/a", "n/a", "n/a"])
            continue
        n = len(d.runs)
        st = d.runs["status"].astype(str) if "status" in d.runs else pd.Series(["ok"] * n)
        n_ok = int((st == "ok").sum())
        summary.append([_code(sc.name), sc.mission, sc.sampler, _fmt(d.planned), n, n_ok, n - n_ok,
                        _pct((n - n_ok) / n if n else NAN)])
        if d.planned is not None and n != d.planned:
            doc.state_missing(f"scenario {sc.name} has {n} runs of {d.planned} planned")
        fc = failure_counts(d.runs)
        for r in fc.itertuples():
            fails.append([_code(sc.name), r.reason, r.count, _pct(r.share), r.example])
        crit = [("run_ok (status ok)", n - n_ok)]
        if d.stats is not None:
            for r in d.stats[(d.stats["statistic"] == "probability") & (d.stats["metric"] != "run_ok")].itertuples():
                if math.isfinite(r.value):
                    crit.append((r.metric, int(r.n) - int(round(r.value * r.n))))
        if sc.sampler in SAMPLE_SAMPLERS and n:
            for name, k in crit:
                lb = demonstrated_success_probability(n, k, conf)
                counts.append([_code(sc.name), name, n, k, _fmt(lb), n0, runs_for_success_probability(p, conf, k),
                               "yes" if lb >= p else "no"])
    doc.table(["scenario", "mission", "sampler", "runs planned", "runs", "ok", "failed", "failed share"], summary,
              csv_name="run_summary.csv", caption="runs per scenario")
    doc.sub("Failures by reason")
    if fails:
        doc.table(["scenario", "reason", "runs", "share of runs", "example"], fails, csv_name="failures.csv",
                  caption="failed runs by reason")
    else:
        doc.p("No run failed.")
        doc.table(["scenario", "reason", "runs", "share of runs", "example"], [], csv_name="failures.csv",
                  caption="failed runs by reason (none)")
    doc.sub("Demonstrated success probability")
    if counts:
        doc.table(["scenario", "criterion", "runs", "failures", f"demonstrated p (one-sided {100 * conf:g} %)",
                   "runs needed, 0 failures", "runs needed with the observed failures", f"p >= {p:g} shown"],
                  counts, csv_name="run_counts.csv", caption="demonstrated success probability and runs needed")
    else:
        doc.state_missing("no sampled scenario with a runs table: no demonstrated success probability")
    for d in data:
        if d.run_count is not None:
            doc.link_table(d.folder / "run_count.csv", f"runs needed for {d.sc.name} (run_count.csv)")
        elif d.runs is not None:
            doc.state_missing(f"run_count.csv of scenario {d.sc.name} not found")


def _versions() -> list[list[str]]:
    rows = [["python", platform.python_version()]]
    for name in VERSION_PACKAGES:
        try:
            rows.append([name, _md.version(name)])
        except _md.PackageNotFoundError:
            rows.append([name, "not installed"])
    return rows


def _section_provenance(doc: _Doc, cfg, data: list[_ScenarioData], cfg_hash: str):
    import lunarmc
    from lunarmc import tables

    doc.section(8, SECTIONS[7])
    doc.table(["item", "value"], [
        ["config hash", cfg_hash], ["base seed", _get(cfg, "study", "seed", default="n/a")],
        ["lunarmc version (report)", lunarmc.__version__], ["git commit (report)", tables.git_commit()],
        ["tables schema version", tables.TABLES_SCHEMA_VERSION],
        ["platform", f"{platform.system()} {platform.machine()}"],
    ])
    rows = []
    for d in data:
        if d.runs is None:
            continue
        h = d.meta.get("config_hash", "n/a")
        rows.append([_code(d.sc.name), d.meta.get("base_seed", "n/a"), h, "yes" if h == cfg_hash else "NO",
                     d.meta.get("package_version", "n/a"), d.meta.get("git_commit", "n/a")])
    if rows:
        doc.p("Provenance of the runs tables (schema metadata):")
        doc.table(["scenario", "base seed", "config hash", "same config", "lunarmc version", "git commit"], rows,
                  csv_name="provenance.csv", caption="provenance of the runs tables")
        if any(r[3] == "NO" for r in rows):
            doc.p("**Warning:** a runs table was written with another configuration than this report's.")
    doc.p("Software versions:")
    doc.table(["package", "version"], _versions(), csv_name="versions.csv", caption="software versions")


# ============================================================================ API
def _prepare_dirs(fig_dir: Path, table_dir: Path):
    for kind in FIGURE_KINDS:
        d = fig_dir / kind
        d.mkdir(parents=True, exist_ok=True)
        for f in list(d.glob("*.svg")) + list(d.glob("*.png")):
            f.unlink()  # stale figures of an earlier build (the folders belong to the report)
    table_dir.mkdir(parents=True, exist_ok=True)
    for f in table_dir.glob("*.csv"):
        f.unlink()


def build_report(cfg: dict, results_dir: Path, out_md: Path, fig_dir: Path) -> dict:
    """Write the Markdown report of a study, its figures and its tables.

    Parameters
    ----------
    cfg : dict
        Validated study config (the resolved ``results/<study>/config.yaml``).
    results_dir : Path
        The study's results folder ``results/<study>`` (layout in the module docstring).
    out_md : Path
        Markdown file to write (normally ``results/<study>/report.md``); its folder also gets
        ``tables/*.csv`` (the report's tables).
    fig_dir : Path
        Figure folder; one sub-folder per kind of :data:`FIGURE_KINDS` (``landing`` PNG,
        ``histograms``/``ranking``/``navigation`` SVG). Existing ``*.svg``/``*.png`` in those
        sub-folders and ``*.csv`` in ``tables/`` are replaced.

    Returns
    -------
    dict
        Manifest: ``report`` (path), ``study``, ``config_hash``, ``figures`` (written by the
        report: ``path, kind, caption, section``), ``linked_figures`` (produced upstream),
        ``tables`` (CSV files linked: ``path, caption, section``), ``sections`` (title ->
        ``{"missing": [...]}``) and ``missing`` (every statement of a missing part:
        ``section, text``).

    Raises
    ------
    ValueError
        If ``results_dir`` is not a folder or a JSON input cannot be read.
    """
    from lunarmc import tables

    results_dir, out_md, fig_dir = Path(results_dir), Path(out_md), Path(fig_dir)
    if not results_dir.is_dir():
        raise ValueError(f"build_report: results folder {str(results_dir)!r} does not exist")
    if out_md.suffix.lower() != ".md":
        raise ValueError(f"build_report: out_md {str(out_md)!r} must end in .md")
    out_md.parent.mkdir(parents=True, exist_ok=True)
    doc = _Doc(out_md=out_md, fig_dir=fig_dir, table_dir=out_md.parent / "tables")
    _prepare_dirs(fig_dir, doc.table_dir)
    conf = float(_get(cfg, "montecarlo", "confidence", default=0.95))
    cfg_hash = tables.config_hash(cfg)
    sp = results_dir / "descent" / "nominal" / "summary.json"
    pp = results_dir / "rendezvous" / "plan" / "plan.json"
    summary = _read_json(sp) if sp.is_file() else None
    plan = _read_json(pp) if pp.is_file() else None
    data = [_load_scenario(cfg, results_dir, sc) for sc in _scenarios(cfg)]
    name = _get(cfg, "study", "name", default=results_dir.name)
    doc.lines += [f"# Robustness study `{name}`: statistical report", "",
                  "Generated by `lunarmc.analysis.report` from the study's results folder; every number comes from "
                  "the files linked in the text. Parts that could not be filled are marked **Not available**.", ""]
    doc.lines += ["Contents: " + " | ".join(f"{i + 1}. {t}" for i, t in enumerate(SECTIONS)), ""]
    _section_config(doc, cfg, results_dir, summary, plan, cfg_hash)
    _section_nominal(doc, results_dir, summary, plan, conf)
    _section_statistics(doc, data, conf)
    _section_dispersions(doc, data, results_dir, conf)
    _section_ranking(doc, results_dir, data)
    _section_force_model(doc, results_dir, cfg)
    _section_navigation(doc, results_dir, cfg, data, conf)
    _section_runs(doc, data, cfg, conf)
    _section_provenance(doc, cfg, data, cfg_hash)
    if doc.missing:
        doc.lines += ["", "---", "", f"{len(doc.missing)} part(s) of this report are not available; see the "
                      "**Not available** notes in each section.", ""]
    text = "\n".join(doc.lines).rstrip() + "\n"
    write_text(out_md, text)
    return {"report": str(out_md), "study": name, "config_hash": cfg_hash, "figures": doc.figures,
            "linked_figures": doc.linked_figures, "tables": doc.tables, "sections": doc.sections,
            "missing": doc.missing}


def run_report(cfg: dict, results_dir: Path, out_dir: Path) -> dict:
    """The ``lunarmc report`` command: :func:`build_report` into ``out_dir``.

    Writes ``out_dir/report.md``, ``out_dir/figures/<kind>/*.svg|png`` (kinds
    :data:`FIGURE_KINDS`), ``out_dir/tables/*.csv`` and ``out_dir/report_manifest.json``
    (the manifest), then checks the links (:func:`check_report`).

    Returns
    -------
    dict
        The manifest (see :func:`build_report`).
    """
    from lunarmc.io import begin_outputs, write_json

    # report.md is written after its figures and tables: it marks a complete report
    out_dir = begin_outputs(out_dir, [], marker="report.md", optional=["report_manifest.json"])
    manifest = build_report(cfg, Path(results_dir), out_dir / "report.md", out_dir / "figures")
    check_report(out_dir / "report.md")
    write_json(out_dir / "report_manifest.json", manifest)
    return manifest


def check_report(out_md: Path) -> list[Path]:
    """Check that every file a Markdown report links to (figures and tables) exists.

    Links are ``[text](target)`` and ``![alt](target)`` with a relative target (URL-quoted,
    resolved against the report's folder); ``http(s):``, ``mailto:`` and ``#anchor`` targets
    are skipped.

    Returns
    -------
    list of pathlib.Path
        The linked files, in order of appearance (duplicates kept once).

    Raises
    ------
    ValueError
        Naming the report and every linked file that does not exist (or if the report does
        not exist).
    """
    out_md = Path(out_md)
    if not out_md.is_file():
        raise ValueError(f"check_report: report {str(out_md)!r} does not exist")
    text = out_md.read_text(encoding="utf-8")
    seen: dict[Path, None] = {}
    missing = []
    for m in _LINK_RE.finditer(text):
        target = m.group(1).strip("<>")
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith("#"):
            continue
        p = (out_md.parent / unquote(target.split("#", 1)[0])).resolve()
        if p in seen:
            continue
        seen[p] = None
        if not p.is_file():
            missing.append(str(p))
    if missing:
        raise ValueError(f"{out_md}: linked files missing: {', '.join(missing)}")
    return list(seen)

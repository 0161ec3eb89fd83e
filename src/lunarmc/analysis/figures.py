"""Figures of a Monte Carlo study (matplotlib, no pyplot state): ranking, dispersions, terrain.

Every function writes one file and returns its path; the format follows the extension
(``.png``, ``.svg`` or ``.pdf``). Figures are built on :class:`matplotlib.figure.Figure`
with the Agg canvas (no GUI, no global pyplot figure list, safe in worker processes).
Every numeric axis is labelled with its unit; quantities passed in by the caller carry
their unit in the label (``"fuel used [kg]"``), which :func:`histogram_cdf` checks.

Map conventions (:func:`scatter_ellipse`, :func:`hillshade`): x east, y north in m, as the
local DEMs of :mod:`lunarmc.terrain.dem`; raster row 0 is the north edge and
``extent = (west, east, south, north)`` in m (matplotlib's ``imshow`` order).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

__all__ = ["FORMATS", "tornado_plot", "index_bars", "omission_bars", "histogram_cdf", "scatter_ellipse", "hillshade"]

#: File extensions accepted for figures.
FORMATS = (".png", ".svg", ".pdf")
_UNIT_RE = re.compile(r"[\[(][^\])]+[\])]")


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _check_path(path) -> Path:
    p = Path(path)
    if p.suffix.lower() not in FORMATS:
        raise ValueError(f"figure file {str(p)!r}: extension must be one of {', '.join(FORMATS)}")
    return p


def _save(fig, path: Path, dpi: int = 120) -> Path:
    """Write atomically; SVG text stays text (searchable, small), not glyph paths."""
    import matplotlib

    from lunarmc.io import atomic_path

    with atomic_path(path) as tmp, matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "lunarmc"}):
        fig.savefig(tmp, dpi=dpi, metadata={"Date": None} if path.suffix.lower() == ".svg" else None)
    return path


def _unit_label(unit: str) -> str:
    return f"[{unit}]" if unit else "[1]"


# ============================================================================ ranking
def tornado_plot(oat_df: pd.DataFrame, metric: str, path, unit: str | None = None, top: int = 20,
                 title: str | None = None) -> Path:
    """Tornado plot of the one-at-a-time effects on one metric.

    One bar pair per input column (effect at ``+k sigma`` and ``-k sigma``) and one bar per
    switched-on source (mismatch, process, navigation), sorted by the largest ``|effect|``,
    the largest on top; at most ``top`` rows.

    Parameters
    ----------
    oat_df : pandas.DataFrame
        :func:`lunarmc.analysis.ranking.one_at_a_time` output.
    metric : str
        Metric to plot.
    path : path-like
        Output file (``.png``, ``.svg`` or ``.pdf``).
    unit : str, optional
        Metric unit (default: the table's ``unit`` column).
    top : int
        Maximum number of rows.
    title : str, optional
        Figure title (default names the metric and its nominal value).

    Returns
    -------
    pathlib.Path
    """
    p = _check_path(path)
    df = oat_df[oat_df["metric"] == metric]
    if df.empty:
        raise ValueError(f"tornado_plot: no one-at-a-time rows for metric {metric!r}")
    if unit is None:
        unit = str(df["unit"].iloc[0]) if "unit" in df.columns else ""
    label = df["column"].where(df["column"].notna(), df["source"].astype(str) + " (on)")
    df = df.assign(_label=label.astype(str))
    bars = []
    for lab, g in df.groupby("_label", sort=False):
        plus = g.loc[g["direction"] > 0, "effect"]
        minus = g.loc[g["direction"] < 0, "effect"]
        on = g.loc[g["direction"] == 0, "effect"]
        vals = pd.concat([plus, minus, on]).to_numpy(dtype=float)
        size = float(np.nanmax(np.abs(vals))) if np.any(np.isfinite(vals)) else 0.0
        bars.append((size, lab, plus.iloc[0] if len(plus) else np.nan, minus.iloc[0] if len(minus) else np.nan,
                     on.iloc[0] if len(on) else np.nan))
    bars.sort(key=lambda b: -b[0])
    bars = bars[: int(top)][::-1]
    k = df["k_sigma"].dropna()
    ktxt = f"{k.iloc[0]:g}" if len(k) else "k"
    fig = _figure((8.0, 1.2 + 0.32 * len(bars)))
    ax = fig.add_subplot()
    ypos = np.arange(len(bars))
    ax.barh(ypos, [b[2] for b in bars], color="tab:red", alpha=0.8, label=f"+{ktxt} sigma")
    ax.barh(ypos, [b[3] for b in bars], color="tab:blue", alpha=0.8, label=f"-{ktxt} sigma")
    ax.barh(ypos, [b[4] for b in bars], color="tab:gray", alpha=0.9, label="switched on")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(ypos, [b[1] for b in bars], fontsize=8)
    ax.set_xlabel(f"change of {metric} from nominal {_unit_label(unit)}")
    ax.set_ylabel("error source (input column)")
    nominal = float(df["nominal"].iloc[0]) if "nominal" in df.columns else math.nan
    ax.set_title(title or f"one-at-a-time effects on {metric} (nominal {nominal:.4g} {unit})".strip())
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, p)


def index_bars(sobol_df: pd.DataFrame, metric: str, path, top: int = 20, title: str | None = None) -> Path:
    """Bar chart of sensitivity indices with their confidence intervals, for one metric.

    With :func:`lunarmc.analysis.ranking.sobol_indices` output: first-order ``S1`` and
    total ``ST`` side by side with whiskers from ``*_lower`` to ``*_upper``. With
    :func:`lunarmc.analysis.ranking.given_data_indices` output (column ``index``): one bar
    per name with ``index_lower``..``index_upper``. Sorted by ``ST`` (or ``index``), at most
    ``top`` bars.

    Returns
    -------
    pathlib.Path
    """
    p = _check_path(path)
    df = sobol_df[sobol_df["metric"] == metric]
    if df.empty:
        raise ValueError(f"index_bars: no index rows for metric {metric!r}")
    if {"S1", "ST"} <= set(df.columns):
        series = [("S1", "first order S1", "tab:blue"), ("ST", "total ST", "tab:orange")]
        key = "ST"
        ylabel = "Sobol' index [1]"
    elif "index" in df.columns:
        meth = str(df["method"].iloc[0]) if "method" in df.columns else "index"
        series = [("index", meth, "tab:green")]
        key = "index"
        ylabel = f"{meth} index [1]"
    else:
        raise ValueError("index_bars: expected columns S1/ST (sobol_indices) or index (given_data_indices)")
    df = df.sort_values(key, ascending=False, na_position="last").head(int(top))
    names = df["name"].astype(str).tolist()
    x = np.arange(len(names))
    width = 0.8 / len(series)
    fig = _figure((max(5.0, 1.5 + 0.55 * len(names)), 4.2))
    ax = fig.add_subplot()
    for i, (col, lab, colour) in enumerate(series):
        lo_col = f"{col}_lower" if col != "index" else "index_lower"
        hi_col = f"{col}_upper" if col != "index" else "index_upper"
        v = df[col].to_numpy(dtype=float)
        err = np.vstack([v - df[lo_col].to_numpy(dtype=float), df[hi_col].to_numpy(dtype=float) - v])
        err = np.where(np.isfinite(err), np.abs(err), 0.0)
        ax.bar(x + (i - (len(series) - 1) / 2) * width, v, width, yerr=err, capsize=3, color=colour, label=lab)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
    ax.set_xlabel("error source")
    ax.set_ylabel(ylabel)
    conf = df["conf_level"].iloc[0] if "conf_level" in df.columns else None
    ctxt = f", {100 * float(conf):g} % bootstrap intervals" if conf is not None else ", bootstrap intervals"
    ax.set_title(title or f"sensitivity of {metric}{ctxt}")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, p)


def omission_bars(df: pd.DataFrame, panels, path, title: str | None = None) -> Path:
    """Log-scale bar chart of a force-model ranking by omission (one mission).

    Parameters
    ----------
    df : pandas.DataFrame
        Omission rows (:data:`lunarmc.analysis.omission.COLUMNS`) of one mission.
    panels : sequence of (method, metric)
        One panel each: ``|effect|`` per source, log scale, in the metric's unit; the
        sources are in the order of the first panel's effects, and a last panel shows the
        peak acceleration of each term along the nominal trajectory (m/s^2). Rows that are
        not computed, or zero, are drawn as an empty bar with their status.
    path : path-like
        Output file.

    Returns
    -------
    pathlib.Path
    """
    p = _check_path(path)
    panels = [tuple(x) for x in panels]
    if not panels:
        raise ValueError("omission_bars: no panels")
    first = df[(df["method"] == panels[0][0]) & (df["metric"] == panels[0][1])]
    if first.empty:
        raise ValueError(f"omission_bars: no rows for {panels[0]}")
    order = first.assign(_a=first["effect"].abs()).sort_values("_a", ascending=False, na_position="last")
    names = order["source"].astype(str).tolist()
    peaks = order.set_index("source")["peak_accel_mps2"]
    n_pan = len(panels) + (1 if np.isfinite(peaks.to_numpy(dtype=float)).any() else 0)
    fig = _figure((3.6 * n_pan + 1.6, 0.36 * len(names) + 1.6))
    axes = fig.subplots(1, n_pan, sharey=True, squeeze=False)[0]
    y = np.arange(len(names))
    for ax, (method, metric) in zip(axes, panels):
        g = df[(df["method"] == method) & (df["metric"] == metric)].set_index("source")
        unit = str(g["unit"].dropna().iloc[0]) if len(g) and g["unit"].notna().any() else ""
        vals = np.array([abs(float(g.at[nm, "effect"])) if nm in g.index else np.nan for nm in names])
        ok = np.isfinite(vals) & (vals > 0)
        lo = vals[ok].min() / 3.0 if ok.any() else 1e-12
        colours = np.where(order["group"].to_numpy()[ok] == "numerics", "tab:grey", "tab:blue")
        ax.barh(y[ok], vals[ok] - lo, left=lo, color=colours)  # log axis: bars from a common base
        for i in np.nonzero(~ok)[0]:
            st = str(g.at[names[i], "status"]) if names[i] in g.index else "absent"
            ax.text(lo, y[i], " 0" if st == "computed" else f" {st}", va="center", fontsize=7, color="0.4")
        if "noise_floor" in g.columns:
            fl = np.array([float(g.at[nm, "noise_floor"]) if nm in g.index else np.nan for nm in names])
            m = np.isfinite(fl) & (fl > 0)
            ax.plot(fl[m], y[m], "|", color="tab:red", ms=10, label="noise floor")
            if m.any():
                ax.legend(fontsize=7, loc="lower right")
        ax.set_xscale("log")
        ax.set_xlabel(f"|effect| {_unit_label(unit)}".strip())
        ax.set_title(f"{method.replace('omission_', '').replace('_', ' ')}: {metric}", fontsize=9)
        ax.grid(axis="x", alpha=0.3, which="both")
    if n_pan > len(panels):
        ax = axes[-1]
        pv = peaks.reindex(names).to_numpy(dtype=float)
        m = np.isfinite(pv) & (pv > 0)
        base = pv[m].min() / 3.0
        ax.barh(y[m], pv[m] - base, left=base, color="tab:orange")
        ax.set_xscale("log")
        ax.set_xlabel("peak acceleration [m/s^2]")
        ax.set_title("peak along the nominal (third bodies: tidal)", fontsize=9)
        ax.grid(axis="x", alpha=0.3, which="both")
    axes[0].set_yticks(y, names, fontsize=8)
    axes[0].invert_yaxis()
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, p)


# ============================================================================ dispersions
def histogram_cdf(values, label_with_unit: str, path, bins="auto", title: str | None = None) -> Path:
    """Histogram and empirical CDF of one quantity over the runs.

    Parameters
    ----------
    values : array-like
        One value per run; NaN/inf (failed runs) are left out and counted in the title.
    label_with_unit : str
        Axis label naming the quantity and its unit in brackets or parentheses, e.g.
        ``"fuel used [kg]"``.
    path : path-like
        Output file.
    bins : int or str
        ``numpy.histogram_bin_edges`` bins.
    title : str, optional

    Raises
    ------
    ValueError
        if the label has no unit or no value is finite.
    """
    p = _check_path(path)
    if not _UNIT_RE.search(str(label_with_unit)):
        raise ValueError(f"histogram_cdf: label {label_with_unit!r} must give the unit, e.g. 'fuel used [kg]'")
    v = np.asarray(values, dtype=float).ravel()
    ok = np.isfinite(v)
    if not ok.any():
        raise ValueError(f"histogram_cdf: no finite value for {label_with_unit!r}")
    x = np.sort(v[ok])
    fig = _figure((9.0, 3.8))
    ax1, ax2 = fig.subplots(1, 2)
    ax1.hist(x, bins=np.histogram_bin_edges(x, bins=bins), color="tab:blue", alpha=0.8)
    ax1.set_xlabel(label_with_unit)
    ax1.set_ylabel("runs [count]")
    ax1.grid(alpha=0.3)
    ax2.step(x, np.arange(1, x.size + 1) / x.size, where="post", color="tab:blue")
    for q, ls in ((0.5, "--"), (0.99, ":")):
        ax2.axhline(q, color="k", lw=0.6, ls=ls)
    ax2.set_xlabel(label_with_unit)
    ax2.set_ylabel("cumulative fraction of runs [1]")
    ax2.set_ylim(0.0, 1.0)
    ax2.grid(alpha=0.3)
    dropped = int((~ok).sum())
    fig.suptitle(title or f"{label_with_unit}: {x.size} runs" + (f" ({dropped} without a value)" if dropped else ""))
    return _save(fig, p)


def _boundary(e) -> np.ndarray:
    if hasattr(e, "boundary"):
        return np.asarray(e.boundary(), dtype=float)
    b = np.asarray(e, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2:
        raise ValueError(f"scatter_ellipse: an ellipse must be an Ellipse or an (n, 2) array, got shape {b.shape}")
    return b


def scatter_ellipse(x, y, ellipses, path, background=None, hazard=None, xlabel: str = "east [m]",
                    ylabel: str = "north [m]", title: str | None = None, points_label: str = "runs") -> Path:
    """Point cloud with dispersion ellipses, optionally over a hillshade and a hazard map.

    Parameters
    ----------
    x, y : array-like
        Point coordinates (e.g. touchdown east/north of the site, m); non-finite points
        are left out.
    ellipses : Ellipse, (n, 2) array, sequence of them, or mapping label -> one of them
        :class:`lunarmc.analysis.statistics.Ellipse` objects (their ``boundary()``) or
        boundary point arrays, in the units of ``x``/``y``.
    path : path-like
        Output file.
    background : (ndarray, extent), optional
        Hillshade (:func:`hillshade`, values in [0, 1], row 0 north) and its extent
        ``(west, east, south, north)`` in the units of ``x``/``y``.
    hazard : ndarray of bool, optional
        Hazard mask on the background's grid (True = unsafe), drawn in translucent red.
    xlabel, ylabel : str
        Axis labels with units.
    title, points_label : str
    """
    p = _check_path(path)
    for lab in (xlabel, ylabel):
        if not _UNIT_RE.search(lab):
            raise ValueError(f"scatter_ellipse: axis label {lab!r} must give the unit, e.g. 'east [m]'")
    xv, yv = np.asarray(x, dtype=float).ravel(), np.asarray(y, dtype=float).ravel()
    if xv.shape != yv.shape:
        raise ValueError(f"scatter_ellipse: x and y differ in length ({xv.size} vs {yv.size})")
    ok = np.isfinite(xv) & np.isfinite(yv)
    if isinstance(ellipses, Mapping):
        items = [(str(k), v) for k, v in ellipses.items()]
    elif hasattr(ellipses, "boundary") or (isinstance(ellipses, np.ndarray) and ellipses.ndim == 2):
        items = [("ellipse", ellipses)]
    else:
        items = [(f"ellipse {i + 1}", e) for i, e in enumerate(ellipses or [])]
    for i, (lab, e) in enumerate(items):
        if hasattr(e, "scale") and lab.startswith("ellipse"):
            items[i] = (f"{getattr(e, 'scale'):.3g}-sigma ellipse ({100 * getattr(e, 'coverage'):.1f} % of runs)", e)
    fig = _figure((6.8, 6.0))
    ax = fig.add_subplot()
    if background is not None:
        shade, extent = background
        shade = np.asarray(shade, dtype=float)
        if shade.ndim != 2 or len(extent) != 4:
            raise ValueError("scatter_ellipse: background must be (2-D array, (west, east, south, north))")
        ax.imshow(shade, extent=tuple(map(float, extent)), origin="upper", cmap="gray", vmin=0.0, vmax=1.0,
                  interpolation="nearest")
        if hazard is not None:
            hz = np.asarray(hazard, dtype=bool)
            if hz.shape != shade.shape:
                raise ValueError(f"scatter_ellipse: hazard map shape {hz.shape} differs from the background {shade.shape}")
            ax.imshow(np.where(hz, 0.0, np.nan), extent=tuple(map(float, extent)), origin="upper", cmap="autumn",
                      vmin=0.0, vmax=1.0, alpha=0.35, interpolation="nearest")
    elif hazard is not None:
        raise ValueError("scatter_ellipse: a hazard map needs the background's extent")
    ax.scatter(xv[ok], yv[ok], s=6, c="tab:cyan", edgecolors="none", alpha=0.8,
               label=f"{points_label} ({int(ok.sum())})")
    colours = ["tab:orange", "tab:red", "tab:purple", "tab:green"]
    for i, (lab, e) in enumerate(items):
        b = _boundary(e)
        ax.plot(b[:, 0], b[:, 1], color=colours[i % len(colours)], lw=1.6, label=lab)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    if title:
        ax.set_title(title)
    return _save(fig, p)


# ============================================================================ terrain
def hillshade(heights, pixel_m: float, azimuth_deg: float = 315.0, altitude_deg: float = 45.0) -> np.ndarray:
    """Lambertian hillshade of a height grid: ``max(0, n . s)``.

    Parameters
    ----------
    heights : array-like, shape (rows, cols)
        Heights, m; row 0 is the north edge, columns increase eastwards; NaN = no data.
    pixel_m : float
        Pixel size, m (square pixels).
    azimuth_deg : float
        Direction of the light source, deg clockwise from north (315 = north-west).
    altitude_deg : float
        Elevation of the light source above the horizon, deg.

    Returns
    -------
    ndarray, shape (rows, cols)
        Illumination in [0, 1] (1 = surface facing the light, 0 = in shadow or facing
        away); NaN at no-data pixels and where a difference uses one (their 4 neighbours). The unit normal is
        ``(-dz/dx, -dz/dy, 1) / norm`` with central differences (``numpy.gradient``, one-sided
        at the edges), x east, y north; the light direction
        ``(sin az cos alt, cos az cos alt, sin alt)``. No cast shadows.
    """
    h = np.asarray(heights, dtype=float)
    if h.ndim != 2 or min(h.shape) < 2:
        raise ValueError(f"hillshade: heights must be a 2-D grid of at least 2 x 2, got shape {h.shape}")
    if not (math.isfinite(pixel_m) and pixel_m > 0):
        raise ValueError(f"hillshade: pixel_m must be > 0, got {pixel_m!r}")
    dz_drow, dz_dx = np.gradient(h, float(pixel_m))
    dz_dy = -dz_drow  # rows increase southwards
    az, alt = math.radians(azimuth_deg), math.radians(altitude_deg)
    s = (math.sin(az) * math.cos(alt), math.cos(az) * math.cos(alt), math.sin(alt))
    norm = np.sqrt(dz_dx**2 + dz_dy**2 + 1.0)
    shade = np.clip((-dz_dx * s[0] - dz_dy * s[1] + s[2]) / norm, 0.0, 1.0)
    shade[~np.isfinite(h)] = np.nan
    return shade

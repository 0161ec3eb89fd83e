"""Rendezvous recording: the Moon, both orbits, maneuvers, tracking arcs, LVLH motion, elements.

Entity tree (``root`` default ``rendezvous``; ``mission_time`` = time - ``t0_s``, s)
----------------------------------------------------------------------------------
==========================================  ==============  ==================================
entity                                      archetype       time
==========================================  ==============  ==================================
``<root>/mci``                              ViewCoordinates static (MCI, m)
``<root>/mci/moon``                         Mesh3D          static (1737.4 km sphere)
``<root>/mci/orbits/<vehicle>``             LineStrips3D    static (whole path)
``<root>/mci/vehicles/<vehicle>``           Points3D        mission_time
``<root>/mci/maneuvers``                    Points3D        static (labels ``M<i>``)
``<root>/mci/maneuver_dv``                  Arrows3D        static (delta-v * scale, MCI)
``<root>/mci/tracking``                     LineStrips3D    static (one strip per arc)
``<root>/lvlh``                             ViewCoordinates static (x along, y cross, z radial)
``<root>/lvlh/orbiter``                     Points3D        static (origin)
``<root>/lvlh/path``                        LineStrips3D    static
``<root>/lvlh/ascender``                    Points3D        mission_time
``<root>/elements/<column>/<vehicle>``      Scalars         mission_time
``<root>/navigation/position_m/{r,t,n}``    Scalars         mission_time (filter runs: error, +-3 sigma, RTN)
``<root>/navigation/velocity_mps/{r,t,n}``  Scalars         mission_time (same, m/s)
``<root>/navigation/nees``                  Scalars         mission_time (6-dof NEES)
``<root>/events``                           TextLog         mission_time (maneuvers, AOS/LOS)
``<root>/plan``                             TextDocument    static (markdown plan summary)
==========================================  ==============  ==================================
"""

from __future__ import annotations

import json
from typing import Mapping

import numpy as np
import pandas as pd
import rerun as rr

from lunarmc.constants import R_MOON_SPHERE_M
from lunarmc.recording import _inputs as I
from lunarmc.recording import columns as C
from lunarmc.recording import geometry as G
from lunarmc.recording.descent import log_events
from lunarmc.recording.stream import duration_index, log_static, send

#: Default delta-v arrow scale, m per (m/s) (50 m/s -> 100 km).
DV_ARROW_M_PER_MPS = 2000.0

_TIME_KEYS = ("t_s", "t_tdb_s", "t_impulse", "time_s")


def _record_time(r: Mapping, keys, where: str, required: bool = True):
    for k in keys:
        if r.get(k) is not None:
            return float(r[k])
    if r.get("time_utc") is not None and keys is _TIME_KEYS:
        from lunarmc.timescales import utc_to_tdb_s

        return float(utc_to_tdb_s(str(r["time_utc"])))
    if required:
        raise ValueError(f"{where}: expected a time ({', '.join(keys)} or time_utc), got keys {sorted(r)}")
    return None


def _orbit(df, where: str):
    if not isinstance(df, pd.DataFrame):
        raise ValueError(f"{where}: expected a DataFrame, got {type(df).__name__}")
    tc = I.time_column(df, where)
    I.frame(df, (tc,) + C.MCI_COLUMNS, where)
    t = I.col(df, tc)
    order = np.argsort(t, kind="stable")
    r = I.xyz(df, C.MCI_COLUMNS)[order]
    t = t[order]
    if all(c in df.columns for c in C.MCI_VEL_COLUMNS):
        v = I.xyz(df, C.MCI_VEL_COLUMNS)[order]
    elif len(t) > 1:
        v = np.gradient(r, t, axis=0)
    else:
        v = np.full_like(r, np.nan)
    return t, r, v


def _interp(t, tq, a):
    return np.column_stack([np.interp(tq, t, a[:, k]) for k in range(a.shape[1])])


def _dv_rtn(r: Mapping, where: str):
    if r.get("dv_rtn_mps") is not None:
        v = np.asarray(r["dv_rtn_mps"], float)
        if v.shape != (3,):
            raise ValueError(f"{where}.dv_rtn_mps: expected [R, T, N], got {r['dv_rtn_mps']!r}")
        return v
    if all(r.get(k) is not None for k in ("dv_r_mps", "dv_t_mps", "dv_n_mps")):
        return np.array([r["dv_r_mps"], r["dv_t_mps"], r["dv_n_mps"]], float)
    return None


def maneuver_records(maneuvers, orbits: dict, vehicle: str, t0: float) -> list[dict]:
    """Maneuvers with MCI position and delta-v.

    Each record has a time (``t_s``/``t_tdb_s``/``t_impulse``/``time_s``, same scale as the
    orbit tables, or ``time_utc`` converted to TDB s) and a delta-v: ``dv_rtn_mps`` [R, T, N]
    (or ``dv_r_mps``, ``dv_t_mps``, ``dv_n_mps``) rotated to MCI with the vehicle's RTN frame
    at that time, or ``dv_mci_mps``. Optional ``index``, ``vehicle``.
    """
    from lunarmc import frames

    out = []
    for i, r in enumerate(G.as_records(maneuvers, "maneuvers")):
        where = f"maneuvers[{i}]"
        t = _record_time(r, _TIME_KEYS, where)
        veh = str(r.get("vehicle", vehicle))
        if veh not in orbits:
            raise ValueError(f"{where}: vehicle '{veh}' has no orbit (orbits: {sorted(orbits)})")
        ot, orr, ov = orbits[veh]
        if not (ot[0] <= t <= ot[-1]):
            raise ValueError(f"{where}: time {t} outside the '{veh}' orbit table [{ot[0]}, {ot[-1]}]")
        pos = _interp(ot, [t], orr)[0]
        vel = _interp(ot, [t], ov)[0]
        dv_rtn = _dv_rtn(r, where)
        if dv_rtn is not None:
            dv = frames.rtn_matrix(pos, vel).T @ dv_rtn
        elif r.get("dv_mci_mps") is not None:
            dv = np.asarray(r["dv_mci_mps"], float)
            dv_rtn = frames.rtn_matrix(pos, vel) @ dv
        else:
            raise ValueError(f"{where}: expected 'dv_rtn_mps' (or dv_r/t/n_mps, dv_mci_mps), got keys {sorted(r)}")
        idx = int(r.get("index", i + 1))
        out.append({"index": idx, "t": t, "mission_t_s": t - t0, "vehicle": veh, "r_mci_m": pos,
                    "dv_mci_mps": dv, "dv_rtn_mps": dv_rtn, "rev": r.get("rev"), "u_deg": r.get("u_deg")})
    return out


def arc_records(arcs) -> list[dict]:
    """Tracking arcs: ``start`` (``t_aos``/``t_start_s``/``aos_s``), ``end``
    (``t_los``/``t_end_s``/``los_s``), ``label`` (``station``/``name``/``label``), ``vehicle``."""
    out = []
    for i, r in enumerate(G.as_records(arcs, "tracking_arcs")):
        where = f"tracking_arcs[{i}]"
        a = _record_time(r, ("t_aos", "t_start_s", "aos_s", "start_s"), where)
        b = _record_time(r, ("t_los", "t_end_s", "los_s", "end_s"), where)
        if not b > a:
            raise ValueError(f"{where}: end {b} not after start {a}")
        lab = next((r[k] for k in ("station", "name", "label") if r.get(k) is not None), None)
        if lab is None:
            lab = f"window {r.get('index', i + 1)}"
        out.append({"start": a, "end": b, "label": str(lab), "vehicle": r.get("vehicle")})
    return out


def _plan_markdown(plan: Mapping) -> str:
    lines = ["# Rendezvous plan", ""]
    for k in ("strategy", "total_dv_mps", "converged", "iterations"):
        if k in plan:
            lines.append(f"- **{k}**: {plan[k]}")
    man = plan.get("maneuvers") or []
    if man:
        keys = [k for k in ("index", "rev", "u_deg", "time_utc", "dv_rtn_mps", "dv_mps", "burn_s",
                            "aos_margin_min", "los_margin_min") if any(k in m for m in man)]
        lines += ["", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        for m in man:
            cells = []
            for k in keys:
                v = m.get(k, "")
                if isinstance(v, float):
                    v = f"{v:.6g}"
                elif isinstance(v, (list, tuple)):
                    v = "[" + ", ".join(f"{float(x):.4g}" for x in v) + "]"
                cells.append(str(v))
            lines.append("| " + " | ".join(cells) + " |")
    if "aim_miss" in plan:
        lines += ["", "## Aim miss", "", "```json", json.dumps(plan["aim_miss"], indent=1, default=str), "```"]
    return "\n".join(lines)


#: RTN axis names and (entity, first column of the 6-vector, unit) of the navigation entities
NAV_AXES = ("r", "t", "n")
NAV_GROUPS = (("position_m", 0, "m"), ("velocity_mps", 3, "m/s"))
#: navigation columns of a rendezvous run's series: error and 1-sigma, RTN position then velocity
NAV_ERR_COLUMNS = ("err_r_m", "err_t_m", "err_n_m", "err_vr_mps", "err_vt_mps", "err_vn_mps")
NAV_SIGMA_COLUMNS = ("sigma_r_m", "sigma_t_m", "sigma_n_m", "sigma_vr_mps", "sigma_vt_mps", "sigma_vn_mps")


def log_navigation_styles(stream: rr.RecordingStream, root: str = "rendezvous", n_sigma: float = 3.0) -> None:
    """Static series styles of the navigation entities (log once, before :func:`send_navigation`)."""
    base = f"{root.strip('/')}/navigation"
    for g, _, unit in NAV_GROUPS:
        for ax in NAV_AXES:
            log_static(stream, f"{base}/{g}/{ax}", rr.SeriesLines(
                names=[f"error {ax} [{unit}]", f"+{n_sigma:g} sigma {ax} [{unit}]", f"-{n_sigma:g} sigma {ax} [{unit}]"],
                colors=[G.palette(0), (150, 150, 150), (150, 150, 150)]))
    log_static(stream, f"{base}/nees", rr.SeriesLines(names=["NEES (6 dof)"]))


def send_navigation(stream: rr.RecordingStream, t_s, err_rtn, sigma_rtn, nees, root: str = "rendezvous",
                    n_sigma: float = 3.0) -> int:
    """Navigation error against ``+-n_sigma`` bounds in the ascender's RTN axes and the NEES.

    ``t_s`` (n,) mission time, s; ``err_rtn``, ``sigma_rtn`` (n, 6): estimate - truth and the
    filter 1-sigma, position (m) then velocity (m/s), RTN; ``nees`` (n,). Returns n.
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    er = np.asarray(err_rtn, dtype=np.float64).reshape(-1, 6)
    sd = np.asarray(sigma_rtn, dtype=np.float64).reshape(-1, 6)
    if not (t.size == er.shape[0] == sd.shape[0] == np.size(nees)):
        raise ValueError(f"send_navigation: t_s ({t.size}), err_rtn ({er.shape[0]}), sigma_rtn ({sd.shape[0]}) "
                         f"and nees ({np.size(nees)}) must have the same length")
    base = f"{root.strip('/')}/navigation"
    idx = duration_index(t)
    lengths = np.full(t.size, 3)
    for g, off, _ in NAV_GROUPS:
        for a, ax in enumerate(NAV_AXES):
            vals = np.column_stack([er[:, off + a], n_sigma * sd[:, off + a], -n_sigma * sd[:, off + a]])
            send(stream, f"{base}/{g}/{ax}", idx, rr.Scalars.columns(scalars=vals.ravel()).partition(lengths))
    send(stream, f"{base}/nees", idx, rr.Scalars.columns(scalars=np.asarray(nees, dtype=np.float64).reshape(-1)))
    return int(t.size)


def record_rendezvous(stream: rr.RecordingStream, plan: Mapping | None, orbits: Mapping[str, pd.DataFrame],
                      maneuvers=None, tracking_arcs=None, rel_lvlh_df: pd.DataFrame | None = None,
                      elements_df=None, *, nav_df: pd.DataFrame | None = None, root: str = "rendezvous",
                      t0_s: float | None = None,
                      dv_arrow_m_per_mps: float = DV_ARROW_M_PER_MPS, maneuver_vehicle: str = "ascender",
                      blueprint: bool = True) -> dict[str, int]:
    """Record a rendezvous plan (see the module docstring for the entity tree).

    Parameters
    ----------
    stream : rerun.RecordingStream
    plan : dict, optional
        ``plan.json`` content; summarised as a markdown document; its ``maneuvers`` are used
        when ``maneuvers`` is None (they then need a time, see :func:`maneuver_records`).
    orbits : dict name -> DataFrame
        MCI positions over time (columns ``t_s`` or ``t_tdb_s``, ``x_mci_m``, ``y_mci_m``,
        ``z_mci_m``, optional velocities), e.g. ``{'ascender': ..., 'orbiter': ...}``.
    maneuvers : DataFrame or list of dicts, optional
    tracking_arcs : DataFrame or list of dicts, optional
        Arcs drawn along the orbit of their ``vehicle`` (default ``maneuver_vehicle``).
    rel_lvlh_df : DataFrame, optional
        ``t_s``, ``radial_m``, ``along_m``, ``cross_m`` of the ascender in the orbiter's LVLH.
    elements_df : DataFrame or dict name -> DataFrame, optional
        Time column plus numeric element columns; a single DataFrame is the ascender's.
    nav_df : DataFrame, optional
        Navigation of a filter run: time column plus :data:`NAV_ERR_COLUMNS`,
        :data:`NAV_SIGMA_COLUMNS` and ``nees`` (the series of a rendezvous Monte Carlo run);
        logged by :func:`send_navigation`.
    t0_s : float, optional
        Origin of ``mission_time`` (default: the earliest orbit sample). All tables (orbits,
        maneuvers, arcs, LVLH, elements) must share one time scale; ``mission_time = t - t0_s``.
    dv_arrow_m_per_mps : float
        Arrow length per m/s of delta-v.
    maneuver_vehicle : str
        Orbit that maneuvers and arcs belong to by default.
    """
    if not isinstance(orbits, Mapping) or not orbits:
        raise ValueError("orbits: expected a non-empty dict name -> DataFrame of MCI positions")
    root = root.strip("/")
    out: dict[str, int] = {}
    orb = {str(k): _orbit(v, f"orbits[{k!r}]") for k, v in orbits.items()}
    if maneuver_vehicle not in orb:
        maneuver_vehicle = next(iter(orb))
    t0 = float(t0_s) if t0_s is not None else min(o[0][0] for o in orb.values())
    mci = f"{root}/mci"
    log_static(stream, mci, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    v, tri, n = G.uv_sphere(R_MOON_SPHERE_M)
    log_static(stream, f"{mci}/moon", rr.Mesh3D(vertex_positions=v, triangle_indices=tri, vertex_normals=n,
                                                albedo_factor=(150, 150, 150, 255)))
    out[f"{mci}/moon"] = int(tri.shape[0])
    for i, (name, (t, r, _)) in enumerate(orb.items()):
        col = G.palette(i)
        log_static(stream, f"{mci}/orbits/{name}", rr.LineStrips3D([r], colors=[col], labels=[name], radii=[2000.0]))
        ent = f"{mci}/vehicles/{name}"
        send(stream, ent, duration_index(t - t0), rr.Points3D.columns(positions=r))
        log_static(stream, ent, rr.Points3D.from_fields(colors=[col], radii=[20000.0], labels=[name],
                                                        show_labels=True))
        out[f"{mci}/orbits/{name}"] = len(t)
        out[ent] = len(t)

    events: list[dict] = []
    if maneuvers is None and plan is not None and plan.get("maneuvers"):
        maneuvers = plan["maneuvers"]
    man = maneuver_records(maneuvers, orb, maneuver_vehicle, t0) if maneuvers is not None else []
    if man:
        pos = np.array([m["r_mci_m"] for m in man])
        dv = np.array([m["dv_mci_mps"] for m in man])
        labels = [f"M{m['index']} {np.linalg.norm(m['dv_mci_mps']):.3f} m/s" for m in man]
        log_static(stream, f"{mci}/maneuvers", rr.Points3D(pos, labels=labels, radii=[30000.0],
                                                           colors=[(255, 60, 60)], show_labels=True))
        log_static(stream, f"{mci}/maneuver_dv", rr.Arrows3D(origins=pos, vectors=dv * float(dv_arrow_m_per_mps),
                                                             colors=[(255, 60, 60)], radii=[5000.0]))
        out[f"{mci}/maneuvers"] = len(man)
        for m, lab in zip(man, labels):
            rtn = ", ".join(f"{x:.4f}" for x in m["dv_rtn_mps"])
            extra = "".join(f", {k}={m[k]}" for k in ("rev", "u_deg") if m[k] is not None)
            events.append({"t_s": m["mission_t_s"], "text": f"{lab}: dv_rtn=[{rtn}] m/s{extra}", "level": "INFO"})

    arcs = arc_records(tracking_arcs) if tracking_arcs is not None else []
    if arcs:
        strips, cols, labs = [], [], []
        for i, a in enumerate(arcs):
            veh = a["vehicle"] or maneuver_vehicle
            if veh not in orb:
                raise ValueError(f"tracking_arcs[{i}]: vehicle '{veh}' has no orbit")
            t, r, _ = orb[veh]
            inside = (t > a["start"]) & (t < a["end"])
            ends = _interp(t, [max(a["start"], t[0]), min(a["end"], t[-1])], r)
            strips.append(np.vstack([ends[:1], r[inside], ends[1:]]))
            cols.append(G.palette(i + 2))
            labs.append(a["label"])
            events.append({"t_s": a["start"] - t0, "text": f"AOS {a['label']}", "level": "DEBUG"})
            events.append({"t_s": a["end"] - t0, "text": f"LOS {a['label']}", "level": "DEBUG"})
        log_static(stream, f"{mci}/tracking", rr.LineStrips3D(strips, colors=cols, labels=labs, radii=[6000.0]))
        out[f"{mci}/tracking"] = len(arcs)
    if events:
        events.sort(key=lambda e: e["t_s"])
        out[f"{root}/events"] = log_events(stream, events, f"{root}/events")

    if rel_lvlh_df is not None:
        tc = I.time_column(rel_lvlh_df, "rel_lvlh_df")
        rel = I.frame(rel_lvlh_df, (tc,) + C.LVLH_COLUMNS, "rel_lvlh_df")
        t = I.col(rel, tc) - t0
        p = I.xyz(rel, C.LVLH_COLUMNS)
        base = f"{root}/lvlh"
        log_static(stream, base, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        log_static(stream, f"{base}/orbiter", rr.Points3D([[0.0, 0.0, 0.0]], labels=["orbiter"], radii=[500.0],
                                                          colors=[G.palette(1)], show_labels=True))
        log_static(stream, f"{base}/path", rr.LineStrips3D([p], colors=[G.palette(0)], radii=[100.0]))
        send(stream, f"{base}/ascender", duration_index(t), rr.Points3D.columns(positions=p))
        log_static(stream, f"{base}/ascender", rr.Points3D.from_fields(radii=[800.0], colors=[G.palette(0)],
                                                                       labels=["ascender"], show_labels=True))
        out[f"{base}/ascender"] = len(t)

    groups: list[str] = []
    if elements_df is not None:
        el = elements_df if isinstance(elements_df, Mapping) else {maneuver_vehicle: elements_df}
        for veh, df in el.items():
            tc = I.time_column(df, f"elements_df[{veh!r}]")
            I.frame(df, (tc,), f"elements_df[{veh!r}]")
            t = I.col(df, tc) - t0
            for c in df.columns:
                if c in (C.T_S, C.T_TDB_S) or not pd.api.types.is_numeric_dtype(df[c]):
                    continue
                ent = f"{root}/elements/{c}/{veh}"
                log_static(stream, ent, rr.SeriesLines(names=[f"{c} {veh}"]))
                send(stream, ent, duration_index(t), rr.Scalars.columns(scalars=I.col(df, c)))
                out[ent] = len(t)
                if c not in groups:
                    groups.append(c)
    nav_on = False
    if nav_df is not None and len(nav_df):
        tc = I.time_column(nav_df, "nav_df")
        nav = I.frame(nav_df, (tc, *NAV_ERR_COLUMNS, *NAV_SIGMA_COLUMNS, "nees"), "nav_df")
        log_navigation_styles(stream, root)
        out[f"{root}/navigation/nees"] = send_navigation(
            stream, I.col(nav, tc) - t0, nav[list(NAV_ERR_COLUMNS)].to_numpy(float),
            nav[list(NAV_SIGMA_COLUMNS)].to_numpy(float), I.col(nav, "nees"), root)
        nav_on = True
    if plan is not None:
        log_static(stream, f"{root}/plan", rr.TextDocument(_plan_markdown(plan), media_type="text/markdown"))
    if blueprint:
        from lunarmc.recording.blueprints import rendezvous_blueprint

        stream.send_blueprint(rendezvous_blueprint(root, groups, navigation=nav_on), make_active=True,
                              make_default=True)
    return out

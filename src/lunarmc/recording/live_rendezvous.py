"""Live rendezvous logging: stream a Monte Carlo run to a Rerun viewer while it flies.

:class:`RendezvousLive` is a :class:`lunarmc.rendezvous.live.RendezvousObserver`; passed as
``observer=`` to :func:`lunarmc.rendezvous.montecarlo.simulate_run` it logs every truth segment,
re-plan and burn as they are computed, with the entity paths and the default blueprint of the
file recording (:func:`lunarmc.recording.record_rendezvous`, entity tree in
:mod:`lunarmc.recording.rendezvous`), so a streamed run and its file look alike.
:func:`stream_rendezvous_run` re-flies run ``N`` of a scenario (the same run, same seed, as in
the Monte Carlo table) to a viewer (``lunarmc record --mission rendezvous --connect``).

Entities (``root`` default ``rendezvous``; ``mission_time`` = TDB s since insertion)
----------------------------------------------------------------------------------
======================================================  ============  =================================
entity                                                  archetype     when
======================================================  ============  =================================
``<root>/mci``, ``<root>/mci/moon``                     static        begin
``<root>/mci/orbits/orbiter``                           LineStrips3D  begin (whole orbit, known ahead)
``<root>/mci/orbits/ascender``                          LineStrips3D  re-logged: path so far
``<root>/mci/vehicles/{ascender,orbiter}``              Points3D      mission_time, per segment
``<root>/mci/maneuvers``, ``<root>/mci/maneuver_dv``    Points3D,     re-logged: all burns so far
                                                        Arrows3D
``<root>/mci/tracking``                                 LineStrips3D  finish (station visibility arcs)
``<root>/lvlh``, ``<root>/lvlh/orbiter``                static        begin
``<root>/lvlh/ascender``                                Points3D      mission_time (x along, y cross,
                                                                      z radial, m)
``<root>/lvlh/path``                                    LineStrips3D  re-logged: relative path so far
``<root>/elements/<col>/ascender``                      Scalars       mission_time (:data:`ELEMENT_COLUMNS`)
``<root>/navigation/position_m/{r,t,n}``                Scalars       mission_time, filter runs: three
``<root>/navigation/velocity_mps/{r,t,n}``                            series [error, +3 sigma, -3 sigma]
                                                                      in the ascender's RTN
``<root>/navigation/nees``                              Scalars       mission_time, filter runs
``<root>/events``                                       TextLog       insertion, re-plans, burns, AOS/LOS,
                                                                      final status (WARN if failed)
``<root>/plan``                                         TextDocument  finish (burns, re-plans, metrics)
======================================================  ============  =================================

The elements are computed from the exact truth velocities (:func:`ascender_elements`), not by
differencing the positions.
"""

from __future__ import annotations

import math
import time
from typing import Mapping

import numpy as np
import pandas as pd
import rerun as rr

from lunarmc.constants import R_MOON_SPHERE_M
from lunarmc.recording import geometry as G
from lunarmc.recording.descent import log_events
from lunarmc.recording.rendezvous import DV_ARROW_M_PER_MPS, NAV_AXES, log_navigation_styles, send_navigation
from lunarmc.recording.stream import duration_index, log_static, send
from lunarmc.rendezvous.live import RendezvousObserver

__all__ = ["RendezvousLive", "stream_rendezvous_run", "ascender_elements", "ELEMENT_COLUMNS", "NAV_AXES"]

#: Element columns (as :func:`lunarmc.recording.cli._elements`).
ELEMENT_COLUMNS = ("a_km", "ex", "ey", "i_deg", "raan_deg", "u_deg")

_ASC, _ORB = "ascender", "orbiter"
_RED = (255, 60, 60)


def ascender_elements(mu_m3ps2: float, t_s, r_mci_m, v_mci_mps) -> pd.DataFrame:
    """Near-circular elements ``[a, ex, ey, i, Omega, u]`` in MCE of MCI states.

    Parameters
    ----------
    mu_m3ps2 : float
        Gravitational parameter, m^3/s^2.
    t_s : array_like (n,)
        Times (any scale; copied to the ``t_s`` column).
    r_mci_m, v_mci_mps : array_like (n, 3)
        Position (m) and velocity (m/s), MCI.

    Returns
    -------
    DataFrame
        ``t_s``, ``a_km``, ``ex``, ``ey``, ``i_deg``, ``raan_deg`` and ``u_deg`` (both in
        [0, 360)); NaN rows for non-elliptic states.
    """
    from lunarmc import frames
    from lunarmc.rendezvous.elements import state_to_elements

    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    r = np.asarray(r_mci_m, dtype=np.float64).reshape(-1, 3)
    v = np.asarray(v_mci_mps, dtype=np.float64).reshape(-1, 3)
    if not (t.size == r.shape[0] == v.shape[0]):
        raise ValueError(f"ascender_elements: t_s ({t.size}), r_mci_m ({r.shape[0]}) and v_mci_mps "
                         f"({v.shape[0]}) must have the same length")
    if t.size == 0:
        return pd.DataFrame({c: np.zeros(0) for c in ("t_s",) + ELEMENT_COLUMNS})
    E = np.asarray(state_to_elements(frames.mci_to_mce(r), frames.mci_to_mce(v), float(mu_m3ps2), strict=False))
    return pd.DataFrame({"t_s": t, "a_km": E[:, 0] / 1e3, "ex": E[:, 1], "ey": E[:, 2],
                         "i_deg": np.degrees(E[:, 3]), "raan_deg": np.degrees(E[:, 4]) % 360.0,
                         "u_deg": np.degrees(E[:, 5]) % 360.0})


class RendezvousLive(RendezvousObserver):
    """Streams a rendezvous run as it flies (entity tree in the module docstring).

    Parameters
    ----------
    stream : rerun.RecordingStream
        Open stream (e.g. :func:`lunarmc.recording.open_stream` with ``connect_url``); not
        closed here.
    root : str
        Entity root.
    pace : float
        > 0: hold each sample back until mission time has advanced at most ``pace`` mission
        seconds per wall-clock second since the first sample (the samples of a segment are
        then sent one by one); 0: send as fast as the run computes.
    dv_arrow_m_per_mps : float
        Delta-v arrow length per m/s.
    blueprint : bool
        Send the default blueprint (:func:`lunarmc.recording.rendezvous_blueprint`) at the end.
    title : str
        Heading of the ``<root>/plan`` document.
    """

    def __init__(self, stream: rr.RecordingStream, root: str = "rendezvous", *, pace: float = 0.0,
                 dv_arrow_m_per_mps: float = DV_ARROW_M_PER_MPS, blueprint: bool = True,
                 title: str = "Rendezvous run (live)"):
        pace = float(pace)
        if not (math.isfinite(pace) and pace >= 0.0):
            raise ValueError(f"RendezvousLive: pace must be a finite factor >= 0, got {pace}")
        self.stream = stream
        self.root = root.strip("/")
        self.pace = pace
        self.scale = float(dv_arrow_m_per_mps)
        self.blueprint = bool(blueprint)
        self.title = str(title)
        self.ctx = None
        self._t: list[np.ndarray] = []
        self._r: list[np.ndarray] = []
        self._v: list[np.ndarray] = []
        self._lvlh: list[np.ndarray] = []
        self._man: list[dict] = []
        self._replans: list[dict] = []
        self._orb_sent = 0
        self._nav_started = False
        self._wall0 = None
        self._sim0 = 0.0
        self.finished = False
        self.n_samples = 0

    # ------------------------------------------------------------------ helpers
    @property
    def _mci(self) -> str:
        return f"{self.root}/mci"

    def _event(self, t_s: float, text: str, level: str = "INFO") -> None:
        send(self.stream, f"{self.root}/events", duration_index([float(t_s)]),
             rr.TextLog.columns(text=[str(text)], level=[level]))

    def _orbiter_until(self, t_s: float) -> None:
        """Send the orbiter's samples up to mission time ``t_s`` (all with ``inf``)."""
        n = self._t_orb.size
        j = n if math.isinf(t_s) else int(np.searchsorted(self._t_orb, t_s, side="right"))
        if j > self._orb_sent:
            sl = slice(self._orb_sent, j)
            send(self.stream, f"{self._mci}/vehicles/{_ORB}", duration_index(self._t_orb[sl]),
                 rr.Points3D.columns(positions=self.ctx.orbiter_r[sl]))
            self._orb_sent = j

    def _path(self) -> np.ndarray:
        return np.concatenate(self._r) if self._r else np.zeros((0, 3))

    def _times(self) -> np.ndarray:
        return np.concatenate(self._t) if self._t else np.zeros(0)

    # ------------------------------------------------------------------ observer
    def begin(self, ctx) -> None:
        """Log the scene that is known before the run: Moon, frames, the orbiter's orbit."""
        s = self.stream
        self.ctx = ctx
        dt = float(ctx.tracking.sample_interval_s * ctx.series_every)
        self._t_orb = np.arange(ctx.orbiter_r.shape[0]) * dt
        mci = self._mci
        log_static(s, mci, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        v, tri, n = G.uv_sphere(R_MOON_SPHERE_M)
        log_static(s, f"{mci}/moon", rr.Mesh3D(vertex_positions=v, triangle_indices=tri, vertex_normals=n,
                                               albedo_factor=(150, 150, 150, 255)))
        for i, name in enumerate((_ASC, _ORB)):
            log_static(s, f"{mci}/vehicles/{name}", rr.Points3D.from_fields(colors=[G.palette(i)], radii=[20000.0],
                                                                           labels=[name], show_labels=True))
        log_static(s, f"{mci}/orbits/{_ORB}", rr.LineStrips3D([ctx.orbiter_r], colors=[G.palette(1)], labels=[_ORB],
                                                              radii=[2000.0]))
        base = f"{self.root}/lvlh"
        log_static(s, base, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        log_static(s, f"{base}/orbiter", rr.Points3D([[0.0, 0.0, 0.0]], labels=[_ORB], radii=[500.0],
                                                     colors=[G.palette(1)], show_labels=True))
        log_static(s, f"{base}/{_ASC}", rr.Points3D.from_fields(radii=[800.0], colors=[G.palette(0)], labels=[_ASC],
                                                                show_labels=True))
        for c in ELEMENT_COLUMNS:
            log_static(s, f"{self.root}/elements/{c}/{_ASC}", rr.SeriesLines(names=[f"{c} {_ASC}"]))
        self._event(0.0, f"insertion ({ctx.navigation} navigation); aim at T + {(ctx.t_f - ctx.t0) / 3600.0:.2f} h")

    def segment(self, t_s, r_mci_m, v_mci_mps, nav) -> None:
        """Log new samples (all at once, or one by one at the configured pace)."""
        t = np.array(t_s, dtype=np.float64)
        r = np.array(r_mci_m, dtype=np.float64).reshape(-1, 3)
        v = np.array(v_mci_mps, dtype=np.float64).reshape(-1, 3)
        if t.size == 0:
            return
        nav = list(nav)
        if self.pace <= 0.0:
            self._emit(t, r, v, nav)
            return
        tn = np.array([a[0] for a in nav]) if nav else np.zeros(0)
        for i in range(t.size):
            self._wait(float(t[i]))
            lo = t[i - 1] if i else -np.inf
            sel = [a for a, tt in zip(nav, tn) if lo < tt <= t[i]]
            self._emit(t[i:i + 1], r[i:i + 1], v[i:i + 1], sel)

    def _wait(self, t_s: float) -> None:
        if self._wall0 is None:
            self._wall0, self._sim0 = time.monotonic(), t_s
            return
        dt = self._wall0 + (t_s - self._sim0) / self.pace - time.monotonic()
        if dt > 0.0:
            time.sleep(dt)

    def _emit(self, t, r, v, nav) -> None:
        from lunarmc.rendezvous.montecarlo import lvlh_relative

        s = self.stream
        ctx = self.ctx
        mci = self._mci
        idx = duration_index(t)
        self._t.append(t)
        self._r.append(r)
        self._v.append(v)
        self.n_samples += t.size
        send(s, f"{mci}/vehicles/{_ASC}", idx, rr.Points3D.columns(positions=r))
        self._orbiter_until(float(t[-1]))
        log_static(s, f"{mci}/orbits/{_ASC}", rr.LineStrips3D([self._path()], colors=[G.palette(0)], labels=[_ASC],
                                                              radii=[2000.0]))
        radial, along, cross = lvlh_relative(ctx, t, r)
        p = np.column_stack([along, cross, radial])  # LVLH view: x along, y cross, z radial
        self._lvlh.append(p)
        send(s, f"{self.root}/lvlh/{_ASC}", idx, rr.Points3D.columns(positions=p))
        log_static(s, f"{self.root}/lvlh/path", rr.LineStrips3D([np.concatenate(self._lvlh)], colors=[G.palette(0)],
                                                                radii=[100.0]))
        el = ascender_elements(ctx.mu, t, r, v)
        for c in ELEMENT_COLUMNS:
            send(s, f"{self.root}/elements/{c}/{_ASC}", idx, rr.Scalars.columns(scalars=el[c].to_numpy()))
        if nav:
            self._navigation(t, r, v, nav)

    def _navigation(self, t, r, v, nav) -> None:
        from lunarmc.rendezvous.montecarlo import navigation_rtn

        s = self.stream
        tn = np.array([a[0] for a in nav], dtype=np.float64)
        j = np.clip(np.searchsorted(t, tn), 0, t.size - 1)  # nav records sit on sample epochs
        er, sd, ne = navigation_rtn(np.array([a[1] for a in nav]), np.array([a[3] for a in nav]), r[j], v[j])
        if not self._nav_started:
            log_navigation_styles(s, self.root)
            self._nav_started = True
        send_navigation(s, tn, er, sd, ne, self.root)

    def maneuver(self, k, t_s, dv_exec_mci_mps, dv_cmd_mci_mps, x_pre_mci) -> None:
        """Add burn ``k`` to the markers and arrows (at the pre-burn truth state); an event
        with the RTN delta-v."""
        from lunarmc import frames

        t_s = float(t_s)
        dv = np.array(dv_exec_mci_mps, dtype=np.float64)
        dv_cmd = np.array(dv_cmd_mci_mps, dtype=np.float64)
        x_pre = np.array(x_pre_mci, dtype=np.float64)
        r_pre, v_pre = x_pre[:3], x_pre[3:]
        dv_rtn = frames.rtn_matrix(r_pre, v_pre) @ dv
        m = {"index": int(k) + 1, "t_s": t_s, "r_mci_m": r_pre, "dv_mci_mps": dv, "dv_rtn_mps": dv_rtn,
             "dv_mps": float(np.linalg.norm(dv)), "dv_cmd_mps": float(np.linalg.norm(dv_cmd))}
        self._man.append(m)
        pos = np.array([x["r_mci_m"] for x in self._man])
        vec = np.array([x["dv_mci_mps"] for x in self._man])
        labels = [f"M{x['index']} {x['dv_mps']:.3f} m/s" for x in self._man]
        log_static(self.stream, f"{self._mci}/maneuvers", rr.Points3D(pos, labels=labels, radii=[30000.0],
                                                                      colors=[_RED], show_labels=True))
        log_static(self.stream, f"{self._mci}/maneuver_dv", rr.Arrows3D(origins=pos, vectors=vec * self.scale,
                                                                        colors=[_RED], radii=[5000.0]))
        rtn = ", ".join(f"{x:.4f}" for x in dv_rtn)
        self._event(t_s, f"{labels[-1]}: dv_rtn=[{rtn}] m/s (commanded {m['dv_cmd_mps']:.3f} m/s)")

    def replan(self, k, t_s, info) -> None:
        """Event: maneuvers ``k+1..4`` re-planned."""
        dv = np.asarray(info.get("dv_rtn_mps"), float).reshape(4, 3)
        it = int(info.get("iterations", 0))
        rec = {"k": int(k), "t_s": float(t_s), "iterations": it, "dv_rtn_mps": dv}
        self._replans.append(rec)
        parts = "; ".join(f"M{j + 1} [" + ", ".join(f"{x:.3f}" for x in dv[j]) + "]" for j in range(int(k), 4))
        self._event(t_s, f"re-plan before M{int(k) + 1} ({it} iterations): dv_rtn {parts} m/s", "INFO")

    def finish(self, result: Mapping) -> None:
        """Tracking arcs, the rest of the orbiter, the final status, the plan summary, the blueprint."""
        if self.finished:
            return
        self.finished = True
        if self.ctx is None:  # begin never ran
            return
        s = self.stream
        self._orbiter_until(math.inf)
        t = self._times()
        r = self._path()
        events = []
        if t.size >= 2:
            from lunarmc.recording.cli import _tracking_arcs

            df = pd.DataFrame({"t_s": t, "x_mci_m": r[:, 0], "y_mci_m": r[:, 1], "z_mci_m": r[:, 2]})
            arcs = _tracking_arcs(self.ctx, df)
            if arcs:
                strips, cols, labs = [], [], []
                for i, a in enumerate(arcs):
                    inside = (t > a["t_aos"]) & (t < a["t_los"])
                    ends = np.column_stack([np.interp([a["t_aos"], a["t_los"]], t, r[:, c]) for c in range(3)])
                    strips.append(np.vstack([ends[:1], r[inside], ends[1:]]))
                    cols.append(G.palette(i + 2))
                    labs.append(str(a["station"]))
                    events.append({"t_s": a["t_aos"], "text": f"AOS {a['station']}", "level": "DEBUG"})
                    events.append({"t_s": a["t_los"], "text": f"LOS {a['station']}", "level": "DEBUG"})
                log_static(s, f"{self._mci}/tracking", rr.LineStrips3D(strips, colors=cols, labels=labs,
                                                                       radii=[6000.0]))
        if events:
            events.sort(key=lambda e: e["t_s"])
            log_events(s, events, f"{self.root}/events")
        status = str(result.get("status", "failed"))
        metrics = dict(result.get("metrics") or {})
        t_end = max(([float(t[-1])] if t.size else [0.0]) + [m["t_s"] for m in self._man])
        if status == "ok":
            t_end = max(t_end, self.ctx.t_f - self.ctx.t0)
            self._event(t_end, "run ok: " + _summary(metrics), "INFO")
        else:
            self._event(t_end, f"run failed: {result.get('reason', '')}", "WARN")
        log_static(s, f"{self.root}/plan", rr.TextDocument(self._markdown(status, result, metrics),
                                                           media_type="text/markdown"))
        if self.blueprint:
            from lunarmc.recording.blueprints import rendezvous_blueprint

            s.send_blueprint(rendezvous_blueprint(self.root, ELEMENT_COLUMNS, navigation=self._nav_started),
                             make_active=True, make_default=True)

    def _markdown(self, status, result, metrics) -> str:
        lines = [f"# {self.title}", "", f"- **status**: {status}" + (f" ({result.get('reason')})"
                                                                    if status != "ok" else "")]
        if metrics:
            lines.append(f"- **outcome**: {_summary(metrics)}")
        if self._man:
            lines += ["", "| maneuver | t [s] | dv executed [m/s] | dv commanded [m/s] | dv_rtn executed [m/s] |",
                      "|---|---|---|---|---|"]
            for m in self._man:
                rtn = ", ".join(f"{x:.4f}" for x in m["dv_rtn_mps"])
                lines.append(f"| M{m['index']} | {m['t_s']:.1f} | {m['dv_mps']:.4f} | {m['dv_cmd_mps']:.4f} | [{rtn}] |")
        if self._replans:
            lines += ["", "| re-plan | t [s] | iterations | planned dv [m/s] of M_k..M4 |", "|---|---|---|---|"]
            for p in self._replans:
                dv = ", ".join(f"{np.linalg.norm(p['dv_rtn_mps'][j]):.4f}" for j in range(p["k"], 4))
                lines.append(f"| before M{p['k'] + 1} | {p['t_s']:.1f} | {p['iterations']} | {dv} |")
        return "\n".join(lines)


def _summary(m: Mapping) -> str:
    def f(key, fmt):
        v = m.get(key)
        try:
            return format(float(v), fmt)
        except (TypeError, ValueError):
            return "n/a"

    return (f"aim miss {f('aim_miss_m', '.1f')} m (along {f('aim_along_m', '.1f')}, radial {f('aim_radial_m', '.1f')},"
            f" cross {f('aim_cross_m', '.1f')} m), time {f('aim_time_s', '.1f')} s, total dv "
            f"{f('total_dv_mps', '.3f')} m/s, window_ok {m.get('window_ok')}, aim_ok {m.get('aim_ok')}")


def stream_rendezvous_run(cfg: Mapping, run: int | None, scenario: str | None, url: str, pace: float = 0.0) -> dict:
    """Fly the rendezvous nominal (``run=None``) or Monte Carlo run ``run`` and stream it to
    the viewer at ``url`` while it flies.

    The run is the one of the Monte Carlo table: scenario as ``lunarmc record``
    (:func:`lunarmc.recording.cli._scenario`: the first rendezvous scenario, or ``scenario``;
    the nominal is run 0 of its one-at-a-time design with every source off and perfect
    navigation), flown by :func:`lunarmc.mc.runner.run_runs` with the live view as its
    observer (:func:`lunarmc.recording.cli.fly_run`); an exception of the run is a ``failed``
    result, as there.

    Parameters
    ----------
    cfg : mapping
        Validated study config.
    run : int or None
    scenario : str or None
    url : str
        Viewer address, e.g. ``rerun+http://127.0.0.1:9876/proxy``.
    pace : float
        Mission seconds per wall-clock second at most (0: as fast as it computes).

    Returns
    -------
    dict
        ``what`` (e.g. ``"run 3, live"``), ``url``, ``status``, ``reason``, ``metrics``,
        ``scenario``, ``samples`` (ascender samples streamed).

    Raises
    ------
    lunarmc.errors.InputError
        Unknown scenario, run outside the scenario, bad ``url`` or ``pace``.
    ConnectionError
        The viewer could not be reached (from :func:`lunarmc.recording.close`).
    """
    from lunarmc import recording as R
    from lunarmc.errors import InputError
    from lunarmc.recording.cli import _scenario, fly_run

    if not isinstance(url, str) or not url:
        raise InputError(f"record --connect: expected a viewer URL (rerun+http://HOST:PORT/proxy), got {url!r}")
    try:
        pace = float(pace)
    except (TypeError, ValueError):
        raise InputError(f"record --pace: expected a number >= 0, got {pace!r}") from None
    if not (math.isfinite(pace) and pace >= 0.0):
        raise InputError(f"record --pace: expected a finite factor >= 0, got {pace}")
    rid = 0 if run is None else int(run)
    what = "nominal" if run is None else f"run {rid}"
    sc = _scenario(cfg, "rendezvous", scenario, run is None)
    stream = R.open_stream(R.APP_RENDEZVOUS, f"rendezvous {what} (live)", rid, connect_url=url)
    live = RendezvousLive(stream, pace=pace, title=f"Rendezvous {what} of {sc.name} (live)")
    try:
        _sc, row, res = fly_run(cfg, "rendezvous", run, scenario, observer=live)
    except BaseException:
        try:
            R.close(stream)
        except Exception:  # noqa: BLE001 - report the run's error, not the stream's
            pass
        raise
    R.close(stream)
    return {"what": f"{what}, live", "url": url, "status": str(row["status"]), "reason": str(row["reason"]),
            "metrics": res.get("metrics") or {}, "scenario": sc.name, "samples": live.n_samples}

"""Live descent logging: one call per simulation sample, for watching a run as it flies.

Uses the same entity paths as :func:`lunarmc.recording.record_descent`, so a streamed run and
its file recording look alike in the viewer. Typical use::

    rec = open_stream(APP_DESCENT, "nominal", seed, connect_url=True)
    live = DescentLive(rec, terrain=terrain)
    for row in simulation:            # dicts with the trajectory columns
        live.sample(row)
    live.event(t_s, "main_braking end")
    live.finish()
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import rerun as rr

from lunarmc.descent.live import DescentObserver
from lunarmc.recording import columns as C
from lunarmc.recording import geometry as G
from lunarmc.recording.descent import LANDER_CENTRE_M, LANDER_HALF_SIZES_M, THRUST_ARROW_M_PER_N, log_terrain
from lunarmc.recording.stream import TIMELINE, log_static


class DescentLive:
    """Incremental descent logger (see the module docstring).

    Parameters
    ----------
    stream : rerun.RecordingStream
    root : str
    terrain : dict, optional
        As for :func:`record_descent`; logged at once.
    trail_every : int
        Re-log the trajectory strip every this many samples (and at :meth:`finish`).
    """

    def __init__(self, stream: rr.RecordingStream, root: str = "descent", terrain: Mapping | None = None,
                 thrust_arrow_m_per_n: float = THRUST_ARROW_M_PER_N, trail_every: int = 20,
                 max_triangles: int = G.MAX_TRIANGLES):
        self.stream = stream
        self.root = root.strip("/")
        self.scale = float(thrust_arrow_m_per_n)
        self.trail_every = max(1, int(trail_every))
        self.points: list[tuple[float, float, float]] = []
        self.nav_keys: list[str] = []
        self._dir = np.array([0.0, 0.0, 1.0])
        loc = f"{self.root}/local"
        log_static(stream, loc, rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        log_static(stream, f"{loc}/lander/body", rr.Boxes3D(half_sizes=[LANDER_HALF_SIZES_M],
                                                            centers=[LANDER_CENTRE_M], colors=[(230, 200, 80)],
                                                            fill_mode="solid"))
        for c, (sub, label, unit) in C.DESCENT_SERIES.items():
            log_static(stream, f"{self.root}/series/{sub}", rr.SeriesLines(names=[f"{label} [{unit}]"]))
        if terrain:
            log_terrain(stream, terrain, self.root, max_triangles)

    def sample(self, row: Mapping | None = None, **values) -> None:
        """Log one sample: a mapping (or keywords) with ``t_s``, ``east_m``, ``north_m``,
        ``up_m`` and any optional trajectory columns."""
        r = dict(row or {}, **values)
        for a, canon in C.ALIASES.items():
            if a in r and canon not in r:
                r[canon] = r.pop(a)
        missing = [c for c in C.DESCENT_REQUIRED if c not in r]
        if missing:
            raise ValueError(f"DescentLive.sample: missing {missing}")
        s = self.stream
        s.set_time(TIMELINE, duration=float(r[C.T_S]))
        p = [float(r[c]) for c in C.ENU_COLUMNS]
        loc = f"{self.root}/local"
        if all(c in r for c in C.THRUST_COLUMNS):
            th = np.array([float(r[c]) for c in C.THRUST_COLUMNS])
            if np.all(np.isfinite(th)) and np.linalg.norm(th) > 1e-9:
                self._dir = th
            s.log(f"{loc}/thrust", rr.Arrows3D(origins=[p], vectors=[np.nan_to_num(th) * self.scale],
                                               colors=[(255, 120, 30)]), strict=True)
        s.log(f"{loc}/lander", rr.Transform3D(translation=p, quaternion=G.quat_z_to(self._dir)[0]), strict=True)
        for c, (sub, _, _) in C.DESCENT_SERIES.items():
            if c in r and r[c] is not None:
                s.log(f"{self.root}/series/{sub}", rr.Scalars(float(r[c])), strict=True)
        self.points.append(tuple(p))
        if len(self.points) % self.trail_every == 0:
            self._trail()

    def navigation(self, row: Mapping, n_sigma: float = 3.0) -> None:
        """Log one navigation row: ``err_<k>`` against ``+-n_sigma * sigma_<k>`` (entities of
        :func:`lunarmc.recording.descent.log_navigation`) and the position covariance ellipsoid
        around the estimate (the last truth sample plus the position error)."""
        r = dict(row)
        s = self.stream
        s.set_time(TIMELINE, duration=float(r[C.T_S]))
        for c, e in r.items():
            if not (isinstance(c, str) and c.startswith(C.NAV_ERR_PREFIX)):
                continue
            k = c[len(C.NAV_ERR_PREFIX):]
            sig = r.get(C.NAV_SIGMA_PREFIX + k)
            if sig is None:
                continue
            base = f"{self.root}/nav/{k}"
            if k not in self.nav_keys:
                self.nav_keys.append(k)
                for sub, name, col in (("error", f"error {k}", (31, 119, 180)),
                                       ("plus_sigma", f"+{n_sigma:g} sigma", (150, 150, 150)),
                                       ("minus_sigma", f"-{n_sigma:g} sigma", (150, 150, 150))):
                    log_static(s, f"{base}/{sub}", rr.SeriesLines(names=[name], colors=[col]))
            s.log(f"{base}/error", rr.Scalars(float(e)), strict=True)
            s.log(f"{base}/plus_sigma", rr.Scalars(n_sigma * float(sig)), strict=True)
            s.log(f"{base}/minus_sigma", rr.Scalars(-n_sigma * float(sig)), strict=True)
        if self.points and all(c in r for c in C.NAV_POS_ERR + C.NAV_POS_SIGMA):
            cov = np.diag([float(r[c]) ** 2 for c in C.NAV_POS_SIGMA])
            for (i, j), c in zip(((0, 1), (0, 2), (1, 2)), C.NAV_POS_COV):
                if c in r:
                    cov[i, j] = cov[j, i] = float(r[c])
            if np.all(np.isfinite(cov)):
                centre = np.asarray(self.points[-1]) + np.array([float(r[c]) for c in C.NAV_POS_ERR])
                half, quat = G.covariance_ellipsoids(cov[None], n_sigma)
                s.log(f"{self.root}/local/nav_covariance",
                      rr.Ellipsoids3D(centers=[centre], half_sizes=half, quaternions=quat, colors=[(80, 200, 255)]),
                      strict=True)

    def event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """Log a phase event."""
        self.stream.set_time(TIMELINE, duration=float(t_s))
        self.stream.log(f"{self.root}/events", rr.TextLog(str(text), level=level), strict=True)

    def _trail(self) -> None:
        if len(self.points) >= 2:
            log_static(self.stream, f"{self.root}/local/trajectory",
                       rr.LineStrips3D([np.asarray(self.points)], colors=[G.palette(0)], radii=[0.5]))

    def finish(self, blueprint: bool = True) -> None:
        """Log the full trajectory and send the default blueprint (then :func:`close` the stream)."""
        self._trail()
        self.stream.reset_time()
        if blueprint:
            from lunarmc.recording.blueprints import descent_blueprint

            self.stream.send_blueprint(descent_blueprint(self.root, nav_keys=self.nav_keys), make_active=True,
                                       make_default=True)


class DescentViewObserver(DescentObserver):
    """A :class:`lunarmc.descent.live.DescentObserver` that streams the descent to a
    :class:`DescentLive` as it flies.

    Every trajectory row becomes a sample with the columns of the Monte Carlo series
    (:func:`lunarmc.descent.montecarlo.series_columns`: the streamed values are the run's
    series values, not a re-computation); phase ends become events; navigation rows are
    logged against their bounds.

    Parameters
    ----------
    setup : lunarmc.descent.simulate.DescentSetup
    live : DescentLive
    pace : float
        > 0: hold the flight so that mission time runs at most ``pace`` times wall-clock
        time (watchable at the viewer); 0: as fast as it computes.
    """

    def __init__(self, setup, live: DescentLive, pace: float = 0.0):
        import time

        self.setup = setup
        self.live = live
        self.pace = float(pace)
        self.n_rows = 0
        self.t_last_s = 0.0
        self.coarse_index = 0  # the fine DEM shown: candidate 0's until the run picks its site
        self._clock = time.perf_counter
        self._wall0 = None

    def rows(self, rows: np.ndarray, gs: np.ndarray) -> None:
        from lunarmc.core import descent as kd
        from lunarmc.descent.montecarlo import series_columns

        k = int(gs[kd.GS_COARSE_I])
        if k != self.coarse_index:
            self.coarse_index = k
            self._show_fine(k)

        cols = series_columns(self.setup, rows, gs)
        keys = [k for k in cols if k not in ("phase_name", "t_tdb_s")]
        for i in range(rows.shape[0]):
            self.live.sample({k: cols[k][i] for k in keys})
        self.n_rows += rows.shape[0]
        self.t_last_s = float(cols["t_s"][-1])
        if self.pace > 0.0:
            self._hold(self.t_last_s)

    def _show_fine(self, coarse_index: int) -> None:
        """Show the fine DEM of the coarse site the run has just selected (if it has its own)."""
        terr = getattr(self.setup, "terrain", None)
        if terr is None or coarse_index <= 0 or not hasattr(terr, "fine_for"):
            return
        dem, _sel = terr.fine_for(coarse_index)
        if dem is None:
            return
        from lunarmc.recording import _inputs as I
        from lunarmc.recording.descent import log_terrain

        datum = I.datum_of({"coarse": terr.coarse, "fine": terr.fine})  # the ENU origin of the stream
        log_terrain(self.live.stream, {"fine": dem, "datum_m": datum}, self.live.root)
        self.live.event(self.t_last_s, f"coarse site {coarse_index} selected: its fine DEM shown")

    def _hold(self, t_s: float) -> None:
        import time

        now = self._clock()
        if self._wall0 is None:
            self._wall0 = now - t_s / self.pace
        wait = self._wall0 + t_s / self.pace - now
        if wait > 0.0:
            time.sleep(wait)

    def phase_end(self, phase: int, ev_row: np.ndarray, tel_s: float) -> None:
        from lunarmc.core import descent as kd
        from lunarmc.descent.phases import PHASE_NAMES

        ok = ev_row[kd.E_OK] == 1.0
        self.live.event(tel_s, f"{PHASE_NAMES[phase]} end: height {ev_row[kd.E_H]:.2f} m, speed "
                               f"{ev_row[kd.E_SPEED]:.2f} m/s, mass {ev_row[kd.E_M]:.1f} kg"
                               + ("" if ok else " - end conditions NOT met"), level="INFO" if ok else "WARN")

    def navigation(self, row: dict) -> None:
        self.live.navigation(row)


def stream_descent(cfg: Mapping, run: int | None, scenario: str | None, url: str, pace: float = 0.0,
                   stream: rr.RecordingStream | None = None) -> dict:
    """Fly the nominal descent (``run=None``) or Monte Carlo run ``run`` of ``scenario`` and
    stream it to the viewer at ``url`` while it flies.

    A Monte Carlo run is the same run as in the scenario's table (the runner's inputs, seed
    and adapter, :func:`lunarmc.mc.runner.run_runs` with an observer): its status and metrics
    are returned. ``stream``: log into this stream instead of opening one at ``url``.
    """
    from lunarmc import recording as R
    from lunarmc.descent.montecarlo import cached_setup
    from lunarmc.recording.cli import _scenario, fly_run

    own = stream is None
    if own:
        stream = R.open_stream(R.APP_DESCENT, f"descent {'nominal' if run is None else f'run {run}'} (live)",
                               0 if run is None else int(run), connect_url=url)
    try:
        if run is None:
            from lunarmc.descent.simulate import build_setup

            setup = build_setup(cfg)
        else:
            from lunarmc.mc import runner

            setup = cached_setup(runner.scenario_config(cfg, _scenario(cfg, "descent", scenario, False)))
        live = DescentLive(stream, terrain=_terrain(setup))
        obs = DescentViewObserver(setup, live, pace)
        try:
            if run is None:
                from lunarmc.descent.simulate import simulate

                res = simulate(setup, observer=obs, record_every=1)
                info = {"what": "nominal, live", "status": res.status, "fuel_kg": res.fuel_kg,
                        "duration_s": res.duration_s}
            else:
                sc, row, res = fly_run(cfg, "descent", run, scenario, observer=obs)
                info = {"what": f"{sc.name} run {run}, live", "status": str(row["status"]),
                        "reason": str(row["reason"]), "metrics": res.get("metrics", {})}
            if info["status"] != "ok":
                live.event(obs.t_last_s, f"run failed: {info['status']} {info.get('reason', '')}", level="WARN")
            info["samples"] = obs.n_rows
        finally:
            live.finish()
    finally:
        if own:
            R.close(stream)
    info["url"] = url
    return info


def _terrain(setup):
    if setup.terrain is None:
        return None
    return {"coarse": setup.terrain.coarse, "fine": setup.terrain.fine}

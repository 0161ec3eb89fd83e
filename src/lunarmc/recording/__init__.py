"""Rerun review recordings (``.rrd``) of descents, rendezvous plans and Monte Carlo studies.

The functions take plain tables (pandas DataFrames with the columns of
:mod:`lunarmc.recording.columns`), :class:`lunarmc.terrain.Dem` objects and dicts, so they
do not depend on how the missions are simulated.

Typical use::

    from lunarmc import recording as rec
    s = rec.open_stream(rec.APP_DESCENT, "nominal", run_id=seed, path="out/descent.rrd")
    rec.record_descent(s, traj_df, events, terrain=dict(coarse=..., fine=..., hazard_coarse=...,
                       hazard_fine=..., sites=...), nav_df=nav)
    rec.close(s)                      # writes the footer

or in one call :func:`write_descent` / :func:`write_rendezvous` / :func:`write_montecarlo`.
Open with ``rerun FILE.rrd``; stream live with ``connect_url=True`` (the local viewer,
``rerun+http://127.0.0.1:9876/proxy``) or a URL.

Modules: :mod:`~lunarmc.recording.stream` (streams, sinks, reproducibility),
:mod:`~lunarmc.recording.descent`, :mod:`~lunarmc.recording.rendezvous`,
:mod:`~lunarmc.recording.montecarlo` (entity trees in their docstrings),
:mod:`~lunarmc.recording.blueprints`, :mod:`~lunarmc.recording.live`,
:mod:`~lunarmc.recording.readback` (headless reading, ``rerun rrd verify``/``compare``),
:mod:`~lunarmc.recording.geometry` (meshes), :mod:`~lunarmc.recording.columns`.
"""

from __future__ import annotations

from lunarmc.recording import columns
from lunarmc.recording.blueprints import descent_blueprint, montecarlo_blueprint, rendezvous_blueprint
from lunarmc.recording.descent import record_descent
from lunarmc.recording.inputs import load_hazard_geotiff
from lunarmc.recording.live import DescentLive
from lunarmc.recording.montecarlo import record_montecarlo
from lunarmc.recording.readback import Recording, compare_rrd, read_rrd, verify_rrd
from lunarmc.recording.rendezvous import record_rendezvous
from lunarmc.recording.stream import (APP_DESCENT, APP_MONTECARLO, APP_RENDEZVOUS, DEFAULT_URL, RUN_TIMELINE,
                                      TIMELINE, close, connect, flush, open_stream, recording_id, save)

__all__ = [
    "APP_DESCENT", "APP_MONTECARLO", "APP_RENDEZVOUS", "DEFAULT_URL", "DescentLive", "RUN_TIMELINE",
    "Recording", "TIMELINE", "close", "columns", "compare_rrd", "connect", "descent_blueprint", "flush",
    "load_hazard_geotiff", "montecarlo_blueprint", "open_stream", "read_rrd", "record_descent",
    "record_montecarlo", "record_rendezvous", "recording_id", "rendezvous_blueprint", "save", "verify_rrd",
    "write_descent", "write_montecarlo", "write_rendezvous",
]


def _write(app: str, fn, path, recording_name: str, run_id, connect_url, args, kwargs) -> dict:
    s = open_stream(app, recording_name, run_id, path=path, connect_url=connect_url)
    try:
        out = fn(s, *args, **kwargs)
    except BaseException:
        try:
            close(s, ok=False)  # no half-written recording is left at path
        except Exception:  # noqa: BLE001 - report the recording's error, not the stream's
            pass
        raise
    close(s)
    return out


def write_descent(path, traj_df, events=None, terrain=None, nav_df=None, *, recording_name: str = "descent",
                  run_id=0, connect_url=None, **kwargs) -> dict:
    """Open a stream to ``path`` (and ``connect_url``), :func:`record_descent`, close.
    Returns the entity counts of :func:`record_descent`."""
    return _write(APP_DESCENT, record_descent, path, recording_name, run_id, connect_url,
                  (traj_df, events, terrain, nav_df), kwargs)


def write_rendezvous(path, plan, orbits, maneuvers=None, tracking_arcs=None, rel_lvlh_df=None, elements_df=None,
                     *, recording_name: str = "rendezvous", run_id=0, connect_url=None, **kwargs) -> dict:
    """Open a stream to ``path``, :func:`record_rendezvous`, close."""
    return _write(APP_RENDEZVOUS, record_rendezvous, path, recording_name, run_id, connect_url,
                  (plan, orbits, maneuvers, tracking_arcs, rel_lvlh_df, elements_df), kwargs)


def write_montecarlo(path, runs_df, landing_points, ellipse=None, sample_trajectories=None, worst_cases=None,
                     *, recording_name: str = "montecarlo", run_id=0, connect_url=None, **kwargs) -> dict:
    """Open a stream to ``path``, :func:`record_montecarlo`, close."""
    return _write(APP_MONTECARLO, record_montecarlo, path, recording_name, run_id, connect_url,
                  (runs_df, landing_points, ellipse, sample_trajectories, worst_cases), kwargs)

"""Live rendezvous streaming (lunarmc.recording.live_rendezvous, the observer hooks of
lunarmc.rendezvous.montecarlo.simulate_run): the observer sees exactly the run's series and
does not change the run; the stream (to a file and to a headless viewer) holds the run with
the file recording's entity paths.

References: the run without an observer (exact equality of metrics and series); the
series' own columns (exact in memory; float32 in the recording: Rerun stores positions and
scalars as float32, relative step 2^-24, so |x| < 4e6 m gives < 0.25 m); the osculating
semi-major axis from vis-viva (independent of the element conversion); the maneuver
marker against a DOP853 propagation of the last pre-burn sample in the onboard model; the
file recording of the same run (entity paths, tracking arcs)."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time

import numpy as np
import pytest
from conftest import ROOT, load_cfg

from lunarmc import recording as R
from lunarmc.mc import runner
from lunarmc.mc.seeding import seed_sequence_from_seed
from lunarmc.recording.cli import _scenario
from lunarmc.recording.live_rendezvous import ELEMENT_COLUMNS, RendezvousLive, stream_rendezvous_run
from lunarmc.rendezvous import montecarlo as M
from lunarmc.rendezvous.live import ObserverError, RecordingObserver
from lunarmc.tables import FAILURE_REASONS

XYZ = ["x_mci_m", "y_mci_m", "z_mci_m"]
LVLH = ["along_m", "cross_m", "radial_m"]  # the LVLH view's x, y, z


def _f32_tol(a) -> float:
    """Float32 storage of values up to max|a|: half a unit in the last place, doubled."""
    return float(np.max(np.abs(a))) * 2.0 ** -23 + 1e-30


@pytest.fixture(scope="module")
def run0():
    """Run 0 of the first rendezvous scenario (filter navigation, re-planning) as the runner flies it."""
    cfg = load_cfg("default.yaml")
    sc = _scenario(cfg, "rendezvous", None, False)
    scfg = runner.scenario_config(cfg, sc)
    inputs, run_srcs, _ = runner.sample_runs(scfg, sc, [0])
    ctx = runner.mission_adapter("rendezvous").prepare(scfg, sc)
    row = inputs.to_dict("records")[0]
    _t, results, _u = runner.run_runs(cfg, sc, [0], progress=False)
    return {"cfg": cfg, "sc": sc, "ctx": ctx, "row": row, "srcs": run_srcs[0], "ref": results[0]}


def _fly(run0, observer=None, **kw):
    row = dict(run0["row"], **kw)
    return M.run_one(run0["ctx"], 0, row, seed_sequence_from_seed(int(run0["row"]["seed"])), run0["srcs"],
                     observer=observer)


def test_observer_sees_the_series_and_changes_nothing(run0):
    ref = run0["ref"]
    assert ref["status"] == "ok", ref["reason"]
    obs = RecordingObserver()
    res = _fly(run0, obs)
    assert res["metrics"] == ref["metrics"]  # same run as in the Monte Carlo table
    assert res["series"].equals(ref["series"])
    s = ref["series"]
    t, r, v = obs.samples()
    assert np.array_equal(t, s["t_s"].to_numpy()) and np.array_equal(r, s[XYZ].to_numpy())
    names = [m for m, _ in obs.calls]
    assert names[0] == "begin" and names[-1] == "finish" and names.count("finish") == 1
    assert obs.of("finish")[0][0] is res
    assert [a[0] for a in obs.of("maneuver")] == [0, 1, 2, 3]
    assert [a[0] for a in obs.of("replan")] == [1, 2, 3]
    # burn times and executed delta-v are the run's events
    man = [e for e in res["events"] if e["event"].startswith("maneuver_")]
    for (k, t_k, dv_e, dv_c, _x_pre), e in zip(obs.of("maneuver"), man):
        assert t_k == e["t_s"] and np.linalg.norm(dv_e) == e["dv_mps"] and np.linalg.norm(dv_c) == e["dv_cmd_mps"]
    # the LVLH helper and the navigation helper reproduce the series' columns bit for bit
    rad, alo, cro = M.lvlh_relative(run0["ctx"], t, r)
    assert np.array_equal(rad, s["radial_m"]) and np.array_equal(alo, s["along_m"]) and np.array_equal(cro, s["cross_m"])
    nav = [n for a in obs.of("segment") for n in a[3]]
    assert len(nav) == len(s)  # filter run: one record per sample epoch
    tn = np.array([n[0] for n in nav])
    j = np.searchsorted(t, tn)
    assert np.array_equal(t[j], tn)
    er, sd, ne = M.navigation_rtn(np.array([n[1] for n in nav]), np.array([n[3] for n in nav]), r[j], v[j])
    assert np.array_equal(er[:, 1], s["err_t_m"]) and np.array_equal(sd[:, 3], s["sigma_vr_mps"])
    assert np.array_equal(ne, s["nees"])


def test_finish_once_on_failures(run0, monkeypatch):
    # crash: maneuver 1 reversed puts the perilune below the surface (return after a burn)
    obs = RecordingObserver()
    res = _fly(run0, obs, **{"maneuver_magnitude_scale.m1": -2.0})
    assert res["status"] == "failed" and res["reason"].split(":")[0] in FAILURE_REASONS
    assert [m for m, _ in obs.calls].count("finish") == 1 and obs.of("finish")[0][0] is res
    assert len(obs.of("maneuver")) == 1 and not obs.of("replan")
    # re-planning failure before maneuver 2
    def no_replan(*a, **k):
        raise M.ReplanFailed("numerical_failure", "forced by the test")

    monkeypatch.setattr(M, "replan", no_replan)
    obs = RecordingObserver()
    res = _fly(run0, obs)
    assert res["status"] == "failed" and "forced by the test" in res["reason"]
    assert [m for m, _ in obs.calls].count("finish") == 1 and obs.of("finish")[0][0] is res
    t, r, _ = obs.samples()
    assert np.array_equal(r, res["series"][XYZ].to_numpy())
    monkeypatch.undo()

    # an observer error is not a failure of the run: it propagates, after one finish
    class Broken(RecordingObserver):
        def segment(self, *a):
            super().segment(*a)
            raise RuntimeError("viewer gone")

    obs = Broken()
    with pytest.raises(ObserverError, match="viewer gone"):
        _fly(run0, obs)
    fin = obs.of("finish")
    assert len(fin) == 1 and fin[0][0]["status"] == "failed" and fin[0][0]["reason"].startswith("exception:")


def test_live_to_file_verifies_and_matches_the_file_recording(run0, tmp_path):
    from lunarmc.integrate import propagate
    from lunarmc.recording.cli import rendezvous_run_kwargs

    ctx = run0["ctx"]
    s = run0["ref"]["series"]
    out = tmp_path / "live.rrd"
    stream = R.open_stream(R.APP_RENDEZVOUS, "live test", 0, path=out)
    pace = (s["t_s"].iloc[-1] - s["t_s"].iloc[0]) / 0.8  # the whole run in ~0.8 s wall
    live = RendezvousLive(stream, pace=pace)
    w0 = time.monotonic()
    res = _fly(run0, live)
    wall = time.monotonic() - w0
    R.close(stream)
    assert res["metrics"] == run0["ref"]["metrics"]
    assert wall >= 0.8 * 0.95  # paced (5 % for the clock and the first-sample origin)
    vr = R.verify_rrd(out)
    assert vr.returncode == 0, vr.stderr[-2000:]
    rec = R.read_rrd(out)
    asc = rec.entity("rendezvous/mci/vehicles/ascender")
    assert asc.n_rows == len(s)
    assert np.allclose(asc.seconds(), s["t_s"], rtol=0, atol=1e-9)  # ns timeline
    p = asc.array("Points3D:positions")
    assert np.max(np.abs(p - s[XYZ].to_numpy())) <= _f32_tol(s[XYZ].to_numpy())
    # semi-major axis against vis-viva of the true states (within the float32 of ~1900 km: 1e-3 km)
    a_km = rec.entity("rendezvous/elements/a_km/ascender").array("Scalars:scalars")
    _, rr_, vv = _states(run0)
    a_vv = 1.0 / (2.0 / np.linalg.norm(rr_, axis=1) - np.sum(vv * vv, axis=1) / ctx.mu) / 1e3
    assert np.max(np.abs(a_km - a_vv)) < 1e-3
    # navigation error vs the series (float32)
    pos_t = rec.entity("rendezvous/navigation/position_m/t").array("Scalars:scalars")
    assert pos_t.shape == (len(s), 3)
    assert np.max(np.abs(pos_t[:, 0] - s["err_t_m"])) <= _f32_tol(s["err_t_m"])
    assert np.max(np.abs(pos_t[:, 1] - 3 * s["sigma_t_m"])) <= _f32_tol(3 * s["sigma_t_m"])
    # maneuver markers at the pre-burn truth: DOP853 (onboard model) from the last sample before the
    # burn; two-body over < 300 s differs by < 50 m (0.5 * 1e-3 m/s^2 of non-central gravity * 300^2)
    pos = np.asarray(rec.entity("rendezvous/mci/maneuvers").static["Points3D:positions"])
    t, r, v = _states(run0)
    man = [e for e in res["events"] if e["event"].startswith("maneuver_")]
    assert pos.shape == (4, 3)
    for e, pk in zip(man, pos):
        i = int(np.searchsorted(t, e["t_s"], side="right")) - 1
        tr = propagate(ctx.t0 + t[i], r[i], v[i], e["t_s"] - t[i], ctx.fa_onboard, method="dop853", rtol=1e-12,
                       atol=1e-6)
        assert np.linalg.norm(tr.r_mci_m[-1] - pk) < 50.0
    # every entity of the file recording of this run is in the live stream; same tracking arcs
    fpath = tmp_path / "file.rrd"
    R.write_rendezvous(fpath, recording_name="file", **rendezvous_run_kwargs(run0["cfg"], 0, None))
    frec = R.read_rrd(fpath)
    missing = sorted(set(frec) - set(rec) - {"/__properties"})
    assert not missing, missing
    n_arcs = len(frec.entity("rendezvous/mci/tracking").static["LineStrips3D:strips"])
    assert n_arcs > 0 and len(rec.entity("rendezvous/mci/tracking").static["LineStrips3D:strips"]) == n_arcs
    ev = rec.entity("rendezvous/events").columns["TextLog:text"]
    assert sum(str(x[0] if isinstance(x, list) else x).startswith("M") for x in ev) == 4
    assert any("run ok" in str(x) for x in ev)
    assert set(ELEMENT_COLUMNS) <= {p.split("/")[3] for p in rec if p.startswith("/rendezvous/elements/")}


def _states(run0):
    """(t_s, r, v) of run 0 from an observer (the series has no velocities)."""
    if "states" not in run0:
        obs = RecordingObserver()
        _fly(run0, obs)
        run0["states"] = obs.samples()
    return run0["states"]


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the --save server writes none
def test_stream_rendezvous_run_to_a_headless_viewer(run0, rerun_server, capsys):
    """Through the CLI: `lunarmc record --mission rendezvous --run 0 --connect URL`."""
    from lunarmc.cli import main

    url, stop = rerun_server
    assert main(["record", "--config", str(ROOT / "config" / "default.yaml"), "--mission", "rendezvous", "--run",
                 "0", "--connect", url]) == 0
    assert "run 0, live, ok" in capsys.readouterr().out
    out = stop()
    ref = run0["ref"]
    s = ref["series"]
    rec = R.read_rrd(out)
    assert rec.application_id == R.APP_RENDEZVOUS
    assert rec.entity("rendezvous/mci/vehicles/ascender").n_rows == len(s)
    lv = rec.entity("rendezvous/lvlh/ascender")
    assert lv.n_rows == len(s)
    p = lv.array("Points3D:positions")
    assert np.max(np.abs(p - s[LVLH].to_numpy())) <= _f32_tol(s[LVLH].to_numpy())
    assert len(rec.entity("rendezvous/mci/maneuvers").static["Points3D:positions"]) == 4
    assert len(rec.entity("rendezvous/mci/maneuver_dv").static["Arrows3D:vectors"]) == 4
    ev = [str(x) for x in rec.entity("rendezvous/events").columns["TextLog:text"]]
    assert any("run ok" in x and f"aim miss {ref['metrics']['aim_miss_m']:.1f} m" in x for x in ev), ev[-3:]

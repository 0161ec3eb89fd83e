"""`lunarmc record` end to end: the nominal rendezvous is flown, recorded with orbits, maneuvers,
tracking arcs and elements, and the file verifies and reads back."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lunarmc.cli import main
from lunarmc.recording import read_rrd

ROOT = Path(__file__).resolve().parents[1]


def test_record_rendezvous_nominal(tmp_path):
    out = tmp_path / "rv.rrd"
    rc = main(["record", "--config", str(ROOT / "config" / "default.yaml"), "--mission", "rendezvous",
               "--out", str(out)])
    assert rc == 0 and out.is_file()
    res = subprocess.run([str(Path(sys.executable).with_name("rerun")), "rrd", "verify", str(out)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    ents = set(read_rrd(out))
    for e in ("/rendezvous/mci/tracking", "/rendezvous/elements/a_km/ascender", "/rendezvous/lvlh/path"):
        assert any(x.startswith(e) for x in ents), (e, sorted(ents)[:40])


def test_tracking_arcs_follow_visibility():
    """Arcs from the recording helper start and end where the visibility kernel switches."""
    from lunarmc.config import load_config
    from lunarmc.recording.cli import _fly, _tracking_arcs
    from lunarmc.rendezvous.montecarlo import prepare_context

    cfg = load_config(ROOT / "config" / "default.yaml")
    _sc, res = _fly(cfg, "rendezvous", None, None)
    ctx = prepare_context(cfg)
    arcs = _tracking_arcs(ctx, res["series"])
    assert arcs, "no tracking arc over two days"
    span = res["series"]["t_s"].to_numpy()
    for a in arcs:
        assert span[0] <= a["t_aos"] < a["t_los"] <= span[-1]
    # the Moon hides the ascender for part of every orbit: no single arc covers the whole span
    assert max(a["t_los"] - a["t_aos"] for a in arcs) < 0.5 * (span[-1] - span[0])
    assert np.isfinite([a["t_aos"] for a in arcs]).all()


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the --save server writes none
def test_record_connect_streams_the_descent_while_it_flies(rerun_server):
    """`lunarmc record --mission descent --connect URL` flies the nominal step by step and streams
    every sample to the viewer (a headless `rerun --save` server stands in for it)."""
    from lunarmc import recording as R

    url, stop = rerun_server
    rc = main(["record", "--config", str(ROOT / "config" / "reference_problem.yaml"), "--mission", "descent",
               "--connect", url])
    assert rc == 0
    out = stop()
    rec = R.read_rrd(out)
    n = rec.entity("descent/local/lander").n_rows
    assert n > 500  # one sample per guidance step over the whole descent (~850)
    assert rec.entity("descent/events").n_rows == 6  # the six phase ends


def test_record_rendezvous_filter_run_has_navigation_and_exact_elements(tmp_path):
    """A filter run's file recording holds the OD error against its bounds (one row per
    navigation sample of the series) and elements from the exact states: the semi-major axis
    equals vis-viva on the series' positions and velocities (float64 scalars; 1e-9 relative
    covers the MCI -> MCE rotation round-off)."""
    from lunarmc.config import load_config
    from lunarmc.recording import verify_rrd
    from lunarmc.recording.cli import rendezvous_run_kwargs
    from lunarmc.rendezvous.montecarlo import prepare_context

    cfg_path = ROOT / "config" / "default.yaml"
    out = tmp_path / "rv_run.rrd"
    assert main(["record", "--config", str(cfg_path), "--mission", "rendezvous", "--run", "0", "--scenario",
                 "rendezvous_replan", "--out", str(out)]) == 0
    assert verify_rrd(out).returncode == 0
    rec = read_rrd(out)
    cfg = load_config(cfg_path)
    kw = rendezvous_run_kwargs(cfg, 0, "rendezvous_replan")
    nav = kw["nav_df"]
    assert nav is not None and len(nav) > 50
    assert rec.entity("rendezvous/navigation/nees").n_rows == len(nav)
    np.testing.assert_array_equal(rec.entity("rendezvous/navigation/nees").array("Scalars:scalars"),
                                  nav["nees"].to_numpy())
    s = kw["orbits"]["ascender"]
    r = np.linalg.norm(s[["x_mci_m", "y_mci_m", "z_mci_m"]].to_numpy(), axis=1)
    v = np.linalg.norm(s[["vx_mci_mps", "vy_mci_mps", "vz_mci_mps"]].to_numpy(), axis=1)
    mu = prepare_context(cfg).mu
    a_km = 1.0 / (2.0 / r - v * v / mu) / 1e3
    got = rec.entity("rendezvous/elements/a_km/ascender").array("Scalars:scalars")
    np.testing.assert_allclose(got, a_km, rtol=1e-9)

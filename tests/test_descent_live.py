"""A descent flown cycle by cycle with an observer (``lunarmc record --connect``) is the same run
as the one-call kernel and the Monte Carlo table, and it reaches a viewer while it flies.

Reference: the one-call kernel ``run_descent`` (and the runner's batch path) on the same
inputs; the comparisons are exact (bit for bit): the stepped flight calls the very kernels
the one-call flight is made of, in the same order, on the same buffers.
"""

from __future__ import annotations

import numpy as np
import pytest

from lunarmc.core import descent as kd
from lunarmc.descent import montecarlo as mc
from lunarmc.descent import simulate as sim
from lunarmc.descent.live import DescentObserver
from lunarmc.mc import runner

from conftest import load_cfg
from test_descent_montecarlo import _small_terrain


class Collect(DescentObserver):
    def __init__(self):
        self.rows_seen = []
        self.ends = []
        self.nav = []

    def rows(self, rows, gs):
        self.rows_seen.append(rows)
        self.gs = gs.copy()

    def phase_end(self, phase, ev_row, tel_s):
        self.ends.append((phase, ev_row, tel_s))

    def navigation(self, row):
        self.nav.append(row)

    @property
    def all_rows(self):
        return np.vstack(self.rows_seen)


def test_stepwise_flight_is_the_kernel_flight(ref_setup):
    a = sim.simulate(ref_setup, record_every=1)
    obs = Collect()
    b = sim.simulate(ref_setup, record_every=1, observer=obs)
    assert a.status == b.status == "ok"
    np.testing.assert_array_equal(a.rows, b.rows)
    np.testing.assert_array_equal(a.ev, b.ev)
    np.testing.assert_array_equal(a.info, b.info)
    np.testing.assert_array_equal(a.gs, b.gs)
    # the observer saw every row once, in order, and the six phase ends at their times
    np.testing.assert_array_equal(obs.all_rows, a.rows)
    assert [p for p, _, _ in obs.ends] == list(range(kd.N_PHASES))
    np.testing.assert_array_equal([t for _, _, t in obs.ends], a.ev[:, kd.E_T1] - a.t0_tdb_s)


@pytest.fixture(scope="module")
def mc_cfg():
    cfg = load_cfg("default.yaml")
    terrain = _small_terrain()
    for sc in runner.scenarios(cfg):
        if sc.mission == "descent":
            mc.cached_setup(runner.scenario_config(cfg, sc), terrain=terrain)
    yield cfg
    mc.clear_cache()


@pytest.mark.parametrize("scenario, run", [("descent_dispersed", 7), ("descent_filter", 1)])
def test_monte_carlo_run_with_observer_is_the_table_run(mc_cfg, scenario, run):
    sc = runner.get_scenario(mc_cfg, scenario)
    t_plain, r_plain, _ = runner.run_runs(mc_cfg, sc, [run], progress=False)
    obs = Collect()
    t_obs, r_obs, _ = runner.run_runs(mc_cfg, sc, [run], progress=False, observer=obs)
    assert t_plain.equals(t_obs)
    assert r_plain[0]["series"].equals(r_obs[0]["series"])
    assert r_plain[0]["events"] == r_obs[0]["events"]
    # the decimated series is a subset of the observed rows, with the same values
    seen = mc.series_columns(mc.cached_setup(runner.scenario_config(mc_cfg, sc)), obs.all_rows, obs.gs)
    s = r_obs[0]["series"]
    idx = np.searchsorted(seen["t_s"], s["t_s"].to_numpy())
    np.testing.assert_array_equal(seen["t_s"][idx], s["t_s"].to_numpy())
    for c in ("east_m", "north_m", "up_m", "height_m", "mass_kg", "thrust_up_n"):
        np.testing.assert_array_equal(seen[c][idx], s[c].to_numpy())
    if sc.navigation == "filter":
        assert len(obs.nav) > 100
        assert {"err_east_m", "sigma_east_m", "nees"} <= set(obs.nav[0])
    else:
        assert obs.nav == []



@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the --save server writes none
def test_record_connect_streams_a_monte_carlo_run_while_it_flies(mc_cfg, rerun_server):
    """`lunarmc record --run N --scenario descent_filter --connect URL` streams Monte Carlo run N
    (filter in the loop) as it flies: every trajectory row, the navigation error against its
    bounds, the phase ends; the streamed heights are the run's series heights."""
    from lunarmc.cli import main
    from lunarmc.recording import read_rrd

    from conftest import ROOT

    url, stop = rerun_server
    rc = main(["record", "--config", str(ROOT / "config" / "default.yaml"), "--mission", "descent", "--run", "1",
               "--scenario", "descent_filter", "--connect", url])
    assert rc == 0
    rec = read_rrd(stop())
    sc = runner.get_scenario(mc_cfg, "descent_filter")
    obs = Collect()
    _t, res, _ = runner.run_runs(mc_cfg, sc, [1], progress=False, observer=obs)
    n_rows = obs.all_rows.shape[0]
    assert rec.entity("descent/local/lander").n_rows == n_rows
    height = rec.entity("descent/series/height_m")
    assert height.n_rows == n_rows
    s = res[0]["series"]
    t_live = height.seconds()
    idx = np.searchsorted(t_live, s["t_s"].to_numpy() - 1e-6)
    np.testing.assert_allclose(t_live[idx], s["t_s"].to_numpy(), rtol=0, atol=1e-6)  # timeline in integer ns
    # float64 scalars; streamed row by row, the MCI->PA rotation rounds differently from the
    # batch over the whole series: 1 ulp of a 1.74e6 m radius is 2.3e-10 m
    np.testing.assert_allclose(height.array("Scalars:scalars")[idx], s["height_m"].to_numpy(), rtol=0, atol=1e-8)
    assert rec.entity("descent/nav/east_m/error").n_rows == len(obs.nav)
    assert rec.entity("descent/local/nav_covariance").n_rows > 0
    assert rec.entity("descent/events").n_rows >= 6

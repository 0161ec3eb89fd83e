"""Error-source ranking (lunarmc.analysis.ranking) and the toy missions (lunarmc.mc.toy).

References: the analytic Sobol' indices of the Ishigami function (Saltelli et al. 2008) and of
a linear model with independent inputs (S_i = c_i^2 sigma_i^2 / sum c^2 sigma^2); exact
one-at-a-time effects c_i k sigma_i of the linear toy; SALib's own delta estimator
(calc_delta) as a second implementation; the closed-form Riemann sum of the free-space STM.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from lunarmc.analysis import ranking as R
from lunarmc.mc.dispersions import parse_error_sources
from lunarmc.mc.samplers import one_at_a_time_cases, sample_inputs, saltelli_design
from lunarmc.mc.toy import (LINEAR_COEFFICIENTS_Y, LINEAR_COEFFICIENTS_Z, LINEAR_OFFSET_M, TOY_MISSIONS,
                            ishigami_analytic, ishigami_y)
from lunarmc.tables import read_table

BASE_SEED = 20240607
ANALYTIC = ishigami_analytic()


def _sources(name):
    return parse_error_sources(TOY_MISSIONS[name].default_sources(), f"toy.{name}")


def _run(name, inputs_df, cfg=None):
    """Run a toy over an inputs table the way the runner will (row dict -> run_one)."""
    toy = TOY_MISSIONS[name]
    ctx = toy.prepare(cfg or {})
    out = [toy.run_one(ctx, int(r["run_id"]), r, None) for r in inputs_df.to_dict("records")]
    df = pd.DataFrame({m: [o["metrics"][m] for o in out] for m in toy.METRICS})
    df["status"] = [o["status"] for o in out]
    df["reason"] = [o["reason"] for o in out]
    return df


# ============================================================================ toys
def test_toy_interface_and_values():
    for name, toy in TOY_MISSIONS.items():
        srcs = _sources(name)
        assert set(toy.METRICS) and all(isinstance(u, str) for u in toy.METRICS.values())
        df = sample_inputs(srcs, range(3), BASE_SEED, name)
        res = _run(name, df)
        assert list(res["status"]) == ["ok"] * 3
    # Ishigami at points with hand-computed values: y(pi/2, pi/2, 1) = 1 + 7 + 0.1
    ctx = TOY_MISSIONS["ishigami"].prepare({})
    r = TOY_MISSIONS["ishigami"].run_one(ctx, 0, {"x1": math.pi / 2, "x2": math.pi / 2, "x3": 1.0}, None)
    assert r["metrics"]["y"] == pytest.approx(8.1, abs=1e-14)
    assert ishigami_y(0.0, 0.0, 2.0) == 0.0
    # the brief's values of the analytic indices (4 decimals)
    assert [round(ANALYTIC["S1"][k], 4) for k in ("x1", "x2", "x3")] == [0.3139, 0.4424, 0.0]
    assert [round(ANALYTIC["ST"][k], 4) for k in ("x1", "x2", "x3")] == [0.5576, 0.4424, 0.2437]


def test_toy_config_errors_and_failures():
    lin = TOY_MISSIONS["linear"]
    with pytest.raises(ValueError, match="toy.linear.bogus"):
        lin.prepare({"toy": {"linear": {"bogus": 1}}})
    with pytest.raises(ValueError, match="toy.linear.coefficients_y.q"):
        lin.prepare({"toy": {"linear": {"coefficients_y": {"q": 1.0}}}})
    with pytest.raises(ValueError, match="toy.ishigami.a"):
        TOY_MISSIONS["ishigami"].prepare({"toy": {"ishigami": {"a": "seven"}}})
    with pytest.raises(ValueError, match="'c'"):
        lin.run_one(lin.prepare({}), 0, {"a": 0.0, "b.u_mps": 0.0, "b.v_mps": 0.0, "offset_model": False}, None)
    # y ~ N(20.75 m, 3.9 m): a run above the threshold fails with a reason and NaN metrics, the others are ok
    df = sample_inputs(_sources("linear"), range(200), BASE_SEED, "linear")
    res = _run("linear", df, {"toy": {"linear": {"fail_above_m": 24.0}}})
    failed = res["status"] == "failed"
    assert 0 < failed.sum() < len(res)
    assert set(res.loc[failed, "reason"]) == {"constraint_missed"}
    assert res.loc[failed, "y"].isna().all() and res.loc[~failed, "y"].le(24.0).all()


# ============================================================================ Sobol'
# Sobol': the analytic indices must lie inside SALib's 95 % bootstrap intervals as they are
# (no widening). Over 12 other base seeds (N = 1024, 120 indices) the largest
# |estimate - analytic| was 0.37 of the half-width: the bootstrap, which assumes iid rows,
# is conservative for the scrambled Sobol' design. The half-widths are checked to be < 0.1,
# so the test can fail: a wrong index (S1 and ST swapped, the x1-x3 interaction lost:
# ST1 - S1 = 0.24) lies far outside.
# RBD-FAST (given data, random sample): its bias correction (Tissot & Prieur 2012) is
# approximate; at this test's seed x2 is 1.07 half-widths off, hence a stated widening of 1.5.
WIDEN = 1.5


def _check_within(S, analytic_s1, analytic_st):
    for r in S.itertuples():
        for key, ref in (("S1", analytic_s1[r.name]), ("ST", analytic_st[r.name])):
            val, half = getattr(r, key), getattr(r, f"{key}_conf")
            assert 0.0 < half < 0.1, (r.name, key, half)
            assert abs(val - ref) <= half, (r.name, key, val, ref, half)


def _ishigami_saltelli(n_base, group_by):
    srcs = _sources("ishigami")
    design, problem = saltelli_design(srcs, n_base, BASE_SEED, "ishigami", group_by=group_by)
    res = _run("ishigami", design)
    return srcs, problem, design, res


def test_ishigami_sobol_indices_within_bootstrap_intervals():
    _srcs, problem, design, res = _ishigami_saltelli(1024, "source")
    S = R.sobol_indices(problem, res[["y"]].assign(run_id=design["run_id"]), num_resamples=200, seed=1)
    assert list(S.columns) == R.SOBOL_COLUMNS
    assert list(S["name"]) == ["x1", "x2", "x3"] and set(S["n_base"]) == {1024}
    _check_within(S, ANALYTIC["S1"], ANALYTIC["ST"])
    # deterministic bootstrap for a fixed seed
    S2 = R.sobol_indices(problem, res["y"].to_numpy(), metrics="y", num_resamples=200, seed=1)
    np.testing.assert_array_equal(S["S1_conf"].to_numpy(), S2["S1_conf"].to_numpy())


def test_ishigami_sobol_grouped_by_ranking_group():
    # groups x1_x3 = {x1, x3} and x2: closed index S1 = ST = (V1 + V13) / V = 0.5576
    _srcs, problem, _design, res = _ishigami_saltelli(1024, "group")
    S = R.sobol_indices(problem, res["y"].to_numpy(), metrics="y", num_resamples=200, seed=2)
    assert sorted(S["name"]) == ["x1_x3", "x2"]
    _check_within(S, ANALYTIC["S1_group"], ANALYTIC["ST_group"])


def test_sobol_failed_blocks_and_constant_output():
    srcs, problem, _design, res = _ishigami_saltelli(256, "source")
    y = res["y"].to_numpy().copy()
    step = 3 + 2
    y[[0, 3, 7 * step + 1, 100 * step + 4]] = np.nan  # blocks 0, 7, 100
    S = R.sobol_indices(problem, y, metrics="y", num_resamples=50, seed=3)
    assert set(S["n_dropped"]) == {3} and set(S["n_base"]) == {253}
    # same as SALib on the design with those three blocks removed by hand
    from SALib.analyze import sobol
    keep = np.setdiff1d(np.arange(256), [0, 7, 100])
    ref = sobol.analyze(problem, res["y"].to_numpy().reshape(256, step)[keep].ravel(), calc_second_order=False,
                        num_resamples=50, seed=R._salib_seed(3))
    np.testing.assert_allclose(S["S1"], ref["S1"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(S["ST_conf"], ref["ST_conf"], rtol=0, atol=1e-15)
    const = R.sobol_indices(problem, np.full(256 * step, 2.5), metrics="y")
    assert (const["S1"] == 0).all() and const["note"].str.contains("constant output").all()
    with pytest.raises(ValueError, match="multiple of 5"):
        R.sobol_indices(problem, y[:-1], metrics="y")


# ============================================================================ given data
def test_plischke_delta_matches_salib_calc_delta():
    from SALib.analyze.delta import calc_delta

    rng = np.random.default_rng(5)
    for n in (150, 1200):
        x = rng.uniform(-np.pi, np.pi, (n, 3))
        y = ishigami_y(*x.T)
        r = rng.integers(n, size=n)  # a bootstrap resample, with ties in x
        m = R.delta_classes(n)
        grid = np.linspace(y.min(), y.max(), 100)
        for j in range(3):
            # same formula, different summation order of the KDE: agreement to rounding
            assert R.plischke_delta(x[r, j], y[r], m, grid) == pytest.approx(calc_delta(y[r], grid, x[r, j], m),
                                                                             abs=1e-12)


def test_given_data_indices_rank_ishigami():
    srcs = _sources("ishigami")
    X = sample_inputs(srcs, range(4000), BASE_SEED, "ishigami", method="random")
    X["y"] = _run("ishigami", X)["y"]
    delta = R.given_data_indices(X, "y", "delta", seed=4, num_resamples=20, sources=srcs).set_index("name")
    rbd = R.given_data_indices(X, "y", "rbd_fast", seed=4, num_resamples=50, sources=srcs).set_index("name")
    for df in (delta, rbd):
        assert min(df.at["x1", "index"], df.at["x2", "index"]) > df.at["x3", "index"]
        assert (df["n"] == 4000).all() and (df["n_dropped"] == 0).all()
    # RBD-FAST estimates the first-order index: analytic S1 within the (widened) interval
    for k in ("x1", "x2", "x3"):
        assert abs(rbd.at[k, "index"] - ANALYTIC["S1"][k]) <= WIDEN * rbd.at[k, "conf"], k


def test_given_data_constant_columns_and_failed_runs():
    srcs = _sources("ishigami")
    X = sample_inputs(srcs, range(600), BASE_SEED, "ishigami")
    X["y"] = _run("ishigami", X)["y"]
    X["k"] = 3.0  # an input that did not vary
    bad = [2, 50, 51, 400]
    X.loc[bad, "y"] = np.nan
    cols = ["x1", "x2", "x3", "k"]
    for method in ("delta", "rbd_fast"):
        G = R.given_data_indices(X, "y", method, seed=6, num_resamples=10, columns=cols).set_index("name")
        assert G.at["k", "index"] == 0.0 and G.at["k", "index_upper"] == 0.0
        assert "constant input" in G.at["k", "note"]
        assert (G["n_dropped"] == len(bad)).all() and (G["n"] == 600 - len(bad)).all()
        clean = X.drop(index=bad).reset_index(drop=True)
        ref = R.given_data_indices(clean, "y", method, seed=6, num_resamples=10, columns=cols[:3]).set_index("name")
        np.testing.assert_allclose(G.loc[cols[:3], "index"], ref["index"], rtol=0, atol=1e-14)
    few = R.given_data_indices(X.iloc[:30], "y", "delta", columns=cols[:3])
    assert few["index"].isna().all() and few["note"].str.contains("valid runs").all()


def test_given_data_grouped_linear_toy():
    # linear model, independent normal inputs: S_i = c_i^2 s_i^2 / V; group b: S_b = S_u + S_v exactly
    # (RBD-FAST intervals widened by WIDEN as above)
    spec = TOY_MISSIONS["linear"].default_sources()
    srcs = parse_error_sources(spec, "toy.linear")
    sig = {"a": 2.0, "b.u_mps": 0.5, "b.v_mps": 1.5, "c": 0.1}
    part = {c: (LINEAR_COEFFICIENTS_Y[c] * s) ** 2 for c, s in sig.items()}
    V = sum(part.values())
    expected = {"a": part["a"] / V, "b": (part["b.u_mps"] + part["b.v_mps"]) / V, "c": part["c"] / V}
    X = sample_inputs(srcs, range(3000), BASE_SEED, "linear")
    X = pd.concat([X, _run("linear", X)[["y", "z"]]], axis=1)
    cols = R.given_data_indices(X, ["y", "z"], "rbd_fast", seed=7, num_resamples=50, sources=srcs)
    by_src = R.given_data_indices(X, ["y", "z"], "rbd_fast", seed=7, num_resamples=50, sources=srcs,
                                  group_by="source")
    g = by_src[by_src.metric == "y"].set_index("name")
    c = cols[cols.metric == "y"].set_index("name")
    assert g.at["b", "members"] == "b.u_mps,b.v_mps" and "sum over 2" in g.at["b", "note"]
    assert g.at["b", "index"] == pytest.approx(c.at["b.u_mps", "index"] + c.at["b.v_mps", "index"], abs=1e-15)
    for k, ref in expected.items():
        assert abs(g.at[k, "index"] - ref) <= WIDEN * g.at[k, "conf"], (k, g.at[k, "index"], ref)
    assert "offset_model" not in g.index  # a switch is no sampled input
    # delta aggregates by max (monotone lower bound)
    d = R.given_data_indices(X, "y", "delta", seed=7, num_resamples=5, sources=srcs, group_by="group")
    dc = R.given_data_indices(X, "y", "delta", seed=7, num_resamples=5, sources=srcs).set_index("name")
    vel = d.set_index("name").loc["velocity"]
    assert vel["index"] == pytest.approx(max(dc.at["b.u_mps", "index"], dc.at["b.v_mps", "index"]), abs=1e-15)
    assert "max over 2" in vel["note"]


# ============================================================================ one at a time
def _linear_oat(k_sigma=3.0, fail_case=None):
    srcs = _sources("linear")
    cases = one_at_a_time_cases(srcs, k_sigma=k_sigma)
    rows = []
    for case in cases:
        df = sample_inputs(case.sources, [0], BASE_SEED, "linear")
        res = _run("linear", df).iloc[0].to_dict()
        res["case"] = case.label
        if case.label == fail_case:
            res.update(status="failed", reason="crash", y=np.nan, z=np.nan)
        rows.append(res)
    return srcs, cases, pd.DataFrame(rows)


def test_oat_linear_toy_exact():
    k = 3.0
    _srcs, cases, results = _linear_oat(k)
    oat = R.one_at_a_time(results, cases, {"y": "m", "z": "m/s"})
    assert list(oat.columns) == R.OAT_COLUMNS
    sig = {"a": 2.0, "b.u_mps": 0.5, "b.v_mps": 1.5, "c": 0.1}
    for metric, coef in (("y", LINEAR_COEFFICIENTS_Y), ("z", LINEAR_COEFFICIENTS_Z)):
        sub = oat[oat.metric == metric].set_index("case")
        for col, s in sig.items():
            for sign, d in (("+", 1), ("-", -1)):
                row = sub.loc[f"{col}:{sign}3sigma"]
                # floating point: y = sum c x with |c x| <= 20: rounding ~1e-14 at most
                assert row["effect"] == pytest.approx(d * coef[col] * k * s, rel=1e-12, abs=1e-12), (metric, col, sign)
                assert row["half_range"] == pytest.approx(coef[col] * k * s, rel=1e-12, abs=1e-12)
                assert row["pair_sign"] == np.sign(coef[col]) and row["k_sigma"] == k
        on = sub.loc["offset_model:on"]
        assert on["effect"] == pytest.approx(LINEAR_OFFSET_M if metric == "y" else 0.0, abs=1e-12)
        assert math.isnan(on["half_range"]) and on["direction"] == 0
        # ranks follow |effect|
        ordered = sub.sort_values("rank")
        assert np.all(np.diff(ordered["effect"].abs().to_numpy()) <= 1e-12)
        assert ordered["rank"].iloc[0] == 1
    # nominal: every input at its mean (c = 1 s), the switch off
    np.testing.assert_allclose(oat.loc[oat.metric == "y", "nominal"], LINEAR_COEFFICIENTS_Y["c"] * 1.0, rtol=1e-15)


def test_oat_errors_and_failed_case():
    _srcs, cases, results = _linear_oat(fail_case="a:+3sigma")
    oat = R.one_at_a_time(results, cases, ["y"])
    row = oat.set_index("case").loc["a:+3sigma"]
    assert math.isnan(row["effect"]) and row["status"] == "failed" and row["rank"] == len(oat)
    with pytest.raises(ValueError, match="lack the cases"):
        R.one_at_a_time(results.iloc[1:], cases, ["y"])
    with pytest.raises(ValueError, match="more than once"):
        R.one_at_a_time(pd.concat([results, results.iloc[:1]]), cases, ["y"])
    bad = results.copy()
    bad.loc[bad.case == "nominal", "status"] = "failed"
    with pytest.raises(ValueError, match="baseline"):
        R.one_at_a_time(bad, cases, ["y"])
    with pytest.raises(ValueError, match="column 'w'"):
        R.one_at_a_time(results, cases, ["w"])


# ============================================================================ table
def test_ranking_table_and_files(tmp_path):
    srcs, cases, results = _linear_oat()
    oat = R.one_at_a_time(results, cases, {"y": "m", "z": "m/s"})
    X = sample_inputs(srcs, range(800), BASE_SEED, "linear")
    X = pd.concat([X, _run("linear", X)[["y", "z"]]], axis=1)
    gd = R.given_data_indices(X, ["y", "z"], "rbd_fast", seed=1, num_resamples=20, sources=srcs, group_by="source")
    gg = R.given_data_indices(X, "y", "rbd_fast", seed=1, num_resamples=20, sources=srcs, group_by="group")
    table = R.ranking_table(oat=oat, given_data=[gd, gg], sources=srcs)
    assert list(table.columns) == R.RANKING_COLUMNS
    assert set(table["method"]) == {"oat", "rbd_fast"}
    # one oat row per source and metric, effect = signed largest effect; rank by |effect|
    oy = table[(table.method == "oat") & (table.metric == "y")].set_index("source")
    assert sorted(oy.index) == ["a", "b", "c", "offset_model"]
    assert oy.at["b", "effect"] == pytest.approx(-3.0 * 3 * 0.5, abs=1e-12)  # b.u at +3 sigma
    assert oy.at["b", "group"] == "velocity"
    assert list(oy.sort_values("rank").index) == ["a", "c", "b", "offset_model"]  # |9|, |6|, |4.5|, 0.75
    for (_m, _meth), grp in table.groupby(["metric", "method"]):
        score = grp["effect"].abs() if _meth == "oat" else grp["index"]
        assert (score.rank(ascending=False, method="min", na_option="bottom").astype(int) == grp["rank"]).all()
    grp_rows = table[table.source == R.ALL_SOURCES]
    assert set(grp_rows["group"]) >= {"position", "velocity", "timing"}
    ok = table[table.method == "rbd_fast"]
    assert ok["interval"].str.match(r"^\[.*, .*\]$").all()
    pq_path, csv_path = R.write_ranking(table, tmp_path / "rank", metadata={"base_seed": BASE_SEED})
    back, meta = read_table(pq_path)
    assert list(back.columns) == R.RANKING_COLUMNS and len(back) == len(table)
    assert meta["units"]["index"] == "1" and meta["metric_units"] == {"y": "m", "z": "m/s"}
    assert meta["base_seed"] == BASE_SEED
    csv = pd.read_csv(csv_path, keep_default_na=False, na_values=[""])
    assert list(csv.columns) == R.RANKING_COLUMNS
    np.testing.assert_array_equal(csv["rank"].to_numpy(), table["rank"].to_numpy())
    with pytest.raises(ValueError, match="expected columns"):
        R.write_ranking(table.drop(columns=["rank"]), tmp_path)


def test_ranking_table_sobol_rows_and_names():
    srcs, problem, _design, res = _ishigami_saltelli(128, "group")
    S = R.sobol_indices(problem, res["y"].to_numpy(), metrics="y", num_resamples=20)
    t = R.ranking_table(sobol=S, sources=srcs)
    assert set(t["method"]) == {"sobol_S1", "sobol_ST"} and len(t) == 4
    # group x1_x3 is no source: a group row; group x2 is also the source x2
    assert set(zip(t["source"], t["group"])) == {("*", "x1_x3"), ("x2", "x2")}
    with pytest.raises(ValueError, match="no source"):
        R.ranking_table(sobol=S.assign(name="nope"), sources=srcs)

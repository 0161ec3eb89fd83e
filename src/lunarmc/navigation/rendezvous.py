"""``lunarmc rendezvous plan --navigation filter``: the plan flown with ground OD in the loop.

:func:`run_plan_navigated` solves the plan exactly as :func:`lunarmc.rendezvous.simulate.run_plan`
(which writes ``plan.json``), then flies it once in the truth model with navigation in the
loop (:func:`lunarmc.rendezvous.montecarlo.simulate_run`): nominal insertion and exact
maneuver execution (every dispersion at its nominal value) so that the only errors are
the tracking noise and biases (drawn from the study seed) and the truth/onboard model
difference; maneuver 1 as planned; orbit determination from the tracking arcs and
re-planning before maneuvers 2, 3 and 4. The nominal plan of the loop is re-solved in the
onboard model at the arguments of latitude of the plan (optimised or configured).

Outputs in ``out_dir``:

* ``plan.json``: the plan of ``run_plan`` plus a ``navigation`` block (OD error, 3-sigma
  and NEES before maneuvers 2-4, re-planned maneuvers, the navigated aim-point miss,
  NIS, settings, models);
* ``navigation.parquet``: time series (``t_s`` s after insertion) of the OD error
  (estimate - truth) and its 1-sigma and 3-sigma in the vehicle's RTN (``err_r_m``,
  ``sigma_r_m``, ``sigma3_r_m``, ... ``err_vn_mps``), and the NEES;
* ``navigation_consistency.png``: errors against the +/- 3-sigma envelopes and the NEES
  against its chi-square(6) 95 % bounds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["run_plan_navigated", "consistency_figure", "NAV_SCENARIO_KEY"]

#: Seed key of the navigated plan's random stream (tracking noise).
NAV_SCENARIO_KEY = "rendezvous/plan_navigated"

_COMPONENTS = (("r_m", "radial", "m"), ("t_m", "along-track", "m"), ("n_m", "cross-track", "m"),
               ("vr_mps", "radial velocity", "m/s"), ("vt_mps", "along-track velocity", "m/s"),
               ("vn_mps", "cross-track velocity", "m/s"))


def consistency_figure(nav: pd.DataFrame, path, events=None, n_sigma: float = 3.0):
    """|Error| against the ``n_sigma`` envelope per RTN component, and NEES against chi-square(6).

    Parameters
    ----------
    nav : DataFrame
        ``t_s`` and ``err_<k>`` / ``sigma_<k>`` (1-sigma) columns of :data:`_COMPONENTS`,
        and ``nees``.
    path : path-like
        Output image.
    events : list of dict, optional
        ``t_s`` and ``event`` (vertical lines).
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from scipy.stats import chi2

    fig = Figure(figsize=(12, 10), constrained_layout=True)
    gs = fig.add_gridspec(4, 2)
    t_h = nav["t_s"].to_numpy() / 3600.0
    axs = []
    for i, (k, label, unit) in enumerate(_COMPONENTS):
        ax = fig.add_subplot(gs[i % 3, i // 3])
        axs.append(ax)
        e = np.abs(nav[f"err_{k}"].to_numpy())
        s = n_sigma * nav[f"sigma_{k}"].to_numpy()
        ax.fill_between(t_h, 0.0, s, color="0.85", label=f"{n_sigma:g} sigma")
        ax.semilogy(t_h, e, lw=0.7, color="tab:blue", label="|error|")
        finite = e[np.isfinite(e) & (e > 0)]
        if finite.size:
            ax.set_ylim(max(np.percentile(finite, 1) / 3.0, 1e-9), max(np.nanmax(s), finite.max()) * 2.0)
        ax.set_ylabel(f"{label} [{unit}]")
        if i % 3 == 0:
            ax.set_title("position (RTN)" if i == 0 else "velocity (RTN)")
    axs[0].legend(loc="lower right", fontsize=8)
    ax = fig.add_subplot(gs[3, :])
    ne = nav["nees"].to_numpy()
    ax.semilogy(t_h, ne, lw=0.8, color="tab:red", label="NEES (position + velocity)")
    lo, hi = chi2.ppf([0.025, 0.975], 6)
    ax.axhline(lo, color="0.4", ls="--", lw=0.8, label="chi-square(6) 95 % bounds")
    ax.axhline(hi, color="0.4", ls="--", lw=0.8)
    ax.set_xlabel("time after insertion [h]")
    ax.set_ylabel("NEES")
    ax.legend(loc="upper right", fontsize=8)
    for ev in events or []:
        if str(ev.get("event", "")).startswith("maneuver"):
            for a in axs + [ax]:
                a.axvline(float(ev["t_s"]) / 3600.0, color="tab:green", lw=0.6, alpha=0.6)
    fig.suptitle("Ground orbit determination: error against the filter's 3-sigma envelope")
    from lunarmc.io import save_figure

    save_figure(fig, path, dpi=110)
    return Path(path)


def run_plan_navigated(cfg: dict, out_dir) -> dict:
    """Plan (as ``run_plan``) and fly it once with orbit determination in the loop.

    Parameters
    ----------
    cfg : dict
        Validated study config.
    out_dir : path-like
        Output folder (created): ``plan.json``, ``navigation.parquet``,
        ``navigation_consistency.png``.

    Returns
    -------
    dict
        The plan (JSON types) with its ``navigation`` block.

    Raises
    ------
    ConfigError
        Invalid ``rendezvous`` section or orbit-determination settings.
    RuntimeError
        The plan does not converge, or the navigated flight fails (the reason is given).
    """
    from lunarmc import tables
    from lunarmc.mc.seeding import run_seed_int, seed_sequence_from_seed
    from lunarmc.rendezvous import montecarlo as M
    from lunarmc.io import begin_outputs, write_json
    from lunarmc.rendezvous.simulate import _jsonable, solve_plan

    plan = solve_plan(cfg)
    u_deg = [float(m["u_deg"]) for m in plan["maneuvers"]]
    srcs = M.sources(cfg)
    ctx = M.prepare_context(cfg, "filter", srcs, u_deg=u_deg)
    seed = run_seed_int(int(cfg["study"]["seed"]), NAV_SCENARIO_KEY, 0)
    res = M.simulate_run(ctx, {}, seed_sequence_from_seed(seed), srcs, navigation="filter", keep_details=True)
    if res["status"] != "ok":
        raise RuntimeError(f"navigated rendezvous flight failed: {res['reason']}")
    series = res["series"]
    nav = series[["t_s"] + [c for c in series.columns if c.startswith(("err_", "sigma_"))] + ["nees"]]
    nav = nav[np.isfinite(nav["nees"].to_numpy())].reset_index(drop=True).copy()
    for k, _, _ in _COMPONENTS:
        nav[f"sigma3_{k}"] = 3.0 * nav[f"sigma_{k}"]
    units = {"t_s": "s", "nees": "1"}
    for c in nav.columns:
        if c.endswith("_m"):
            units[c] = "m"
        elif c.endswith("_mps"):
            units[c] = "m/s"
    out = begin_outputs(out_dir, ["navigation.parquet", "navigation_consistency.png"], marker="plan.json")
    tables.write_table(nav, out / "navigation.parquet", units=units,
                       metadata=tables.provenance(cfg, mission="rendezvous", scenario="plan_navigated", seed=seed,
                                                  frame="RTN of the true vehicle state; error = estimate - truth",
                                                  n_sigma=3))
    fig = consistency_figure(nav, out / "navigation_consistency.png", res["events"])
    m = res["metrics"]
    det = res["details"]
    od = {}
    for name in ("m2", "m3", "m4"):
        od[name] = {"pos_err_m": m.get(f"od_pos_err_m_before_{name}"), "pos_3sigma_m": m.get(f"od_pos_3sigma_m_before_{name}"),
                    "vel_err_mps": m.get(f"od_vel_err_mps_before_{name}"), "nees": m.get(f"od_nees_before_{name}"),
                    "t_tdb_s": det["od"].get(name, {}).get("t_tdb_s")}
    from dataclasses import asdict

    block = {
        "mode": "filter",
        "seed": seed,
        "inputs": "nominal insertion and execution; tracking noise and biases drawn from the seed",
        "od_before_maneuver": od,
        "nis_mean": m.get("od_nis_mean"),
        "maneuvers_executed": [{"index": k + 1, "t_tdb_s": det["t_exec"][k], "dv_mci_mps": det["dv_exec_mci"][k],
                                "dv_mps": float(np.linalg.norm(det["dv_exec_mci"][k]))} for k in range(4)],
        "replans": det["plans"],
        "aim_miss": {"along_km": m["aim_along_m"] / 1e3, "radial_km": m["aim_radial_m"] / 1e3,
                     "cross_km": m["aim_cross_m"] / 1e3, "time_s": m["aim_time_s"], "position_m": m["aim_miss_m"],
                     "a_m": m["aim_da_m"], "ex": m["aim_dex"], "ey": m["aim_dey"],
                     "i_deg": math.degrees(m["aim_di_rad"]), "raan_deg": math.degrees(m["aim_draan_rad"]),
                     "u_deg": math.degrees(m["aim_du_rad"])},
        "total_dv_mps": m["total_dv_mps"],
        "window_ok": m["window_ok"],
        "window_violations": det["window_violations"],
        "tracking": {k: v for k, v in asdict(ctx.tracking).items()},
        "orbit_determination": asdict(ctx.od),
        "models": {"truth": M._truth_model(ctx, srcs, {})[2], "onboard": ctx.scenario.models},
        "nominal_plan_onboard": {"dv_rtn_mps": ctx.nominal.dv_rtn.tolist(),
                                 "u_deg": np.degrees(ctx.nominal.u_rad).tolist(),
                                 "total_dv_mps": ctx.nominal.total_dv_mps},
        "files": ["navigation.parquet", fig.name],
    }
    plan["navigation"] = _jsonable(block)
    write_json(out / "plan.json", plan)  # last: the marker of a complete output
    return plan

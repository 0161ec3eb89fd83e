"""Force-model ranking by omission: which perturbations matter, in what order, by how much.

For every perturbation of the truth model (gravity above the onboard degree, Earth, Sun,
Jupiter, SRP, relativity, solid tide, exosphere drag) and for the numerical error of the
solution itself (the truth integrator and the guidance cycle at their configured steps
against a 10x finer reference), the effect of *leaving it out* is measured by propagation,
two ways, for each mission:

``omission_open_loop``
    the reference flight's commands (descent: the thrust vector per guidance step as the
    closed loop flew it; rendezvous: the finite burns as the truth flew them) replayed with
    the perturbation removed from the truth, guidance frozen: the effect on the trajectory
    (:mod:`lunarmc.descent.omission`, :mod:`lunarmc.rendezvous.omission`, kernels
    :mod:`lunarmc.core.replay`).
``omission_closed_loop``
    guidance, navigation and re-planning running, the onboard model lacking the
    perturbation: ``effect = metric(truth, onboard as configured) - metric(truth, onboard as
    configured plus the perturbation)``. A perturbation the onboard model already has gives
    two identical runs and an effect of exactly 0. ``gravity_field_truncation``: the onboard
    field at its degree against the truth's field; ``integrator_step`` / ``guidance_cycle``:
    the configured steps against 10x finer.

Rows (one per source, metric and method) carry the columns of the ranking table plus
``unit``, ``peak_accel_mps2`` (largest acceleration of the term along the nominal trajectory;
a third body's is its tidal term, direct minus indirect, which is what acts on a
Moon-centred trajectory), ``status`` (``computed``; ``not_in_truth`` when the truth model
lacks the term; ``not_applicable`` with the reason in ``note``), ``noise_floor`` (the
numerical noise of an effect that is a difference of two separately integrated
trajectories, in the metric's unit; NaN where the difference is integrated directly) and
``note``. ``rank`` orders ``|effect|`` within (mission, method, metric), 1 = largest.

``lunarmc omission --mission M`` writes ``omission_<M>.parquet``; ``lunarmc rank --omission
FILE...`` appends those rows to ``ranking.csv`` (:func:`lunarmc.analysis.study.force_model_rows`).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Mapping

import numpy as np
import pandas as pd

from lunarmc.errors import ConfigError

__all__ = ["PERTURBATIONS", "NUMERICAL", "SOURCES", "GROUPS", "METHODS", "COLUMNS", "in_model", "truth_without",
           "onboard_with", "same_onboard", "settings", "nominal_inputs", "sampled_inputs", "omission_missions",
           "make_row", "absent_rows", "omission_table", "write_omission", "read_omission", "run_omission"]

#: Perturbations ranked by omission -> the ``forces.<model>`` switches they own (empty: the
#: gravity field above the onboard degree).
PERTURBATIONS: dict[str, tuple[str, ...]] = {
    "gravity_field_truncation": (),
    "third_body_earth": ("earth",),
    "third_body_sun": ("sun",),
    "third_body_jupiter": ("jupiter",),
    "srp": ("srp", "earth_shadow"),
    "relativity": ("relativity",),
    "solid_tide": ("tide",),
    "exosphere_drag": ("drag",),
}
#: The numerical error of the solution: truth integrator step and guidance cycle.
NUMERICAL = ("integrator_step", "guidance_cycle")
SOURCES = (*PERTURBATIONS, *NUMERICAL)
#: Ranking group of each source (the mismatch sources' groups, lunarmc.mc.dispersions).
GROUPS = {"gravity_field_truncation": "gravity_model", "third_body_earth": "third_bodies",
          "third_body_sun": "third_bodies", "third_body_jupiter": "third_bodies", "srp": "srp",
          "relativity": "minor_effects", "solid_tide": "minor_effects", "exosphere_drag": "minor_effects",
          "integrator_step": "numerics", "guidance_cycle": "numerics"}
METHODS = ("omission_open_loop", "omission_closed_loop")
#: Columns of an omission table, in order.
COLUMNS = ["mission", "scenario", "source", "group", "metric", "effect", "index", "index_lower", "index_upper",
           "interval", "rank", "method", "unit", "peak_accel_mps2", "p_value", "significant", "status",
           "noise_floor", "note"]
NAN = float("nan")


# ====================================================================== config transforms
def _gravity_key(g: Mapping) -> tuple:
    return (g.get("file"), g.get("format", "auto"), g.get("gm_m3ps2"), g.get("r_ref_m"))


def in_model(cfg: Mapping, which: str, source: str) -> bool:
    """Whether the ``which`` ('truth' or 'onboard') model of ``cfg`` has the perturbation.

    ``gravity_field_truncation``: the onboard model "has" the truth's field when its gravity
    block names the same field at a degree >= the truth's; the truth "has" it when its degree
    is above the onboard's or its field differs. (The per-run anomaly switches,
    :data:`ANOMALY_SWITCHES`, are not part of the nominal models: :func:`nominal_truth`.)
    """
    if source not in PERTURBATIONS:
        raise ValueError(f"in_model: unknown perturbation {source!r}")
    g, f = cfg["gravity"], cfg["forces"]
    if source == "gravity_field_truncation":
        gt, go = g["truth"], g["onboard"]
        same = _gravity_key(gt) == _gravity_key(go)
        if which == "onboard":
            return same and int(go["degree"]) >= int(gt["degree"])
        return (not same) or int(gt["degree"]) > int(go["degree"])
    return bool(f[which].get(PERTURBATIONS[source][0]))


#: Truth switches of the per-run gravity anomaly (:mod:`lunarmc.gravity.anomaly`): zero-mean
#: uncertainties of the field, not perturbations; the nominal truth has none.
ANOMALY_SWITCHES = ("mascons", "gravity_uncertainty")


def nominal_truth(cfg: Mapping) -> dict:
    """``cfg`` with the per-run gravity anomaly switched off (:data:`ANOMALY_SWITCHES`).

    The omission ranking measures the perturbations of the nominal truth; the basin-mascon
    dispersion and the coefficient uncertainty are zero-mean per-run anomalies about the same
    field (zero on the nominal run), ranked by the Monte Carlo scenarios instead.
    """
    c = copy.deepcopy(dict(cfg))
    for sw in ANOMALY_SWITCHES:
        if sw in c["forces"]["truth"]:
            c["forces"]["truth"][sw] = False
    return c


def truth_without(cfg: Mapping, source: str) -> dict:
    """``cfg`` with the perturbation removed from the truth model.

    Force terms: their switch off (SRP with its Earth shadow). ``gravity_field_truncation``:
    the truth's field truncated at the onboard degree (the truth keeps its own file; the
    onboard degree is capped at the truth's).
    """
    c = copy.deepcopy(dict(cfg))
    if source == "gravity_field_truncation":
        gt = c["gravity"]["truth"]
        gt["degree"] = min(int(gt["degree"]), int(c["gravity"]["onboard"]["degree"]))
    elif source in PERTURBATIONS:
        for sw in PERTURBATIONS[source]:
            c["forces"]["truth"][sw] = False
    else:
        raise ValueError(f"truth_without: unknown perturbation {source!r}")
    return c


def onboard_with(cfg: Mapping, source: str) -> dict:
    """``cfg`` with the perturbation added to the onboard model as the truth has it.

    Force terms: the truth's switch values (SRP: ``srp`` and ``earth_shadow``).
    ``gravity_field_truncation``: the onboard gravity block becomes the truth's (field and
    degree). A perturbation the onboard model already has leaves the config unchanged.
    """
    c = copy.deepcopy(dict(cfg))
    if in_model(c, "onboard", source):
        return c
    if source == "gravity_field_truncation":
        c["gravity"]["onboard"] = copy.deepcopy(c["gravity"]["truth"])
    elif source in PERTURBATIONS:
        for sw in PERTURBATIONS[source]:
            c["forces"]["onboard"][sw] = copy.deepcopy(c["forces"]["truth"].get(sw, False))
    else:
        raise ValueError(f"onboard_with: unknown perturbation {source!r}")
    return c


def same_onboard(a: Mapping, b: Mapping) -> bool:
    """Whether two configs have the same onboard model (gravity and force blocks)."""
    return a["gravity"]["onboard"] == b["gravity"]["onboard"] and a["forces"]["onboard"] == b["forces"]["onboard"]


def settings(cfg: Mapping) -> dict:
    """The ``omission`` block of a validated config (defaults filled by the schema)."""
    o = dict((cfg or {}).get("omission") or {})
    out = {"refinement": int(o.get("refinement", 10)), "rendezvous_step_s": float(o.get("rendezvous_step_s", 5.0)),
           "closed_loop": bool(o.get("closed_loop", True)), "missions": o.get("missions")}
    if out["refinement"] < 2:
        raise ConfigError("omission.refinement", f"expected an integer >= 2, got {out['refinement']}")
    if not out["rendezvous_step_s"] > 0.0:
        raise ConfigError("omission.rendezvous_step_s", f"expected a step > 0 s, got {out['rendezvous_step_s']}")
    return out


def omission_missions(cfg: Mapping) -> list[str]:
    """Missions whose force ranking the study computes: ``omission.missions`` (default the
    study's ``study.missions``)."""
    m = ((cfg or {}).get("omission") or {}).get("missions")
    return list((cfg.get("study") or {}).get("missions", [])) if m is None else list(m)


def nominal_inputs(srcs) -> dict:
    """The inputs row of the nominal run: every source's column at its nominal value,
    mismatch switches as the sources say (``enabled``)."""
    row = {}
    for s in srcs:
        cols = s.columns
        if not cols:
            continue
        if s.kind == "mismatch":
            row[cols[0]] = bool(s.enabled)
            continue
        for c, v in zip(cols, s.nominal()):
            row[c] = float(v)
    return row


def sampled_inputs(srcs, seed: int, mission: str) -> tuple[dict, "np.random.SeedSequence"]:
    """Run 0's inputs row and seed sequence of the stream ``<mission>/omission`` of base seed
    ``seed`` (a dispersed reference flight, :func:`lunarmc.mc.samplers.sample_inputs`)."""
    from lunarmc.mc.samplers import sample_inputs
    from lunarmc.mc.seeding import seed_sequence_from_seed

    df = sample_inputs(srcs, [0], int(seed), f"{mission}/omission")
    row = df.iloc[0].to_dict()
    return row, seed_sequence_from_seed(int(row["seed"]))


# ============================================================================== rows
def make_row(mission: str, source: str, metric: str, method: str, effect: float, unit: str, *,
             peak_accel_mps2: float = NAN, status: str = "computed", noise_floor: float = NAN,
             note: str = "") -> dict:
    """One row of an omission table (``rank`` is set by :func:`omission_table`)."""
    if source not in SOURCES:
        raise ValueError(f"make_row: unknown source {source!r}")
    if method not in METHODS:
        raise ValueError(f"make_row: unknown method {method!r}")
    return {"mission": mission, "scenario": "nominal", "source": source, "group": GROUPS[source], "metric": metric,
            "effect": float(effect), "index": NAN, "index_lower": NAN, "index_upper": NAN, "interval": "",
            "rank": 0, "method": method, "unit": unit, "peak_accel_mps2": float(peak_accel_mps2), "p_value": NAN,
            "significant": NAN, "status": status, "noise_floor": float(noise_floor), "note": note}


def absent_rows(mission: str, source: str, method: str, metrics: Mapping[str, str]) -> list[dict]:
    """Rows (status ``not_in_truth``, effect NaN) of a term the truth model does not have."""
    return [make_row(mission, source, m, method, NAN, u, status="not_in_truth",
                     note="the truth model does not have this term") for m, u in metrics.items()]


def omission_table(rows) -> pd.DataFrame:
    """Rows -> a table with :data:`COLUMNS`, ranked by ``|effect|`` within (mission, method,
    metric): 1 = largest, ties sharing the smaller rank, NaN effects last. Sorted by mission,
    method, metric, rank."""
    df = pd.DataFrame(list(rows), columns=COLUMNS)
    if df.empty:
        return df.astype({"rank": "int64"})
    score = df["effect"].abs()
    df["rank"] = (score.groupby([df["mission"], df["method"], df["metric"]])
                  .rank(method="min", ascending=False, na_option="bottom").astype("int64"))
    order = {m: i for i, m in enumerate(METHODS)}
    df["_m"] = df["method"].map(order)
    df = df.sort_values(["mission", "_m", "metric", "rank", "source"], kind="mergesort").drop(columns="_m")
    return df.reset_index(drop=True)


_UNITS = {"effect": "unit of the row (column unit)", "peak_accel_mps2": "m/s^2", "noise_floor": "unit of the row",
          "index": "1", "index_lower": "1", "index_upper": "1", "rank": "1", "p_value": "1"}
_DESCRIPTIONS = {
    "effect": "omission_open_loop: size of the trajectory change with the term left out of the truth, commands "
              "replayed; omission_closed_loop: metric(onboard as configured) - metric(onboard plus the term)",
    "peak_accel_mps2": "largest acceleration of the term along the nominal trajectory (third bodies: tidal term, "
                       "direct minus indirect)",
    "status": "computed | not_in_truth | not_applicable",
    "noise_floor": "numerical noise of a difference of two separately integrated trajectories (NaN: integrated "
                   "directly as a difference)",
    "rank": "rank of |effect| within (mission, method, metric), 1 = largest",
}


def write_omission(df: pd.DataFrame, path, cfg: Mapping | None = None, extra: Mapping | None = None) -> Path:
    """Write an omission table (Parquet, units and provenance in the metadata)."""
    from lunarmc import tables

    if list(df.columns) != COLUMNS:
        raise ValueError(f"write_omission: expected columns {COLUMNS}, got {list(df.columns)}")
    md = {"kind": "omission", **({"config": cfg, "base_seed": int(cfg["study"]["seed"])} if cfg else {}),
          **dict(extra or {})}
    return tables.write_table(df, Path(path), units=_UNITS, metadata=md, descriptions=_DESCRIPTIONS)


def read_omission(path) -> pd.DataFrame:
    """An omission table written by :func:`write_omission`.

    Raises
    ------
    FileNotFoundError
        naming the file if it does not exist.
    InputError
        if the file is not an omission table (names the missing columns).
    """
    from lunarmc import tables
    from lunarmc.errors import InputError

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"omission table not found: {p} (written by `lunarmc omission`)")
    df, _ = tables.read_table(p)
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"{p}: not an omission table (missing columns {', '.join(missing)})")
    return df[COLUMNS]


def run_omission(cfg: Mapping, mission: str, out_dir) -> pd.DataFrame:
    """``lunarmc omission``: the force-model ranking of one mission -> ``out_dir/omission_<mission>.parquet``."""
    import time

    t_start = time.perf_counter()
    if mission == "descent":
        from lunarmc.descent.omission import omission_rows as mission_rows
    elif mission == "rendezvous":
        from lunarmc.rendezvous.omission import omission_rows as mission_rows
    else:
        raise ConfigError("omission.missions", f"expected 'descent' or 'rendezvous', got {mission!r}")
    rows, info = mission_rows(nominal_truth(cfg))
    df = omission_table(rows)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    info = dict(info, wall_s=time.perf_counter() - t_start)
    write_omission(df, out / f"omission_{mission}.parquet", cfg, {"omission": info})
    return df

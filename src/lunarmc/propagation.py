"""``lunarmc propagate``: propagate the configured initial state with the configured model."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import numpy as np

from lunarmc.errors import ConfigError


def initial_state_mci(cfg: Mapping, gm_m3ps2: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``propagate.initial`` block as an MCI state (m, m/s).

    ``type: circular`` places a circular orbit of ``height_km`` above the reference
    sphere with inclination, node and argument of latitude given in ``frame``
    (MCE by default, or MCI); ``type: state`` takes ``r_mci_m`` and ``v_mci_mps``.
    """
    from lunarmc import frames

    init = cfg["propagate"]["initial"]
    if init["type"] == "state":
        r = np.asarray(init["r_mci_m"], dtype=float)
        v = np.asarray(init["v_mci_mps"], dtype=float)
        if np.linalg.norm(r) <= cfg["constants"]["r_moon_sphere_m"]:
            raise ConfigError("propagate.initial.r_mci_m", "position is inside the Moon's reference sphere")
        return r, v
    a = cfg["constants"]["r_moon_sphere_m"] + 1e3 * float(init["height_km"])
    inc, raan, u = (math.radians(init[k]) for k in ("inclination_deg", "raan_deg", "u_deg"))
    # node line P and in-plane normal Q of the orbit; r along cos u P + sin u Q
    P = np.array([math.cos(raan), math.sin(raan), 0.0])
    Q = np.array([-math.cos(inc) * math.sin(raan), math.cos(inc) * math.cos(raan), math.sin(inc)])
    r = a * (math.cos(u) * P + math.sin(u) * Q)
    v = math.sqrt(gm_m3ps2 / a) * (-math.sin(u) * P + math.cos(u) * Q)
    if init.get("frame", "mce") == "mce":
        r, v = frames.mce_to_mci(r), frames.mce_to_mci(v)
    return np.asarray(r, float), np.asarray(v, float)


def run_propagate(cfg: Mapping, out_dir: Path) -> dict:
    """Propagate and write ``trajectory.parquet`` and then ``final_state.json`` (the marker of a
    complete output, :func:`lunarmc.io.begin_outputs`) into ``out_dir``."""
    from lunarmc import tables
    from lunarmc.io import begin_outputs, write_json
    from lunarmc.integrate import propagate
    from lunarmc.models import build_model
    from lunarmc.timescales import tdb_s_to_utc, utc_to_tdb_s

    p = cfg["propagate"]
    try:
        t0 = float(utc_to_tdb_s(p["epoch_utc"]))
    except ValueError as exc:
        raise ConfigError("propagate.epoch_utc", str(exc)) from None
    model = build_model(cfg, p["model"], t0, t0 + p["duration_s"])
    gm = float(model.force_arrays.params[0])
    r0, v0 = initial_state_mci(cfg, gm)
    traj = propagate(t0, r0, v0, p["duration_s"], model.force_arrays, method=p["method"], dt_s=p["dt_s"],
                     rtol=p["rtol"], atol=p["atol"], n_out=p["n_out"], mass_kg=cfg["spacecraft"]["mass_kg"])
    out_dir = begin_outputs(out_dir, ["trajectory.parquet"], marker="final_state.json")
    t_rel = traj.t_tdb_s - t0
    summary = {
        "t_s": float(t_rel[-1]),
        "t_tdb_s": float(traj.t_tdb_s[-1]),
        "time_utc": tdb_s_to_utc(float(traj.t_tdb_s[-1])),
        "epoch_utc": p["epoch_utc"],
        "r_mci_m": [float(x) for x in traj.r_mci_m[-1]],
        "v_mci_mps": [float(x) for x in traj.v_mci_mps[-1]],
        "method": traj.method,
        "n_steps": int(traj.n_steps),
        "models": model.description,
    }
    import pandas as pd

    r = traj.r_mci_m
    df = pd.DataFrame({
        "t_s": t_rel, "t_tdb_s": traj.t_tdb_s,
        "x_mci_m": r[:, 0], "y_mci_m": r[:, 1], "z_mci_m": r[:, 2],
        "vx_mci_mps": traj.v_mci_mps[:, 0], "vy_mci_mps": traj.v_mci_mps[:, 1], "vz_mci_mps": traj.v_mci_mps[:, 2],
        "height_m": np.linalg.norm(r, axis=1) - cfg["constants"]["r_moon_sphere_m"],
    })
    units = {"t_s": "s", "t_tdb_s": "s (TDB past J2000)", "height_m": "m"}
    units.update({c: "m" for c in df.columns if c.endswith("_m") and c not in units})
    units.update({c: "m/s" for c in df.columns if c.endswith("_mps")})
    tables.write_table(df, out_dir / "trajectory.parquet", units=units, require_units=True,
                       metadata={"config": cfg, "base_seed": cfg["study"]["seed"], "kind": "propagation",
                                 "models": model.description})
    write_json(out_dir / "final_state.json", summary)
    return summary

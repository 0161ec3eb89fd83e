"""Study config -> the models a simulation uses (gravity fields, ephemeris, force arrays).

This is the one place where the ``gravity``, ``forces``, ``constants`` and
``spacecraft`` blocks of a validated config become packed kernel inputs, separately
for the **truth** model and the **onboard** model (guidance, planning, navigation).
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass
from typing import Any, Mapping

from lunarmc.config import resolve_path
from lunarmc.errors import ConfigError, InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BuiltModel:
    """A packed force model and the description that goes into every output's ``models``."""

    force_arrays: Any
    gravity_field: Any
    ephemeris_table: Any
    description: dict


def load_gravity(cfg: Mapping, which: str = "truth"):
    """Read the ``gravity.<which>`` field of a config (or the built-in field).

    A configured file that does not exist falls back to the built-in low-degree field
    when ``missing_file: builtin`` (the description then says ``fallback``), and is an
    error naming the field and file when ``missing_file: error``. The returned field is
    truncated to ``degree``; a degree above what the file holds is an error.
    """
    from lunarmc.gravity.io import DegreeError, builtin_low_degree_field, read_gravity_field

    g = cfg["gravity"][which]
    path = resolve_path(cfg, g.get("file"))
    key = f"gravity.{which}"
    degree = int(g["degree"])
    note = None
    if path is None:
        field = builtin_low_degree_field()
        note = "no file configured: built-in field"
    elif path.exists() and not path.is_file():
        # missing_file: builtin is for a file that is not there; something else at the path
        # (a folder) is a mistake to report, not to paper over with the built-in field
        raise ConfigError(f"{key}.file", f"gravity file {str(path)!r} is a folder, expected a coefficient file")
    elif not path.exists():
        if g.get("missing_file", "builtin") == "error":
            raise ConfigError(f"{key}.file", f"gravity file {str(path)!r} does not exist")
        field = builtin_low_degree_field()
        note = f"configured file {str(path)!r} not found: built-in field used instead"
        warnings.warn(f"{key}: {note}", stacklevel=2)
    else:
        # read to the degree used: the reader checks every coefficient up to it is there
        try:
            field = read_gravity_field(path, format=g.get("format", "auto"), gm_m3ps2=g.get("gm_m3ps2"),
                                       r_ref_m=g.get("r_ref_m"), nmax=degree)
        except DegreeError as exc:
            raise ConfigError(f"{key}.degree", f"degree {degree} is above the field's degree {exc.available} "
                                               f"({path})") from None
        except InputError as exc:
            raise ConfigError(f"{key}.file", str(exc)) from None
    if degree > field.nmax:
        if note is None:
            raise ConfigError(f"{key}.degree", f"degree {degree} is above the field's degree {field.nmax} ({path})")
        degree = field.nmax  # built-in fallback: use all it has, and say so
        note += f"; degree limited to {degree}"
    field = field.truncated(degree)
    return field, note


#: Switches of ``forces.<which>`` that describe the Monte Carlo truth's per-run gravity anomaly
#: (mascon dispersion, coefficient uncertainty), not the packed nominal model (ignored by
#: :meth:`lunarmc.forces.ForceModelConfig.from_switches`).
ANOMALY_SWITCHES = ("mascons", "gravity_uncertainty")


def force_config(cfg: Mapping, which: str = "truth", spacecraft: Mapping | None = None, **overrides):
    """The :class:`lunarmc.forces.ForceModelConfig` of ``forces.<which>`` plus constants.

    The anomaly switches (:data:`ANOMALY_SWITCHES`) are not part of a nominal model: in a
    study config ``forces.truth.mascons`` / ``gravity_uncertainty`` say that each Monte Carlo
    run adds a zero-mean anomaly to the truth field (:mod:`lunarmc.gravity.mascons`,
    :mod:`lunarmc.gravity.uncertainty`), so the nominal model has neither; explicit point
    mascons are packed only when given (``overrides["mascons"]`` or :func:`build_model`'s
    ``mascons``).
    """
    from lunarmc.forces import ForceModelConfig

    k = cfg["constants"]
    sc = dict(cfg.get("spacecraft", {})) if spacecraft is None else dict(spacecraft)
    sc.pop("mass_kg", None)
    return ForceModelConfig.from_switches(
        cfg["forces"][which],
        spacecraft=sc,
        srp_1au_npm2=k["srp_1au_npm2"],
        gm_earth_m3ps2=k["gm_earth_m3ps2"],
        gm_sun_m3ps2=k["gm_sun_m3ps2"],
        gm_jupiter_m3ps2=k["gm_jupiter_m3ps2"],
        c_light_mps=k["c_light_mps"],
        k2=k["k2_moon"],
        rho_kgpm3=k["rho_exosphere_kgpm3"],
        r_sphere_m=k["r_moon_sphere_m"],
        r_moon_tide_m=k["r_moon_sphere_m"],
        **overrides,
    )


def build_model(cfg: Mapping, which: str, t_start_tdb_s: float, t_end_tdb_s: float,
                spacecraft: Mapping | None = None, mascons=None, ephemeris_table=None,
                **overrides) -> BuiltModel:
    """Pack the ``which`` ('truth' or 'onboard') force model covering a time span.

    Parameters
    ----------
    cfg : validated config
    which : 'truth' | 'onboard'
    t_start_tdb_s, t_end_tdb_s : float
        span the ephemeris table must cover (TDB seconds past J2000); padded by a day.
    spacecraft : mapping, optional
        area_m2, cr, cd of the vehicle (default: the config's ``spacecraft`` block).
    mascons : (K, 4) array, optional
        explicit point mascons [x_pa_m, y_pa_m, z_pa_m, gm_m3ps2] packed into the model (the
        ``forces.<which>.mascons`` switch of a study config is the Monte Carlo's per-run
        dispersion and does not pack anything here, see :func:`force_config`).
    ephemeris_table : EphemerisTable, optional
        reuse a table (truth and onboard can share one).
    """
    from lunarmc.ephemeris import build_ephemeris_table
    from lunarmc.forces import force_model_describe, needs_ephemeris, pack_force_model

    if which not in ("truth", "onboard"):
        raise InputError(f"model must be 'truth' or 'onboard', got {which!r}")
    field, note = load_gravity(cfg, which)
    if mascons is not None and len(mascons) and "mascons" not in overrides:
        overrides = {**overrides, "mascons": True}
    if which == "onboard":
        on = [k for k in ANOMALY_SWITCHES if (cfg["forces"]["onboard"] or {}).get(k)]
        if on:
            raise ConfigError(f"forces.onboard.{on[0]}", "the onboard models have no per-run gravity anomaly "
                                                         "(mascon dispersion, coefficient uncertainty); switch it off")
    fcfg = force_config(cfg, which, spacecraft=spacecraft, **overrides)
    table = ephemeris_table
    if table is None and needs_ephemeris(fcfg):
        pad = 86400.0
        table = build_ephemeris_table(min(t_start_tdb_s, t_end_tdb_s) - pad, max(t_start_tdb_s, t_end_tdb_s) + pad)
    fa = pack_force_model(fcfg, gravity_field=field, mascons=mascons, ephemeris_table=table, nmax=field.nmax)
    desc = force_model_describe(fa, gravity_field=field, ephemeris_table=table)
    desc = dict(desc)
    desc["which"] = which
    if note:
        desc["gravity_note"] = note
    return BuiltModel(force_arrays=fa, gravity_field=field, ephemeris_table=table, description=desc)

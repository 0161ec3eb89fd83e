"""Semantic checks of the ``rendezvous`` config section, run at validation (before any job).

Registered with :func:`lunarmc.config_checks.register`. A leaf module (it imports nothing of
lunarmc but the registry, the errors and the constants), so validating a config does not load
the rendezvous models and the registration creates no import cycle. It also holds what the
checks need: the section's defaults (:data:`DEFAULTS`, :func:`section`), the default stations
and ranges and :func:`parse_ranges` (re-exported by :mod:`lunarmc.rendezvous.windows` and
:mod:`lunarmc.rendezvous.simulate`, where they are used).
"""

from __future__ import annotations

import copy
import math

from lunarmc.config_checks import register
from lunarmc.errors import ConfigError

TWO_PI = 2.0 * math.pi

__all__ = ["DEFAULT_STATIONS", "DEFAULT_RANGES_DEG", "DEFAULT_MANEUVER_RANGES_DEG", "parse_ranges", "DEFAULTS",
           "section", "check_config"]

#: Default ground stations (see the module docstring for the sources).
DEFAULT_STATIONS = (
    {"name": "Kashi", "lat_deg": 38.4214, "lon_deg": 76.7144, "height_m": 0.0},
    {"name": "Jiamusi", "lat_deg": 46.4939, "lon_deg": 130.7706, "height_m": 0.0},
    {"name": "Neuquen", "lat_deg": -38.1914, "lon_deg": -70.1495, "height_m": 0.0},
)
#: Tracking-visible u ranges (deg, MCE), rendezvous.md.
DEFAULT_RANGES_DEG = {"1": [59.0, 279.0], "2": [52.0, 285.0], "3": [57.0, 290.0], "4": [64.0, 297.0]}
#: Whole-maneuver-visible u ranges (deg, MCE), rendezvous.md.
DEFAULT_MANEUVER_RANGES_DEG = {"1": [104.0, 276.0], "2": [97.0, 282.0], "3": [100.0, 287.0], "4": [106.0, 293.0]}


def parse_ranges(ranges, path: str):
    """Validate ``{1..4: [lo, hi]}`` (keys int or str, degrees) -> ``{0..3: (lo, hi) rad}``.

    Raises
    ------
    ConfigError
        Naming ``path.<k>`` for a missing maneuver, a malformed pair, ``lo >= hi`` or a
        range outside [0, 360].
    """
    if not isinstance(ranges, dict):
        raise ConfigError(path, "expected a mapping {1: [lo, hi], 2: ..., 3: ..., 4: ...} in degrees")
    norm = {str(k): v for k, v in ranges.items()}
    out = {}
    for k in ("1", "2", "3", "4"):
        if k not in norm:
            raise ConfigError(f"{path}.{k}", "missing the range of this maneuver")
        v = norm[k]
        if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
            raise ConfigError(f"{path}.{k}", f"expected [lo_deg, hi_deg], got {v!r}")
        lo, hi = float(v[0]), float(v[1])
        if not (0.0 <= lo < hi <= 360.0):
            raise ConfigError(f"{path}.{k}", f"expected 0 <= lo < hi <= 360 deg, got [{lo}, {hi}]")
        out[int(k) - 1] = (math.radians(lo), math.radians(hi))
    extra = sorted(set(norm) - {"1", "2", "3", "4"})
    if extra:
        raise ConfigError(f"{path}.{extra[0]}", "unknown maneuver (expected keys 1, 2, 3, 4)")
    return out



#: Defaults of the ``rendezvous`` config section (mirrors the schema fragment).
DEFAULTS = {
    "insertion": {
        "epoch_utc": "2020-12-03T15:16:00Z",
        "perilune_height_km": 15.0,
        "apolune_height_km": 180.0,
        "arg_perilune_deg": 108.7,
        "true_anomaly_deg": 0.0,
        "inclination_deg": None,
        "raan_deg": None,
        "ascent_site": {"lat_deg": 43.1, "lon_deg": -51.9, "downrange_deg": 10.0,
                        "liftoff_utc": "2020-12-03T15:10:00Z"},
    },
    "aim": {"height_km": 210.0, "u_deg": 268.9, "rev": 25, "time_after_insertion_h": 51.0},
    "orbiter": {"height_km": 200.0, "ahead_km": 50.0, "delta_inclination_deg": 0.0, "delta_raan_deg": 0.0},
    # near the constrained optimum of the default scenario (inside the windows), rounded
    "maneuvers": [{"rev": 4, "u_deg": 270.0}, {"rev": 9, "u_deg": None}, {"rev": 15, "u_deg": 105.0},
                  {"rev": 22, "u_deg": 290.0}],
    "strategy": "fixed_u",
    "optimize": True,
    "compare_classical": True,
    "model": "truth",
    "gravity_degree": 20,
    "vehicle": {"mass_kg": 750.0, "area_m2": 4.0, "cr": 1.3, "ve_mps": 2900.0},
    "finite": {"enabled": True, "slew_min": 15.0, "main_thrust_n": 480.0, "trim_thrust_n": 20.0,
               "trim_dv_mps": 0.3, "step_s": 1.0},
    "windows": {
        "enabled": True,
        "source": "config",
        "ranges_deg": copy.deepcopy(DEFAULT_RANGES_DEG),
        "maneuver_ranges_deg": copy.deepcopy(DEFAULT_MANEUVER_RANGES_DEG),
        "aos_margin_min": 1.0,
        "los_margin_min": 1.0,
        "elevation_mask_deg": 10.0,
        "stations": [dict(s) for s in DEFAULT_STATIONS],
    },
    "correct": {"max_iter": 25, "tol_dv_mps": 1.0e-6, "tol_u_rad": 1.0e-9, "jacobian": "exact"},
    "integrator": {"rtol": 1.0e-13, "atol": 1.0e-7},
    "optimizer": {"grid_deg": 8.0, "polish_model": False, "maxfev_model": 60},
    "map": {"step_deg": 6.0, "near_optimal_frac": 0.01, "u1_slice_deg": None, "refine_top": 5},
}


def _merge(base, over):
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        k = str(k) if isinstance(base, dict) and str(k) in base and k not in base else k
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def section(cfg: dict) -> dict:
    """The ``rendezvous`` section of ``cfg`` with every default filled in."""
    return _merge(DEFAULTS, cfg.get("rendezvous") or {})


# ---------------------------------------------------------------------------------------
# Semantic checks
# ---------------------------------------------------------------------------------------
def _num(r, path, lo=None, hi=None, allow_none=False, strict_lo=False):
    node = r
    for part in path.split(".")[1:]:
        node = node[int(part)] if isinstance(node, list) else node[part]
    if node is None and allow_none:
        return None
    if isinstance(node, bool) or not isinstance(node, (int, float)) or not math.isfinite(node):
        raise ConfigError(path, f"expected a number, got {node!r}")
    if lo is not None and (node < lo or (strict_lo and node <= lo)):
        raise ConfigError(path, f"must be {'>' if strict_lo else '>='} {lo}, got {node}")
    if hi is not None and node > hi:
        raise ConfigError(path, f"must be <= {hi}, got {node}")
    return float(node)


def check_config(cfg: dict) -> dict:
    """Semantic checks of the ``rendezvous`` section; returns the filled section.

    Raises
    ------
    ConfigError
        With the dotted path of the offending field: revolutions out of order, a
        missing or superfluous ``u_deg`` for the strategy, an impossible aim time
        (beyond 3 days, or needing a mean orbit outside the physically sensible range),
        or a tracking window too short to hold a slew and the margins.
    """
    r = section(cfg)
    P = "rendezvous"
    if r["strategy"] not in ("fixed_u", "classical"):
        raise ConfigError(f"{P}.strategy", f"expected 'fixed_u' or 'classical', got {r['strategy']!r}")
    if r["model"] not in ("truth", "onboard", "two_body"):
        raise ConfigError(f"{P}.model", f"expected 'truth', 'onboard' or 'two_body', got {r['model']!r}")
    ins = r["insertion"]
    hp = _num(r, f"{P}.insertion.perilune_height_km", lo=0.0, strict_lo=True)
    ha = _num(r, f"{P}.insertion.apolune_height_km", lo=hp)
    _num(r, f"{P}.insertion.inclination_deg", lo=0.0, hi=180.0, allow_none=True)
    _num(r, f"{P}.insertion.raan_deg", allow_none=True)
    if (ins["inclination_deg"] is None) != (ins["raan_deg"] is None):
        raise ConfigError(f"{P}.insertion.raan_deg", "give both inclination_deg and raan_deg, or neither "
                                                     "(null: both from the ascent site)")
    man = r["maneuvers"]
    if not isinstance(man, list) or len(man) != 4:
        raise ConfigError(f"{P}.maneuvers", "expected a list of 4 maneuvers {rev, u_deg}")
    free_u = {1} if r["strategy"] == "fixed_u" else {1, 3}
    u0_deg = (ins["arg_perilune_deg"] + ins["true_anomaly_deg"]) % 360.0
    prev = (1, u0_deg)  # (revolution, u_deg or None) of the previous event
    prev_name = "insertion"

    def _after(rev, u, prev):
        if u is None or prev[1] is None:
            return rev > prev[0]
        return (rev, u) > prev

    for k, m in enumerate(man):
        if not isinstance(m, dict):
            raise ConfigError(f"{P}.maneuvers.{k}", "expected a mapping {rev, u_deg}")
        rev = m.get("rev")
        if isinstance(rev, bool) or not isinstance(rev, int) or rev < 1:
            raise ConfigError(f"{P}.maneuvers.{k}.rev", f"expected an integer revolution >= 1, got {rev!r}")
        u = m.get("u_deg")
        if u is None and k not in free_u:
            raise ConfigError(f"{P}.maneuvers.{k}.u_deg",
                              f"strategy {r['strategy']} fixes the position of maneuver {k + 1}: give u_deg")
        if u is not None:
            u = _num(r, f"{P}.maneuvers.{k}.u_deg", lo=0.0, hi=360.0)
        if not _after(rev, u, prev):
            raise ConfigError(f"{P}.maneuvers.{k}.rev",
                              f"revolutions out of order: maneuver {k + 1} (rev {rev}"
                              f"{'' if u is None else f', u {u:g} deg'}) must come after {prev_name} "
                              f"(rev {prev[0]}{'' if prev[1] is None else f', u {prev[1]:g} deg'})")
        prev = (rev, u)
        prev_name = f"maneuver {k + 1}"
    aim = r["aim"]
    u_aim = _num(r, f"{P}.aim.u_deg", lo=0.0, hi=360.0)
    arev = aim.get("rev")
    if isinstance(arev, bool) or not isinstance(arev, int) or not _after(arev, u_aim, prev):
        raise ConfigError(f"{P}.aim.rev", f"the aim point (rev {arev!r}) must come after maneuver 4 (rev {prev[0]})")
    h_aim = _num(r, f"{P}.aim.height_km", lo=0.0, strict_lo=True)
    hours = _num(r, f"{P}.aim.time_after_insertion_h", lo=0.0, strict_lo=True)
    if hours > 72.0:
        raise ConfigError(f"{P}.aim.time_after_insertion_h", f"{hours} h exceeds the 3-day limit of the mission")
    # mean orbit implied by the aim time and the number of revolutions
    from lunarmc.constants import GM_MOON_M3PS2, R_MOON_SPHERE_M

    gm = float(cfg.get("constants", {}).get("gm_moon_m3ps2", GM_MOON_M3PS2))
    R = float(cfg.get("constants", {}).get("r_moon_sphere_m", R_MOON_SPHERE_M))
    revs_total = (arev - 1) + (u_aim - u0_deg) / 360.0
    T = hours * 3600.0 / revs_total
    a_req = (gm * (T / TWO_PI) ** 2) ** (1.0 / 3.0)
    a0 = R + 0.5 * (hp + ha) * 1e3
    af = R + h_aim * 1e3
    lo_a = max(R + 20e3, a0 - abs(af - a0))
    hi_a = max(a0, af) + abs(af - a0)
    if not lo_a <= a_req <= hi_a:
        raise ConfigError(f"{P}.aim.time_after_insertion_h",
                          f"impossible aim time: {revs_total:.2f} revolutions in {hours} h need a mean orbit "
                          f"height of {(a_req - R) / 1e3:.1f} km, outside the reachable "
                          f"{(lo_a - R) / 1e3:.1f} .. {(hi_a - R) / 1e3:.1f} km between insertion and aim orbits")
    _num(r, f"{P}.orbiter.height_km", lo=0.0, strict_lo=True)
    _num(r, f"{P}.orbiter.ahead_km", lo=0.0)
    gd = r["gravity_degree"]
    if gd is not None and (isinstance(gd, bool) or not isinstance(gd, int) or gd < 0):
        raise ConfigError(f"{P}.gravity_degree", f"expected an integer >= 0 or null, got {gd!r}")
    fin = r["finite"]
    _num(r, f"{P}.finite.slew_min", lo=0.0, hi=15.0)
    _num(r, f"{P}.finite.main_thrust_n", lo=0.0, strict_lo=True)
    _num(r, f"{P}.finite.trim_thrust_n", lo=0.0, strict_lo=True)
    w = r["windows"]
    if w["source"] not in ("config", "geometry"):
        raise ConfigError(f"{P}.windows.source", f"expected 'config' or 'geometry', got {w['source']!r}")
    vis = parse_ranges(w["ranges_deg"], f"{P}.windows.ranges_deg")
    whole = parse_ranges(w["maneuver_ranges_deg"], f"{P}.windows.maneuver_ranges_deg")
    if w["enabled"]:
        need_s = float(fin["slew_min"]) * 60.0 + (float(w["aos_margin_min"]) + float(w["los_margin_min"])) * 60.0
        n_fast = math.sqrt(gm / (R + hp * 1e3) ** 3)  # fastest angular rate (perilune, circular bound)
        v_p = math.sqrt(gm * (2.0 / (R + hp * 1e3) - 1.0 / a0))
        rate = max(n_fast, v_p / (R + hp * 1e3))
        for k in range(4):
            lo, hi = vis[k]
            span_s = (hi - lo) / rate
            if span_s < need_s:
                raise ConfigError(f"{P}.windows.ranges_deg.{k + 1}",
                                  f"window too narrow to hold a burn: [{math.degrees(lo):g}, {math.degrees(hi):g}] deg "
                                  f"lasts at most {span_s / 60:.1f} min, the slew and margins alone need "
                                  f"{need_s / 60:.1f} min")
            mlo, mhi = whole[k]
            if mhi <= lo or mlo >= hi:
                raise ConfigError(f"{P}.windows.maneuver_ranges_deg.{k + 1}",
                                  "whole-maneuver range does not overlap the tracking range")
    if w["source"] == "geometry":
        st = w["stations"]
        if not isinstance(st, list) or not st:
            raise ConfigError(f"{P}.windows.stations", "expected a non-empty list of stations")
        for j, s in enumerate(st):
            for key in ("lat_deg", "lon_deg"):
                if key not in s:
                    raise ConfigError(f"{P}.windows.stations.{j}.{key}", "required field is missing")
    return r


@register
def _check_rendezvous(cfg: dict) -> None:
    if "rendezvous" in cfg:
        check_config(cfg)

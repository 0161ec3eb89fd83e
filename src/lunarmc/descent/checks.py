"""Semantic checks of the ``descent`` config section, run at validation (before any job).

Registered with :func:`lunarmc.config_checks.register`; this module imports nothing of lunarmc
but the registry, the errors and the constants, so validating a config never imports the
descent models (and the registration creates no import cycle).

What is checked (each a :class:`~lunarmc.errors.ConfigError` naming the field):

* throttle bounds ``0 < thrust_min_n < thrust_max_n``; usable propellant below the mass;
* phase heights in flight order, ``braking_end > adjust_end > coarse_hover > fine_hover >
  slow_end > 0`` (m above the site); the preparation orbit's apoapsis not below its
  periapsis, and the periapsis above the braking end height;
* thrust-to-weight against lunar gravity at the site (``g = GM / r_site^2``): the maximum
  thrust above the weight at ignition (as :meth:`lunarmc.descent.engine.Vehicle.check`), the
  minimum thrust below the weight of the dry lander (else it cannot settle at the hovers);
* the delta-v budget: the ideal delta-v of the usable propellant (rocket equation) must
  cover :func:`descent_delta_v_need`, a lower bound on what any descent from the
  preparation orbit's periapsis to rest at the site needs.
"""

from __future__ import annotations

import math
from typing import Mapping

from lunarmc.config_checks import register
from lunarmc.constants import GM_MOON_M3PS2, MOON_SIDEREAL_PERIOD_S, R_MOON_SPHERE_M
from lunarmc.errors import ConfigError

P = "descent"

#: Defaults of the fields read here (the schema's; used when a section is partial).
_VEHICLE = {"mass_kg": 2400.0, "propellant_kg": 1300.0, "thrust_min_n": 1500.0, "thrust_max_n": 7500.0,
            "exhaust_velocity_mps": 2940.0}
_PHASES = {"braking_end_height_m": 3000.0, "adjust_end_height_m": 2400.0, "coarse_hover_height_m": 100.0,
           "fine_hover_height_m": 30.0, "slow_end_height_m": 4.0}
_ORBIT = {"periapsis_height_m": 15000.0, "apoapsis_height_m": 100000.0}
_SITE = {"elevation_m": -2641.0}
_TOL = {"adjust_horizontal_speed_mps": 0.1}


def _sub(cfg: Mapping, key: str, defaults: dict) -> dict:
    out = dict(defaults)
    out.update(((cfg.get(P) or {}).get(key)) or {})
    return out


def _gm(cfg: Mapping) -> float:
    """GM of the onboard model: ``gravity.onboard.gm_m3ps2`` if set, else ``constants.gm_moon_m3ps2``
    (the coefficient files' GM differ from it by < 1e-6 relative)."""
    gm = ((cfg.get("gravity") or {}).get("onboard") or {}).get("gm_m3ps2")
    if gm is None:
        gm = (cfg.get("constants") or {}).get("gm_moon_m3ps2", GM_MOON_M3PS2)
    return float(gm)


def descent_delta_v_need(gm_m3ps2: float, r_periapsis_m: float, r_apoapsis_m: float, r_site_m: float,
                         adjust_end_height_m: float, slow_end_height_m: float,
                         adjust_horizontal_speed_mps: float = 0.1) -> dict:
    """Lower bound on the delta-v of a powered descent from periapsis to rest at the site, m/s.

    Two parts, on disjoint time intervals, so their sum bounds ``int |a_thrust| dt``:

    1. **Braking to the end of the fast adjustment** (horizontal speed relative to the surface
       cancelled at ``adjust_end_height_m``). In a central field the angular momentum
       ``h = |r x v|`` changes only by the thrust, ``|dh/dt| <= r |a|``; while the lander
       stays below its periapsis radius ``r_p`` (it descends from there), the thrust must
       therefore supply at least ``(r_p v_p - h_2) / r_p``, with ``v_p`` the periapsis speed
       (vis-viva) and ``h_2 = r_2 (omega r_2 + tol)`` the largest angular momentum left at
       the end of the adjustment (surface speed ``omega r_2`` at the equator, ``r_2`` the
       radius there, ``tol`` its horizontal-speed tolerance). The non-central field's torque
       over a ~10 min descent is negligible.
    2. **Descent from the fast-adjustment end to rest at the slow-descent end height**
       ``dh = adjust_end - slow_end`` (vertical, 1-D): the least upward impulse that ends at
       rest is that of falling freely and stopping at once, ``sqrt(v_2^2 + 2 g dh) >=
       sqrt(2 g dh)``, with ``g = GM / r_2^2 - omega^2 r_2`` (the smallest gravity on the way).

    The actual descent needs more (gravity and steering losses of the braking, the hovers):
    the default study flies it with about 1940 m/s; this bound (about 1780 m/s) only
    catches vehicles that cannot land whatever the guidance.

    Returns
    -------
    dict
        ``need_mps`` (the bound), ``braking_mps`` (part 1), ``vertical_mps`` (part 2),
        ``periapsis_speed_mps``.
    """
    mu = float(gm_m3ps2)
    rp, ra = float(r_periapsis_m), float(r_apoapsis_m)
    a = 0.5 * (rp + ra)
    vp = math.sqrt(mu * (2.0 / rp - 1.0 / a))
    omega = 2.0 * math.pi / MOON_SIDEREAL_PERIOD_S
    r2 = float(r_site_m) + float(adjust_end_height_m)
    h2 = r2 * (omega * r2 + float(adjust_horizontal_speed_mps))
    braking = max(0.0, (rp * vp - h2) / rp)
    g = mu / r2**2 - omega**2 * r2
    dh = max(0.0, float(adjust_end_height_m) - float(slow_end_height_m))
    vertical = math.sqrt(2.0 * g * dh)
    return {"need_mps": braking + vertical, "braking_mps": braking, "vertical_mps": vertical,
            "periapsis_speed_mps": vp}


@register
def check_descent(cfg: Mapping) -> None:
    """Semantic checks of ``descent`` (see the module docstring); raises ConfigError."""
    veh = _sub(cfg, "vehicle", _VEHICLE)
    ph = _sub(cfg, "phases", _PHASES)
    orbit = _sub(cfg, "orbit", _ORBIT)
    site = _sub(cfg, "site", _SITE)
    tol = _sub(cfg, "tolerances", _TOL)
    V = f"{P}.vehicle"
    m0, mp = float(veh["mass_kg"]), float(veh["propellant_kg"])
    tmin, tmax, ve = float(veh["thrust_min_n"]), float(veh["thrust_max_n"]), float(veh["exhaust_velocity_mps"])
    if not tmin < tmax:
        raise ConfigError(f"{V}.thrust_min_n", f"minimum thrust {tmin:g} N must be below thrust_max_n {tmax:g} N")
    if not mp < m0:
        raise ConfigError(f"{V}.propellant_kg", f"usable propellant {mp:g} kg must be below the mass at ignition "
                                                f"mass_kg {m0:g} kg")
    order = ("braking_end_height_m", "adjust_end_height_m", "coarse_hover_height_m", "fine_hover_height_m",
             "slow_end_height_m")
    for hi, lo in zip(order, order[1:]):
        if not float(ph[lo]) < float(ph[hi]):
            raise ConfigError(f"{P}.phases.{lo}", f"{float(ph[lo]):g} m must be below {hi} ({float(ph[hi]):g} m): "
                                                  "phase heights decrease in flight order "
                                                  + " > ".join(k.replace("_height_m", "") for k in order))
    R = float((cfg.get("constants") or {}).get("r_moon_sphere_m", R_MOON_SPHERE_M))
    r_site = R + float(site["elevation_m"])
    hp, ha = float(orbit["periapsis_height_m"]), float(orbit["apoapsis_height_m"])
    if not ha >= hp:
        raise ConfigError(f"{P}.orbit.apoapsis_height_m", f"{ha:g} m is below the periapsis height {hp:g} m")
    h1 = float(ph["braking_end_height_m"])
    if not R + hp > r_site + h1:
        raise ConfigError(f"{P}.orbit.periapsis_height_m",
                          f"periapsis {hp:g} m above the {R:g} m sphere is not above the braking end height "
                          f"({h1:g} m above the site at elevation {float(site['elevation_m']):g} m)")
    gm = _gm(cfg)
    g = gm / r_site**2
    weight = m0 * g
    if not tmax > weight:
        raise ConfigError(f"{V}.thrust_max_n",
                          f"maximum thrust {tmax:g} N is not above the lunar weight at ignition {weight:.1f} N "
                          f"({m0:g} kg x {g:.4f} m/s^2; thrust-to-weight {tmax / weight:.3f}): the lander can "
                          "never hover or brake")
    dry_weight = (m0 - mp) * g
    if not tmin < dry_weight:
        raise ConfigError(f"{V}.thrust_min_n",
                          f"minimum thrust {tmin:g} N is not below the lunar weight of the dry lander "
                          f"{dry_weight:.1f} N ({m0 - mp:g} kg x {g:.4f} m/s^2): it could not descend slowly "
                          "enough to settle at the hover points")
    need = descent_delta_v_need(gm, R + hp, R + ha, r_site, float(ph["adjust_end_height_m"]),
                                float(ph["slow_end_height_m"]), float(tol["adjust_horizontal_speed_mps"]))
    budget = ve * math.log(m0 / (m0 - mp))
    if not budget > need["need_mps"]:
        raise ConfigError(f"{V}.propellant_kg",
                          f"delta-v budget too small: {mp:g} kg of propellant at exhaust velocity {ve:g} m/s give "
                          f"at most {budget:.1f} m/s (rocket equation, {m0:g} kg at ignition), the descent needs "
                          f"at least {need['need_mps']:.1f} m/s ({need['braking_mps']:.1f} m/s to cancel the "
                          f"{need['periapsis_speed_mps']:.1f} m/s periapsis speed, {need['vertical_mps']:.1f} m/s "
                          "to descend from the fast-adjustment end to rest); raise propellant_kg or "
                          "exhaust_velocity_mps")

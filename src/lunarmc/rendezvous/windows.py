"""Tracking windows and the maneuver timelines checked against them.

Two sources of windows (``rendezvous.windows.source``):

* ``config``: the arguments-of-latitude ranges of rendezvous.md (MCE, per maneuver):
  ``ranges_deg`` = the tracking-visible ranges (acquisition of signal, AOS, at ``lo``;
  loss of signal, LOS, at ``hi``, on the revolution of the maneuver) and
  ``maneuver_ranges_deg`` = the narrower whole-maneuver-visible ranges, used as
  optimiser bounds.
* ``geometry``: visibility computed along the trajectory: the vehicle is tracked when
  at least one ground station sees it above its elevation mask and the line of sight is
  not blocked by the Moon (sphere of the reference radius). Earth position from DE421
  (:class:`lunarmc.ephemeris.EphemerisTable`); station positions from WGS84 geodetic
  coordinates (``erfa.gd2gc``) rotated to GCRS with the IAU 2006/2000A celestial-to-
  intermediate matrix (``erfa.c2i06a``, evaluated once per window, it changes by < 0.1
  arcsec/day) and the Earth rotation angle (``erfa.era00``). Approximations, each below
  1 s in AOS/LOS time: UT1 = UTC (|DUT1| < 0.9 s), polar motion 0, TT = TDB (< 2 ms),
  no light time (1.3 s; it shifts AOS and LOS alike).

Default stations (Chinese deep-space network; published coordinates, heights unknown
and taken as 0 m, which moves the elevation by < 0.001 deg):

=========  ==========  ===========  ==========================================
Kashi      38.4214 N   76.7144 E    Wikipedia "Chinese Deep Space Network"
Jiamusi    46.4939 N   130.7706 E   Wikipedia "Chinese Deep Space Network"
Neuquen    38.1914 S   70.1495 W    Wikipedia "Espacio Lejano Station"
=========  ==========  ===========  ==========================================

Timeline of a maneuver (rendezvous.md, "Finite-burn timeline"): the burn of duration
``T_b`` is centred on the impulse time ``t_i``; the slew (``slew_s``) precedes it.
``aos_margin = (t_i - T_b/2 - slew) - t_AOS`` and ``los_margin = t_LOS - (t_i + T_b/2)``;
both must be at least the configured margins (1 min). Times of given arguments of
latitude within the maneuver's revolution follow from the osculating elements just
before (AOS side) or after (LOS side) the impulse by Kepler's equation; over a fraction
of a revolution the perturbations move them by less than a second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, asdict

import numpy as np

from lunarmc.errors import ConfigError
from lunarmc.rendezvous.checks import (DEFAULT_MANEUVER_RANGES_DEG, DEFAULT_RANGES_DEG,  # noqa: F401 (re-exported)
                                       DEFAULT_STATIONS, parse_ranges)
from lunarmc.rendezvous._kepler import kepler_propagate, lambda_to_u, mean_motion, u_to_lambda
from lunarmc.rendezvous.elements import TWO_PI, wrap_2pi
from lunarmc.rendezvous.trajectory import FiniteBurnModel, Flight, elements_mce, to_mce

__all__ = [
    "DEFAULT_STATIONS",
    "DEFAULT_RANGES_DEG",
    "DEFAULT_MANEUVER_RANGES_DEG",
    "parse_ranges",
    "time_at_u",
    "u_at_time",
    "ManeuverTimeline",
    "timelines",
    "station_positions_mci",
    "visible",
    "geometry_window",
    "optimizer_bounds",
    "check_timelines",
]

def time_at_u(t_ref, x_ref_mci, U_ref, U, mu):
    """Time at which the osculating Kepler orbit of ``x_ref`` reaches unwrapped ``U``."""
    E = elements_mce(x_ref_mci, mu)
    Ea, Eb = E.copy(), E.copy()
    Ea[5] = U_ref
    Eb[5] = U
    return float(t_ref + (u_to_lambda(Eb) - u_to_lambda(Ea)) / mean_motion(E[0], mu))


def u_at_time(t_ref, x_ref_mci, U_ref, t, mu):
    """Unwrapped argument of latitude on the osculating Kepler orbit of ``x_ref`` at ``t``."""
    E = elements_mce(x_ref_mci, mu)
    E[5] = U_ref
    lam = u_to_lambda(E) + mean_motion(E[0], mu) * (t - t_ref)
    return float(lambda_to_u(E[0], E[1], E[2], lam))


@dataclass
class ManeuverTimeline:
    """Timeline of one maneuver and its tracking margins (times TDB s, angles deg)."""

    index: int
    rev: int
    t_impulse: float
    t_slew_start: float
    t_burn_start: float
    t_burn_end: float
    burn_s: float
    u_deg: float
    burn_start_u_deg: float
    burn_end_u_deg: float
    t_aos: float
    t_los: float
    aos_margin_min: float
    los_margin_min: float
    window_source: str

    def as_dict(self):
        return asdict(self)


def _burn_times(flight: Flight, k: int, finite: FiniteBurnModel):
    dv = float(np.linalg.norm(flight.dv_rtn[k]))
    if flight.finite:
        return flight.t_start[k], flight.t_end[k], flight.t_end[k] - flight.t_start[k]
    T_b = finite.duration(dv, flight.mass_pre[k]) if dv > 0 else 0.0
    return flight.t_imp[k] - 0.5 * T_b, flight.t_imp[k] + 0.5 * T_b, T_b


def timelines(flight: Flight, revs, mu, finite: FiniteBurnModel, windows: dict | None = None,
              source: str = "config", geometry_windows: dict | None = None):
    """Per-maneuver timelines with AOS/LOS margins.

    Parameters
    ----------
    flight : Flight
        Impulsive or finite-burn flight (finite: the burn times are those flown).
    revs : sequence of 4 int
    mu : float
    finite : FiniteBurnModel
        Slew time and, for impulsive flights, the burn durations.
    windows : dict {0..3: (lo, hi) rad}, optional
        Tracking-visible u ranges (source ``config``).
    source : {'config', 'geometry', 'none'}
    geometry_windows : dict {0..3: (t_aos, t_los)}, optional
        Windows from :func:`geometry_window` (source ``geometry``).

    Returns
    -------
    list of ManeuverTimeline
    """
    out = []
    for k in range(4):
        t_s, t_e, T_b = _burn_times(flight, k, finite)
        x_pre, x_post = flight.x_pre[k], flight.x_post[k]
        U_pre = flight.U_pre[k]
        t_ref_post = flight.t_end[k]
        u_s = u_at_time(flight.t_imp[k], x_pre, U_pre, t_s, mu)
        u_e = u_at_time(t_ref_post, x_post, flight.U_post[k], t_e, mu)
        base = TWO_PI * (int(revs[k]) - 1)
        if source == "config" and windows is not None:
            lo, hi = windows[k]
            t_aos = time_at_u(flight.t_imp[k], x_pre, U_pre, base + lo, mu)
            t_los = time_at_u(t_ref_post, x_post, flight.U_post[k], base + hi, mu)
        elif source == "geometry" and geometry_windows is not None:
            t_aos, t_los = geometry_windows[k]
        else:
            t_aos, t_los = -math.inf, math.inf
        slew0 = t_s - finite.slew_s
        out.append(ManeuverTimeline(
            index=k + 1, rev=int(revs[k]), t_impulse=float(flight.t_imp[k]), t_slew_start=float(slew0),
            t_burn_start=float(t_s), t_burn_end=float(t_e), burn_s=float(T_b),
            u_deg=math.degrees(float(wrap_2pi(U_pre))), burn_start_u_deg=math.degrees(float(wrap_2pi(u_s))),
            burn_end_u_deg=math.degrees(float(wrap_2pi(u_e))), t_aos=float(t_aos), t_los=float(t_los),
            aos_margin_min=float((slew0 - t_aos) / 60.0), los_margin_min=float((t_los - t_e) / 60.0),
            window_source=source))
    return out


def check_timelines(tls, aos_margin_min: float, los_margin_min: float):
    """Violations (list of str) of the AOS/LOS margins; empty when all burns are covered."""
    bad = []
    for tl in tls:
        if tl.aos_margin_min < aos_margin_min - 1e-9:
            bad.append(f"maneuver {tl.index}: slew starts {tl.aos_margin_min:.2f} min after AOS "
                       f"(needs >= {aos_margin_min:g})")
        if tl.los_margin_min < los_margin_min - 1e-9:
            bad.append(f"maneuver {tl.index}: engines stop {tl.los_margin_min:.2f} min before LOS "
                       f"(needs >= {los_margin_min:g})")
    return bad


# ---------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------
def _utc_jd_from_tdb(t_tdb_s):
    import erfa

    t = np.asarray(t_tdb_s, float)
    tt1 = np.full_like(t, 2451545.0)
    tt2 = t / 86400.0  # TT = TDB to < 2 ms
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a1, a2 = erfa.tttai(tt1, tt2)
        u1, u2 = erfa.taiutc(a1, a2)
    return tt1, tt2, u1, u2


def station_positions_mci(stations, t_tdb_s, table):
    """Station positions and local-vertical unit vectors in MCI (wrt the Moon), m.

    Parameters
    ----------
    stations : sequence of mapping
        ``name, lat_deg, lon_deg, height_m`` (WGS84 geodetic).
    t_tdb_s : ndarray (N,)
    table : EphemerisTable
        DE421 table covering ``t_tdb_s``.

    Returns
    -------
    r_mci : ndarray (S, N, 3)
    up_mci : ndarray (S, N, 3)
    """
    import erfa

    from lunarmc.ephemeris import BODY_EARTH

    t = np.atleast_1d(np.asarray(t_tdb_s, float))
    tt1, tt2, u1, u2 = _utc_jd_from_tdb(t)
    mid = t.size // 2
    rc2i = erfa.c2i06a(tt1[mid], tt2[mid])
    era = erfa.era00(u1, u2)
    c, s = np.cos(era), np.sin(era)
    # ITRS = R3(era) C2I GCRS (polar motion neglected); GCRS vector = C2I^T R3(-era) itrs
    earth = table.position(BODY_EARTH, t)  # (N, 3) Earth wrt Moon, ICRF
    r_out, up_out = [], []
    for st in stations:
        lat = math.radians(float(st["lat_deg"]))
        lon = math.radians(float(st["lon_deg"]))
        xyz = erfa.gd2gc(1, lon, lat, float(st.get("height_m", 0.0)))
        up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])

        def to_gcrs(v):
            # R3(-era) v  (rotate back by the Earth rotation angle)
            x = c * v[0] - s * v[1]
            y = s * v[0] + c * v[1]
            z = np.full_like(x, v[2])
            w = np.stack([x, y, z], axis=-1)
            return w @ rc2i  # C2I^T w

        r_out.append(earth + to_gcrs(xyz))
        up_out.append(to_gcrs(up))
    return np.array(r_out), np.array(up_out)


def visible(t_tdb_s, r_sc_mci, stations, table, elevation_mask_deg: float, r_moon_m: float):
    """Tracking visibility of the vehicle at each time (any station).

    Returns
    -------
    vis : ndarray (N,) bool
    per_station : ndarray (S, N) bool
    """
    r_sta, up = station_positions_mci(stations, t_tdb_s, table)
    d = np.asarray(r_sc_mci)[None, :, :] - r_sta
    dn = np.linalg.norm(d, axis=-1)
    sin_el = np.sum(d * up, axis=-1) / dn
    above = sin_el >= math.sin(math.radians(elevation_mask_deg))
    # Moon occultation: closest approach of the segment station -> vehicle to the Moon centre
    s = np.clip(-np.sum(r_sta * d, axis=-1) / (dn * dn), 0.0, 1.0)
    closest = r_sta + s[..., None] * d
    clear = np.linalg.norm(closest, axis=-1) >= r_moon_m
    per = above & clear
    return per.any(axis=0), per


def geometry_window(flight: Flight, k: int, mu, stations, table, elevation_mask_deg: float, r_moon_m: float,
                    step_s: float = 20.0):
    """AOS and LOS (TDB s) of the tracking pass around the impulse of maneuver ``k``.

    The trajectory is the osculating Kepler orbit before (after) the impulse for times
    before (after) it. When the impulse itself is not visible, the nearest pass is
    returned (the margins are then negative).
    """
    x_pre, x_post = flight.x_pre[k], flight.x_post[k]
    E = elements_mce(x_pre, mu)
    period = TWO_PI / float(mean_motion(E[0], mu))
    t_i = flight.t_imp[k]
    ts = t_i + np.arange(-period, period + step_s, step_s)

    def states(tq):
        tq = np.atleast_1d(tq)
        r = np.empty((tq.size, 3))
        pre = tq <= t_i
        for mask, x, tr in ((pre, x_pre, t_i), (~pre, x_post, flight.t_end[k])):
            if mask.any():
                xm = to_mce(x)
                rr, _ = kepler_propagate(np.tile(xm[:3], (mask.sum(), 1)), np.tile(xm[3:], (mask.sum(), 1)),
                                         tq[mask] - tr, mu)
                from lunarmc.rendezvous.trajectory import R_MCE

                r[mask] = rr @ R_MCE  # MCE -> MCI
        return r

    return _pass_around(t_i, ts, states, stations, table, elevation_mask_deg, r_moon_m)


def _pass_around(t_c, ts, states, stations, table, elevation_mask_deg, r_moon_m):
    """AOS and LOS (TDB s, bisected to ~step/4096) of the pass containing ``t_c`` (else the
    nearest pass) on the sample times ``ts`` of the trajectory ``states(t) -> r_mci_m``."""
    vis, _ = visible(ts, states(ts), stations, table, elevation_mask_deg, r_moon_m)
    i0 = int(np.argmin(np.abs(ts - t_c)))
    if not vis[i0]:
        idx = np.nonzero(vis)[0]
        if idx.size == 0:
            return -math.inf, -math.inf
        i0 = int(idx[np.argmin(np.abs(idx - i0))])
    a = i0
    while a > 0 and vis[a - 1]:
        a -= 1
    b = i0
    while b < ts.size - 1 and vis[b + 1]:
        b += 1

    def edge(t_in, t_out):
        for _ in range(12):
            tm = 0.5 * (t_in + t_out)
            v, _ = visible(np.array([tm]), states(tm), stations, table, elevation_mask_deg, r_moon_m)
            if v[0]:
                t_in = tm
            else:
                t_out = tm
        return 0.5 * (t_in + t_out)

    t_aos = edge(ts[a], ts[a - 1]) if a > 0 else -math.inf
    t_los = edge(ts[b], ts[b + 1]) if b < ts.size - 1 else math.inf
    return float(t_aos), float(t_los)


#: The aim time must fall this many minutes after the AOS of its tracking pass
#: (rendezvous.md: [T + 64 min, T + 83 min], nominally T + 74 min).
AIM_AFTER_AOS_MIN = (64.0, 83.0)
AIM_AFTER_AOS_NOMINAL_MIN = 74.0


def aim_pass(t_aim_tdb_s: float, x_aim_mci, mu, stations, table, elevation_mask_deg: float, r_moon_m: float,
             step_s: float = 20.0) -> dict:
    """The tracking pass of the aim point and where the aim time falls in it.

    The trajectory around the aim time is the osculating Kepler orbit of the state
    ``x_aim_mci`` (MCI m, m/s) at ``t_aim_tdb_s``, over one period either side; visibility
    from any of ``stations`` (elevation mask, lunar occultation: :func:`visible`).

    Returns
    -------
    dict
        ``t_aos``, ``t_los`` (TDB s; the nearest pass if the aim time is not visible),
        ``visible`` (the aim time inside the pass), ``minutes_after_aos``, ``window_min``
        (:data:`AIM_AFTER_AOS_MIN`), ``in_window`` (visible and inside it),
        ``offset_from_nominal_min`` (minutes after AOS minus 74).
    """
    x = np.asarray(x_aim_mci, dtype=np.float64)
    E = elements_mce(x, mu)
    period = TWO_PI / float(mean_motion(E[0], mu))
    ts = t_aim_tdb_s + np.arange(-period, period + step_s, step_s)
    xm = to_mce(x)

    def states(tq):
        from lunarmc.rendezvous.trajectory import R_MCE

        tq = np.atleast_1d(tq)
        rr, _ = kepler_propagate(np.tile(xm[:3], (tq.size, 1)), np.tile(xm[3:], (tq.size, 1)), tq - t_aim_tdb_s, mu)
        return rr @ R_MCE  # MCE -> MCI

    t_aos, t_los = _pass_around(t_aim_tdb_s, ts, states, stations, table, elevation_mask_deg, r_moon_m)
    inside = bool(t_aos <= t_aim_tdb_s <= t_los)
    after = (t_aim_tdb_s - t_aos) / 60.0 if math.isfinite(t_aos) else math.nan
    lo, hi = AIM_AFTER_AOS_MIN
    return {"t_aos": t_aos, "t_los": t_los, "visible": inside, "minutes_after_aos": after,
            "window_min": [lo, hi], "in_window": bool(inside and lo <= after <= hi),
            "offset_from_nominal_min": after - AIM_AFTER_AOS_NOMINAL_MIN}


def optimizer_bounds(flight: Flight, revs, mu, finite: FiniteBurnModel, maneuver_ranges: dict,
                     aos_margin_min: float, los_margin_min: float, windows: dict | None = None,
                     geometry_windows: dict | None = None, which=(0, 2, 3), path: str = "rendezvous.windows"):
    """Bounds (rad) on the impulse positions that keep each whole maneuver tracked.

    The bound is the intersection of the whole-maneuver range (``maneuver_ranges``) and
    the range implied by the timeline inside the tracking window:
    ``t_AOS + aos_margin + slew + T_b/2 <= t_i <= t_LOS - los_margin - T_b/2``, with the
    burn durations of ``flight``.

    Raises
    ------
    ConfigError
        Naming ``<path>.ranges_deg.<k>`` when no position of maneuver ``k`` is feasible.
    """
    out = {}
    for k in which:
        _, _, T_b = _burn_times(flight, k, finite)
        base = TWO_PI * (int(revs[k]) - 1)
        x_pre, x_post = flight.x_pre[k], flight.x_post[k]
        need_lo = aos_margin_min * 60.0 + finite.slew_s + 0.5 * T_b
        need_hi = los_margin_min * 60.0 + 0.5 * T_b
        if geometry_windows is not None:
            t_aos, t_los = geometry_windows[k]
        else:
            lo, hi = windows[k]
            t_aos = time_at_u(flight.t_imp[k], x_pre, flight.U_pre[k], base + lo, mu)
            t_los = time_at_u(flight.t_end[k], x_post, flight.U_post[k], base + hi, mu)
        u_lo = u_at_time(flight.t_imp[k], x_pre, flight.U_pre[k], t_aos + need_lo, mu) - base
        u_hi = u_at_time(flight.t_end[k], x_post, flight.U_post[k], t_los - need_hi, mu) - base
        m_lo, m_hi = maneuver_ranges[k] if maneuver_ranges is not None else (0.0, TWO_PI)
        lo_b, hi_b = max(u_lo, m_lo), min(u_hi, m_hi)
        if not lo_b < hi_b:
            span = (t_los - t_aos) / 60.0
            raise ConfigError(f"{path}.ranges_deg.{k + 1}",
                              f"window too narrow to hold maneuver {k + 1}: the pass lasts {span:.1f} min, "
                              f"the maneuver needs {(need_lo + need_hi) / 60.0:.1f} min (slew "
                              f"{finite.slew_s / 60:.1f} + burn {T_b / 60:.2f} + margins "
                              f"{aos_margin_min + los_margin_min:g}), within the whole-maneuver range "
                              f"[{math.degrees(m_lo):.1f}, {math.degrees(m_hi):.1f}] deg")
        out[k] = (lo_b, hi_b)
    return out

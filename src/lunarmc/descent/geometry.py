"""Landing-site frame and the start geometry of the powered descent.

:class:`SiteFrame`
    The landing site (ME latitude/longitude, elevation) in the Moon-fixed PA frame, its
    ENU axes, and the Moon's orientation linearised about a reference epoch of the
    descent: ``r_pa = R0 Q(t)^T r_mci`` with ``Q(t)`` the rotation by ``|w| (t - t_ref)``
    about the angular velocity ``w`` (MCI) of the configured orientation model (DE421
    librations, uniform rotation, or none). The kernels use this form; its error against
    the full model over the descent is measured and stored (``linearisation_error_m``,
    millimetres for DE421 over +-20 min).
:func:`solve_start_geometry`
    Where and when periapsis must be so that the main braking, flown with its design
    thrust from the 15 km periapsis of the 15 x 100 km preparation orbit, ends at the aim
    point above the site while the Moon rotates: the orbit plane contains the site's
    inertial position at the predicted end of braking (heading ``approach_azimuth`` over
    the site), and the central angle from periapsis to the site is solved by Newton
    iterations on the along-track miss of the onboard predictor
    (:func:`lunarmc.core.descent.npc_solve`); the arrival time is iterated to a fixed
    point. Reports the periapsis/apoapsis positions and speeds (vis-viva).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from lunarmc.core import descent as kd
from lunarmc.core import forces as cf
from lunarmc.errors import InputError

__all__ = ["SiteFrame", "site_frame", "StartGeometry", "solve_start_geometry",
           "orbit_speeds", "rotate_about"]


def rotate_about(v, axis, angle_rad) -> np.ndarray:
    """Rotate vector(s) ``v`` by ``angle_rad`` about the unit ``axis`` (Rodrigues, active)."""
    k = np.asarray(axis, float)
    v = np.asarray(v, float)
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return v * c + np.cross(k, v) * s + np.outer(v @ k, k).reshape(v.shape) * (1.0 - c)


def _enu_rows(lat, lon) -> np.ndarray:
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


@dataclass
class SiteFrame:
    """Landing site and the linearised Moon-fixed frame of the descent.

    Attributes
    ----------
    lat_deg, lon_deg, elevation_m : float
        Site (ME planetocentric latitude, east longitude; height above the sphere, m).
    r_sphere_m : float
        Reference sphere radius for heights, m.
    r_site_m : float
        Radius of the site surface point, ``r_sphere_m + elevation_m``.
    t_ref_tdb_s : float
        Epoch of ``r0_mci_to_pa``, TDB s.
    r0_mci_to_pa : ndarray (3, 3)
        MCI -> PA at ``t_ref``.
    w_mci_radps : ndarray (3,)
        Angular velocity of the PA frame in MCI, rad/s.
    pa_to_me : ndarray (3, 3)
        PA -> ME (identity when the orientation model has no PA/ME distinction).
    site_pa_m : ndarray (3,)
        Site surface point, PA, m.
    enu_pa : ndarray (3, 3)
        Rows: east, north, up unit vectors at the site, PA axes.
    rotation : str
        'de421', 'uniform' or 'none'.
    linearisation_error_m : float
        Largest surface displacement between the linearised and the full orientation model
        over ``t_ref +- check span``, m.
    map_sphere_m : float
        Radius of the orthographic map sphere of the DEMs (1737.4 km).
    """

    lat_deg: float
    lon_deg: float
    elevation_m: float
    r_sphere_m: float
    r_site_m: float
    t_ref_tdb_s: float
    r0_mci_to_pa: np.ndarray
    w_mci_radps: np.ndarray
    pa_to_me: np.ndarray
    site_pa_m: np.ndarray
    enu_pa: np.ndarray
    rotation: str
    linearisation_error_m: float = 0.0
    map_sphere_m: float = 1737.4e3
    _table: object = field(default=None, repr=False)
    _fa: object = field(default=None, repr=False)

    # ---------------------------------------------------------------- rotations
    def _q(self, t, v, sign):
        w = np.asarray(self.w_mci_radps, float)
        wn = float(np.linalg.norm(w))
        v = np.asarray(v, float)
        if wn == 0.0:
            return v
        t = np.asarray(t, float)
        ang = sign * wn * (t - self.t_ref_tdb_s)
        k = w / wn
        c = np.cos(ang)[..., None]
        s = np.sin(ang)[..., None]
        return v * c + np.cross(k, v) * s + (v @ k)[..., None] * k * (1.0 - c)

    def mci_to_pa(self, t_tdb_s, r_mci):
        """Rotate MCI vectors (..., 3) to PA with the linearised orientation."""
        return self._q(t_tdb_s, r_mci, -1.0) @ self.r0_mci_to_pa.T

    def pa_to_mci(self, t_tdb_s, r_pa):
        """Rotate PA vectors (..., 3) to MCI (inverse of :meth:`mci_to_pa`)."""
        return self._q(t_tdb_s, np.asarray(r_pa, float) @ self.r0_mci_to_pa, 1.0)

    def mci_to_pa_state(self, t_tdb_s, r_mci, v_mci):
        """MCI state -> PA position and surface-relative velocity (linearised model)."""
        r = np.asarray(r_mci, float)
        v = np.asarray(v_mci, float) - np.cross(self.w_mci_radps, r)
        return self.mci_to_pa(t_tdb_s, r), self.mci_to_pa(t_tdb_s, v)

    def exact_mci_to_pa_matrix(self, t_tdb_s) -> np.ndarray:
        """MCI -> PA matrix of the full orientation model at one time."""
        return _rotation_matrix(self._fa, self._table, float(t_tdb_s))

    # ----------------------------------------------------------- site geometry
    def pa_to_latlon(self, r_pa):
        """PA positions -> (ME latitude deg, east longitude deg, height above sphere m)."""
        r = np.asarray(r_pa, float) @ self.pa_to_me.T
        rho = np.hypot(r[..., 0], r[..., 1])
        return (np.degrees(np.arctan2(r[..., 2], rho)), np.degrees(np.arctan2(r[..., 1], r[..., 0])),
                np.hypot(rho, r[..., 2]) - self.r_sphere_m)

    def pa_to_enu(self, r_pa):
        """PA positions -> topocentric ENU at the site (m)."""
        return (np.asarray(r_pa, float) - self.site_pa_m) @ self.enu_pa.T

    def pa_to_map(self, r_pa):
        """PA positions -> orthographic map (x east, y north, m) of the DEMs."""
        r = np.asarray(r_pa, float)
        u = r / np.linalg.norm(r, axis=-1, keepdims=True)
        return self.map_sphere_m * (u @ self.enu_pa[0]), self.map_sphere_m * (u @ self.enu_pa[1])

    def map_to_pa(self, x_m, y_m, dz_m=0.0):
        """Map point -> PA surface point ``dz_m`` above the site surface radius.

        The direction is that of the orthographic map point on the map sphere; the radius
        is ``r_site_m + dz_m`` (``dz_m``: DEM height minus the DEM's site elevation).
        """
        x = np.asarray(x_m, float)
        y = np.asarray(y_m, float)
        R = self.map_sphere_m
        zz = np.sqrt(np.maximum(R * R - x * x - y * y, 0.0))
        d = (x[..., None] * self.enu_pa[0] + y[..., None] * self.enu_pa[1]
             + zz[..., None] * self.enu_pa[2]) / R
        return d * (self.r_site_m + np.asarray(dz_m, float))[..., None]

    def describe(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if not k.startswith("_")}
        for k, v in list(d.items()):
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
        return d


def _rotation_matrix(fa, table, t):
    mode = int(fa.flags[cf.F_ROTATION])
    if mode == cf.ROT_DE421:
        from lunarmc import frames

        return np.asarray(frames.mci_to_pa_matrix(table, t), float)
    m = cf.rotation_mci_to_pa(t, fa)
    return np.array(m, float).reshape(3, 3)


def site_frame(lat_deg: float, lon_deg: float, elevation_m: float, r_sphere_m: float,
               t_ref_tdb_s: float, force_arrays, ephemeris_table=None,
               check_span_s: float = 1200.0) -> SiteFrame:
    """Build the :class:`SiteFrame` for a truth force model's orientation.

    Parameters
    ----------
    lat_deg, lon_deg, elevation_m : float
        Site: ME latitude (deg), east longitude (deg), height above the sphere (m).
    r_sphere_m : float
        Reference sphere, m.
    t_ref_tdb_s : float
        Linearisation epoch (middle of the descent), TDB s.
    force_arrays : ForceArrays
        Truth model: its ``F_ROTATION`` selects DE421 / uniform / none.
    ephemeris_table : EphemerisTable
        Required for DE421.
    check_span_s : float
        Half-width of the span over which the linearisation error is measured, s.
    """
    if not (-90.0 <= lat_deg <= 90.0 and math.isfinite(lon_deg)):
        raise InputError(f"descent.site: latitude/longitude ({lat_deg}, {lon_deg}) deg out of range")
    mode = int(force_arrays.flags[cf.F_ROTATION])
    t = float(t_ref_tdb_s)
    if mode == cf.ROT_DE421:
        if ephemeris_table is None:
            raise InputError("site_frame: the DE421 orientation needs an ephemeris table")
        from lunarmc import frames

        r0 = np.asarray(frames.mci_to_pa_matrix(ephemeris_table, t), float)
        w = np.asarray(frames.mci_angular_velocity(ephemeris_table, t), float)
        pa_to_me = np.asarray(frames.PA_TO_ME_MATRIX, float)
        rot = "de421"
    elif mode == cf.ROT_UNIFORM:
        r0 = np.array(cf.rotation_mci_to_pa(t, force_arrays), float).reshape(3, 3)
        w = r0.T @ np.array([0.0, 0.0, force_arrays.params[cf.P_WDOT]])
        pa_to_me = np.eye(3)
        rot = "uniform"
    else:
        r0 = np.eye(3)
        w = np.zeros(3)
        pa_to_me = np.eye(3)
        rot = "none"
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    enu_me = _enu_rows(lat, lon)
    r_site = r_sphere_m + elevation_m
    site_me = enu_me[2] * r_site
    site_pa = pa_to_me.T @ site_me
    enu_pa = enu_me @ pa_to_me        # rows (E, N, U) in PA: v_pa = M^T v_me
    sf = SiteFrame(float(lat_deg), float(lon_deg), float(elevation_m), float(r_sphere_m),
                   float(r_site), t, r0, w, pa_to_me, site_pa, enu_pa, rot,
                   _table=ephemeris_table, _fa=force_arrays)
    # linearisation error: the site point moved with both models
    err = 0.0
    for dt in np.linspace(-check_span_s, check_span_s, 9):
        m = _rotation_matrix(force_arrays, ephemeris_table, t + dt)
        exact = m.T @ site_pa
        lin = sf.pa_to_mci(t + dt, site_pa)
        err = max(err, float(np.linalg.norm(exact - lin)))
    sf.linearisation_error_m = err
    return sf


def orbit_speeds(gm_m3ps2: float, r_periapsis_m: float, r_apoapsis_m: float):
    """Vis-viva speeds at periapsis and apoapsis, m/s, and the period, s."""
    a = 0.5 * (r_periapsis_m + r_apoapsis_m)
    vp = math.sqrt(gm_m3ps2 * (2.0 / r_periapsis_m - 1.0 / a))
    va = math.sqrt(gm_m3ps2 * (2.0 / r_apoapsis_m - 1.0 / a))
    return vp, va, 2.0 * math.pi * math.sqrt(a ** 3 / gm_m3ps2)


@dataclass
class StartGeometry:
    """Where and when the powered descent starts (periapsis of the preparation orbit).

    Positions are MCI (m) at ``t0_tdb_s``; latitudes/longitudes ME (deg); speeds inertial.
    ``braking_params``/``braking_tgo_s`` are the nominal braking solution at ignition.
    """

    t0_tdb_s: float
    r0_mci_m: np.ndarray
    v0_mci_mps: np.ndarray
    mass_kg: float
    periapsis_time_utc: str
    periapsis_lat_deg: float
    periapsis_lon_deg: float
    apoapsis_time_utc: str
    apoapsis_lat_deg: float
    apoapsis_lon_deg: float
    periapsis_speed_mps: float
    apoapsis_speed_mps: float
    period_s: float
    downrange_angle_deg: float
    orbit_normal_mci: np.ndarray
    braking_params: np.ndarray
    braking_tgo_s: float
    aim_along_m: float
    aim_cross_m: float
    iterations: int
    along_miss_m: float

    def summary(self) -> dict:
        """The ``orbit`` block of ``summary.json``."""
        return {
            "periapsis_speed_mps": self.periapsis_speed_mps,
            "apoapsis_speed_mps": self.apoapsis_speed_mps,
            "periapsis_lat_deg": self.periapsis_lat_deg,
            "periapsis_lon_deg": self.periapsis_lon_deg,
            "apoapsis_lat_deg": self.apoapsis_lat_deg,
            "apoapsis_lon_deg": self.apoapsis_lon_deg,
            "periapsis_time_utc": self.periapsis_time_utc,
            "apoapsis_time_utc": self.apoapsis_time_utc,
            "period_s": self.period_s,
            "downrange_angle_deg": self.downrange_angle_deg,
            "periapsis_r_mci_m": np.asarray(self.r0_mci_m).tolist(),
            "periapsis_v_mci_mps": np.asarray(self.v0_mci_mps).tolist(),
        }


def _latlon_exact(site: SiteFrame, t, r_mci):
    m = site.exact_mci_to_pa_matrix(t)
    lat, lon, _ = site.pa_to_latlon(m @ np.asarray(r_mci, float))
    return float(lat), float(lon)


def _braking_infeasible(site: SiteFrame, gp: np.ndarray, mass_kg: float, braking_thrust_n: float,
                        periapsis_height_m: float) -> str:
    """What is infeasible when no braking trajectory reaches the braking end conditions: the
    design thrust and its thrust-to-weight at ignition (``g = GM / r_site^2``), the end
    conditions and the config fields that set them."""
    g = float(gp[kd.G_GM]) / site.r_site_m ** 2
    tw = braking_thrust_n / (mass_kg * g) if g > 0 else float("nan")
    v1 = float(gp[kd.G_V1])
    vz1 = float(gp[kd.G_VZ1])
    fpa = math.degrees(math.asin(min(max(-vz1 / v1, -1.0), 1.0))) if v1 > 0 else float("nan")
    return (f"main braking at the design thrust {braking_thrust_n:.0f} N (descent.guidance.braking_throttle x "
            f"descent.vehicle.thrust_max_n; thrust-to-weight {tw:.3f} at ignition, {mass_kg:g} kg) cannot reach its "
            f"end conditions ({float(gp[kd.G_H1]):g} m above the site at {v1:g} m/s, {fpa:.0f} deg below the "
            f"horizontal: descent.phases) from the {periapsis_height_m:g} m periapsis (descent.orbit); a larger "
            "thrust_max_n or braking_throttle, or less demanding end conditions, are needed")


def solve_start_geometry(site: SiteFrame, gp: np.ndarray, t0_tdb_s: float, mass_kg: float,
                         periapsis_height_m: float, apoapsis_height_m: float,
                         approach_azimuth_rad: float, braking_thrust_n: float,
                         gm_m3ps2: float, max_iter: int = 40, tol_m: float = 0.01,
                         initial_params=None) -> StartGeometry:
    """Solve the periapsis position so that the main braking ends at the aim point.

    Parameters
    ----------
    site : SiteFrame
    gp : ndarray
        Packed guidance parameters (:func:`lunarmc.descent.guidance.pack_guidance`); the
        aim point and targets are taken from it.
    t0_tdb_s : float
        Ignition = periapsis time, TDB s.
    mass_kg : float
        Mass at ignition, kg.
    periapsis_height_m, apoapsis_height_m : float
        Heights of the preparation orbit above the reference sphere, m.
    approach_azimuth_rad : float
        Heading of the ground track over the site, clockwise from north, rad.
    braking_thrust_n : float
        Design thrust of main braking, N.
    gm_m3ps2 : float
        Onboard GM (predictor and vis-viva), m^3/s^2.

    Returns
    -------
    StartGeometry

    Raises
    ------
    InputError
        If the iterations do not converge (e.g. an orbit from which the braking cannot
        reach the aim conditions with the given thrust).
    """
    from lunarmc.descent.guidance import new_guidance_state
    from lunarmc.timescales import tdb_s_to_utc

    rp = site.r_sphere_m + periapsis_height_m
    ra = site.r_sphere_m + apoapsis_height_m
    if not (rp > site.r_site_m + gp[kd.G_H1] and ra >= rp):
        raise InputError(f"descent.orbit: periapsis {periapsis_height_m} m / apoapsis "
                         f"{apoapsis_height_m} m must satisfy periapsis above the braking end "
                         "height and apoapsis >= periapsis")
    vp, va, period = orbit_speeds(gm_m3ps2, rp, ra)
    e_az = math.sin(approach_azimuth_rad) * site.enu_pa[0] + math.cos(approach_azimuth_rad) * site.enu_pa[1]
    theta = math.radians(14.0)
    t_arr = t0_tdb_s + 450.0
    p = np.array([braking_thrust_n, 0.0, 1e-3, 0.0, 0.0]) if initial_params is None \
        else np.array(initial_params, float)
    scratch = np.zeros(kd.N_SCRATCH)
    res = np.zeros(5)
    buf = np.zeros(20)
    tgo = t_arr - t0_tdb_s
    along = np.inf
    x0 = np.zeros(7)
    it = 0
    for it in range(1, max_iter + 1):
        s = site.pa_to_mci(t_arr, site.site_pa_m)
        s = s / np.linalg.norm(s)
        h = site.pa_to_mci(t_arr, e_az)
        n = np.cross(s, h)
        n /= np.linalg.norm(n)
        rhat = rotate_about(s, n, -theta)
        x0[:3] = rp * rhat
        x0[3:6] = vp * np.cross(n, rhat)
        x0[6] = mass_kg
        gs = new_guidance_state(p, tgo)
        gs[kd.GS_T1] = t0_tdb_s
        kd.braking_basis(x0, gp, gs)
        p[0] = braking_thrust_n
        if it == 1 and initial_params is None:
            # cold start: continuation in the end flight-path angle from 90 deg (straight
            # down: both along-track branches coincide there) to the target, first on the
            # vertical-speed condition (a wide basin), then on the along-track one the
            # closed loop uses (it excludes the branch that flies back up-range)
            vz_target = gp[kd.G_VZ1]
            v1 = gp[kd.G_V1]
            fpa = math.asin(min(max(-vz_target / v1, -1.0), 1.0))
            gp[kd.G_NPC_VZ] = 1.0
            for f in np.linspace(0.5 * math.pi, fpa, 1 + int(math.ceil(abs(0.5 * math.pi - fpa) / 0.1))):
                gp[kd.G_VZ1] = -v1 * math.sin(f)
                kd.npc_solve(t0_tdb_s, x0, p, 1, 60, 1e-7, gp, gs, scratch)
                gp[kd.G_NPC_VZ] = 0.0
            gp[kd.G_VZ1] = vz_target
        rn, tg, nit, mode = kd.npc_solve(t0_tdb_s, x0, p, 1, 60, 1e-7, gp, gs, scratch)
        if not (np.isfinite(rn) and tg > 0):
            raise InputError(f"start geometry: {_braking_infeasible(site, gp, mass_kg, braking_thrust_n, periapsis_height_m)}"
                             " (the braking predictor finds no crossing of the braking end height and speed)")
        gs[kd.GS_TGO] = tg
        tg = kd.npc_predict(t0_tdb_s, x0, p, max(min(tg / 25.0, 25.0), 0.1), gp, gs, res, buf)
        along = 10.0 * res[2]      # along-track miss of the end point beyond the aim, m
        t_new = t0_tdb_s + tg
        converged = abs(along) < tol_m and abs(t_new - t_arr) < 1e-3 and rn < 1e-4
        theta_used = theta
        theta += along / site.r_site_m      # short of the aim: start closer
        t_arr = t_new
        tgo = tg
        if converged:
            break
    else:
        raise InputError(f"start geometry: {_braking_infeasible(site, gp, mass_kg, braking_thrust_n, periapsis_height_m)}"
                         f" (no braking trajectory found in {max_iter} iterations: end-condition residual "
                         f"{rn:.3g}, along-track miss {along:.3g} m)")
    lat_p, lon_p = _latlon_exact(site, t0_tdb_s, x0[:3])
    t_apo = t0_tdb_s - 0.5 * period
    lat_a, lon_a = _latlon_exact(site, t_apo, -ra * rhat)
    return StartGeometry(
        t0_tdb_s=float(t0_tdb_s), r0_mci_m=x0[:3].copy(), v0_mci_mps=x0[3:6].copy(),
        mass_kg=float(mass_kg), periapsis_time_utc=tdb_s_to_utc(t0_tdb_s),
        periapsis_lat_deg=lat_p, periapsis_lon_deg=lon_p,
        apoapsis_time_utc=tdb_s_to_utc(t_apo), apoapsis_lat_deg=lat_a, apoapsis_lon_deg=lon_a,
        periapsis_speed_mps=vp, apoapsis_speed_mps=va, period_s=period,
        downrange_angle_deg=math.degrees(theta_used), orbit_normal_mci=n.copy(),
        braking_params=p.copy(), braking_tgo_s=float(tgo), aim_along_m=float(gp[kd.G_AIM_DR]),
        aim_cross_m=float(gp[kd.G_AIM_CR]), iterations=it, along_miss_m=float(along))

"""Force-model description -> packed arrays for the numba kernel :func:`accel_mci`.

A :class:`ForceModelConfig` says which effects are on and with which parameters;
:func:`pack_force_model` combines it with a gravity field, optional point mascons and
an ephemeris table into one :data:`~lunarmc.core.forces.ForceArrays` that the
integrators of :mod:`lunarmc.core.integrators` (wrapped by :mod:`lunarmc.integrate`)
consume. :func:`force_model_describe` reports what was used; :func:`accel_mci_numpy`
is an independent plain-numpy implementation of the same model, for tests.

Frames: positions and velocities are MCI (Moon-centred, ICRF axes), m and m/s; times
TDB seconds past J2000. The gravity field is evaluated in the Moon's PA frame.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

import numpy as np

from lunarmc import constants as K
from lunarmc.core import forces as cf
from lunarmc.core.forces import ForceArrays
from lunarmc.errors import InputError

__all__ = [
    "ForceArrays",
    "ForceModelConfig",
    "pack_force_model",
    "force_model_describe",
    "make_work",
    "with_anomaly",
    "accel_mci",
    "accel_mci_numpy",
    "needs_ephemeris",
]

_ROTATIONS = {"uniform": cf.ROT_UNIFORM, "de421": cf.ROT_DE421, "none": cf.ROT_NONE}
_ROT_NAMES = {v: k for k, v in _ROTATIONS.items()}
_SWITCHES = ("earth", "sun", "jupiter", "srp", "earth_shadow", "relativity", "tide", "drag")
#: Study-config switches of the Monte Carlo truth's per-run anomaly (not packed by from_switches).
_ANOMALY_SWITCHES = ("mascons", "gravity_uncertainty")


@dataclass(frozen=True)
class ForceModelConfig:
    """Switches and parameters of a force model (SI units).

    The switch names follow the ``forces.truth`` / ``forces.onboard`` blocks of the
    study config schema (``workflow/schemas/config.schema.yaml``).

    Attributes
    ----------
    nmax, mmax : int or None
        Degree and order of the lunar field (None: everything the field has;
        ``mmax`` None: ``nmax``). 0 means point mass only.
    earth, sun, jupiter : bool
        Third-body perturbations (direct minus indirect), DE421 positions.
    srp, earth_shadow : bool
        Cannonball SRP with conical Moon shadow; also the Earth's shadow.
    relativity, tide, drag, mascons : bool
        Schwarzschild term, Earth-raised lunar solid tide (k2), exosphere drag,
        explicit point mascons.
    rotation : {'de421', 'uniform', 'none'}
        Moon orientation: DE421 librations; uniform rotation ``Rz(w0 + wdot t)`` about
        MCI z; or none (PA = MCI).
    cr, area_m2, cd : float
        SRP coefficient, cross-section (m^2, SRP and drag) and drag coefficient.
        Defaults: the lander (A = 8 m^2, Cr = 1.3, models.md); Cd = 2.2.
    gm_moon_m3ps2 : float or None
        Overrides the gravity field's GM (None: the field's own GM).
    srp_1au_npm2, gm_earth_m3ps2, gm_sun_m3ps2, gm_jupiter_m3ps2, c_light_mps, au_m :
        Constants (defaults from :mod:`lunarmc.constants`).
    k2, r_moon_tide_m : float
        Love number and the radius it refers to, m.
    rho_kgpm3, rho_scale_height_m : float
        Exosphere density at the reference sphere (kg/m^3) and scale height (m;
        <= 0 for a constant density).
    r_sphere_m, r_earth_m, r_sun_m : float
        Radii of the Moon's reference sphere (shadow, drag), Earth and Sun, m.
    w0_rad, wdot_radps : float
        Uniform rotation angle at J2000 (rad) and rate (rad/s); the rate is also the
        exosphere co-rotation rate in every rotation model.
    """

    nmax: int | None = None
    mmax: int | None = None
    earth: bool = True
    sun: bool = True
    jupiter: bool = True
    srp: bool = True
    earth_shadow: bool = True
    relativity: bool = False
    tide: bool = False
    drag: bool = False
    mascons: bool = False
    rotation: str = "de421"
    cr: float = 1.3
    area_m2: float = 8.0
    cd: float = 2.2
    gm_moon_m3ps2: float | None = None
    srp_1au_npm2: float = K.SRP_1AU_NPM2
    gm_earth_m3ps2: float = K.GM_EARTH_M3PS2
    gm_sun_m3ps2: float = K.GM_SUN_M3PS2
    gm_jupiter_m3ps2: float = K.GM_JUPITER_M3PS2
    c_light_mps: float = K.C_LIGHT_MPS
    au_m: float = K.AU_M
    k2: float = K.K2_MOON
    r_moon_tide_m: float = K.R_MOON_SPHERE_M
    rho_kgpm3: float = K.RHO_EXOSPHERE_KGPM3
    rho_scale_height_m: float = 0.0
    r_sphere_m: float = K.R_MOON_SPHERE_M
    r_earth_m: float = K.R_EARTH_M
    r_sun_m: float = K.R_SUN_M
    w0_rad: float = 0.0
    wdot_radps: float = 2.0 * math.pi / K.MOON_SIDEREAL_PERIOD_S

    def __post_init__(self):
        if self.rotation not in _ROTATIONS:
            raise InputError(f"ForceModelConfig.rotation = {self.rotation!r}: expected one of "
                             f"{sorted(_ROTATIONS)}")
        for name in ("nmax", "mmax"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or v < 0):
                raise InputError(f"ForceModelConfig.{name} = {v!r}: expected an integer >= 0 or None")
        for name in ("cr", "area_m2", "cd", "srp_1au_npm2", "k2", "rho_kgpm3"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"ForceModelConfig.{name} = {v!r}: expected a finite value >= 0")
        for name in ("gm_earth_m3ps2", "gm_sun_m3ps2", "gm_jupiter_m3ps2", "c_light_mps", "au_m",
                     "r_moon_tide_m", "r_sphere_m", "r_earth_m", "r_sun_m"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"ForceModelConfig.{name} = {v!r}: expected a finite value > 0")
        if self.gm_moon_m3ps2 is not None and not (np.isfinite(self.gm_moon_m3ps2)
                                                   and self.gm_moon_m3ps2 > 0):
            raise InputError(f"ForceModelConfig.gm_moon_m3ps2 = {self.gm_moon_m3ps2!r}: "
                             "expected a finite value > 0 or None")

    @classmethod
    def from_switches(cls, switches: Mapping[str, Any] | None = None,
                      spacecraft: Mapping[str, Any] | None = None, **overrides) -> "ForceModelConfig":
        """Build from a config ``forces.truth``-style mapping and a ``spacecraft`` block.

        Parameters
        ----------
        switches : mapping, optional
            Keys among earth, sun, jupiter, srp, earth_shadow, relativity, tide, drag
            (bool) and rotation ('de421' | 'uniform' | 'none'). The study config's
            ``mascons`` and ``gravity_uncertainty`` switches are accepted and ignored: they
            say that each Monte Carlo run adds a zero-mean anomaly to the truth
            (:mod:`lunarmc.gravity.anomaly`), not what the nominal model packs; explicit
            point mascons are packed with the ``mascons=True`` override and rows.
        spacecraft : mapping, optional
            ``area_m2``, ``cr``, ``cd`` are taken; ``mass_kg`` is ignored (the mass is
            part of the state).
        **overrides
            Any other field of this dataclass.

        Raises
        ------
        InputError
            For an unknown key (the message names it).
        """
        kw: dict[str, Any] = {}
        for key, val in dict(switches or {}).items():
            if key in _ANOMALY_SWITCHES:
                continue
            if key in _SWITCHES:
                kw[key] = bool(val)
            elif key == "rotation":
                kw[key] = str(val)
            else:
                raise InputError(f"force switches: unknown key {key!r}; expected "
                                 f"{list(_SWITCHES) + list(_ANOMALY_SWITCHES) + ['rotation']}")
        for key, val in dict(spacecraft or {}).items():
            if key in ("area_m2", "cr", "cd"):
                kw[key] = float(val)
            elif key != "mass_kg":
                raise InputError(f"spacecraft: unknown key {key!r}; expected area_m2, cr, cd, mass_kg")
        names = {f.name for f in fields(cls)}
        for key in overrides:
            if key not in names:
                raise InputError(f"ForceModelConfig: unknown field {key!r}")
        kw.update(overrides)
        return cls(**kw)


def needs_ephemeris(config: ForceModelConfig) -> bool:
    """True when the model needs DE421 tables (third bodies, SRP, tide or DE421 rotation)."""
    return bool(config.earth or config.sun or config.jupiter or config.srp or config.tide
                or config.rotation == "de421")


def _dummy_ephemeris():
    coef = np.zeros((4, 1, 3, 2))
    meta = np.array([0.0, 1.0, 1.0])
    return coef, meta


def pack_force_model(config: ForceModelConfig | None = None, gravity_field=None, mascons=None,
                     ephemeris_table=None, nmax: int | None = None,
                     t_span_tdb_s: tuple[float, float] | None = None) -> ForceArrays:
    """Pack a force model into the arrays the numba kernels take.

    Parameters
    ----------
    config : ForceModelConfig, optional
        Switches and parameters (default: ``ForceModelConfig()``).
    gravity_field : lunarmc.gravity.io.GravityField, optional
        Lunar field (fully normalised, PA frame). None: the built-in low-degree field
        (:func:`lunarmc.gravity.io.builtin_low_degree_field`).
    mascons : array_like (K, 4) or MasconSet, optional
        Point mascons in the PA frame, rows ``[x_pa_m, y_pa_m, z_pa_m, gm_m3ps2]``
        (:func:`lunarmc.core.mascons.mascon_accel`), or a
        :class:`lunarmc.gravity.mascons.MasconSet`. Required when ``config.mascons``.
    ephemeris_table : lunarmc.ephemeris.EphemerisTable, optional
        DE421 tables. Required when :func:`needs_ephemeris`, unless ``t_span_tdb_s``
        is given, in which case a table covering it is built.
    nmax : int, optional
        Degree override (else ``config.nmax``, else the field's full degree). The order
        is ``min(config.mmax, field.mmax, degree)``.
    t_span_tdb_s : (float, float), optional
        Span for building the ephemeris table when none is passed, TDB s.

    Returns
    -------
    ForceArrays

    Raises
    ------
    InputError
        Degree above the field's, missing mascons or ephemeris, malformed arrays.
    """
    from lunarmc.core.harmonics import sh_prepare, sh_workspace_size

    cfg = config if config is not None else ForceModelConfig()
    if not isinstance(cfg, ForceModelConfig):
        raise InputError(f"pack_force_model: config must be a ForceModelConfig, got {type(cfg).__name__}")
    if gravity_field is None:
        from lunarmc.gravity.io import builtin_low_degree_field
        gravity_field = builtin_low_degree_field()
    n_field = int(gravity_field.nmax)
    n = nmax if nmax is not None else (cfg.nmax if cfg.nmax is not None else n_field)
    if not isinstance(n, (int, np.integer)) or n < 0:
        raise InputError(f"pack_force_model: nmax = {n!r}: expected an integer >= 0")
    n = int(n)
    if n > n_field:
        raise InputError(f"pack_force_model: degree {n} requested but the gravity field "
                         f"({_field_name(gravity_field)}) only goes to degree {n_field}")
    field_mmax = getattr(gravity_field, "mmax", None)
    m = n if field_mmax is None else min(int(field_mmax), n)
    if cfg.mmax is not None:
        m = min(int(cfg.mmax), m)
    C = np.ascontiguousarray(np.asarray(gravity_field.C, dtype=np.float64)[: n + 1, : n + 1])
    S = np.ascontiguousarray(np.asarray(gravity_field.S, dtype=np.float64)[: n + 1, : n + 1])
    if C.shape != (n + 1, n + 1) or S.shape != (n + 1, n + 1):
        raise InputError(f"pack_force_model: gravity field C/S must be at least ({n + 1}, {n + 1}), "
                         f"got {np.shape(gravity_field.C)} / {np.shape(gravity_field.S)}")
    if mascons is None:
        masc = np.zeros((0, 4))
    else:
        if hasattr(mascons, "as_array"):  # lunarmc.gravity.mascons.MasconSet
            mascons = mascons.as_array()
        masc = np.ascontiguousarray(np.asarray(mascons, dtype=np.float64))
        if masc.ndim != 2 or masc.shape[1] != 4 or not np.all(np.isfinite(masc)):
            raise InputError(f"pack_force_model: mascons must be a finite (K, 4) array, got shape "
                             f"{masc.shape}")
    if cfg.mascons and masc.shape[0] == 0:
        raise InputError("pack_force_model: config.mascons is true but no mascons were given")

    if needs_ephemeris(cfg):
        if ephemeris_table is None:
            if t_span_tdb_s is None:
                raise InputError("pack_force_model: this force model needs the DE421 ephemeris "
                                 "(third bodies, SRP, tide or rotation='de421'); pass "
                                 "ephemeris_table or t_span_tdb_s")
            from lunarmc.ephemeris import build_ephemeris_table
            ephemeris_table = build_ephemeris_table(float(t_span_tdb_s[0]), float(t_span_tdb_s[1]))
        eph_coef = np.ascontiguousarray(ephemeris_table.eph_coef, dtype=np.float64)
        eph_meta = np.ascontiguousarray(ephemeris_table.eph_meta, dtype=np.float64)
    else:
        eph_coef, eph_meta = _dummy_ephemeris()

    gm = float(cfg.gm_moon_m3ps2) if cfg.gm_moon_m3ps2 is not None else float(gravity_field.gm_m3ps2)
    p = np.zeros(cf.N_PARAMS)
    p[cf.P_GM_MOON] = gm
    p[cf.P_R_REF] = float(gravity_field.r_ref_m)
    p[cf.P_CR] = cfg.cr
    p[cf.P_AREA] = cfg.area_m2
    p[cf.P_SRP_1AU] = cfg.srp_1au_npm2
    p[cf.P_GM_EARTH] = cfg.gm_earth_m3ps2
    p[cf.P_GM_SUN] = cfg.gm_sun_m3ps2
    p[cf.P_GM_JUP] = cfg.gm_jupiter_m3ps2
    p[cf.P_C_LIGHT] = cfg.c_light_mps
    p[cf.P_K2] = cfg.k2
    p[cf.P_R_MOON_TIDE] = cfg.r_moon_tide_m
    p[cf.P_RHO] = cfg.rho_kgpm3
    p[cf.P_CD] = cfg.cd
    p[cf.P_R_SPHERE] = cfg.r_sphere_m
    p[cf.P_W0] = cfg.w0_rad
    p[cf.P_WDOT] = cfg.wdot_radps
    p[cf.P_AU] = cfg.au_m
    p[cf.P_R_EARTH] = cfg.r_earth_m
    p[cf.P_R_SUN] = cfg.r_sun_m
    p[cf.P_RHO_H] = cfg.rho_scale_height_m

    fl = np.zeros(cf.N_FLAGS, dtype=np.int64)
    fl[cf.F_NMAX] = n
    fl[cf.F_MMAX] = m
    fl[cf.F_EARTH] = int(cfg.earth)
    fl[cf.F_SUN] = int(cfg.sun)
    fl[cf.F_JUPITER] = int(cfg.jupiter)
    fl[cf.F_SRP] = int(cfg.srp)
    fl[cf.F_EARTH_SHADOW] = int(cfg.srp and cfg.earth_shadow)
    fl[cf.F_RELATIVITY] = int(cfg.relativity)
    fl[cf.F_TIDE] = int(cfg.tide)
    fl[cf.F_DRAG] = int(cfg.drag)
    fl[cf.F_MASCONS] = int(cfg.mascons)
    fl[cf.F_ROTATION] = _ROTATIONS[cfg.rotation]
    fl[cf.F_WORK_SIZE] = int(sh_workspace_size(max(n, 0)))
    fl[cf.F_ANOM_NMAX] = -1

    return ForceArrays(params=p, flags=fl, C=C, S=S,
                       sh_coef=np.ascontiguousarray(sh_prepare(n)), mascons=masc,
                       eph_coef=eph_coef, eph_meta=eph_meta, dC=np.zeros((1, 1)), dS=np.zeros((1, 1)))


def with_anomaly(force_arrays: ForceArrays, mascons=None, dC=None, dS=None) -> ForceArrays:
    """A copy of a packed model with a per-run gravity anomaly as its own term.

    The anomaly is what a Monte Carlo run adds to the nominal truth field
    (:func:`lunarmc.core.forces.anomaly_pa`): point masses (e.g. the dispersed minus the
    nominal basin mascons, :meth:`lunarmc.gravity.mascons.MasconDispersion.anomaly`) and
    fully normalised coefficients ``dC, dS`` (e.g. a draw of
    :class:`lunarmc.gravity.uncertainty.CoefficientUncertainty` plus the mascon
    dispersion's long-wavelength compensation), evaluated with the model's GM and
    reference radius by the spherical-harmonic kernel of the field. The nominal
    coefficients ``C, S`` are not touched. Replaces any anomaly (and explicit mascons)
    the model had; with neither given the result has no anomaly (``F_MASCONS`` 0,
    ``F_ANOM_NMAX`` -1).

    Parameters
    ----------
    force_arrays : ForceArrays
    mascons : array_like (K, 4) or None
        Rows ``[x_pa_m, y_pa_m, z_pa_m, gm_m3ps2]``; None or empty: none.
    dC, dS : array_like (N+1, N+1) or None
        Anomaly coefficients (both or neither); entries above the diagonal are ignored.

    Returns
    -------
    ForceArrays
        Shares the nominal arrays; ``sh_coef`` and ``flags[F_WORK_SIZE]`` cover
        ``max(nominal degree, N)`` (allocate the work buffer with :func:`make_work`).

    Raises
    ------
    InputError
        Malformed arrays.
    """
    from lunarmc.core.harmonics import sh_workspace_size
    from lunarmc.gravity.io import harmonic_table

    fa = force_arrays
    fl = fa.flags.copy()
    if mascons is None or len(mascons) == 0:
        masc = np.zeros((0, 4))
        fl[cf.F_MASCONS] = 0
    else:
        masc = np.ascontiguousarray(np.asarray(mascons, dtype=np.float64))
        if masc.ndim != 2 or masc.shape[1] != 4 or not np.all(np.isfinite(masc)):
            raise InputError(f"with_anomaly: mascons must be a finite (K, 4) array, got shape {masc.shape}")
        fl[cf.F_MASCONS] = 1
    if (dC is None) != (dS is None):
        raise InputError("with_anomaly: give both dC and dS, or neither")
    sh_coef = fa.sh_coef
    if dC is None:
        dCa = np.zeros((1, 1))
        dSa = np.zeros((1, 1))
        fl[cf.F_ANOM_NMAX] = -1
    else:
        dCa = np.ascontiguousarray(np.tril(np.asarray(dC, dtype=np.float64)))
        dSa = np.ascontiguousarray(np.tril(np.asarray(dS, dtype=np.float64)))
        if (dCa.ndim != 2 or dCa.shape[0] != dCa.shape[1] or dSa.shape != dCa.shape
                or not (np.all(np.isfinite(dCa)) and np.all(np.isfinite(dSa)))):
            raise InputError(f"with_anomaly: dC, dS must be finite square (N+1, N+1) arrays, got "
                             f"{np.shape(dC)} / {np.shape(dS)}")
        dSa[:, 0] = 0.0
        na = dCa.shape[0] - 1
        fl[cf.F_ANOM_NMAX] = na
        need = max(int(fl[cf.F_NMAX]), na)
        if int(sh_coef[0]) < need + 3:
            sh_coef = harmonic_table(need)
        fl[cf.F_WORK_SIZE] = max(int(fl[cf.F_WORK_SIZE]), int(sh_workspace_size(need)))
    return fa._replace(flags=fl, mascons=masc, dC=dCa, dS=dSa, sh_coef=sh_coef)


def _field_name(field) -> str:
    try:
        d = field.describe()
    except Exception:  # describe() is informative only
        return type(field).__name__
    if isinstance(d, Mapping):
        return str(d.get("name", d))
    return str(d)


def make_work(force_arrays: ForceArrays) -> np.ndarray:
    """A scratch buffer of the size the kernels need for ``force_arrays``."""
    return np.empty(int(force_arrays.flags[cf.F_WORK_SIZE]))


def ephemeris_span(force_arrays: ForceArrays) -> tuple[float, float] | None:
    """Coverage of the packed ephemeris, TDB s, or None when the model uses none."""
    f = force_arrays.flags
    used = (f[cf.F_EARTH] or f[cf.F_SUN] or f[cf.F_JUPITER] or f[cf.F_SRP] or f[cf.F_TIDE]
            or f[cf.F_ROTATION] == cf.ROT_DE421)
    if not used:
        return None
    meta = force_arrays.eph_meta
    return float(meta[0]), float(meta[0] + meta[1] * meta[2])


def force_model_describe(force_arrays: ForceArrays, gravity_field=None, ephemeris_table=None,
                         config: ForceModelConfig | None = None) -> dict:
    """What a packed model contains, as a JSON-serialisable dict (for logs and outputs).

    Parameters
    ----------
    force_arrays : ForceArrays
        The packed model.
    gravity_field, ephemeris_table, config : optional
        The objects it was packed from, for names and full parameter lists.
    """
    p = force_arrays.params
    f = force_arrays.flags
    grav: dict[str, Any] = {
        "degree": int(f[cf.F_NMAX]),
        "order": int(f[cf.F_MMAX]),
        "gm_m3ps2": float(p[cf.P_GM_MOON]),
        "r_ref_m": float(p[cf.P_R_REF]),
        "frame": "PA (DE421)" if f[cf.F_ROTATION] == cf.ROT_DE421 else _ROT_NAMES[int(f[cf.F_ROTATION])],
    }
    if gravity_field is not None:
        grav["field"] = _field_name(gravity_field)
        grav["field_degree"] = int(gravity_field.nmax)
        try:
            info = gravity_field.describe()
        except Exception:  # informative only
            info = None
        if isinstance(info, Mapping):
            grav["field_info"] = dict(info)
    bodies = [name for flag, name in ((cf.F_EARTH, "earth"), (cf.F_SUN, "sun"),
                                      (cf.F_JUPITER, "jupiter")) if f[flag]]
    out: dict[str, Any] = {
        "gravity": grav,
        "mascons": int(force_arrays.mascons.shape[0]) if f[cf.F_MASCONS] else 0,
        "anomaly_degree": int(f[cf.F_ANOM_NMAX]) if f[cf.F_ANOM_NMAX] >= 0 else None,
        "rotation": _ROT_NAMES[int(f[cf.F_ROTATION])],
        "third_bodies": bodies,
        "srp": ({"cr": float(p[cf.P_CR]), "area_m2": float(p[cf.P_AREA]),
                 "p_1au_npm2": float(p[cf.P_SRP_1AU]),
                 "shadow": "moon+earth" if f[cf.F_EARTH_SHADOW] else "moon"} if f[cf.F_SRP] else None),
        "relativity": bool(f[cf.F_RELATIVITY]),
        "tide": {"k2": float(p[cf.P_K2])} if f[cf.F_TIDE] else None,
        "drag": ({"rho_kgpm3": float(p[cf.P_RHO]), "cd": float(p[cf.P_CD]),
                  "scale_height_m": float(p[cf.P_RHO_H])} if f[cf.F_DRAG] else None),
    }
    span = ephemeris_span(force_arrays)
    if span is not None:
        out["ephemeris"] = (ephemeris_table.describe() if ephemeris_table is not None
                            else "DE421 Chebyshev table")
        out["ephemeris_span_tdb_s"] = list(span)
    else:
        out["ephemeris"] = None
    if config is not None:
        out["config"] = asdict(config)
    return out


def accel_mci(t_tdb_s: float, r_mci_m, v_mci_mps, force_arrays: ForceArrays,
              mass_kg: float = 1000.0) -> np.ndarray:
    """The numba force model at one state (convenience wrapper), m/s^2 in MCI."""
    r = np.asarray(r_mci_m, dtype=np.float64)
    v = np.asarray(v_mci_mps, dtype=np.float64)
    a = cf.accel_mci(float(t_tdb_s), r[0], r[1], r[2], v[0], v[1], v[2], float(mass_kg),
                     force_arrays, make_work(force_arrays))
    return np.array(a)


# ---------------------------------------------------------------------------
# Independent numpy reference (tests and benchmarks only)
# ---------------------------------------------------------------------------


def _np_rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def _np_rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def _np_cheb(fa: ForceArrays, body: int, t: float) -> np.ndarray:
    meta = fa.eph_meta
    nseg = int(meta[2])
    k = min(max(int(np.floor((t - meta[0]) / meta[1])), 0), nseg - 1)
    x = 2.0 * (t - meta[0] - k * meta[1]) / meta[1] - 1.0
    return np.array([np.polynomial.chebyshev.chebval(x, fa.eph_coef[body, k, i]) for i in range(3)])


def _np_degree2(r_pa, gm, rref, C, S):
    """Degree <= 2 field in closed form (unnormalised quadratic-form potential)."""
    x, y, z = r_pa
    r2 = float(r_pa @ r_pa)
    r = math.sqrt(r2)
    a = -gm * C[0, 0] * r_pa / (r2 * r)
    if C.shape[0] > 1:
        # degree 1 (zero for a field centred on the centre of mass):
        # U = sqrt(3) GM R (C11 x + S11 y + C10 z) / r^3
        d1 = math.sqrt(3.0) * rref * np.array([C[1, 1], S[1, 1], C[1, 0]])
        a = a + gm * (d1 / (r2 * r) - 3.0 * float(d1 @ r_pa) * r_pa / (r2 * r2 * r))
    if C.shape[0] > 2:
        c20 = math.sqrt(5.0) * C[2, 0]
        c21 = math.sqrt(5.0 / 3.0) * C[2, 1]
        s21 = math.sqrt(5.0 / 3.0) * S[2, 1]
        c22 = math.sqrt(5.0 / 12.0) * C[2, 2]
        s22 = math.sqrt(5.0 / 12.0) * S[2, 2]
        M = np.array([[-0.5 * c20 + 3.0 * c22, 3.0 * s22, 1.5 * c21],
                      [3.0 * s22, -0.5 * c20 - 3.0 * c22, 1.5 * s21],
                      [1.5 * c21, 1.5 * s21, c20]])
        q = float(r_pa @ M @ r_pa)
        a = a + gm * rref ** 2 * (2.0 * M @ r_pa / r2 ** 2.5 - 5.0 * q * r_pa / r2 ** 3.5)
    return a


def _np_shadow(r_sc, r_sun, r_occ, R_occ, R_sun):
    ds = r_sun - r_sc
    do = r_occ - r_sc
    nds, ndo = np.linalg.norm(ds), np.linalg.norm(do)
    if ndo <= R_occ:
        return 0.0
    a = math.asin(R_sun / nds)
    b = math.asin(R_occ / ndo)
    c = math.acos(float(np.clip(ds @ do / (nds * ndo), -1.0, 1.0)))
    if c >= a + b:
        return 1.0
    if c <= abs(a - b):
        return 0.0 if b >= a else 1.0 - (b / a) ** 2
    # lens area of two intersecting circles (radii a, b, centre distance c)
    d1 = (c * c + a * a - b * b) / (2.0 * c)
    d2 = c - d1
    lens = (a * a * math.acos(np.clip(d1 / a, -1, 1)) - d1 * math.sqrt(max(a * a - d1 * d1, 0.0))
            + b * b * math.acos(np.clip(d2 / b, -1, 1)) - d2 * math.sqrt(max(b * b - d2 * d2, 0.0)))
    return float(np.clip(1.0 - lens / (math.pi * a * a), 0.0, 1.0))


def accel_mci_numpy(t_tdb_s: float, r_mci_m, v_mci_mps, force_arrays: ForceArrays,
                    mass_kg: float = 1000.0) -> np.ndarray:
    """Plain-numpy reference implementation of :func:`lunarmc.core.forces.accel_mci`.

    Independent code for tests and benchmarks: rotation matrices composed with
    numpy, ephemeris evaluated with ``numpy.polynomial.chebyshev.chebval`` on the
    same table, third bodies with the naive direct-minus-indirect formula, the
    shadow with the two-segment lens formula.

    Limitation: the lunar field is evaluated in closed form up to degree 2 only
    (central term, degree-1, C20/C21/S21/C22/S22 as a quadratic-form potential); a
    packed model of higher degree raises ``InputError``; so is the anomaly
    (``dC, dS``, degree <= 2). Mascons are point masses with rows ``(x_pa, y_pa, z_pa, gm)``.

    Parameters and returns as :func:`accel_mci` (m/s^2, MCI).
    """
    fa = force_arrays
    p = fa.params
    f = fa.flags
    if f[cf.F_NMAX] > 2:
        raise InputError(f"accel_mci_numpy: degree {int(f[cf.F_NMAX])} > 2 is not supported by the "
                         "numpy reference (pack with nmax <= 2)")
    t = float(t_tdb_s)
    r = np.asarray(r_mci_m, dtype=np.float64)
    v = np.asarray(v_mci_mps, dtype=np.float64)
    rot = int(f[cf.F_ROTATION])
    if rot == cf.ROT_DE421:
        phi, theta, psi = _np_cheb(fa, 3, t)
        R = _np_rz(psi) @ _np_rx(theta) @ _np_rz(phi)
    elif rot == cf.ROT_UNIFORM:
        R = _np_rz(p[cf.P_W0] + p[cf.P_WDOT] * t)
    else:
        R = np.eye(3)
    r_pa = R @ r
    nm = int(f[cf.F_NMAX])
    mm = int(f[cf.F_MMAX])
    C = fa.C.copy()
    S = fa.S.copy()
    for n_ in range(C.shape[0]):
        for m_ in range(C.shape[1]):
            if m_ > mm:
                C[n_, m_] = 0.0
                S[n_, m_] = 0.0
    a_pa = _np_degree2(r_pa, p[cf.P_GM_MOON], p[cf.P_R_REF], C[: nm + 1, : nm + 1],
                       S[: nm + 1, : nm + 1])
    na = int(f[cf.F_ANOM_NMAX])
    if na >= 0:
        if na > 2:
            raise InputError(f"accel_mci_numpy: anomaly degree {na} > 2 is not supported by the numpy reference")
        a_pa = a_pa + _np_degree2(r_pa, p[cf.P_GM_MOON], p[cf.P_R_REF], fa.dC, fa.dS)
    if f[cf.F_MASCONS]:
        for row in fa.mascons:
            d = r_pa - row[:3]
            a_pa = a_pa - row[3] * d / np.linalg.norm(d) ** 3
    a = R.T @ a_pa
    re = _np_cheb(fa, 0, t)
    rs = _np_cheb(fa, 1, t)
    rj = _np_cheb(fa, 2, t)
    for flag, rb, gm in ((cf.F_EARTH, re, p[cf.P_GM_EARTH]), (cf.F_SUN, rs, p[cf.P_GM_SUN]),
                         (cf.F_JUPITER, rj, p[cf.P_GM_JUP])):
        if f[flag]:
            d = rb - r
            a = a + gm * (d / np.linalg.norm(d) ** 3 - rb / np.linalg.norm(rb) ** 3)
    if f[cf.F_SRP]:
        nu = _np_shadow(r, rs, np.zeros(3), p[cf.P_R_SPHERE], p[cf.P_R_SUN])
        if f[cf.F_EARTH_SHADOW]:
            nu *= _np_shadow(r, rs, re, p[cf.P_R_EARTH], p[cf.P_R_SUN])
        d = r - rs
        dn = np.linalg.norm(d)
        a = a + nu * p[cf.P_SRP_1AU] * (p[cf.P_AU] / dn) ** 2 * p[cf.P_CR] * p[cf.P_AREA] / mass_kg * d / dn
    if f[cf.F_RELATIVITY]:
        gm = p[cf.P_GM_MOON]
        c = p[cf.P_C_LIGHT]
        rn = np.linalg.norm(r)
        a = a + gm / (c * c * rn ** 3) * ((4 * gm / rn - v @ v) * r + 4 * (r @ v) * v)
    if f[cf.F_TIDE]:
        # a = grad of k2 GM_E R^5 / (2 rE^3 r^3) P2-type term, written via (r.e)
        e = re / np.linalg.norm(re)
        rn = np.linalg.norm(r)
        kk = p[cf.P_K2] * p[cf.P_GM_EARTH] * p[cf.P_R_MOON_TIDE] ** 5 / (2 * np.linalg.norm(re) ** 3)
        s = r @ e
        a = a + kk * (6 * s * e / rn ** 5 + (3 / rn ** 5 - 15 * s * s / rn ** 7) * r)
    if f[cf.F_DRAG]:
        w = p[cf.P_WDOT] * (R.T @ np.array([0.0, 0.0, 1.0]))
        vrel = v - np.cross(w, r)
        rho = p[cf.P_RHO]
        if p[cf.P_RHO_H] > 0:
            rho *= math.exp(-(np.linalg.norm(r) - p[cf.P_R_SPHERE]) / p[cf.P_RHO_H])
        a = a - 0.5 * rho * p[cf.P_CD] * p[cf.P_AREA] / mass_kg * np.linalg.norm(vrel) * vrel
    return a

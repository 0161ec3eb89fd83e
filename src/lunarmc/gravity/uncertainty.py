"""The gravity field's own uncertainty: a per-run perturbation of its coefficients.

A coefficient file either carries formal sigmas (PDS SHADR and 6-column tables, read by
:mod:`lunarmc.gravity.io`; then they are used, times ``sigma_scale``) or it does not (the
GMAT ``.cof`` LP165P file and the other fields in ``../shared/data``); then a degree-variance
model is used: Kaula's rule with a low-degree taper,
``sigma_n = kaula_scale * K / n^2 * min(1, (n / taper_degree)^taper_power)`` per fully
normalised coefficient for ``degree_min <= n <= degree_max`` (``taper_power = 0``: the plain
rule). A Monte Carlo run draws ``dC_nm, dS_nm ~ N(0, sigma_nm^2)`` independently (one draw
per run from the ``gravity_coefficients`` source's own stream), and its truth is the nominal
field plus the anomaly ``(dC, dS)`` evaluated as a separate term of the packed model
(:func:`lunarmc.forces.with_anomaly`).

Default model and why (``montecarlo.md``: "coefficients perturbed by their formal sigmas
where the file has them, or by a configurable degree-variance model"). LP165P has no
sigmas. Its actual error can be measured against GRAIL GL0660B, which is orders of
magnitude more accurate at these degrees: the RMS per coefficient of LP165P - GL0660B
(:func:`error_degree_sigmas`) is 0.1 % of the lunar Kaula rule (``K = 2.5e-4``) at degree
2, 1.6 % at 8, 4.6 % at 10, 19 % at 15, 48 % at 20, 58 % at 30 and 80-110 % at 50-80
(tracking pins the long wavelengths; the farside was not tracked). A constant fraction of
Kaula would make J2 uncertain by a good part of its value; the default ``0.5 K / n^2``
tapered by ``(n / 20)^3.5`` below degree 20 follows the measured error from degree 5 to 50
within a factor 0.63-2.5 per degree, and its acceleration RMS (:func:`degree_accel_rms`)
at 15, 100 and 210 km height within 0.86-1.04 of the measured one, to degree 30 or 50
(tests/test_gravity_uncertainty.py checks this against the files; ``bench/anomaly.py``
prints the table). It is a global (isotropic) model: over the well-tracked nearside
descent site the LP165P error is smaller than its global RMS.

Default degree 30: the acceleration RMS of the measured error summed to degree 30 is 65 %
of that to 50 at 15 km height, 88 % at 100 km and 98 % at 210 km; the position response of
a flight at 1.7 km/s (per degree, acceleration x (wavelength / (2 pi v))^2, the heuristic of
``bench/anomaly.py``) converges faster: 95 % at 15 km, 99 % at 100 km and 100 % at 210 km by
degree 30 (82 %, 94 %, 99 % by degree 20). The degree-30 anomaly costs roughly a third to
two thirds of the nominal degree-50 truth acceleration per call (``bench/anomaly.py``, ratios
against the nominal truth in the same run; degree 50 about three quarters more).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from lunarmc.errors import ConfigError
from lunarmc.gravity.io import KAULA_K_MOON

#: Default parameters of the ``gravity_coefficients`` error source (see the module docstring).
DEFAULT_PARAMS = {
    "model": "auto",
    "kaula_k": KAULA_K_MOON,
    "kaula_scale": 0.5,
    "taper_degree": 20,
    "taper_power": 3.5,
    "degree_min": 2,
    "degree_max": 30,
    "sigma_scale": 1.0,
}
MODELS = ("auto", "kaula", "sigmas")


def kaula_sigmas(nmax, kaula_k=KAULA_K_MOON, scale=1.0, degree_min=2, degree_max=None, taper_degree=1.0,
                 taper_power=0.0):
    """Per-coefficient sigma by degree, array ``(nmax+1,)`` (0 outside ``[degree_min, degree_max]``):
    ``scale K / n^2 min(1, (n / taper_degree)^taper_power)``."""
    n = np.arange(int(nmax) + 1, dtype=np.float64)
    hi = int(nmax) if degree_max is None else int(degree_max)
    nn = np.maximum(n, 1.0)
    taper = np.minimum(1.0, (nn / float(taper_degree)) ** float(taper_power))
    return np.where((n >= max(int(degree_min), 1)) & (n <= hi), float(scale) * float(kaula_k) / nn ** 2 * taper, 0.0)


def degree_rms(C, S, nmax=None):
    """RMS per fully normalised coefficient of each degree, ``sqrt(sum_m (C^2 + S^2) / (2n + 1))``."""
    C = np.asarray(C, dtype=np.float64)
    S = np.asarray(S, dtype=np.float64)
    N = C.shape[0] - 1 if nmax is None else int(nmax)
    out = np.zeros(N + 1)
    for n in range(N + 1):
        out[n] = math.sqrt((np.sum(C[n, : n + 1] ** 2) + np.sum(S[n, 1: n + 1] ** 2)) / (2 * n + 1))
    return out


def error_degree_sigmas(field, reference, nmax=None):
    """Empirical error degree sigmas of ``field``: :func:`degree_rms` of ``field - reference``.

    Both fields must use the same reference radius (the coefficients are compared as
    given); ``nmax`` defaults to the smaller degree.
    """
    if abs(float(field.r_ref_m) - float(reference.r_ref_m)) > 1e-6 * float(field.r_ref_m):
        raise ValueError("error_degree_sigmas: the fields have different reference radii")
    N = min(int(field.nmax), int(reference.nmax)) if nmax is None else int(nmax)
    return degree_rms(field.C[: N + 1, : N + 1] - reference.C[: N + 1, : N + 1],
                      field.S[: N + 1, : N + 1] - reference.S[: N + 1, : N + 1], N)


def degree_accel_rms(sigma_n, gm_m3ps2, r_ref_m, r_m):
    """RMS acceleration per degree of a random isotropic coefficient perturbation, m/s^2.

    For independent zero-mean coefficients of variance ``sigma_n^2`` (all ``2n + 1`` of
    degree ``n``), the addition theorem gives at any point of radius ``r``
    ``E|da_n|^2 = (GM/r^2)^2 (R/r)^(2n) (2n + 1) [(n + 1)^2 + n (n + 1)] sigma_n^2``
    (radial and horizontal parts), i.e. ``(GM/r^2) (R/r)^n (2n + 1) sqrt(n + 1) sigma_n``.

    Parameters
    ----------
    sigma_n : array_like (N+1,)
        Per-coefficient sigma of degree n = 0..N.
    gm_m3ps2, r_ref_m : float
    r_m : float
        Radius of the point, m.
    """
    s = np.asarray(sigma_n, dtype=np.float64)
    n = np.arange(s.size, dtype=np.float64)
    g = float(gm_m3ps2) / float(r_m) ** 2
    return g * (float(r_ref_m) / float(r_m)) ** n * (2.0 * n + 1.0) * np.sqrt(n + 1.0) * s


@dataclasses.dataclass(frozen=True, eq=False)
class CoefficientUncertainty:
    """Zero-mean normal perturbation of a field's coefficients (see the module docstring).

    Attributes
    ----------
    sigma_C, sigma_S : numpy.ndarray (N+1, N+1)
        One-sigma of each perturbed coefficient (0 elsewhere; ``sigma_S[:, 0] = 0``).
    model : str
        ``kaula`` or ``sigmas`` (the one used).
    degree_min, degree_max : int
        Degree range actually perturbed (``degree_max < degree_min``: nothing, inactive).
    params : dict
        The parameters as validated.
    note : str
        Why the range is empty or was cut (e.g. above the field's degree), or "".
    """

    sigma_C: np.ndarray
    sigma_S: np.ndarray
    model: str
    degree_min: int
    degree_max: int
    params: dict
    note: str = ""

    @property
    def active(self) -> bool:
        """True when some coefficient is perturbed."""
        return bool(np.any(self.sigma_C > 0.0) or np.any(self.sigma_S > 0.0))

    @property
    def nmax(self) -> int:
        return int(self.sigma_C.shape[0] - 1)

    @staticmethod
    def validate_params(params: Mapping | None, path: str = "gravity_coefficients.params") -> dict:
        """The parameters with the defaults filled in, validated (no field needed).

        Raises
        ------
        ConfigError
            Naming ``<path>.<key>`` and what was expected.
        """
        p = dict(DEFAULT_PARAMS)
        for key, val in dict(params or {}).items():
            if key not in DEFAULT_PARAMS:
                raise ConfigError(f"{path}.{key}", f"unknown parameter (allowed: {', '.join(DEFAULT_PARAMS)})")
            p[key] = val
        if p["model"] not in MODELS:
            raise ConfigError(f"{path}.model", f"expected one of {', '.join(MODELS)}, got {p['model']!r}")
        for key, lo, strict in (("kaula_k", 0.0, True), ("kaula_scale", 0.0, False), ("sigma_scale", 0.0, False),
                                ("taper_degree", 0.0, True), ("taper_power", 0.0, False)):
            v = p[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo \
                    or (strict and v == lo):
                raise ConfigError(f"{path}.{key}", f"expected a finite number {'>' if strict else '>='} {lo:g}, got {v!r}")
        for key in ("degree_min", "degree_max"):
            v = p[key]
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise ConfigError(f"{path}.{key}", f"expected an integer >= 2, got {v!r}")
        if p["degree_max"] < p["degree_min"]:
            raise ConfigError(f"{path}.degree_max", f"must be >= degree_min ({p['degree_min']}), got {p['degree_max']}")
        return p

    @classmethod
    def from_params(cls, params: Mapping | None, field, path: str = "gravity_coefficients.params"):
        """Validate the source's ``params`` and build the sigmas for ``field`` (the truth).

        ``model``: ``auto`` (the file's sigmas when it has them, else Kaula), ``kaula`` or
        ``sigmas`` (an error when the file has none). ``kaula_k`` (> 0), ``kaula_scale``
        (>= 0), ``taper_degree`` (> 0), ``taper_power`` (>= 0), ``degree_min`` (>= 2; Kaula
        only, file sigmas start at 2), ``degree_max`` (>= degree_min), ``sigma_scale`` (>= 0).
        The perturbed degrees are cut to the field's degree (the note says so).

        Raises
        ------
        ConfigError
            Naming ``<path>.<key>`` and what was expected.
        """
        p = cls.validate_params(params, path)
        model = p["model"]
        has = bool(getattr(field, "has_sigmas", False))
        if model == "sigmas" and not has:
            raise ConfigError(f"{path}.model", f"'sigmas' but the truth field ({getattr(field, 'name', '?')}) has no "
                                               "formal sigmas; use 'kaula' or 'auto'")
        if model == "auto":
            model = "sigmas" if has else "kaula"
        nf = int(field.nmax)
        mf = int(getattr(field, "mmax", nf) or nf)
        lo = int(p["degree_min"]) if model == "kaula" else 2
        hi = min(int(p["degree_max"]), nf)
        note = ""
        if hi < int(p["degree_max"]):
            note = f"degree_max {p['degree_max']} cut to the truth field's degree {nf}"
        N = max(hi, 0)
        n = np.arange(N + 1)[:, None] * np.ones((1, N + 1), dtype=int)
        m = np.arange(N + 1)[None, :] * np.ones((N + 1, 1), dtype=int)
        mask = (m <= n) & (n >= lo) & (n <= hi) & (m <= mf)
        if model == "kaula":
            sn = kaula_sigmas(N, float(p["kaula_k"]), float(p["kaula_scale"]), lo, hi, float(p["taper_degree"]),
                              float(p["taper_power"]))
            sC = np.where(mask, sn[:, None], 0.0)
            sS = sC.copy()
        else:
            sC = np.where(mask, float(p["sigma_scale"]) * field.sigma_C[: N + 1, : N + 1], 0.0)
            sS = np.where(mask, float(p["sigma_scale"]) * field.sigma_S[: N + 1, : N + 1], 0.0)
        sS[:, 0] = 0.0
        if hi < lo:
            note = (note + "; " if note else "") + (f"no coefficient in degrees {lo}..{p['degree_max']} (the truth field "
                                                    f"has degree {nf}): no perturbation")
        for a in (sC, sS):
            a.flags.writeable = False
        return cls(sC, sS, model, lo, hi, p, note)

    def draw(self, rng: np.random.Generator):
        """One perturbation ``(dC, dS)``, each ``(N+1, N+1)``: ``sigma * N(0, 1)`` entrywise.

        Two ``standard_normal((N+1, N+1))`` calls (C then S) whatever the sigmas, so a draw
        depends only on the generator and ``N``.
        """
        shape = self.sigma_C.shape
        zc = rng.standard_normal(shape)
        zs = rng.standard_normal(shape)
        return self.sigma_C * zc, self.sigma_S * zs

    def degree_sigmas(self):
        """RMS sigma per coefficient of each degree (:func:`degree_rms` of the sigmas)."""
        return degree_rms(self.sigma_C, self.sigma_S)

    def accel_rms_mps2(self, gm_m3ps2, r_ref_m, r_m):
        """Expected RMS of the perturbation's acceleration at radius ``r_m`` (all degrees), m/s^2."""
        return float(np.sqrt(np.sum(degree_accel_rms(self.degree_sigmas(), gm_m3ps2, r_ref_m, r_m) ** 2)))

    def describe(self, gm_m3ps2=None, r_ref_m=None, r_sphere_m=1737.4e3):
        """JSON-serialisable summary (with the expected RMS acceleration at 15, 100, 210 km)."""
        d = {"model": self.model, "degree_min": int(self.degree_min), "degree_max": int(self.degree_max),
             "params": {k: (float(v) if isinstance(v, float) else v) for k, v in self.params.items()},
             "active": self.active}
        if self.note:
            d["note"] = self.note
        if gm_m3ps2 is not None and r_ref_m is not None and self.active:
            d["accel_rms_mps2"] = {f"{h:g}km": self.accel_rms_mps2(gm_m3ps2, r_ref_m, r_sphere_m + h * 1e3)
                                   for h in (15, 100, 210)}
        return d

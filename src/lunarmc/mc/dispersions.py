"""Error sources of a Monte Carlo study: declaration, validation, defaults, mapping.

An error source is declared in the config as a mapping (see :func:`parse_error_source`)::

    {name: thrust_misalignment, group: thrust_pointing, kind: bias, distribution: normal,
     params: {sigma: 0.1, unit: deg}, unit: rad, dims: [x_rad, y_rad, z_rad],
     acts_on: truth, enabled: true}

Kinds
-----
``bias``
    a per-run constant drawn once per run (one input column per component).
``process``
    zero-mean first-order Gauss-Markov noise, ``distribution: normal`` with
    ``correlation_time_s`` (0 = white, ``.inf`` = random constant) and ``sample_dt_s``; the
    runner draws the sequence with :func:`gauss_markov` from the source's own stream
    (:func:`process_sequence`). No input column.
``mismatch``
    a model switch, not random: ``truth`` / ``onboard`` map ``"<section>.<key>"`` (config
    sections ``gravity``, ``forces``: ``cfg[section]["truth"|"onboard"][key]``) to values;
    ``null`` means "the value in the config". When the mismatch is *on* (``enabled``), truth
    and onboard keep their values; when *off*, the truth takes the onboard value (the truth
    lacks the effect too). One bool input column ``<name>`` records the switch, so the
    one-at-a-time ranking can toggle it. Applied by :func:`apply_mismatches`.
``navigation``
    a placeholder for an error the runner computes itself (orbit determination by the
    filter); ``params`` is a free mapping of settings (e.g. station noise) and the source's
    stream is available to the runner via ``source_generator(run_ss, name)``. No input column.
``field``
    a random field the mission adapter draws itself, once per run, from the source's own
    stream ``source_generator(run_ss, name)`` (e.g. ``gravity_coefficients``: a zero-mean
    normal perturbation of hundreds of gravity coefficients, too many for input columns);
    ``params`` is a free mapping the adapter validates. No input column: the one-at-a-time
    ranking switches it on alone; sampled designs see it as variance no column explains.
    Disabled: no perturbation.

Units
-----
The source's ``unit`` is the SI unit of the sampled values (``m``, ``m/s``, ``m/s^2``, ``s``,
``kg``, ``rad``, ``N``, ``1``). ``params.unit`` (optional) is the unit the parameters are
written in (``%``, ``ppm``, ``deg``, ``arcsec``, ``km``, ``mm/s`` ...); it must convert to the
source unit and is converted at parse time, so sampled values are always SI.

Vector sources name their components in ``dims``; their input columns are
``<name>.<dim>``; scalar sources have the single column ``<name>``.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field, replace
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from scipy import stats

from lunarmc.errors import ConfigError

DISTRIBUTIONS = ("normal", "truncnormal", "uniform", "mvnormal", "fixed")
KINDS = ("bias", "process", "mismatch", "navigation", "field")
ACTS_ON = ("truth", "onboard")

#: SI units a source's samples may carry.
SI_UNITS = ("1", "m", "m/s", "m/s^2", "s", "kg", "rad", "N")

#: Parameter units -> (SI unit, factor to SI).
UNIT_FACTORS: dict[str, tuple[str, float]] = {
    "1": ("1", 1.0),
    "%": ("1", 1e-2),
    "ppm": ("1", 1e-6),
    "m": ("m", 1.0),
    "mm": ("m", 1e-3),
    "cm": ("m", 1e-2),
    "km": ("m", 1e3),
    "m/s": ("m/s", 1.0),
    "mm/s": ("m/s", 1e-3),
    "cm/s": ("m/s", 1e-2),
    "km/s": ("m/s", 1e3),
    "m/s^2": ("m/s^2", 1.0),
    "mm/s^2": ("m/s^2", 1e-3),
    "s": ("s", 1.0),
    "ms": ("s", 1e-3),
    "min": ("s", 60.0),
    "kg": ("kg", 1.0),
    "rad": ("rad", 1.0),
    "mrad": ("rad", 1e-3),
    "urad": ("rad", 1e-6),
    "deg": ("rad", math.pi / 180.0),
    "arcmin": ("rad", math.pi / 180.0 / 60.0),
    "arcsec": ("rad", math.pi / 180.0 / 3600.0),
    "N": ("N", 1.0),
}

#: Uniform variates are clipped to [U_EPS, 1 - U_EPS] before an inverse CDF (finite tails,
#: about 8.2 sigma for a normal).
U_EPS = 2.0**-53

_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_DIM_RE = re.compile(r"^[A-Za-z0-9_]+$")
_MISMATCH_KEY_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*\.[A-Za-z_][A-Za-z0-9_]*$")

_COMMON_KEYS = {"name", "group", "kind", "enabled", "description", "acts_on"}
_KEYS_BY_KIND = {
    "bias": _COMMON_KEYS | {"distribution", "params", "unit", "dims"},
    "process": _COMMON_KEYS | {"distribution", "params", "unit", "dims", "correlation_time_s", "sample_dt_s"},
    "mismatch": _COMMON_KEYS | {"truth", "onboard"},
    "navigation": _COMMON_KEYS | {"params", "unit"},
    "field": _COMMON_KEYS | {"params", "unit"},
}
_PARAM_KEYS = {
    "normal": ({"sigma"}, {"mean", "unit"}),
    "truncnormal": ({"sigma", "low", "high"}, {"mean", "unit"}),
    "uniform": ({"low", "high"}, {"unit"}),
    "mvnormal": ({"cov"}, {"mean", "unit"}),
    "fixed": ({"value"}, {"unit"}),
}


@dataclass(frozen=True, eq=False)
class ErrorSource:
    """One validated error source (parameters already in SI, see the module docstring).

    Attributes
    ----------
    name, group : str
        Unique name (input-column prefix, stream key) and ranking group.
    kind : str
        ``bias``, ``process``, ``mismatch``, ``navigation`` or ``field``.
    distribution : str or None
        One of :data:`DISTRIBUTIONS` (bias, process); None for mismatch, navigation and field.
    params : dict
        SI parameters as float arrays of length ``size`` (``mean``, ``sigma``, ``low``,
        ``high``, ``value``; ``cov`` and its lower Cholesky factor ``chol`` of shape
        (size, size)); for ``navigation`` and ``field`` the free mapping as given.
    unit : str
        SI unit of the samples (``""`` for mismatch and navigation sources).
    dims : tuple of str
        Component names; empty for a scalar source.
    acts_on : str
        ``truth`` or ``onboard``.
    enabled : bool
        Disabled: bias at its nominal value, process off, mismatch off (truth = onboard),
        navigation perfect, field unperturbed.
    correlation_time_s, sample_dt_s : float or None
        Gauss-Markov correlation time and sample interval, s (process only).
    truth, onboard : dict or None
        Mismatch settings ``{"section.key": value or None}``.
    description : str
        Free text.
    """

    name: str
    group: str
    kind: str
    distribution: str | None
    params: dict = field(repr=False)
    unit: str = ""
    dims: tuple[str, ...] = ()
    acts_on: str = "truth"
    enabled: bool = True
    correlation_time_s: float | None = None
    sample_dt_s: float | None = None
    truth: dict | None = None
    onboard: dict | None = None
    description: str = ""

    # ----------------------------------------------------------------- shape
    @property
    def size(self) -> int:
        """Number of scalar components (1 for a scalar source)."""
        return max(1, len(self.dims))

    @property
    def columns(self) -> list[str]:
        """Input-table columns of the source (empty for process, navigation and field sources)."""
        if self.kind in ("process", "navigation", "field"):
            return []
        if self.kind == "mismatch" or not self.dims:
            return [self.name]
        return [f"{self.name}.{d}" for d in self.dims]

    @property
    def component_names(self) -> list[str]:
        """``<name>.<dim>`` per component (``<name>`` for a scalar), whatever the kind."""
        return [self.name] if not self.dims else [f"{self.name}.{d}" for d in self.dims]

    @property
    def is_sampled(self) -> bool:
        """True if the source contributes random per-run inputs (enabled, bias, not fixed)."""
        return self.enabled and self.kind == "bias" and self.distribution != "fixed"

    # ------------------------------------------------------------ statistics
    def nominal(self) -> np.ndarray:
        """Nominal (undispersed) value per component, SI: mean (truncated normal: mean
        clipped to its bounds), uniform midpoint, fixed value. Shape (size,)."""
        self._require_numeric()
        p = self.params
        if self.distribution == "fixed":
            return p["value"].copy()
        if self.distribution == "uniform":
            return 0.5 * (p["low"] + p["high"])
        if self.distribution == "truncnormal":
            return np.clip(p["mean"], p["low"], p["high"])
        return p["mean"].copy()

    def std(self) -> np.ndarray:
        """Scale per component, SI: normal and truncated-normal ``sigma`` (before
        truncation), uniform ``(high - low)/sqrt(12)``, mvnormal ``sqrt(diag(cov))``, fixed 0."""
        self._require_numeric()
        p = self.params
        if self.distribution == "fixed":
            return np.zeros(self.size)
        if self.distribution == "uniform":
            return (p["high"] - p["low"]) / math.sqrt(12.0)
        if self.distribution == "mvnormal":
            return np.sqrt(np.diag(p["cov"]))
        return p["sigma"].copy()

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds per component (``-inf``/``inf`` when unbounded)."""
        self._require_numeric()
        p = self.params
        if self.distribution in ("truncnormal", "uniform"):
            return p["low"].copy(), p["high"].copy()
        if self.distribution == "fixed":
            return p["value"].copy(), p["value"].copy()
        return np.full(self.size, -np.inf), np.full(self.size, np.inf)

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Map uniform variates to samples by the inverse CDF.

        Parameters
        ----------
        u : ndarray, shape (n, size)
            Uniform(0, 1) variates, clipped to ``[U_EPS, 1 - U_EPS]``. For ``mvnormal`` the
            columns are mapped to independent standard normals ``z`` and then correlated:
            ``x = mean + z @ chol.T``.

        Returns
        -------
        ndarray, shape (n, size)
            Samples in the source's SI unit.
        """
        self._require_numeric()
        u = np.clip(np.asarray(u, dtype=float), U_EPS, 1.0 - U_EPS)
        if u.ndim != 2 or u.shape[1] != self.size:
            raise ValueError(f"source '{self.name}': expected u of shape (n, {self.size}), got {u.shape}")
        p = self.params
        if self.distribution == "normal":
            return p["mean"] + p["sigma"] * stats.norm.ppf(u)
        if self.distribution == "truncnormal":
            sig = p["sigma"]
            a = (p["low"] - p["mean"]) / sig
            b = (p["high"] - p["mean"]) / sig
            return stats.truncnorm.ppf(u, a, b, loc=p["mean"], scale=sig)
        if self.distribution == "uniform":
            return p["low"] + (p["high"] - p["low"]) * u
        if self.distribution == "mvnormal":
            return p["mean"] + stats.norm.ppf(u) @ p["chol"].T
        return np.broadcast_to(p["value"], u.shape).copy()

    def _require_numeric(self):
        if self.kind not in ("bias", "process"):
            raise ValueError(f"source '{self.name}' of kind '{self.kind}' has no distribution")

    # -------------------------------------------------------------- export
    def to_dict(self) -> dict:
        """Config mapping of the source (parameters in SI), accepted by :func:`parse_error_source`."""
        out: dict[str, Any] = {"name": self.name, "group": self.group, "kind": self.kind}
        if self.kind in ("bias", "process"):
            out["distribution"] = self.distribution
            keys = {
                "normal": ("mean", "sigma"),
                "truncnormal": ("mean", "sigma", "low", "high"),
                "uniform": ("low", "high"),
                "mvnormal": ("mean", "cov"),
                "fixed": ("value",),
            }[self.distribution]
            if self.kind == "process":
                keys = ("sigma",)
            params = {}
            for k in keys:
                v = self.params[k]
                if k == "cov":
                    params[k] = [[float(x) for x in row] for row in v]
                elif self.dims:
                    params[k] = [float(x) for x in v]
                else:
                    params[k] = float(v[0])
            out["params"] = params
            out["unit"] = self.unit
            if self.dims:
                out["dims"] = list(self.dims)
            if self.kind == "process":
                out["correlation_time_s"] = float(self.correlation_time_s)
                out["sample_dt_s"] = float(self.sample_dt_s)
        elif self.kind == "mismatch":
            out["truth"] = dict(self.truth)
            out["onboard"] = dict(self.onboard)
        else:
            out["params"] = copy.deepcopy(self.params)
            if self.unit:
                out["unit"] = self.unit
        out["acts_on"] = self.acts_on
        out["enabled"] = bool(self.enabled)
        if self.description:
            out["description"] = self.description
        return out


# =============================================================================
# parsing and validation
# =============================================================================
def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _vector(value, size: int, is_scalar: bool, path: str, what: str) -> np.ndarray:
    """A number (broadcast) or, for vector sources, a list of ``size`` numbers -> float array."""
    if _is_number(value):
        arr = np.full(size, float(value))
    elif isinstance(value, (list, tuple)) and not is_scalar:
        if len(value) != size:
            raise ConfigError(path, f"expected {size} values (one per dims entry), got {len(value)}")
        if not all(_is_number(v) for v in value):
            raise ConfigError(path, f"expected a list of numbers for {what}")
        arr = np.array(value, dtype=float)
    else:
        expected = "a number" if is_scalar else f"a number or a list of {size} numbers"
        raise ConfigError(path, f"expected {expected} for {what}, got {value!r}")
    if np.any(np.isnan(arr)):
        raise ConfigError(path, f"{what} must not be NaN")
    return arr


def _finite(arr: np.ndarray, path: str, what: str) -> None:
    if not np.all(np.isfinite(arr)):
        raise ConfigError(path, f"{what} must be finite")


def _check_keys(d: Mapping, allowed: set, path: str) -> None:
    for key in d:
        if key not in allowed:
            raise ConfigError(f"{path}.{key}", f"unknown key (allowed here: {', '.join(sorted(allowed))})")


def _parse_params(dist: str, params: Any, unit: str, dims: tuple, path: str) -> dict:
    ppath = f"{path}.params"
    if not isinstance(params, Mapping):
        raise ConfigError(ppath, f"expected a mapping of parameters for distribution '{dist}'")
    required, optional = _PARAM_KEYS[dist]
    _check_keys(params, required | optional, ppath)
    for key in sorted(required):
        if key not in params:
            raise ConfigError(f"{ppath}.{key}", f"required for distribution '{dist}'")
    factor = 1.0
    if "unit" in params:
        punit = params["unit"]
        if punit not in UNIT_FACTORS:
            raise ConfigError(f"{ppath}.unit", f"unknown unit {punit!r} (known: {', '.join(UNIT_FACTORS)})")
        si, factor = UNIT_FACTORS[punit]
        if si != unit:
            raise ConfigError(f"{ppath}.unit", f"unit {punit!r} converts to {si!r} but the source unit is {unit!r}")
    size = max(1, len(dims))
    scalar = not dims
    out: dict[str, np.ndarray] = {}

    def vec(key, default=None):
        if key not in params:
            return np.full(size, float(default))
        return _vector(params[key], size, scalar, f"{ppath}.{key}", key) * factor

    if dist in ("normal", "truncnormal"):
        out["mean"] = vec("mean", 0.0)
        _finite(out["mean"], f"{ppath}.mean", "mean")
        out["sigma"] = vec("sigma")
        _finite(out["sigma"], f"{ppath}.sigma", "sigma")
        if np.any(out["sigma"] < 0):
            raise ConfigError(f"{ppath}.sigma", f"sigma must be >= 0, got {params['sigma']!r}")
        if dist == "truncnormal":
            if np.any(out["sigma"] <= 0):
                raise ConfigError(f"{ppath}.sigma", "a truncated normal needs sigma > 0")
            out["low"], out["high"] = vec("low"), vec("high")
            if np.any(out["low"] >= out["high"]):
                raise ConfigError(f"{ppath}.low", f"low must be < high (low={params['low']!r}, high={params['high']!r})")
    elif dist == "uniform":
        out["low"], out["high"] = vec("low"), vec("high")
        _finite(out["low"], f"{ppath}.low", "low")
        _finite(out["high"], f"{ppath}.high", "high")
        if np.any(out["low"] >= out["high"]):
            raise ConfigError(f"{ppath}.low", f"low must be < high (low={params['low']!r}, high={params['high']!r})")
    elif dist == "mvnormal":
        if not dims:
            raise ConfigError(f"{path}.dims", "a multivariate normal needs dims (one name per component)")
        cov = params["cov"]
        if (
            not isinstance(cov, (list, tuple))
            or len(cov) != size
            or not all(isinstance(r, (list, tuple)) and len(r) == size and all(_is_number(x) for x in r) for r in cov)
        ):
            raise ConfigError(f"{ppath}.cov", f"expected a {size}x{size} matrix of numbers (dims has {size} entries)")
        c = np.array(cov, dtype=float) * factor**2
        _finite(c, f"{ppath}.cov", "cov")
        scale = float(np.max(np.abs(c))) if c.size else 0.0
        if not np.allclose(c, c.T, rtol=1e-10, atol=1e-12 * scale):
            raise ConfigError(f"{ppath}.cov", "covariance is not symmetric")
        try:
            chol = np.linalg.cholesky(c)
        except np.linalg.LinAlgError:
            raise ConfigError(f"{ppath}.cov", "covariance is not positive definite (Cholesky failed)") from None
        out["mean"] = vec("mean", 0.0)
        _finite(out["mean"], f"{ppath}.mean", "mean")
        out["cov"] = 0.5 * (c + c.T)
        out["chol"] = chol
    else:  # fixed
        out["value"] = vec("value")
        _finite(out["value"], f"{ppath}.value", "value")
    return out


def parse_error_source(spec: Mapping, path: str = "error_source") -> ErrorSource:
    """Validate one error-source mapping and return an :class:`ErrorSource`.

    Parameters
    ----------
    spec : mapping
        ``name`` (identifier, no dots), ``group`` (default: the name), ``kind`` (``bias``
        default, ``process``, ``mismatch``, ``navigation``, ``field``), ``enabled`` (default true),
        ``acts_on`` (``truth`` default or ``onboard``), ``description``; for bias/process
        ``distribution``, ``params``, ``unit`` (SI, required) and ``dims`` (optional list of
        component names); for process ``correlation_time_s`` (>= 0, may be ``.inf``) and
        ``sample_dt_s`` (> 0), ``distribution: normal`` without ``mean``; for mismatch
        ``truth`` and ``onboard`` mappings with the same ``"section.key"`` keys; for
        navigation and field an optional free ``params`` mapping and ``unit``.
    path : str
        Dotted config path of ``spec`` for error messages.

    Raises
    ------
    ConfigError
        naming the dotted path of the bad field and what was expected.
    """
    if not isinstance(spec, Mapping):
        raise ConfigError(path, f"expected a mapping describing an error source, got {type(spec).__name__}")
    name = spec.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ConfigError(f"{path}.name", f"expected an identifier (letters, digits, '_'; no dots), got {name!r}")
    kind = spec.get("kind", "bias")
    if kind not in KINDS:
        raise ConfigError(f"{path}.kind", f"unknown kind {kind!r} (expected one of {', '.join(KINDS)})")
    _check_keys(spec, _KEYS_BY_KIND[kind], path)
    group = spec.get("group", name)
    if not isinstance(group, str) or not group:
        raise ConfigError(f"{path}.group", f"expected a non-empty string, got {group!r}")
    enabled = spec.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ConfigError(f"{path}.enabled", f"expected true or false, got {enabled!r}")
    acts_on = spec.get("acts_on", "truth")
    if acts_on not in ACTS_ON:
        raise ConfigError(f"{path}.acts_on", f"expected one of {', '.join(ACTS_ON)}, got {acts_on!r}")
    description = spec.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{path}.description", "expected a string")
    common = dict(name=name, group=group, kind=kind, acts_on=acts_on, enabled=enabled, description=description)

    if kind == "mismatch":
        sides = {}
        for side in ("truth", "onboard"):
            m = spec.get(side)
            if not isinstance(m, Mapping) or not m:
                raise ConfigError(f"{path}.{side}", "expected a non-empty mapping of 'section.key': value (null = as in the config)")
            for key, val in m.items():
                if not isinstance(key, str) or not _MISMATCH_KEY_RE.match(key):
                    raise ConfigError(f"{path}.{side}", f"key {key!r} must look like 'section.key' (e.g. 'forces.sun')")
                if val is not None and not isinstance(val, (bool, int, float, str)):
                    raise ConfigError(f"{path}.{side}.{key}", f"expected a scalar or null, got {type(val).__name__}")
            sides[side] = dict(m)
        if set(sides["truth"]) != set(sides["onboard"]):
            diff = sorted(set(sides["truth"]) ^ set(sides["onboard"]))
            raise ConfigError(f"{path}.onboard", f"truth and onboard must set the same keys (differ in: {', '.join(diff)})")
        return ErrorSource(distribution=None, params={}, **common, **sides)

    if kind in ("navigation", "field"):
        params = spec.get("params", {})
        if not isinstance(params, Mapping):
            raise ConfigError(f"{path}.params", "expected a mapping")
        unit = spec.get("unit", "")
        if not isinstance(unit, str):
            raise ConfigError(f"{path}.unit", "expected a string")
        return ErrorSource(distribution=None, params=copy.deepcopy(dict(params)), unit=unit, **common)

    dist = spec.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise ConfigError(f"{path}.distribution", f"unknown distribution {dist!r} (expected one of {', '.join(DISTRIBUTIONS)})")
    unit = spec.get("unit")
    if unit not in SI_UNITS:
        hint = ""
        if unit in UNIT_FACTORS:
            hint = f"; write the parameters in {unit!r} with params.unit and set unit: {UNIT_FACTORS[unit][0]!r}"
        raise ConfigError(f"{path}.unit", f"expected an SI unit ({', '.join(SI_UNITS)}), got {unit!r}{hint}")
    dims = spec.get("dims", [])
    if dims is None:
        dims = []
    if not isinstance(dims, (list, tuple)) or not all(isinstance(d, str) and _DIM_RE.match(d) for d in dims):
        raise ConfigError(f"{path}.dims", f"expected a list of component names (letters, digits, '_'), got {dims!r}")
    if len(set(dims)) != len(dims):
        raise ConfigError(f"{path}.dims", f"component names must be unique, got {list(dims)!r}")
    dims = tuple(dims)
    if "params" not in spec:
        raise ConfigError(f"{path}.params", f"required for distribution '{dist}'")

    tau = dt = None
    if kind == "process":
        if dist != "normal":
            raise ConfigError(f"{path}.distribution", f"a process must be 'normal' (zero-mean Gauss-Markov), got {dist!r}")
        if isinstance(spec["params"], Mapping) and "mean" in spec["params"]:
            raise ConfigError(f"{path}.params.mean", "a process is zero-mean; put a constant offset in a separate bias source")
        for key in ("correlation_time_s", "sample_dt_s"):
            if key not in spec:
                raise ConfigError(f"{path}.{key}", "required for kind 'process'")
        tau, dt = spec["correlation_time_s"], spec["sample_dt_s"]
        if not _is_number(tau) or math.isnan(tau) or tau < 0:
            raise ConfigError(f"{path}.correlation_time_s", f"expected a number >= 0 (0 = white, .inf = constant), got {tau!r}")
        if not _is_number(dt) or not math.isfinite(dt) or dt <= 0:
            raise ConfigError(f"{path}.sample_dt_s", f"expected a finite number > 0, got {dt!r}")
        tau, dt = float(tau), float(dt)

    params = _parse_params(dist, spec["params"], unit, dims, path)
    return ErrorSource(
        distribution=dist, params=params, unit=unit, dims=dims,
        correlation_time_s=tau, sample_dt_s=dt, **common,
    )


def parse_error_sources(items: Sequence[Mapping] | None, path_prefix: str = "montecarlo.descent.error_sources") -> list[ErrorSource]:
    """Validate a list of error-source mappings (see :func:`parse_error_source`).

    Also checks that names are unique and that no two mismatches set the same key.
    Paths in errors are ``<path_prefix>.<index>.<field>``.
    """
    if items is None:
        return []
    if not isinstance(items, (list, tuple)):
        raise ConfigError(path_prefix, f"expected a list of error sources, got {type(items).__name__}")
    out: list[ErrorSource] = []
    seen: dict[str, int] = {}
    keys: dict[str, str] = {}
    for i, spec in enumerate(items):
        src = parse_error_source(spec, f"{path_prefix}.{i}")
        if src.name in seen:
            raise ConfigError(f"{path_prefix}.{i}.name", f"duplicate source name {src.name!r} (also item {seen[src.name]})")
        seen[src.name] = i
        if src.kind == "mismatch":
            for key in src.truth:
                if key in keys:
                    raise ConfigError(f"{path_prefix}.{i}.truth", f"key {key!r} is already switched by mismatch {keys[key]!r}")
                keys[key] = src.name
        out.append(src)
    return out


def find_source(sources: Iterable[ErrorSource], name: str) -> ErrorSource:
    """The source called ``name`` (KeyError naming the known sources otherwise)."""
    sources = list(sources)
    for s in sources:
        if s.name == name:
            return s
    raise KeyError(f"no error source {name!r} (known: {', '.join(s.name for s in sources)})")


# =============================================================================
# processes and mismatches (used by the runner)
# =============================================================================
def gauss_markov(rng: np.random.Generator, sigma, tau_s: float, dt_s: float, n: int) -> np.ndarray:
    """Stationary first-order Gauss-Markov sequence sampled every ``dt_s``.

    ``x_0 = sigma w_0``, ``x_k = phi x_{k-1} + sigma sqrt(1 - phi^2) w_k`` with
    ``phi = exp(-dt_s / tau_s)`` and ``w_k`` standard normal (drawn as one
    ``rng.standard_normal((n, d))`` call, so the sequence equals ``n`` successive
    single-sample draws). Each sample has variance ``sigma^2``; the autocorrelation at lag
    ``k`` is ``sigma^2 phi^k``. ``tau_s = 0`` gives white noise, ``tau_s = inf`` a random
    constant.

    Parameters
    ----------
    rng : numpy.random.Generator
        The source's stream (:func:`lunarmc.mc.seeding.source_generator`).
    sigma : float or array_like, shape (d,)
        Stationary standard deviation per component (any unit; output has the same).
    tau_s : float
        Correlation time, s (>= 0, may be inf).
    dt_s : float
        Sample interval, s (> 0).
    n : int
        Number of samples (>= 0).

    Returns
    -------
    ndarray, shape (n,) for scalar ``sigma`` or (n, d)
    """
    sig = np.asarray(sigma, dtype=float)
    if sig.ndim > 1 or np.any(sig < 0) or not np.all(np.isfinite(sig)):
        raise ValueError(f"sigma must be a finite non-negative scalar or 1-D array, got {sigma!r}")
    if not (tau_s >= 0) or not (dt_s > 0) or not math.isfinite(dt_s):
        raise ValueError(f"need tau_s >= 0 and finite dt_s > 0, got tau_s={tau_s!r}, dt_s={dt_s!r}")
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    d = 1 if sig.ndim == 0 else sig.shape[0]
    w = rng.standard_normal((n, d))
    phi = 0.0 if tau_s == 0 else math.exp(-dt_s / tau_s)
    x = np.empty((n, d))
    if n:
        q = math.sqrt(max(0.0, 1.0 - phi * phi))
        x[0] = w[0]
        if n == 1:
            pass
        elif phi == 0.0:
            x[1:] = w[1:]
        elif q == 0.0:
            x[1:] = w[0]
        else:
            from scipy.signal import lfilter

            x[1:] = lfilter([q], [1.0, -phi], w[1:], axis=0, zi=(phi * w[0])[None, :])[0]
        x *= sig.reshape(1, -1) if sig.ndim else sig
    return x[:, 0] if sig.ndim == 0 else x


def process_sequence(source: ErrorSource, run_ss: np.random.SeedSequence, n: int) -> np.ndarray:
    """The Gauss-Markov sequence of a process source for one run, shape (n, size).

    Drawn from the source's own stream ``source_generator(run_ss, source.name)`` with its
    ``sigma``, ``correlation_time_s`` and ``sample_dt_s``; zeros if the source is disabled.
    """
    from lunarmc.mc.seeding import source_generator

    if source.kind != "process":
        raise ValueError(f"source '{source.name}' is of kind '{source.kind}', not 'process'")
    if not source.enabled:
        return np.zeros((int(n), source.size))
    rng = source_generator(run_ss, source.name)
    return gauss_markov(rng, source.params["sigma"], source.correlation_time_s, source.sample_dt_s, n)


def apply_mismatches(cfg: Mapping, sources: Iterable[ErrorSource], active: Mapping[str, bool] | None = None) -> dict:
    """Return a copy of ``cfg`` with the model-mismatch switches applied.

    For each mismatch source and each key ``"section.key"``: a non-null ``onboard`` value
    is written to ``cfg[section]["onboard"][key]``; if the mismatch is on
    (``active.get(name, source.enabled)``) a non-null ``truth`` value is written to
    ``cfg[section]["truth"][key]``; if it is off, the truth takes the onboard value.

    Parameters
    ----------
    cfg : mapping
        Study config with ``gravity``/``forces`` sections holding ``truth`` and ``onboard``.
    sources : iterable of ErrorSource
        Non-mismatch sources are ignored.
    active : mapping name -> bool, optional
        Overrides of the switches (e.g. a runs-table row, or the one-at-a-time ranking).

    Raises
    ------
    ConfigError
        if a switched key's section is missing from ``cfg``.
    """
    out = copy.deepcopy(dict(cfg))
    active = dict(active or {})
    for src in sources:
        if src.kind != "mismatch":
            continue
        on = bool(active.get(src.name, src.enabled))
        for dotted in src.truth:
            section, key = dotted.split(".")
            sec = out.get(section)
            if not isinstance(sec, Mapping) or not isinstance(sec.get("truth"), Mapping) or not isinstance(sec.get("onboard"), Mapping):
                raise ConfigError(f"{section}", f"mismatch {src.name!r} switches {dotted!r} but the config has no {section}.truth/{section}.onboard mappings")
            if src.onboard[dotted] is not None:
                sec["onboard"][key] = src.onboard[dotted]
            if on:
                if src.truth[dotted] is not None:
                    sec["truth"][key] = src.truth[dotted]
            else:
                if key not in sec["onboard"]:
                    raise ConfigError(f"{section}.onboard.{key}", f"mismatch {src.name!r} is off, so the truth copies this value, but it is not set")
                sec["truth"][key] = copy.deepcopy(sec["onboard"][key])
    return out


# =============================================================================
# defaults (montecarlo.md; all 1-sigma, *assumptions*, configurable)
# =============================================================================
#: Mare-basin mascons dispersed by default (models.md lists these and more).
MASCON_BASINS = ("imbrium", "serenitatis", "crisium", "nectaris", "humorum", "orientale")

#: Default parameters of ``gravity_coefficients`` (justified in :mod:`lunarmc.gravity.uncertainty`).
GRAVITY_COEFFICIENT_PARAMS = {"model": "auto", "kaula_k": 2.5e-4, "kaula_scale": 0.5, "taper_degree": 20,
                              "taper_power": 3.5, "degree_min": 2, "degree_max": 30, "sigma_scale": 1.0}


def _mismatch(name, group, keys, description):
    return {
        "name": name, "group": group, "kind": "mismatch",
        "truth": {k: None for k in keys}, "onboard": {k: None for k in keys},
        "description": description,
    }


def _gravity_and_forces() -> list[dict]:
    """Gravity-model dispersions and model mismatches shared by both missions."""
    return [
        {"name": "mascon_mass_scale", "group": "gravity_model", "kind": "bias", "distribution": "normal",
         "params": {"sigma": 20.0, "unit": "%"}, "unit": "1", "dims": list(MASCON_BASINS), "acts_on": "truth",
         "description": "relative error of each basin's point-mascon GM (GM x (1 + value)), fitted to the truth "
                        "field's basin signal; the run adds dispersed minus nominal, high-passed above "
                        "gravity.mascons.base_degree; used when forces.truth.mascons is on"},
        {"name": "mascon_position", "group": "gravity_model", "kind": "bias", "distribution": "normal",
         "params": {"sigma": 20.0, "unit": "km"}, "unit": "m",
         "dims": [f"{b}_{ax}_m" for b in MASCON_BASINS for ax in ("e", "n", "u")], "acts_on": "truth",
         "description": "east/north/up offset of each basin's point mascon; used when forces.truth.mascons is on"},
        {"name": "gravity_coefficients", "group": "gravity_model", "kind": "field", "acts_on": "truth",
         "params": dict(GRAVITY_COEFFICIENT_PARAMS),
         "description": "zero-mean normal perturbation of the truth field's coefficients (formal sigmas if the "
                        "file has them, else sigma_n = kaula_scale kaula_k / n^2 min(1, (n / taper_degree)^"
                        "taper_power) for degree_min <= n <= degree_max; lunarmc.gravity.uncertainty), one draw "
                        "per run from this source's stream; used when forces.truth.gravity_uncertainty is on"},
        _mismatch("gravity_field_truncation", "gravity_model", ["gravity.degree", "gravity.file"],
                  "truth field at gravity.truth.degree vs onboard at gravity.onboard.degree (off: truth = onboard)"),
        _mismatch("third_body_earth", "third_bodies", ["forces.earth"], "Earth third-body perturbation"),
        _mismatch("third_body_sun", "third_bodies", ["forces.sun"], "Sun third-body perturbation"),
        _mismatch("third_body_jupiter", "third_bodies", ["forces.jupiter"], "Jupiter third-body perturbation"),
        _mismatch("srp", "srp", ["forces.srp", "forces.earth_shadow"], "solar radiation pressure with shadows"),
        _mismatch("relativity", "minor_effects", ["forces.relativity"], "Schwarzschild term of the Moon"),
        _mismatch("solid_tide", "minor_effects", ["forces.tide"], "lunar solid tide raised by the Earth (k2)"),
        _mismatch("exosphere_drag", "minor_effects", ["forces.drag"], "drag in the lunar exosphere"),
    ]


def default_descent_sources() -> list[dict]:
    """Default error sources of the powered descent (montecarlo.md, mission A), as config mappings.

    Sensor noise sample intervals (10 Hz) are *assumptions*; a runner with other sensor
    rates passes its own ``dt_s`` to :func:`gauss_markov`. Velocimeter errors are per body
    axis (x, y, z), not per beam.
    """
    xyz = lambda suffix: [f"{a}_{suffix}" for a in ("x", "y", "z")]  # noqa: E731
    out = [
        {"name": "initial_position_rtn", "group": "initial_state", "distribution": "normal",
         "params": {"sigma": [100.0, 300.0, 100.0]}, "unit": "m", "dims": ["r_m", "t_m", "n_m"],
         "description": "ground orbit-determination error of the position at powered-descent start, RTN"},
        {"name": "initial_velocity_rtn", "group": "initial_state", "distribution": "normal",
         "params": {"sigma": [0.1, 0.3, 0.1]}, "unit": "m/s", "dims": ["r_mps", "t_mps", "n_mps"],
         "description": "ground orbit-determination error of the velocity at powered-descent start, RTN"},
        {"name": "ignition_time", "group": "ignition_time", "distribution": "normal",
         "params": {"sigma": 0.1}, "unit": "s", "description": "main-engine ignition time error"},
        {"name": "initial_mass", "group": "initial_mass", "distribution": "normal",
         "params": {"sigma": 5.0}, "unit": "kg", "description": "mass at powered-descent start"},
        {"name": "thrust_bias", "group": "thrust_magnitude", "distribution": "normal",
         "params": {"sigma": 0.3, "unit": "%"}, "unit": "1",
         "description": "additive thrust-magnitude bias as a fraction of the maximum thrust"},
        {"name": "thrust_scale_factor", "group": "thrust_magnitude", "distribution": "normal",
         "params": {"sigma": 0.3, "unit": "%"}, "unit": "1",
         "description": "thrust-magnitude scale-factor error (thrust x (1 + value))"},
        {"name": "thrust_misalignment", "group": "thrust_pointing", "distribution": "normal",
         "params": {"sigma": 0.1, "unit": "deg"}, "unit": "rad", "dims": xyz("rad"),
         "description": "fixed small rotation of the thrust axis, rotation-vector components in the body frame"},
        {"name": "exhaust_velocity_scale", "group": "exhaust_velocity", "distribution": "normal",
         "params": {"sigma": 0.3, "unit": "%"}, "unit": "1",
         "description": "relative exhaust-velocity error (mass flow = thrust / (ve (1 + value)))"},
        {"name": "accelerometer_bias", "group": "accelerometer", "distribution": "normal",
         "params": {"sigma": 3e-4}, "unit": "m/s^2", "dims": xyz("mps2"),
         "description": "accelerometer bias per body axis"},
        {"name": "accelerometer_noise", "group": "accelerometer", "kind": "process", "distribution": "normal",
         "params": {"sigma": 1e-4}, "unit": "m/s^2", "dims": xyz("mps2"),
         "correlation_time_s": 0.0, "sample_dt_s": 0.1,
         "description": "accelerometer white noise per sample at 10 Hz"},
        {"name": "altimeter_bias", "group": "altimeter", "distribution": "normal",
         "params": {"sigma": 0.5}, "unit": "m", "description": "slant-range altimeter constant bias"},
        {"name": "altimeter_scale_factor", "group": "altimeter", "distribution": "normal",
         "params": {"sigma": 0.1, "unit": "%"}, "unit": "1",
         "description": "slant-range altimeter range-proportional bias (range x (1 + value))"},
        {"name": "altimeter_noise", "group": "altimeter", "kind": "process", "distribution": "normal",
         "params": {"sigma": 0.3}, "unit": "m", "correlation_time_s": 0.0, "sample_dt_s": 0.1,
         "description": "slant-range altimeter white noise (10 Hz assumed)"},
        {"name": "velocimeter_bias", "group": "velocimeter", "distribution": "normal",
         "params": {"sigma": 0.05}, "unit": "m/s", "dims": xyz("mps"),
         "description": "Doppler velocimeter bias per body axis"},
        {"name": "velocimeter_noise", "group": "velocimeter", "kind": "process", "distribution": "normal",
         "params": {"sigma": 0.05}, "unit": "m/s", "dims": xyz("mps"),
         "correlation_time_s": 0.0, "sample_dt_s": 0.1,
         "description": "Doppler velocimeter white noise per body axis (10 Hz assumed)"},
    ]
    out += _gravity_and_forces()
    out.append(
        {"name": "dem_height_error", "group": "terrain", "distribution": "normal",
         "params": {"sigma": 0.2}, "unit": "m", "acts_on": "onboard",
         "description": "constant height offset of the onboard DEM against the true terrain"})
    return copy.deepcopy(out)


def default_rendezvous_sources() -> list[dict]:
    """Default error sources of the rendezvous phasing (montecarlo.md, mission B), as config mappings.

    ``orbit_determination`` is a ``navigation`` placeholder: the runner computes the
    navigation error with its filter from tracking data whose station noise is given in
    its ``params`` (range 1 m, range-rate 1 mm/s, *assumption*) and drawn from the source's
    stream. Maneuver errors are per maneuver ``m1`` .. ``m4``; pointing is a small rotation
    per RTN axis.
    """
    mans = ("m1", "m2", "m3", "m4")
    out = [
        {"name": "insertion_heights", "group": "insertion_state", "distribution": "normal",
         "params": {"sigma": [6.3, 0.5], "unit": "km"}, "unit": "m", "dims": ["apolune_m", "perilune_m"],
         "description": "apolune and perilune height errors at orbit insertion (apolune 3-sigma 19 km)"},
        {"name": "insertion_angles", "group": "insertion_state", "distribution": "normal",
         "params": {"sigma": [0.05, 0.01, 0.01], "unit": "deg"}, "unit": "rad",
         "dims": ["u_rad", "i_rad", "raan_rad"],
         "description": "argument of latitude, inclination and node errors at orbit insertion"},
        {"name": "maneuver_magnitude_scale", "group": "maneuver_execution", "distribution": "normal",
         "params": {"sigma": 1.0, "unit": "%"}, "unit": "1", "dims": list(mans),
         "description": "proportional delta-v magnitude error per maneuver (dv x (1 + value))"},
        {"name": "maneuver_magnitude_bias", "group": "maneuver_execution", "distribution": "normal",
         "params": {"sigma": 0.02}, "unit": "m/s", "dims": list(mans),
         "description": "additive delta-v magnitude error per maneuver"},
        {"name": "maneuver_pointing", "group": "maneuver_execution", "distribution": "normal",
         "params": {"sigma": 0.5, "unit": "deg"}, "unit": "rad",
         "dims": [f"{m}_{ax}_rad" for m in mans for ax in ("r", "t", "n")],
         "description": "small rotation of each maneuver's delta-v, rotation-vector components in RTN"},
        {"name": "ascender_mass", "group": "vehicle_mass", "distribution": "normal",
         "params": {"sigma": 10.0}, "unit": "kg", "description": "ascender mass error"},
        {"name": "orbit_determination", "group": "navigation", "kind": "navigation",
         "params": {"range_sigma_m": 1.0, "range_rate_sigma_mps": 1e-3},
         "description": "ground orbit determination before each maneuver, computed by the runner's filter "
                        "from two-way range/range-rate with this station noise"},
    ]
    out += _gravity_and_forces()
    return copy.deepcopy(out)


# =============================================================================
# config section -> sources
# =============================================================================
MISSIONS = {"descent": default_descent_sources, "rendezvous": default_rendezvous_sources}


def _merge_source(base: dict, change: Mapping) -> dict:
    out = copy.deepcopy(base)
    for key, val in change.items():
        if key == "params" and isinstance(val, Mapping) and "distribution" not in change and isinstance(out.get("params"), Mapping):
            out["params"] = {**out["params"], **copy.deepcopy(dict(val))}
        elif key in ("truth", "onboard") and isinstance(val, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = {**out[key], **copy.deepcopy(dict(val))}
        else:
            out[key] = copy.deepcopy(val)
    return out


def resolve_error_source_specs(cfg: Mapping, mission: str) -> list[dict]:
    """The error-source mappings of a mission after defaults and overrides (not yet parsed).

    Reads ``cfg["montecarlo"][mission]``: ``error_sources`` (a list; absent or null = the
    spec defaults of the mission) and ``error_source_overrides`` (mapping source name ->
    partial mapping merged onto that source: ``params``, ``truth`` and ``onboard`` are
    merged key by key unless ``distribution`` is also given, in which case ``params`` is
    replaced; e.g. ``{thrust_bias: {params: {sigma: 0.5}}, srp: {enabled: false}}``).

    Raises
    ------
    ConfigError
        ``montecarlo.<mission>.error_source_overrides.<name>`` for an unknown source.
    """
    if mission not in MISSIONS:
        raise ConfigError("montecarlo", f"unknown mission {mission!r} (expected one of {', '.join(MISSIONS)})")
    section = ((cfg or {}).get("montecarlo") or {}).get(mission) or {}
    prefix = f"montecarlo.{mission}"
    specs = section.get("error_sources")
    specs = MISSIONS[mission]() if specs is None else copy.deepcopy(list(specs)) if isinstance(specs, (list, tuple)) else specs
    if not isinstance(specs, list):
        raise ConfigError(f"{prefix}.error_sources", f"expected a list of error sources, got {type(specs).__name__}")
    overrides = section.get("error_source_overrides") or {}
    if not isinstance(overrides, Mapping):
        raise ConfigError(f"{prefix}.error_source_overrides", "expected a mapping of source name -> fields to change")
    index = {s.get("name"): i for i, s in enumerate(specs) if isinstance(s, Mapping)}
    for name, change in overrides.items():
        path = f"{prefix}.error_source_overrides.{name}"
        if name not in index:
            raise ConfigError(path, f"unknown error source {name!r} (known: {', '.join(str(k) for k in index)})")
        if not isinstance(change, Mapping):
            raise ConfigError(path, "expected a mapping of fields to change")
        if "name" in change and change["name"] != name:
            raise ConfigError(f"{path}.name", "an override cannot rename a source")
        specs[index[name]] = _merge_source(specs[index[name]], change)
    return specs


def mission_error_sources(cfg: Mapping, mission: str) -> list[ErrorSource]:
    """Parsed and validated error sources of ``mission`` from a study config
    (:func:`resolve_error_source_specs` then :func:`parse_error_sources`)."""
    return parse_error_sources(resolve_error_source_specs(cfg, mission), f"montecarlo.{mission}.error_sources")


def check_error_source_config(cfg: Mapping) -> None:
    """Config check (for ``lunarmc.config_checks.register``): validates the error sources of
    every mission section present under ``montecarlo``; raises ConfigError with the path."""
    mc = (cfg or {}).get("montecarlo") or {}
    for mission in MISSIONS:
        if mission in mc:
            mission_error_sources(cfg, mission)

"""The per-run gravity anomaly of a Monte Carlo truth: mascon dispersion + coefficient uncertainty.

A run's truth gravity is the nominal truth field (``gravity.truth``, unchanged, so the
nominal truth of every study is the field alone) plus a zero-mean anomaly, packed as a
separate term of the force model (:func:`lunarmc.forces.with_anomaly`,
:func:`lunarmc.core.forces.anomaly_pa`):

* ``forces.truth.mascons``: the basin point mascons fitted to the truth field
  (:func:`lunarmc.gravity.mascons.cached_basin_fit`, settings ``gravity.mascons``, basins
  = the dims of the ``mascon_mass_scale`` source) are dispersed with the run's
  ``mascon_mass_scale`` (GM x (1 + e)) and ``mascon_position`` (east/north/up offsets)
  inputs; the anomaly is the dispersed minus the nominal points, minus their expansion to
  the base degree (:meth:`lunarmc.gravity.mascons.MasconDispersion.anomaly`).
* ``forces.truth.gravity_uncertainty``: the ``gravity_coefficients`` source (kind
  ``field``) draws ``(dC, dS)`` from its own stream ``source_generator(run_ss,
  "gravity_coefficients")``, one draw per run
  (:class:`lunarmc.gravity.uncertainty.CoefficientUncertainty`).

A run whose mascon draws are all zero and whose coefficient source is disabled (or has
nothing to perturb) flies the nominal force arrays themselves: bit-identical to the field
alone. Used by both Monte Carlo adapters (:mod:`lunarmc.descent.montecarlo`,
:mod:`lunarmc.rendezvous.montecarlo`).
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from typing import Any, Mapping

import numpy as np

from lunarmc.errors import ConfigError

#: Names of the error sources the anomaly reads.
MASS_SOURCE = "mascon_mass_scale"
POSITION_SOURCE = "mascon_position"
COEFFICIENT_SOURCE = "gravity_coefficients"


@dataclasses.dataclass(frozen=True, eq=False)
class TruthAnomaly:
    """What a mission's Monte Carlo adds to its nominal truth field per run.

    Attributes
    ----------
    mascons : lunarmc.gravity.mascons.MasconDispersion or None
        None: ``forces.truth.mascons`` off, or no basin signal in the truth field.
    coefficients : lunarmc.gravity.uncertainty.CoefficientUncertainty or None
        None: ``forces.truth.gravity_uncertainty`` off or the source absent / disabled.
    position_index : numpy.ndarray (3K,) of int
        For each component of ``mascon_position``: ``3 * basin + axis`` (e, n, u).
    description : dict
        For the outputs' ``models`` field (fitted GMs and depths, fit quality, the
        coefficient model and its expected RMS acceleration).
    """

    mascons: Any
    coefficients: Any
    position_index: np.ndarray
    description: dict

    @property
    def active(self) -> bool:
        return self.mascons is not None or (self.coefficients is not None and self.coefficients.active)

    def run_terms(self, values: Mapping, run_ss: np.random.SeedSequence | None, srcs):
        """``(mascon rows, dC, dS)`` of one run (``rows`` (2J, 4); ``dC``/``dS`` None = no term).

        Parameters
        ----------
        values : mapping
            The run's inputs by source (:func:`lunarmc.mc.samplers.inputs_by_source`);
            a missing mascon source counts as zero.
        run_ss : SeedSequence or None
            The run's root seed sequence (the coefficient draw's stream). None: no draw.
        srcs : list of ErrorSource
            The run's sources (an absent or disabled ``gravity_coefficients`` draws nothing).
        """
        from lunarmc.mc.seeding import source_generator

        rows = np.zeros((0, 4))
        dC = dS = None
        mm = self.mascons
        if mm is not None:
            k = len(mm.names)
            scale = _vector(values, MASS_SOURCE, k)
            pos = np.zeros(3 * k)
            if POSITION_SOURCE in values and values[POSITION_SOURCE] is not None:
                a = np.asarray(values[POSITION_SOURCE], dtype=np.float64).reshape(-1)
                if a.size != self.position_index.size:
                    raise ValueError(f"error source {POSITION_SOURCE!r}: expected {self.position_index.size} "
                                     f"components, got {a.size}")
                pos[self.position_index] = a
            rows, dC, dS = mm.anomaly(scale, pos.reshape(k, 3))
        cu = self.coefficients
        src = next((s for s in srcs if s.name == COEFFICIENT_SOURCE), None)
        if cu is not None and cu.active and run_ss is not None and src is not None and src.enabled:
            c, s = cu.draw(source_generator(run_ss, COEFFICIENT_SOURCE))
            dC, dS = _add_coefficients(dC, dS, c, s)
        return rows, dC, dS

    def apply(self, force_arrays, values: Mapping, run_ss, srcs):
        """The run's truth force arrays: ``force_arrays`` itself when the run has no anomaly,
        else :func:`lunarmc.forces.with_anomaly` of it (the caller sizes the work buffer
        with :func:`lunarmc.forces.make_work`)."""
        from lunarmc.forces import with_anomaly

        if not self.active:
            return force_arrays
        rows, dC, dS = self.run_terms(values, run_ss, srcs)
        if rows.shape[0] == 0 and dC is None:
            return force_arrays
        return with_anomaly(force_arrays, rows if rows.shape[0] else None, dC, dS)


def _vector(values, name, n):
    v = values.get(name)
    if v is None:
        return np.zeros(n)
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size != n:
        raise ValueError(f"error source {name!r}: expected {n} components, got {a.size}")
    return a


def _add_coefficients(C1, S1, C2, S2):
    if C1 is None:
        return np.array(C2, dtype=np.float64), np.array(S2, dtype=np.float64)
    n = max(C1.shape[0], C2.shape[0])
    C = np.zeros((n, n))
    S = np.zeros((n, n))
    C[: C1.shape[0], : C1.shape[0]] += C1
    S[: S1.shape[0], : S1.shape[0]] += S1
    C[: C2.shape[0], : C2.shape[0]] += C2
    S[: S2.shape[0], : S2.shape[0]] += S2
    return C, S


def _position_index(src, names, prefix):
    """Map ``mascon_position`` dims ``<basin>_<e|n|u>_m`` to ``3 * basin + axis``."""
    idx = {str(n).lower(): i for i, n in enumerate(names)}
    axes = {"e": 0, "n": 1, "u": 2}
    out = []
    for d in (src.dims if src is not None else ()):
        m = re.match(r"^(.*)_([enu])_m$", d)
        if m is None or m.group(1).lower() not in idx:
            raise ConfigError(f"{prefix}.{POSITION_SOURCE}.dims",
                              f"component {d!r} must be '<basin>_<e|n|u>_m' with a basin of {MASS_SOURCE}")
        out.append(3 * idx[m.group(1).lower()] + axes[m.group(2)])
    if len(set(out)) != len(out):
        raise ConfigError(f"{prefix}.{POSITION_SOURCE}.dims", "a basin axis appears twice")
    return np.array(out, dtype=np.int64)


def truth_anomaly(cfg: Mapping, srcs, mission: str, field=None) -> TruthAnomaly:
    """The per-run anomaly model of a mission's truth (see the module docstring).

    Parameters
    ----------
    cfg : mapping
        Validated config (the scenario's).
    srcs : list of ErrorSource
        The mission's sources (the basins are the dims of ``mascon_mass_scale``, default
        :data:`lunarmc.mc.dispersions.MASCON_BASINS`).
    mission : str
        For error paths (``montecarlo.<mission>.error_sources``).
    field : GravityField, optional
        The truth field (default: :func:`lunarmc.models.load_gravity` of ``gravity.truth``).

    Raises
    ------
    ConfigError
        An anomaly switch on in ``forces.onboard``, unknown basins, bad ``mascon_position``
        dims, bad ``gravity_coefficients`` parameters.
    """
    from lunarmc.gravity.mascons import MasconDispersion, cached_basin_fit
    from lunarmc.gravity.uncertainty import CoefficientUncertainty
    from lunarmc.mc.dispersions import MASCON_BASINS

    prefix = f"montecarlo.{mission}.error_sources"
    on = ((cfg.get("forces") or {}).get("onboard") or {})
    for key in ("mascons", "gravity_uncertainty"):
        if on.get(key):
            raise ConfigError(f"forces.onboard.{key}", "the onboard models have no per-run gravity anomaly; switch it off")
    truth = ((cfg.get("forces") or {}).get("truth") or {})
    desc: dict = {}
    mm = None
    pos_idx = np.zeros(0, dtype=np.int64)
    if field is None and (truth.get("mascons") or truth.get("gravity_uncertainty")):
        from lunarmc.models import load_gravity

        field, _ = load_gravity(cfg, "truth")
    r_sphere = float((cfg.get("constants") or {}).get("r_moon_sphere_m", 1737.4e3))
    if truth.get("mascons"):
        msrc = next((s for s in srcs if s.name == MASS_SOURCE), None)
        names = [str(d) for d in msrc.dims] if (msrc is not None and msrc.dims) else list(MASCON_BASINS)
        from lunarmc.gravity.mascons import fit_settings

        base = int(fit_settings(cfg)["base_degree"])
        if int(field.nmax) <= base:
            note = (f"mascon dispersion inactive: the truth field ({getattr(field, 'name', '?')}, degree {field.nmax}) "
                    f"has no basin signal above gravity.mascons.base_degree {base}")
            warnings.warn(note, stacklevel=2)
            desc["mascons"] = {"active": False, "note": note}
        else:
            try:
                fit, info = cached_basin_fit(cfg, field, names)
            except KeyError as exc:
                raise ConfigError(f"{prefix}.{MASS_SOURCE}.dims", str(exc.args[0])) from None
            psrc = next((s for s in srcs if s.name == POSITION_SOURCE), None)
            pos_idx = _position_index(psrc, fit.mascons.names, prefix)
            mm = MasconDispersion.from_fit(fit, r_sphere_m=r_sphere)
            d = mm.describe()
            d["active"] = True
            d["cache"] = {k: v for k, v in info.items() if k != "path"}
            desc["mascons"] = d
    cu = None
    if truth.get("gravity_uncertainty"):
        csrc = next((s for s in srcs if s.name == COEFFICIENT_SOURCE), None)
        if csrc is None:
            desc["coefficients"] = {"active": False, "note": f"no {COEFFICIENT_SOURCE} error source"}
        else:
            cu = CoefficientUncertainty.from_params(csrc.params, field, f"{prefix}.{COEFFICIENT_SOURCE}.params")
            d = cu.describe(field.gm_m3ps2, field.r_ref_m, r_sphere)
            if not csrc.enabled:
                d["active"] = False
                d["note"] = (d.get("note", "") + "; " if d.get("note") else "") + "source disabled"
            desc["coefficients"] = d
    return TruthAnomaly(mm, cu, pos_idx, desc)


def check_config(cfg: Mapping) -> None:
    """Semantic checks of the anomaly settings (registered by :mod:`lunarmc.mc.checks`).

    The anomaly switches are off onboard; ``gravity.mascons.depth_km`` is increasing; for
    every mission section present, the ``mascon_mass_scale`` dims are known basins, the
    ``mascon_position`` dims are ``<basin>_<e|n|u>_m`` of those basins and the
    ``gravity_coefficients`` parameters are valid. Raises ConfigError naming the path.
    """
    from lunarmc.gravity.mascons import basin_table
    from lunarmc.gravity.uncertainty import CoefficientUncertainty
    from lunarmc.mc.dispersions import MASCON_BASINS, MISSIONS, mission_error_sources

    on = ((cfg.get("forces") or {}).get("onboard") or {})
    for key in ("mascons", "gravity_uncertainty"):
        if on.get(key):
            raise ConfigError(f"forces.onboard.{key}", "the onboard models have no per-run gravity anomaly "
                                                       "(it is the truth's uncertainty); switch it off")
    d = (((cfg.get("gravity") or {}).get("mascons") or {}).get("depth_km"))
    if d is not None and not (len(d) == 2 and 0 < d[0] < d[1]):
        raise ConfigError("gravity.mascons.depth_km", f"expected [min, max] with 0 < min < max, got {d!r}")
    mc = cfg.get("montecarlo") or {}
    for mission in MISSIONS:
        if mission not in mc:
            continue
        prefix = f"montecarlo.{mission}.error_sources"
        srcs = mission_error_sources(cfg, mission)
        msrc = next((s for s in srcs if s.name == MASS_SOURCE), None)
        names = [str(x) for x in msrc.dims] if (msrc is not None and msrc.dims) else list(MASCON_BASINS)
        try:
            basin_table(names)
        except KeyError as exc:
            raise ConfigError(f"{prefix}.{MASS_SOURCE}.dims", str(exc.args[0])) from None
        _position_index(next((s for s in srcs if s.name == POSITION_SOURCE), None), names, prefix)
        csrc = next((s for s in srcs if s.name == COEFFICIENT_SOURCE), None)
        if csrc is not None:
            CoefficientUncertainty.validate_params(csrc.params, f"{prefix}.{COEFFICIENT_SOURCE}.params")

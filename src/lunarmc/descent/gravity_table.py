"""The truth SH field of a descent tabulated along its corridor (public layer).

:func:`build_gravity_table` packs a :data:`lunarmc.core.gravity_table.GravityTable` for a
truth force model and a nominal descent trajectory: a box in the corridor coordinates
``(q, s, r)`` of :mod:`lunarmc.core.gravity_table` covering the nominal flight with margins
(along-track, cross-track, below and above), nodes every ``along_spacing_m`` /
``cross_spacing_m`` / ``radial_spacing_m``, each node the exact Pines sum of the force
model's field minus its central term. Points outside the box use the exact sum, so the
margins only decide how much of a dispersed flight is tabulated.

Settings (``descent.truth_gravity_table`` in the config, :func:`table_settings`): ``enabled``
and the spacings/margins above. Error bound of the default grid against the exact degree-50
LP165P sum over the whole box: see ``tests/test_gravity_table.py`` and the README.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from lunarmc.core import forces as cf
from lunarmc.core import gravity_table as kg
from lunarmc.errors import ConfigError

__all__ = ["TableSettings", "table_settings", "build_gravity_table", "corridor_basis", "field_key",
           "table_nodes"]


@dataclass(frozen=True)
class TableSettings:
    """Grid of the corridor table (all lengths in m).

    Attributes
    ----------
    enabled : bool
        Use the table in the descent truth (False: the exact SH sum everywhere).
    along_spacing_m, cross_spacing_m, radial_spacing_m : float
        Node spacing along the track (at the reference sphere), across it, and in radius.
    along_margin_m, cross_margin_m : float
        Box beyond the nominal flight's extent along and across the track.
    below_margin_m, above_margin_m : float
        Box below the lowest and above the highest point of the nominal flight.
    """

    enabled: bool = True
    along_spacing_m: float = 2000.0
    cross_spacing_m: float = 2000.0
    radial_spacing_m: float = 1000.0
    along_margin_m: float = 30000.0
    cross_margin_m: float = 8000.0
    below_margin_m: float = 4000.0
    above_margin_m: float = 6000.0

    KEYS = ("enabled", "along_spacing_m", "cross_spacing_m", "radial_spacing_m", "along_margin_m",
            "cross_margin_m", "below_margin_m", "above_margin_m")


def table_settings(cfg: Mapping | None) -> TableSettings:
    """Settings from ``descent.truth_gravity_table`` of a config (defaults for missing keys).

    Raises
    ------
    ConfigError
        ``descent.truth_gravity_table.<key>``: not a bool (``enabled``) or not a positive
        number (spacings; margins >= 0).
    """
    d = ((cfg or {}).get("descent") or {}).get("truth_gravity_table") or {}
    kw = {}
    for k in TableSettings.KEYS:
        if k not in d:
            continue
        v = d[k]
        path = f"descent.truth_gravity_table.{k}"
        if k == "enabled":
            if not isinstance(v, bool):
                raise ConfigError(path, f"expected true or false, got {v!r}")
            kw[k] = v
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(path, f"expected a finite number, got {v!r}")
        if (k.endswith("spacing_m") and v <= 0) or v < 0:
            raise ConfigError(path, f"must be {'> 0' if k.endswith('spacing_m') else '>= 0'}, got {v}")
        kw[k] = float(v)
    return TableSettings(**kw)


def field_key(fa) -> tuple:
    """What a table depends on in a force model: degree, order, GM, radius, coefficients."""
    n = int(fa.flags[cf.F_NMAX])
    m = int(fa.flags[cf.F_MMAX])
    C = np.ascontiguousarray(fa.C[:n + 1, :n + 1])
    S = np.ascontiguousarray(fa.S[:n + 1, :n + 1])
    return (n, m, float(fa.params[cf.P_GM_MOON]), float(fa.params[cf.P_R_REF]), C.tobytes(), S.tobytes())


def _pa_positions(t_tdb_s, r_mci_m, fa) -> np.ndarray:
    out = np.empty((len(t_tdb_s), 3))
    for k, (t, r) in enumerate(zip(t_tdb_s, r_mci_m)):
        m = np.array(cf._rotation_if_needed(float(t), fa)).reshape(3, 3)
        out[k] = m @ r
    return out


def corridor_basis(p_pa_m: np.ndarray) -> np.ndarray:
    """Rows ``e1, e2, n`` (PA) of the corridor through PA positions ``p`` (first to last)."""
    p = np.asarray(p_pa_m, dtype=np.float64)
    e1 = p[0] / np.linalg.norm(p[0])
    n = np.cross(p[0], p[-1])
    if np.linalg.norm(n) == 0.0:
        raise ValueError("corridor_basis: the first and last positions are parallel")
    n /= np.linalg.norm(n)
    e2 = np.cross(n, e1)
    return np.array([e1, e2, n])


def table_nodes(p_pa_m, basis, st: TableSettings, r_ref_m: float):
    """Node coordinates ``(q, s, r)`` of the box around PA positions ``p`` (with margins and
    one extra node on each side for the cubic stencil)."""
    p = np.asarray(p_pa_m, dtype=np.float64)
    u = p @ basis[0]
    v = p @ basis[1]
    w = p @ basis[2]
    r = np.linalg.norm(p, axis=1)
    q = v / u
    s = w / r
    dq = st.along_spacing_m / r_ref_m
    ds = st.cross_spacing_m / r_ref_m
    qm = st.along_margin_m / r_ref_m
    sm = st.cross_margin_m / r_ref_m

    def nodes(lo, hi, h):
        n = int(math.ceil((hi - lo) / h)) + 1
        return lo - h + h * np.arange(n + 2)

    return (nodes(q.min() - qm, q.max() + qm, dq), nodes(s.min() - sm, s.max() + sm, ds),
            nodes(r.min() - st.below_margin_m, r.max() + st.above_margin_m, st.radial_spacing_m))


def build_gravity_table(fa, t_tdb_s, r_mci_m, settings: TableSettings | None = None):
    """Tabulate the SH field of force model ``fa`` along a nominal descent.

    Parameters
    ----------
    fa : ForceArrays
        Truth force model (its SH field ``C, S`` to ``flags[F_NMAX]``; its rotation model
        maps the trajectory to PA).
    t_tdb_s : array_like (N,)
        Times of the nominal trajectory, TDB s.
    r_mci_m : array_like (N, 3)
        Positions of the nominal trajectory, MCI, m.
    settings : TableSettings, optional

    Returns
    -------
    GravityTable
        ``meta[M_ON]`` is 0 (always the exact sum) when the settings disable the table or
        the field has no SH terms (``flags[F_NMAX] < 1``).
    """
    st = settings or TableSettings()
    meta = np.zeros(kg.N_META)
    nmax = int(fa.flags[cf.F_NMAX])
    if not st.enabled or nmax < 1:
        return kg.GravityTable(meta, np.zeros((0, 0, 0, 3)))
    t = np.asarray(t_tdb_s, dtype=np.float64).reshape(-1)
    r = np.asarray(r_mci_m, dtype=np.float64).reshape(-1, 3)
    p = _pa_positions(t, r, fa)
    basis = corridor_basis(p)
    r_ref = float(fa.params[cf.P_R_SPHERE]) or float(np.linalg.norm(p[-1]))
    qn, sn, rn = table_nodes(p, basis, st, r_ref)
    meta[kg.M_ON] = 1.0
    meta[kg.M_E1:kg.M_E1 + 3] = basis[0]
    meta[kg.M_E2:kg.M_E2 + 3] = basis[1]
    meta[kg.M_EN:kg.M_EN + 3] = basis[2]
    meta[kg.M_Q0], meta[kg.M_DQ] = qn[0], qn[1] - qn[0]
    meta[kg.M_S0], meta[kg.M_DS] = sn[0], sn[1] - sn[0]
    meta[kg.M_R0], meta[kg.M_DR] = rn[0], rn[1] - rn[0]
    meta[kg.M_GM] = float(fa.params[cf.P_GM_MOON]) * float(fa.C[0, 0])
    meta[kg.M_NMAX] = nmax
    meta[kg.M_MMAX] = int(fa.flags[cf.F_MMAX])
    # nodes exactly on the uniform grid the kernel indexes
    qn = meta[kg.M_Q0] + meta[kg.M_DQ] * np.arange(qn.size)
    sn = meta[kg.M_S0] + meta[kg.M_DS] * np.arange(sn.size)
    rn = meta[kg.M_R0] + meta[kg.M_DR] * np.arange(rn.size)
    grid = np.empty((qn.size, sn.size, rn.size, 3))
    work = np.empty(int(fa.flags[cf.F_WORK_SIZE]))
    kg.fill_table(meta, qn, sn, rn, fa, work, grid)
    return kg.GravityTable(meta, grid)

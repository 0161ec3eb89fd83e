"""Gravity-field container and coefficient-file readers (public layer).

Frames and units: coefficients are fully normalised (geodesy convention, no
Condon-Shortley phase), for the body-fixed principal-axis (PA) frame of the field;
GM in m^3/s^2, reference radius in m. Evaluation goes through the numba kernels of
:mod:`lunarmc.core.harmonics`.

Formats (see ``../shared/spec/models.md`` "Lunar gravity field"):

* GMAT ``.cof``: ``POTFIELD`` header (degree cols 9-11, order 12-14, then an integer
  flag, GM [m^3/s^2], R [m], normalisation flag), ``RECOEF`` rows (n cols 9-11,
  m 12-14, C cols 18-38, S cols 39-59, S blank for m = 0), comment lines start with
  ``C``, ``END`` ends the file (1-based columns; as read by GMAT's
  ``GravityFileUtil::ReadCofFile``).
* PDS SHADR (``.tab``/``.sha``): header ``R_km, GM_km3s2, sigma_GM, degree, order,
  normalisation_state[, ref_lon, ref_lat]``, then ``n, m, C, S[, sigma_C, sigma_S]``.
* plain tables ``n m C S [sigma_C sigma_S]``, comma and/or whitespace separated,
  optionally with the pykep first line ``R_km,GM_km3s2,degree,order`` (values) or an
  STK ``.grv`` keyword header (``Degree``, ``Gm`` [m^3/s^2], ``RefDistance`` [m],
  ``Normalized``, ``BEGIN Coefficients`` ... ``END Coefficients``).

``C[0, 0]`` is set to 1 when the file omits it or gives 0 (files that store the
perturbing field only); the kernels include the central term through it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import re
from pathlib import Path

import numpy as np

from lunarmc.constants import GM_MOON_M3PS2
from lunarmc.core import harmonics as _h
from lunarmc.errors import InputError

#: Kaula-rule constant for the Moon, ``sigma_n = K / n^2`` per normalised coefficient
#: (Konopliv et al. 2001, LP100 solution: 2.5e-4 / n^2). Used by
#: :meth:`GravityField.perturbed` when a file carries no formal sigmas.
KAULA_K_MOON = 2.5e-4

#: Reference radius of the built-in field, m (the LP/GRAIL fields' 1738 km).
BUILTIN_R_REF_M = 1738.0e3

FORMATS = ("auto", "gmat_cof", "shadr", "nmcs")


class DegreeError(InputError):
    """A degree above what a field holds was requested (``available``: the field's degree)."""

    def __init__(self, message: str, available: int):
        super().__init__(message)
        self.available = int(available)


@functools.lru_cache(maxsize=8)
def harmonic_table(nmax):
    """Cached :func:`lunarmc.core.harmonics.sh_prepare` table for degree ``nmax``.

    The returned array is shared between callers: do not modify it.
    """
    return _h.sh_prepare(int(nmax))


def _readonly(a):
    a = np.ascontiguousarray(a, dtype=np.float64)
    a.flags.writeable = False
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class GravityField:
    """A fully normalised spherical-harmonic gravity field in the body-fixed (PA) frame.

    Parameters
    ----------
    name : str
        Model name (e.g. ``"LP165P"``).
    gm_m3ps2 : float
        GM used with these coefficients, m^3/s^2.
    r_ref_m : float
        Reference radius of the coefficients, m.
    C, S : numpy.ndarray
        Fully normalised coefficients, float64 ``(N+1, N+1)`` indexed ``[n, m]``,
        ``N >= nmax``; stored trimmed to ``(nmax+1, nmax+1)`` and read-only.
        ``C[0, 0]`` (normally 1) is the central term.
    nmax : int
        Degree of the field as used (``>= 0``; 0 = point mass).
    source : str
        Path of the file it was read from, or ``"builtin"``.
    normalized : bool
        Must be True (only fully normalised coefficients are supported).
    sigma_C, sigma_S : numpy.ndarray or None
        Formal one-sigma uncertainties, same shape as ``C``, when the file has them.
    mmax : int or None
        Order as used (``None`` = ``nmax``); orders above it are zero in ``C``/``S``.
    builtin : bool
        True for the built-in default field.
    format : str
        Reader that produced it (``gmat_cof``, ``shadr``, ``nmcs``, ``builtin``, ...).
    file_nmax : int or None
        Degree available in the file.
    gm_r_from : str
        Where GM and R came from: ``"file"``, ``"override"`` or ``"builtin"``.
    notes : tuple of str
        Anything a reader of the outputs should know (e.g. C00 set to 1).
    """

    name: str
    gm_m3ps2: float
    r_ref_m: float
    C: np.ndarray
    S: np.ndarray
    nmax: int
    source: str
    normalized: bool = True
    sigma_C: np.ndarray | None = None
    sigma_S: np.ndarray | None = None
    mmax: int | None = None
    builtin: bool = False
    format: str = ""
    file_nmax: int | None = None
    gm_r_from: str = "file"
    notes: tuple = ()

    def __post_init__(self):
        where = f"gravity field '{self.name}' ({self.source})"
        nmax = int(self.nmax)
        if nmax < 0:
            raise InputError(f"{where}: nmax must be >= 0, got {nmax}")
        mmax = nmax if self.mmax is None else int(self.mmax)
        if not 0 <= mmax <= nmax:
            raise InputError(f"{where}: mmax must be in [0, nmax={nmax}], got {mmax}")
        if not self.normalized:
            raise InputError(f"{where}: only fully normalised coefficients are supported")
        gm = float(self.gm_m3ps2)
        r_ref = float(self.r_ref_m)
        if not (math.isfinite(gm) and gm > 0.0):
            raise InputError(f"{where}: GM must be a positive number of m^3/s^2, got {gm}")
        if not (math.isfinite(r_ref) and r_ref > 0.0):
            raise InputError(f"{where}: reference radius must be positive (m), got {r_ref}")
        arrays = {}
        for key in ("C", "S", "sigma_C", "sigma_S"):
            a = getattr(self, key)
            if a is None:
                if key in ("C", "S"):
                    raise InputError(f"{where}: {key} is required")
                arrays[key] = None
                continue
            a = np.asarray(a, dtype=np.float64)
            if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < nmax + 1:
                raise InputError(
                    f"{where}: {key} must be a square (N+1, N+1) array with N >= nmax={nmax}, "
                    f"got shape {a.shape}"
                )
            a = np.array(a[: nmax + 1, : nmax + 1], dtype=np.float64)
            a[:, mmax + 1 :] = 0.0
            a[np.triu_indices(nmax + 1, 1)] = 0.0
            if not np.all(np.isfinite(a)):
                raise InputError(f"{where}: {key} contains non-finite values")
            arrays[key] = _readonly(a)
        object.__setattr__(self, "nmax", nmax)
        object.__setattr__(self, "mmax", mmax)
        object.__setattr__(self, "gm_m3ps2", gm)
        object.__setattr__(self, "r_ref_m", r_ref)
        object.__setattr__(self, "notes", tuple(self.notes))
        for key, a in arrays.items():
            object.__setattr__(self, key, a)

    # -- derived fields ---------------------------------------------------------

    @property
    def has_sigmas(self):
        """True when formal sigmas are available."""
        return self.sigma_C is not None and self.sigma_S is not None

    def truncated(self, nmax, mmax=None):
        """The same field truncated to degree ``nmax`` and order ``mmax`` (default ``nmax``).

        Raises
        ------
        ValueError
            If ``nmax`` exceeds the degree of this field or ``mmax > nmax``.
        """
        nmax = int(nmax)
        if nmax > self.nmax or nmax < 0:
            raise DegreeError(
                f"gravity field '{self.name}' ({self.source}): degree {nmax} requested, "
                f"but the field has degree {self.nmax}", self.nmax
            )
        mmax = nmax if mmax is None else int(mmax)
        if mmax > nmax or mmax < 0:
            raise InputError(
                f"gravity field '{self.name}': order {mmax} must be in [0, {nmax}]"
            )
        return dataclasses.replace(self, nmax=nmax, mmax=min(mmax, self.mmax))

    def with_gm_r(self, gm_m3ps2=None, r_ref_m=None):
        """Copy with GM and/or reference radius replaced (recorded as ``"override"``)."""
        if gm_m3ps2 is None and r_ref_m is None:
            return self
        gm = self.gm_m3ps2 if gm_m3ps2 is None else float(gm_m3ps2)
        r = self.r_ref_m if r_ref_m is None else float(r_ref_m)
        notes = self.notes
        if self.gm_r_from == "file":
            notes = notes + (
                f"GM/R overridden by caller (file had GM={self.gm_m3ps2!r} m^3/s^2, "
                f"R={self.r_ref_m!r} m)",
            )
        return dataclasses.replace(self, gm_m3ps2=gm, r_ref_m=r, gm_r_from="override", notes=notes)

    def perturbed(self, rng, scale=1.0, kaula_k=None):
        """A copy with every coefficient of degree >= 2 perturbed by Gaussian noise.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of randomness (derived from the run's seed by the caller).
        scale : float
            Multiplier on the sigmas.
        kaula_k : float or None
            If given, use the degree-variance (Kaula) model ``sigma_n = kaula_k / n^2``
            for every normalised coefficient instead of the formal sigmas; required when
            the field has no formal sigmas (:data:`KAULA_K_MOON` is a lunar value).
        """
        n = np.arange(self.nmax + 1, dtype=float)[:, None] * np.ones((1, self.nmax + 1))
        mask = (np.tril(np.ones_like(n)) > 0) & (n >= 2)
        mask &= np.arange(self.nmax + 1)[None, :] <= self.mmax
        if kaula_k is not None:
            sig = np.where(mask, float(kaula_k) / np.maximum(n, 1.0) ** 2, 0.0)
            sc, ss = sig, sig.copy()
            ss[:, 0] = 0.0
        elif self.has_sigmas:
            sc = np.where(mask, self.sigma_C, 0.0)
            ss = np.where(mask, self.sigma_S, 0.0)
        else:
            raise InputError(
                f"gravity field '{self.name}' ({self.source}) has no formal sigmas; "
                "pass kaula_k for a degree-variance model"
            )
        C = self.C + scale * sc * rng.standard_normal(self.C.shape)
        S = self.S + scale * ss * rng.standard_normal(self.S.shape)
        how = f"kaula_k={kaula_k}" if kaula_k is not None else "formal sigmas"
        return dataclasses.replace(
            self, C=C, S=S, notes=self.notes + (f"coefficients perturbed ({how}, scale={scale})",)
        )

    # -- evaluation ---------------------------------------------------------------

    def kernel_args(self):
        """``(gm_m3ps2, r_ref_m, C, S, nmax, mmax)`` in the order the kernels take them."""
        return self.gm_m3ps2, self.r_ref_m, self.C, self.S, self.nmax, self.mmax

    def _points(self, r_pa_m):
        r = np.ascontiguousarray(np.asarray(r_pa_m, dtype=np.float64))
        if r.shape[-1] != 3:
            raise InputError(f"positions must have a last axis of length 3 (m), got {r.shape}")
        return r, r.reshape(-1, 3)

    def accel(self, r_pa_m):
        """Acceleration (m/s^2, PA frame) at PA positions ``r_pa_m`` (m), shape ``(..., 3)``."""
        r, flat = self._points(r_pa_m)
        out = np.empty_like(flat)
        work = np.empty(_h.sh_workspace_size(self.nmax))
        _h.sh_accel_many(flat, *self.kernel_args(), harmonic_table(self.nmax), work, out)
        return out.reshape(r.shape)

    def potential(self, r_pa_m):
        """Potential ``U`` (m^2/s^2, ``a = +grad U``) at PA positions (m), shape ``(...)``."""
        r, flat = self._points(r_pa_m)
        out = np.empty(flat.shape[0])
        work = np.empty(_h.sh_workspace_size(self.nmax))
        _h.sh_potential_many(flat, *self.kernel_args(), harmonic_table(self.nmax), work, out)
        return out.reshape(r.shape[:-1])

    def accel_grad(self, r_pa_m):
        """Acceleration (m/s^2) and gradient ``d a_i/d r_j`` (1/s^2) at PA positions (m)."""
        r, flat = self._points(r_pa_m)
        a = np.empty_like(flat)
        g = np.empty((flat.shape[0], 3, 3))
        work = np.empty(_h.sh_workspace_size(self.nmax))
        _h.sh_accel_grad_many(flat, *self.kernel_args(), harmonic_table(self.nmax), work, a, g)
        return a.reshape(r.shape), g.reshape(r.shape + (3,))

    def describe(self):
        """Provenance for the outputs' ``models`` field (JSON-serialisable dict)."""
        return {
            "name": self.name,
            "source": self.source,
            "builtin": bool(self.builtin),
            "format": self.format,
            "degree": int(self.nmax),
            "order": int(self.mmax),
            "file_degree": None if self.file_nmax is None else int(self.file_nmax),
            "gm_m3ps2": float(self.gm_m3ps2),
            "r_ref_m": float(self.r_ref_m),
            "gm_r_from": self.gm_r_from,
            "normalized": True,
            "has_sigmas": bool(self.has_sigmas),
            "notes": list(self.notes),
        }


# ---------------------------------------------------------------------------
# Readers
# ---------------------------------------------------------------------------


def _read_lines(path, what):
    p = Path(os.fspath(path))
    if p.is_dir():
        raise InputError(f"gravity file '{p}': is a folder ({what} file expected)")
    if not p.is_file():
        raise InputError(f"gravity file '{p}': not found ({what} expected)")
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"gravity file '{p}': cannot be read ({exc})") from exc
    return p, text.splitlines()


def _num(token):
    """Float from a Fortran/C number string (accepts D exponents)."""
    return float(token.strip().replace("D", "E").replace("d", "e"))


_INT_RE = re.compile(r"^[+-]?\d+$")
#: A coefficient of a GMAT .cof row: mantissa with a decimal point and an exponent (E or D).
_COF_NUM_RE = re.compile(r"^[+-]?(\d+\.\d*|\.\d+)[EeDd][+-]?\d+$")


def _is_int(token):
    return bool(_INT_RE.match(token.strip()))


def _is_num(token):
    try:
        _num(token)
    except ValueError:
        return False
    return True


def _assemble(p, rows, nmax_file, what):
    """C, S (and sigmas) arrays from rows (lineno, n, m, c, s, sc, ss)."""
    if nmax_file is None:
        nmax_file = max((r[1] for r in rows), default=0)
    N = nmax_file
    C = np.zeros((N + 1, N + 1))
    S = np.zeros((N + 1, N + 1))
    have_sig = bool(rows) and all(r[5] is not None for r in rows)
    sC = np.zeros((N + 1, N + 1)) if have_sig else None
    sS = np.zeros((N + 1, N + 1)) if have_sig else None
    seen = np.zeros((N + 1, N + 1), dtype=bool)
    for lineno, n, m, c, s, sc, ss in rows:
        if not 0 <= m <= n:
            raise InputError(f"gravity file '{p}', line {lineno}: need 0 <= m <= n, got n={n} m={m}")
        if n > N:
            raise InputError(
                f"gravity file '{p}', line {lineno}: degree {n} exceeds the {what} degree {N}"
            )
        if seen[n, m]:
            raise InputError(f"gravity file '{p}', line {lineno}: duplicate coefficient n={n} m={m}")
        seen[n, m] = True
        C[n, m] = c
        S[n, m] = s
        if have_sig:
            sC[n, m] = sc
            sS[n, m] = ss
    notes = []
    if C[0, 0] == 0.0:
        C[0, 0] = 1.0
        notes.append("C00 set to 1 (" + ("file gives 0" if seen[0, 0] else "absent in file") + ")")
    return C, S, sC, sS, N, notes, seen


def _require_complete(p, field, seen):
    """Every coefficient of degree 2..nmax and order 0..min(n, mmax) of ``field`` must have been
    read (``seen``); degrees 0 and 1 may be absent (C00 = 1, the degree-1 terms vanish in a
    centre-of-mass frame). A file cut short, or with rows missing, is an InputError naming it."""
    n_max, m_max = int(field.nmax), int(field.mmax)
    if n_max < 2:
        return field
    n = np.arange(n_max + 1)[:, None]
    m = np.arange(n_max + 1)[None, :]
    want = (n >= 2) & (m <= n) & (m <= m_max)
    missing = want & ~seen[: n_max + 1, : n_max + 1]
    if missing.any():
        rows, cols = np.nonzero(missing)
        k = np.lexsort((cols, rows))[0]
        raise InputError(
            f"gravity file '{p}': {int(missing.sum())} of the {int(want.sum())} coefficients up to degree "
            f"{n_max} and order {m_max} are missing, first n={int(rows[k])} m={int(cols[k])} (file cut "
            f"short or rows lost?); a field used to degree {n_max} needs all of them"
        )
    return field


def _finish(p, field, seen, nmax, gm_m3ps2, r_ref_m):
    field = field.with_gm_r(gm_m3ps2, r_ref_m)
    if nmax is not None:
        field = field.truncated(nmax)
    return _require_complete(p, field, seen)


def read_gmat_cof(path, nmax=None, gm_m3ps2=None, r_ref_m=None):
    """Read a GMAT ``.cof`` spherical-harmonic file (e.g. ``LP165P.cof``).

    Parameters
    ----------
    path : str or path-like
        The ``.cof`` file.
    nmax : int or None
        Truncation degree (default: the file's degree).
    gm_m3ps2, r_ref_m : float or None
        Override the file's GM (m^3/s^2) and reference radius (m).

    Returns
    -------
    GravityField

    Raises
    ------
    ValueError
        Missing file, no ``POTFIELD`` header, an unparsable, malformed or truncated row (file
        and line named), an unnormalised file (flag 0), ``nmax`` above the file's degree, or a
        coefficient missing up to the degree and order used (``nmax``, default the file's).
    """
    p, lines = _read_lines(path, "GMAT .cof")
    header = None
    rows = []
    for lineno, raw in enumerate(lines, 1):
        line = raw.rstrip("\r\n")
        if not line.strip():
            continue
        key = line[:8].strip()
        if key == "END":
            break
        if key == "POTFIELD":
            try:
                deg = int(line[8:11])
                order = int(line[11:14])
                tok = line[14:].split()
                if len(tok) == 4:
                    tok = tok[1:]
                gm, r_ref, norm = (_num(t) for t in tok)
            except ValueError:
                raise InputError(
                    f"gravity file '{p}', line {lineno}: cannot parse POTFIELD header "
                    "(expected degree, order, flag, GM [m^3/s^2], R [m], normalisation flag)"
                ) from None
            header = (deg, order, gm, r_ref, norm)
            if norm == 0.0:
                raise InputError(
                    f"gravity file '{p}': normalisation flag is 0 (unnormalised coefficients); "
                    "only fully normalised files are supported"
                )
            continue
        if key == "RECOEF":
            if header is None:
                raise InputError(f"gravity file '{p}', line {lineno}: RECOEF before POTFIELD header")
            text = line.rstrip()
            try:
                n = int(line[8:11])
                m = int(line[11:14])
                c_txt = line[17:38].strip()
                s_txt = line[38:59].strip()
                # a well-formed row fills the C field (to col 38), and the S field (to col 59)
                # for m > 0; a number cut short is not one (a row cut mid-line must not read as
                # a smaller coefficient)
                if len(text) < 38 or not _COF_NUM_RE.match(c_txt) or (m > 0 and (len(text) < 59 or not s_txt)) \
                        or (s_txt and not _COF_NUM_RE.match(s_txt)) or len(text) > 59 and text[59:].strip():
                    raise ValueError
                c = _num(c_txt)
                s = _num(s_txt) if s_txt else 0.0
            except ValueError:
                raise InputError(
                    f"gravity file '{p}', line {lineno}: malformed or truncated RECOEF row {line.strip()!r} "
                    "(expected n cols 9-11, m 12-14, C cols 18-38, S cols 39-59 (blank only for m = 0), "
                    "numbers with an exponent)"
                ) from None
            rows.append((lineno, n, m, c, s, None, None))
            continue
        if line[0] == "C":  # COMMENT and CCCC... banner lines
            continue
        raise InputError(f"gravity file '{p}', line {lineno}: unrecognised record {line[:20]!r}")
    if header is None:
        raise InputError(f"gravity file '{p}': no POTFIELD header line (is it a GMAT .cof file?)")
    deg, order, gm, r_ref, _norm = header
    C, S, _, _, N, notes, seen = _assemble(p, rows, deg, "POTFIELD header")
    field = GravityField(
        name=p.stem, gm_m3ps2=gm, r_ref_m=r_ref, C=C, S=S, nmax=N, source=str(p),
        mmax=min(order, N), format="gmat_cof", file_nmax=N, notes=tuple(notes),
    )
    return _finish(p, field, seen, nmax, gm_m3ps2, r_ref_m)


def _split(line):
    return [t for t in re.split(r"[,\s]+", line.strip()) if t]


def _coef_row(p, lineno, line, tok, expected, strict_int=False):
    """Row tuple ``(lineno, n, m, C, S, sigma_C, sigma_S)`` from the tokens of a line.

    ``tok`` must hold 4 (``n m C S``) or 6 values (sigmas then kept, else None);
    ``strict_int`` also requires ``n`` and ``m`` to be written as plain integers.
    Otherwise raises :class:`InputError` naming the file, the line and ``expected``.
    """
    try:
        if len(tok) not in (4, 6) or (strict_int and not (_is_int(tok[0]) and _is_int(tok[1]))):
            raise ValueError
        n = int(tok[0])
        m = int(tok[1])
        vals = [_num(t) for t in tok[2:]]
    except ValueError:
        raise InputError(
            f"gravity file '{p}', line {lineno}: cannot parse row {line[:60]!r} "
            f"(expected {expected})"
        ) from None
    sc, ss = (vals[2], vals[3]) if len(vals) == 4 else (None, None)
    return lineno, n, m, vals[0], vals[1], sc, ss


def read_shadr(path, nmax=None, gm_m3ps2=None, r_ref_m=None):
    """Read a PDS SHADR file (``.tab``/``.sha``, e.g. the GRAIL GRGM/GL fields).

    Header line: ``R_km, GM_km3s2, sigma_GM_km3s2, degree, order, normalisation_state,
    ref_lon_deg, ref_lat_deg`` (normalisation state 1 = fully normalised). Rows:
    ``n, m, C, S[, sigma_C, sigma_S]``; the formal sigmas are kept when every row has them.

    Parameters and errors as :func:`read_gmat_cof` (every coefficient up to the degree
    used must be present); an unnormalised (state 0) or otherwise-normalised file raises
    ``ValueError`` naming the file.
    """
    p, lines = _read_lines(path, "PDS SHADR")
    header = None
    rows = []
    for lineno, raw in enumerate(lines, 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tok = _split(line)
        if header is None:
            try:
                r_km = _num(tok[0])
                gm_km = _num(tok[1])
                deg = int(tok[3])
                order = int(tok[4])
                norm = int(float(tok[5]))
            except (ValueError, IndexError):
                raise InputError(
                    f"gravity file '{p}', line {lineno}: cannot parse SHADR header (expected "
                    "R_km, GM_km3s2, sigma_GM, degree, order, normalisation_state, ref_lon, ref_lat)"
                ) from None
            if norm != 1:
                state = "unnormalised" if norm == 0 else f"normalisation state {norm}"
                raise InputError(
                    f"gravity file '{p}': SHADR header says {state}; only fully normalised "
                    "coefficients (state 1) are supported"
                )
            ref = [_num(t) for t in tok[6:8]] if len(tok) >= 8 else []
            header = (r_km, gm_km, deg, order, ref)
            continue
        rows.append(_coef_row(p, lineno, line, tok, "n, m, C, S[, sigma_C, sigma_S]"))
    if header is None:
        raise InputError(f"gravity file '{p}': empty (no SHADR header line)")
    r_km, gm_km, deg, order, ref = header
    C, S, sC, sS, N, notes, seen = _assemble(p, rows, deg, "SHADR header")
    if ref and any(abs(v) > 0.0 for v in ref):
        notes.append(f"SHADR reference lon/lat = {ref[0]}, {ref[1]} deg (not applied)")
    field = GravityField(
        name=p.stem, gm_m3ps2=gm_km * 1e9, r_ref_m=r_km * 1e3, C=C, S=S, nmax=N,
        source=str(p), sigma_C=sC, sigma_S=sS, mmax=min(order, N), format="shadr",
        file_nmax=N, notes=tuple(notes),
    )
    return _finish(p, field, seen, nmax, gm_m3ps2, r_ref_m)


_STK_KEYS = {"stk.v.", "model", "degree", "order", "gm", "refdistance", "normalized", "begin"}


def read_nmcs_table(path, gm_m3ps2=None, r_ref_m=None, nmax=None):
    """Read a plain coefficient table ``n m C S [sigma_C sigma_S]``.

    Columns are separated by commas and/or whitespace; ``#`` starts a comment. The
    table may start with

    * a pykep line of values ``R_km,GM_km3s2,degree,order`` (the
      ``pykep_moon_*.csv`` files),
    * an STK ``.grv`` keyword header (``Degree``, ``Order``, ``Gm`` in m^3/s^2,
      ``RefDistance`` in m, ``Normalized Yes/No``, ``BEGIN Coefficients``), or
    * one line of column names (skipped);

    or have no header at all (``GL0660B_80x80_noheader.grv``), in which case GM and
    the reference radius must be passed.

    Parameters
    ----------
    path : str or path-like
    gm_m3ps2, r_ref_m : float or None
        GM (m^3/s^2) and reference radius (m); override the header's when given.
    nmax : int or None
        Truncation degree (default: the table's largest degree).

    Returns
    -------
    GravityField

    Raises
    ------
    ValueError
        Missing file, unparsable row (file and line named), missing GM/R, an STK header
        saying ``Normalized No``, ``nmax`` above the table's degree, or a coefficient of
        degree >= 2 missing up to the degree used.
    """
    p, lines = _read_lines(path, "n m C S table")
    gm = r_ref = None
    deg = None
    fmt = "nmcs"
    rows = []
    first = True
    for lineno, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        tok = _split(line)
        key = tok[0].lower()
        if key == "end":
            if len(tok) > 1 or rows:
                break
            continue
        if key in _STK_KEYS or key.startswith("stk.v."):
            fmt = "nmcs (STK .grv header)"
            try:
                if key == "degree":
                    deg = int(tok[1])
                elif key == "gm":
                    gm = _num(tok[1])
                elif key == "refdistance":
                    r_ref = _num(tok[1])
                elif key == "normalized" and tok[1].lower() in ("no", "false", "0"):
                    raise InputError(
                        f"gravity file '{p}', line {lineno}: 'Normalized {tok[1]}' - only "
                        "fully normalised coefficients are supported"
                    )
            except (IndexError, ValueError):
                raise InputError(f"gravity file '{p}', line {lineno}: cannot parse {line!r}") from None
            first = False
            continue
        if first:
            first = False
            if len(tok) == 4 and not (_is_int(tok[0]) and _is_int(tok[1])):
                if all(_is_num(t) for t in tok) and _is_int(tok[2]) and _is_int(tok[3]):
                    # pykep: R_km, GM_km3s2, degree, order
                    r_ref = _num(tok[0]) * 1e3
                    gm = _num(tok[1]) * 1e9
                    deg = int(tok[2])
                    fmt = "nmcs (pykep header)"
                    continue
            if not any(_is_num(t) for t in tok):
                continue  # column names
        rows.append(_coef_row(p, lineno, line, tok, "n m C S [sigma_C sigma_S]",
                              strict_int=True))
    if not rows:
        raise InputError(f"gravity file '{p}': no coefficient rows found")
    gm_from = "file"
    if gm_m3ps2 is not None or r_ref_m is not None:
        gm_from = "override"
    gm = gm if gm_m3ps2 is None else float(gm_m3ps2)
    r_ref = r_ref if r_ref_m is None else float(r_ref_m)
    if gm is None or r_ref is None:
        missing = " and ".join(
            k for k, v in (("gm_m3ps2", gm), ("r_ref_m", r_ref)) if v is None
        )
        raise InputError(
            f"gravity file '{p}' has no GM/reference-radius header; pass {missing} "
            "(e.g. gravity.*.gm_m3ps2 / r_ref_m in the config)"
        )
    C, S, sC, sS, N, notes, seen = _assemble(p, rows, deg, "header")
    field = GravityField(
        name=p.stem, gm_m3ps2=gm, r_ref_m=r_ref, C=C, S=S, nmax=N, source=str(p),
        sigma_C=sC, sigma_S=sS, format=fmt, file_nmax=N, gm_r_from=gm_from, notes=tuple(notes),
    )
    return _finish(p, field, seen, nmax, None, None)


def _sniff(p, lines):
    for raw in lines[:200]:
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(("COMMENT", "POTFIELD", "CCCC", "RECOEF")):
            return "gmat_cof"
        tok = _split(line)
        if (
            len(tok) >= 6
            and all(_is_num(t) for t in tok)
            and not (_is_int(tok[0]) and _is_int(tok[1]))
            and _is_int(tok[3])
            and _is_int(tok[4])
        ):
            return "shadr"
        return "nmcs"
    return "nmcs"


def read_gravity_field(path, format="auto", gm_m3ps2=None, r_ref_m=None, nmax=None):
    """Read a gravity-field file of any supported format.

    Parameters
    ----------
    path : str or path-like
        Coefficient file.
    format : {"auto", "gmat_cof", "shadr", "nmcs"}
        ``auto`` picks by extension (``.cof`` -> GMAT, ``.sha``/``.shadr`` -> SHADR)
        and otherwise by content (a ``POTFIELD``/``COMMENT`` line -> GMAT; a first line
        of >= 6 numbers with integer degree/order in columns 4-5 -> SHADR; else table).
    gm_m3ps2, r_ref_m : float or None
        GM (m^3/s^2) and reference radius (m). When given they replace the file's
        values (``describe()["gm_r_from"] == "override"``); a table without header
        needs them.
    nmax : int or None
        Truncation degree (default: the file's degree).

    Returns
    -------
    GravityField

    Raises
    ------
    ValueError
        Unknown format, or any reader error (see the readers).
    """
    if format not in FORMATS:
        raise InputError(f"gravity format must be one of {FORMATS}, got {format!r}")
    p = Path(os.fspath(path))
    if format == "auto":
        ext = p.suffix.lower()
        if ext == ".cof":
            format = "gmat_cof"
        elif ext in (".sha", ".shadr"):
            format = "shadr"
        else:
            _, lines = _read_lines(p, "gravity coefficients")
            format = _sniff(p, lines)
    if format == "gmat_cof":
        return read_gmat_cof(p, nmax=nmax, gm_m3ps2=gm_m3ps2, r_ref_m=r_ref_m)
    if format == "shadr":
        return read_shadr(p, nmax=nmax, gm_m3ps2=gm_m3ps2, r_ref_m=r_ref_m)
    return read_nmcs_table(p, gm_m3ps2=gm_m3ps2, r_ref_m=r_ref_m, nmax=nmax)


# ---------------------------------------------------------------------------
# Built-in default field
# ---------------------------------------------------------------------------

#: Fully normalised (n, m, C, S) of LP165P to degree and order 8, copied from
#: ``LP165P.cof`` (GMAT data, Lunar Prospector LP165P; Konopliv et al. 2001).
_BUILTIN_LP165P_DEG8 = (
    (2, 0, -9.08901807506000e-05, 0.0),
    (2, 1, -2.72203236159000e-09, -7.57518292083000e-10),
    (2, 2, 3.46354993722000e-05, 1.67294905383000e-08),
    (3, 0, -3.20359140030000e-06, 0.0),
    (3, 1, 2.63274401218000e-05, 5.46436308982000e-06),
    (3, 2, 1.41881793294000e-05, 4.89203650048000e-06),
    (3, 3, 1.22860589447000e-05, -1.78544808164000e-06),
    (4, 0, 3.19730957172000e-06, 0.0),
    (4, 1, -5.99660183015000e-06, 1.66193451947000e-06),
    (4, 2, -7.08180692697000e-06, -6.78362717269000e-06),
    (4, 3, -1.36229833813000e-06, -1.34434722871000e-05),
    (4, 4, -6.02577873583000e-06, 3.93963719538000e-06),
    (5, 0, -2.15703820682000e-07, 0.0),
    (5, 1, -1.01919565376000e-06, -4.10925415073000e-06),
    (5, 2, 4.37660811497000e-06, 1.08409976988000e-06),
    (5, 3, 4.49776787595000e-07, 8.70084120862000e-06),
    (5, 4, 2.78342413603000e-06, 5.93880239330000e-08),
    (5, 5, 3.11962589377000e-06, -2.76096627196000e-06),
    (6, 0, 3.76578061866000e-06, 0.0),
    (6, 1, 1.53198439389000e-06, -2.57660063976000e-06),
    (6, 2, -4.35221812323000e-06, -2.18744801522000e-06),
    (6, 3, -3.27005163460000e-06, -3.46914302843000e-06),
    (6, 4, 3.69782185786000e-07, -4.06881065630000e-06),
    (6, 5, 1.40447461835000e-06, -1.03317018897000e-05),
    (6, 6, -4.70430108546000e-06, 7.23600881351000e-06),
    (7, 0, 5.62221178728000e-06, 0.0),
    (7, 1, 7.55225923445000e-06, -1.29652220233000e-07),
    (7, 2, -6.63194836160000e-07, 2.38478906716000e-06),
    (7, 3, 5.82678799477000e-07, 2.35577226070000e-06),
    (7, 4, -9.26626530130000e-07, 7.91573654661000e-07),
    (7, 5, -2.71947797370000e-07, 1.12687787884000e-06),
    (7, 6, -9.92885724133999e-07, 1.10795486684000e-06),
    (7, 7, -1.78846608865000e-06, -1.61650710716000e-06),
    (8, 0, 2.34649968012000e-06, 0.0),
    (8, 1, -6.08898121792000e-08, 1.11254486148000e-06),
    (8, 2, 2.99477787799000e-06, 1.92583247584000e-06),
    (8, 3, -1.88001218115000e-06, 9.53582550510000e-07),
    (8, 4, 3.37351972159000e-06, -4.56056539569000e-07),
    (8, 5, -1.12527271732000e-06, 2.92571495319000e-06),
    (8, 6, -1.54330144128000e-06, -2.24818427111000e-06),
    (8, 7, -1.59146518001000e-06, 3.22209097255000e-06),
    (8, 8, -2.53069725912000e-06, 2.14062002356000e-06),
)


def builtin_low_degree_field(nmax=8):
    """The built-in low-degree lunar field, used when no coefficient file is given.

    LP165P C/S values to degree and order 8 written into this module, with the
    project's GM (:data:`lunarmc.constants.GM_MOON_M3PS2`, 4902.800066 km^3/s^2) and
    R = 1738 km. ``describe()`` reports ``builtin: True`` and ``source: "builtin"``.

    Parameters
    ----------
    nmax : int
        Degree to use, 0..8.
    """
    N = 8
    C = np.zeros((N + 1, N + 1))
    S = np.zeros((N + 1, N + 1))
    C[0, 0] = 1.0
    for n, m, c, s in _BUILTIN_LP165P_DEG8:
        C[n, m] = c
        S[n, m] = s
    field = GravityField(
        name="builtin-deg8 (from LP165P C/S values to degree 8)",
        gm_m3ps2=GM_MOON_M3PS2, r_ref_m=BUILTIN_R_REF_M, C=C, S=S, nmax=N, source="builtin",
        builtin=True, format="builtin", file_nmax=N, gm_r_from="builtin",
        notes=("built-in default field (no coefficient file given); LP165P values to "
               "degree 8 with GM = 4902.800066 km^3/s^2, R = 1738 km",),
    )
    if int(nmax) != N:
        if not 0 <= int(nmax) <= N:
            raise InputError(f"built-in gravity field: degree must be in [0, 8], got {nmax}")
        field = field.truncated(nmax)
    return field

"""The one place where numba compile options are set for the whole package.

On-disk cache and stale kernels: numba checks a cached kernel against the source file of
*that* function only, so a kernel that calls (and inlines) a function of another file would
keep its old machine code after that other file changed. All kernels live in
``lunarmc/core``; the kernels of module ``m`` are cached in a folder keyed by a fingerprint
of ``m``, every core module it imports (transitively), this file and the numba version
(:func:`module_fingerprint`). An edit of ``forces.py`` recompiles the force model and every
kernel built on it (integrators, descent, navigation), not ``harmonics.py``; a machine pays
each compile once per version of the code. The caches sit in ``core/__pycache__/numba/``
(or under ``NUMBA_CACHE_DIR`` if set); older fingerprints of a module there are removed.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
from pathlib import Path

import numba

CORE_DIR = Path(__file__).resolve().parent
_IMPORT = re.compile(r"^\s*(?:from\s+lunarmc\.core\.(\w+)\s+import|from\s+lunarmc\.core\s+import\s+\(?([\w ,]+)"
                     r"|import\s+lunarmc\.core\.(\w+))", re.M)


def core_imports(source: str) -> set[str]:
    """Names of the ``lunarmc.core`` modules a module's source imports."""
    out = set()
    for m in _IMPORT.finditer(source):
        if m.group(1) or m.group(3):
            out.add(m.group(1) or m.group(3))
        else:
            out.update(n.strip().split(" as ")[0] for n in m.group(2).split(",") if n.strip())
    return out


@functools.lru_cache(maxsize=None)
def module_fingerprint(module: str, core_dir: Path = CORE_DIR) -> str:
    """Hash (16 hex digits) of the numba version and the bytes of ``core_dir/<module>.py``, of
    every core module it imports (transitively) and of ``_jit.py``."""
    seen, todo = set(), [module, "_jit"]
    while todo:
        m = todo.pop()
        p = Path(core_dir) / f"{m}.py"
        if m in seen or not p.is_file():
            continue
        seen.add(m)
        todo.extend(core_imports(p.read_text(encoding="utf-8")))
    h = hashlib.sha256(numba.__version__.encode())
    for m in sorted(seen):
        h.update(m.encode())
        h.update((Path(core_dir) / f"{m}.py").read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=None)
def cache_dir(module_name: str) -> str:
    """Cache folder of the kernels of module ``module_name`` (``lunarmc.core.<m>``)."""
    m = module_name.rsplit(".", 1)[-1]
    user = os.environ.get("NUMBA_CACHE_DIR")
    base = Path(user) if user else CORE_DIR / "__pycache__" / "numba"
    name = f"{m}-{module_fingerprint(m)}"
    if not user and base.is_dir():  # our own folder: drop this module's caches of older code
        for old in base.glob(f"{m}-*"):
            if old.name != name and old.name[len(m) + 1:].isalnum() and len(old.name) == len(name):
                shutil.rmtree(old, ignore_errors=True)
    return str(base / name)


class _Jit:
    """``numba.njit(**options)`` with the cache folder of the decorated function's module."""

    def __init__(self, **options):
        self.options = options

    def __call__(self, func=None, **kwargs):
        if func is None:
            return _Jit(**{**self.options, **kwargs})
        if self.options.get("cache"):
            numba.config.CACHE_DIR = cache_dir(func.__module__)
        return numba.njit(**self.options)(func)


#: Compile with an on-disk cache so each machine pays each compile once.
#: ``error_model='numpy'`` lets divisions follow IEEE rules without Python checks.
njit = _Jit(cache=True, error_model="numpy")

#: For kernels that only *borrow* arrays and never allocate (the force model and the
#: integrator steps): compiled without NRT reference counting. With NRT, every call that
#: is not inlined increfs and decrefs each array of a namedtuple argument (measured
#: 100-170 ns per helper call, ~0.5 us per ``accel_mci`` for a point mass; without it, a
#: few ns). ``_nrt`` is a private numba option: it works with the on-disk cache and with
#: ``prange`` callers, and exceptions still propagate; if a numba upgrade drops it, replace
#: this by ``njit`` (correct, only slower) - ``tests/test_forces.py`` will still pass.
njit_nonrt = _Jit(cache=True, error_model="numpy", _nrt=False)


def pnjit(func=None, **kwargs):
    """``njit`` with ``parallel=True`` for batch kernels using ``numba.prange``."""
    jit = _Jit(cache=True, error_model="numpy", parallel=True, **kwargs)
    return jit if func is None else jit(func)

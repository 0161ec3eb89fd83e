"""The numba cache of a kernel is keyed by its module and every core module it imports, so an
edit of a dependency never leaves stale machine code behind (numba itself only checks the
kernel's own source file)."""

from __future__ import annotations

import shutil

from lunarmc.core import _jit


def test_core_imports_parses_the_import_forms():
    src = ("from lunarmc.core._jit import njit\n"
           "from lunarmc.core.forces import (accel_mci,\n    accel_mci_grad)\n"
           "    from lunarmc.core import descent as kd, terrain\n"
           "import lunarmc.core.frames\n"
           "from lunarmc.corex import nothing\n")
    assert _jit.core_imports(src) == {"_jit", "forces", "descent", "terrain", "frames"}


def test_fingerprint_follows_dependencies(tmp_path):
    core = tmp_path / "core"
    shutil.copytree(_jit.CORE_DIR, core, ignore=shutil.ignore_patterns("__pycache__"))
    fp = _jit.module_fingerprint.__wrapped__
    before = {m: fp(m, core) for m in ("descent", "integrators", "forces", "harmonics", "tracking")}
    assert before == {m: fp(m, _jit.CORE_DIR) for m in before}  # a copy of the same code: same keys
    # an edit of the force model: it and every kernel built on it get new keys, the rest keep theirs
    f = core / "forces.py"
    f.write_text(f.read_text() + "\n# edited\n")
    after = {m: fp(m, core) for m in before}
    assert {m for m in before if after[m] != before[m]} == {"descent", "integrators", "forces"}
    # an edit of the compile options touches everything
    j = core / "_jit.py"
    j.write_text(j.read_text() + "\n# edited\n")
    assert all(fp(m, core) != after[m] for m in before)


def test_kernels_are_cached_under_their_fingerprint():
    from lunarmc.core import descent, forces

    for mod, kernel in (("descent", descent.run_descent), ("forces", forces.accel_mci)):
        path = kernel._cache._cache_path
        assert f"{mod}-{_jit.module_fingerprint(mod)}" in path, path

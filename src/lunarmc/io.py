"""Output files of the commands: atomic writers, standard JSON, complete-or-absent output sets.

Every file a ``lunarmc`` command writes goes through this module (tables through
:mod:`lunarmc.tables`, which uses :func:`atomic_path`):

* **atomic files**: a file is written to a temporary sibling ``.<name>.<pid>-<hex>.tmp<suffix>``
  and renamed into place with :func:`os.replace`, so a reader sees the old file or the new
  one, never a truncated one. Temporary names start with ``.`` (pyarrow datasets and
  Snakemake ignore them) and keep the target's suffix (matplotlib and GDAL pick the format
  by extension).
* **output sets** (:func:`begin_outputs`): a command that writes several files names one of
  them its *marker* (``summary.json``, ``plan.json``, the runs table ...). Before writing
  anything it deletes the previous marker and the temporary files a killed run of the same
  command left beside its outputs; it writes the marker last. So a folder holds a complete
  output set exactly when its marker exists: a kill between two files leaves new files
  without a marker (Snakemake reruns the job), never new files beside an old summary.
* **standard JSON** (:func:`write_json`): ``allow_nan=False``; a number that is not finite
  (NaN: not available, inf: unbounded) is written as ``null``, numpy scalars and arrays as
  plain JSON numbers and lists.
"""

from __future__ import annotations

import json
import math
import os
import re
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator

from lunarmc.errors import InputError

__all__ = ["temp_name", "is_temp_name", "atomic_path", "write_text", "write_bytes", "json_safe", "dumps_json",
           "write_json", "write_csv", "save_figure", "remove_orphans", "output_dir", "output_file",
           "begin_outputs"]

#: Temporary files of :func:`atomic_path`: ``.<target name>.<pid>-<8 hex>.tmp<target suffix>``.
_TMP_RE = re.compile(r"^\.(?P<target>.+)\.\d+-[0-9a-f]{8}\.tmp(\.[^.]+)?$")


def temp_name(path: str | os.PathLike) -> Path:
    """A fresh temporary sibling of ``path`` (see the module docstring)."""
    p = Path(path)
    return p.with_name(f".{p.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp{p.suffix}")


def is_temp_name(name: str, target: str | None = None) -> bool:
    """True if ``name`` is a temporary file of :func:`atomic_path` (of ``target`` if given)."""
    m = _TMP_RE.match(name)
    return bool(m) and (target is None or m.group("target") == target)


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write ``path`` to; on success it replaces ``path`` atomically.

    The parent folder is created. If the block raises, the temporary file is removed and
    ``path`` is left as it was.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(p)
    try:
        yield tmp
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def json_safe(obj: Any) -> Any:
    """``obj`` with only standard-JSON values: numpy scalars/arrays as numbers/lists, paths as
    strings, tuples as lists, and every non-finite float (NaN, +-inf) as ``None``."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, int):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    import numpy as np

    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return json_safe(float(obj))
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return str(obj)


def dumps_json(obj: Any, indent: int | None = 2) -> str:
    """Standard JSON text of ``obj`` (after :func:`json_safe`), with a final newline."""
    return json.dumps(json_safe(obj), indent=indent, allow_nan=False, ensure_ascii=False) + "\n"


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as standard JSON (non-finite numbers as ``null``), atomically."""
    return write_text(path, dumps_json(data))


def write_csv(df, path: str | os.PathLike, **kwargs) -> Path:
    """Write a DataFrame as CSV (``index=False`` unless given), atomically."""
    kwargs.setdefault("index", False)
    with atomic_path(path) as tmp:
        df.to_csv(tmp, **kwargs)
    return Path(path)


def save_figure(fig, path: str | os.PathLike, **kwargs) -> Path:
    """``fig.savefig`` to ``path`` atomically (format from the suffix of ``path``)."""
    p = Path(path)
    with atomic_path(p) as tmp:
        fig.savefig(tmp, format=p.suffix.lstrip(".").lower() or None, **kwargs)
    return p


def remove_orphans(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Remove the temporary files a killed writer of ``paths`` left beside them.

    Only temporaries of the named targets are touched (another job may be writing its own
    files in the same folder at the same time). Returns the removed files.
    """
    removed = []
    by_dir: dict[Path, set[str]] = {}
    for p in paths:
        p = Path(p)
        by_dir.setdefault(p.parent, set()).add(p.name)
    for folder, names in by_dir.items():
        if not folder.is_dir():
            continue
        for f in folder.iterdir():
            m = _TMP_RE.match(f.name)
            if m and m.group("target") in names and f.is_file():
                try:
                    f.unlink()
                    removed.append(f)
                except FileNotFoundError:  # pragma: no cover - raced with another cleaner
                    pass
    return removed


def output_dir(folder: str | os.PathLike, what: str = "--out") -> Path:
    """Create the output folder ``folder``; an existing non-folder there is an InputError."""
    p = Path(folder)
    if p.exists() and not p.is_dir():
        raise InputError(f"{what} {str(p)!r}: is an existing file, expected a folder for the outputs")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise InputError(f"{what} {str(p)!r}: cannot create the folder (a parent is a file)") from None
    return p


def output_file(path: str | os.PathLike, what: str = "--out") -> Path:
    """Check an output *file* path: not an existing folder; its parent folder is created."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{what} {str(p)!r}: is a folder, expected a file name")
    output_dir(p.parent, f"{what} folder")
    remove_orphans([p])
    return p


def begin_outputs(folder: str | os.PathLike, files: Iterable[str], marker: str, optional: Iterable[str] = (),
                  what: str = "--out") -> Path:
    """Start writing an output set into ``folder`` (see the module docstring).

    Creates ``folder`` (InputError if it is a file), removes the temporary files left by a
    killed earlier run for ``files``, ``optional`` and ``marker``, and deletes the previous
    ``marker`` and ``optional`` files (those this run may not write: they would otherwise
    stand beside the files of a newer run). The caller writes ``files`` (and those of
    ``optional`` it produces) atomically, then ``marker`` last.

    Returns
    -------
    pathlib.Path
        The folder.
    """
    out = output_dir(folder, what)
    optional = list(optional)
    names = list(files) + optional + [marker]
    remove_orphans([out / n for n in names])
    for name in optional + [marker]:
        try:
            (out / name).unlink()
        except FileNotFoundError:
            pass
    return out

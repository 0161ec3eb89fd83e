"""Parquet tables of a study (pyarrow): units, provenance metadata, partitioned datasets.

Every file written here carries

* field metadata ``{"unit": ..., "description": ...}`` per column (as given);
* schema metadata (keys prefixed ``lunarmc.``, values JSON): ``config`` (the study config
  as canonical JSON), ``config_hash`` (SHA-256 of that JSON), ``package_version``,
  ``git_commit``, ``schema_version`` (:data:`TABLES_SCHEMA_VERSION`), ``units`` (all column
  units, for tools that do not read field metadata, e.g. DuckDB's
  ``parquet_kv_metadata``), plus whatever the caller adds (``base_seed``, ``mission``,
  ``scenario``, ``chunk``, ...).

Files are written to a temporary name in the target folder and renamed into place
(:func:`lunarmc.io.atomic_path`), so a killed job never leaves a truncated ``.parquet`` behind. The time-series dataset is
hive-partitioned: ``<root>/mission=<m>/scenario=<s>/chunk=<c>/part-0.parquet``; each chunk
job writes only its own folder. Both pandas (pyarrow) and DuckDB
(``read_parquet('<root>/**/*.parquet', hive_partitioning=true)``) read them.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

import lunarmc
from lunarmc.errors import InputError

#: Version of the table layouts and metadata keys written by this module.
TABLES_SCHEMA_VERSION = "1"
#: Prefix of lunarmc's schema-metadata keys.
META_PREFIX = "lunarmc."
#: Run status values and failure reasons of the runs table.
STATUS_OK = "ok"
STATUS_FAILED = "failed"
FAILURE_REASONS = ("fuel_exhausted", "crash", "numerical_failure", "constraint_missed", "exception")
#: Hive partition keys of the time-series dataset, in path order.
PARTITION_KEYS = ("mission", "scenario", "chunk")

_PART_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


# ----------------------------------------------------------------------------- provenance
def _json_default(obj):
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (Path,)):
        return str(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")


def canonical_json(obj: Any) -> str:
    """Canonical JSON (sorted keys, no spaces, UTF-8; ``inf``/``nan`` as ``Infinity``/``NaN``)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=_json_default)


def config_hash(config: Mapping) -> str:
    """SHA-256 (hex) of :func:`canonical_json` of the config."""
    return hashlib.sha256(canonical_json(config).encode("utf-8")).hexdigest()


@lru_cache(maxsize=8)
def git_commit(repo_dir: str | None = None) -> str:
    """``git rev-parse HEAD`` of ``repo_dir`` (default: the package's folder), else ``"unknown"``.

    Computed once per process and folder.
    """
    cwd = repo_dir or str(Path(__file__).resolve().parent)
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and re.fullmatch(r"[0-9a-f]{40,64}", sha) else "unknown"


def provenance(config: Mapping | None = None, **extra) -> dict:
    """Metadata dict for :func:`write_table`: ``config`` (if given), ``package_version``,
    ``git_commit`` (computed once unless given in ``extra``), ``schema_version`` and
    ``extra`` (e.g. ``base_seed=..., mission=..., scenario=...``)."""
    meta: dict[str, Any] = {}
    if config is not None:
        meta["config"] = config
    meta.update(extra)
    meta.setdefault("package_version", lunarmc.__version__)
    meta.setdefault("git_commit", git_commit())
    meta["schema_version"] = TABLES_SCHEMA_VERSION
    return meta


# ----------------------------------------------------------------------------- writing
def _to_arrow(data) -> pa.Table:
    if isinstance(data, pa.Table):
        return data
    if isinstance(data, pd.DataFrame):
        if len(set(map(str, data.columns))) != data.shape[1]:
            raise ValueError("table has duplicate column names")
        return pa.Table.from_pandas(data, preserve_index=False)
    raise TypeError(f"expected a pandas DataFrame or a pyarrow Table, got {type(data).__name__}")


def _with_metadata(table: pa.Table, units, descriptions, metadata) -> pa.Table:
    units = dict(units or {})
    descriptions = dict(descriptions or {})
    names = set(table.column_names)
    for what, d in (("units", units), ("descriptions", descriptions)):
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"{what} name columns that are not in the table: {', '.join(unknown)}")
    fields = []
    for f in table.schema:
        fm = dict(f.metadata or {})
        if f.name in units:
            fm[b"unit"] = str(units[f.name]).encode()
        if f.name in descriptions:
            fm[b"description"] = str(descriptions[f.name]).encode()
        fields.append(f.with_metadata(fm) if fm else f)
    meta = provenance(**dict(metadata or {}))
    schema_meta = {k: v for k, v in (table.schema.metadata or {}).items() if not k.startswith(META_PREFIX.encode())}
    if "config" in meta:
        cfg_json = meta.pop("config")
        cfg_json = cfg_json if isinstance(cfg_json, str) else canonical_json(cfg_json)
        schema_meta[(META_PREFIX + "config").encode()] = cfg_json.encode()
        meta["config_hash"] = hashlib.sha256(cfg_json.encode("utf-8")).hexdigest()
    all_units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in fields}
    meta["units"] = {k: v for k, v in all_units.items() if v}
    for key, value in meta.items():
        schema_meta[(META_PREFIX + key).encode()] = canonical_json(value).encode()
    return pa.Table.from_arrays(table.columns, schema=pa.schema(fields, metadata=schema_meta))


def _atomic_write(table: pa.Table, path: Path) -> Path:
    from lunarmc.io import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


def write_table(data: pd.DataFrame | pa.Table, path: str | os.PathLike, units: Mapping[str, str] | None = None,
                metadata: Mapping[str, Any] | None = None, descriptions: Mapping[str, str] | None = None,
                require_units: bool = False) -> Path:
    """Write a table to Parquet (zstd) with units and provenance, atomically.

    Parameters
    ----------
    data : pandas.DataFrame or pyarrow.Table
        The table (a DataFrame's index is dropped).
    path : path-like
        Target file; parent folders are created.
    units : mapping column -> unit, optional
        Stored as field metadata ``unit`` and in ``lunarmc.units``.
    metadata : mapping, optional
        Provenance: ``config`` (mapping or JSON string; its SHA-256 is stored as
        ``config_hash``), ``base_seed``, ``mission``, ``scenario``, ``git_commit`` (computed
        once if absent), and any other JSON-serialisable entries.
    descriptions : mapping column -> str, optional
        Field metadata ``description``.
    require_units : bool
        If true, every column must have a unit (ValueError listing those without).

    Returns
    -------
    pathlib.Path
        The written file.
    """
    table = _to_arrow(data)
    if require_units:
        missing = [c for c in table.column_names if c not in (units or {})]
        if missing:
            raise ValueError(f"{path}: columns without a unit: {', '.join(missing)}")
    return _atomic_write(_with_metadata(table, units, descriptions, metadata), Path(path))


def _partition_value(value, key: str) -> str:
    if key == "chunk":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or int(value) < 0:
            raise ValueError(f"partition 'chunk' must be an integer >= 0, got {value!r}")
        return str(int(value))
    if not isinstance(value, str) or not _PART_RE.match(value):
        raise ValueError(f"partition {key!r} must be a name of letters, digits and '_.+-' (no '/', '='), got {value!r}")
    return value


def partition_dir(root: str | os.PathLike, mission: str, scenario: str, chunk: int) -> Path:
    """``<root>/mission=<m>/scenario=<s>/chunk=<c>`` (validated)."""
    parts = {"mission": mission, "scenario": scenario, "chunk": chunk}
    return Path(root).joinpath(*(f"{k}={_partition_value(parts[k], k)}" for k in PARTITION_KEYS))


def write_dataset_partition(data: pd.DataFrame | pa.Table, root: str | os.PathLike, mission: str, scenario: str,
                            chunk: int, units: Mapping[str, str] | None = None,
                            metadata: Mapping[str, Any] | None = None,
                            descriptions: Mapping[str, str] | None = None,
                            basename: str = "part-0.parquet") -> Path:
    """Write one chunk of a hive-partitioned dataset, atomically.

    The file is ``<root>/mission=<m>/scenario=<s>/chunk=<c>/<basename>``. Columns named like
    a partition key are dropped if they hold only the partition's value (ValueError
    otherwise): in a hive dataset the path carries them. ``mission``, ``scenario`` and
    ``chunk`` are also added to the schema metadata.
    """
    table = _to_arrow(data)
    values = {"mission": mission, "scenario": scenario, "chunk": chunk}
    folder = partition_dir(root, mission, scenario, chunk)
    for key in PARTITION_KEYS:
        if key in table.column_names:
            col = table.column(key).to_pylist()
            if any(str(v) != str(values[key]) for v in col):
                raise ValueError(f"column {key!r} differs from the partition value {values[key]!r}")
            table = table.drop_columns([key])
    if not basename.endswith(".parquet") or "/" in basename:
        raise ValueError(f"basename must be a file name ending in .parquet, got {basename!r}")
    units = {k: v for k, v in (units or {}).items() if k not in PARTITION_KEYS}
    descriptions = {k: v for k, v in (descriptions or {}).items() if k not in PARTITION_KEYS}
    meta = dict(metadata or {})
    meta.update(values)
    return _atomic_write(_with_metadata(table, units, descriptions, meta), folder / basename)


# ----------------------------------------------------------------------------- reading
def _decode_metadata(schema: pa.Schema) -> dict:
    meta: dict[str, Any] = {}
    for k, v in (schema.metadata or {}).items():
        key = k.decode()
        if not key.startswith(META_PREFIX):
            continue
        name = key[len(META_PREFIX):]
        try:
            meta[name] = json.loads(v.decode())
        except json.JSONDecodeError:
            meta[name] = v.decode()
    meta["units"] = {f.name: f.metadata[b"unit"].decode() for f in schema if f.metadata and b"unit" in f.metadata}
    meta["descriptions"] = {
        f.name: f.metadata[b"description"].decode() for f in schema if f.metadata and b"description" in f.metadata
    }
    return meta


def _table_file(path) -> Path:
    p = Path(path)
    if p.is_dir():
        raise InputError(f"table file {str(p)!r}: is a folder, expected a Parquet file")
    if not p.is_file():
        raise FileNotFoundError(f"table file {str(p)!r} does not exist")
    return p


def _not_parquet(p: Path, exc: Exception) -> InputError:
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return InputError(f"table file {str(p)!r}: not a readable Parquet table (truncated, or another kind of "
                      f"file?): {msg}")


def read_metadata(path: str | os.PathLike) -> dict:
    """Metadata of a Parquet file written by :func:`write_table`, without reading the data:
    ``units``, ``descriptions``, ``config`` (dict), ``config_hash`` and the other entries."""
    p = _table_file(path)
    try:
        return _decode_metadata(pq.read_schema(p))
    except (pa.ArrowException, OSError) as exc:
        raise _not_parquet(p, exc) from None


def read_table(path: str | os.PathLike, columns: Sequence[str] | None = None) -> tuple[pd.DataFrame, dict]:
    """Read a Parquet file written by :func:`write_table`.

    Returns
    -------
    (pandas.DataFrame, dict)
        The data and its metadata (see :func:`read_metadata`).
    """
    p = _table_file(path)
    try:
        table = pq.read_table(p, columns=list(columns) if columns is not None else None)
        schema = pq.read_schema(p)
    except (pa.ArrowException, OSError) as exc:
        raise _not_parquet(p, exc) from None
    return table.to_pandas(), _decode_metadata(schema)


def read_dataset(root: str | os.PathLike, filters=None, columns: Sequence[str] | None = None) -> pd.DataFrame:
    """Read a hive-partitioned dataset (all chunks) into pandas; partition columns
    ``mission``, ``scenario`` (strings) and ``chunk`` (int) are included. ``filters`` as for
    ``pyarrow.parquet.read_table`` (e.g. ``[("scenario", "=", "nominal")]``)."""
    import pyarrow.dataset as ds

    part = ds.partitioning(pa.schema([("mission", pa.string()), ("scenario", pa.string()), ("chunk", pa.int64())]),
                           flavor="hive")
    # files starting with '.' (the temporary files of unfinished writes) are ignored
    dataset = ds.dataset(str(root), format="parquet", partitioning=part)
    # The schema of a dataset is its first file's; chunks differ (a chunk without sampled
    # runs writes only run_id and t_s, each mission has its own columns): unify them all.
    schemas = [f.physical_schema for f in dataset.get_fragments()]
    if schemas:
        schema = pa.unify_schemas(schemas + [part.schema], promote_options="permissive")
        dataset = ds.dataset(str(root), format="parquet", partitioning=part, schema=schema)
    expr = pq.filters_to_expression(filters) if filters is not None else None
    table = dataset.to_table(columns=list(columns) if columns is not None else None, filter=expr)
    return table.to_pandas()


# ----------------------------------------------------------------------------- hashing
def _column_bytes(s: pd.Series) -> tuple[str, bytes]:
    dtype = s.dtype
    if isinstance(dtype, pd.CategoricalDtype):
        s = s.astype(object)
        dtype = s.dtype
    na = s.isna().to_numpy()
    if pd.api.types.is_bool_dtype(dtype) and not na.any():
        return "b", np.asarray(s, dtype=np.uint8).tobytes()
    if pd.api.types.is_integer_dtype(dtype):
        if pd.api.types.is_unsigned_integer_dtype(dtype):
            vals = s.to_numpy(dtype=np.uint64, na_value=0).astype("<u8")
            tag = "u"
        else:
            vals = s.to_numpy(dtype=np.int64, na_value=0).astype("<i8")
            tag = "i"
        return tag, vals.tobytes() + (np.packbits(na).tobytes() if na.any() else b"")
    if pd.api.types.is_float_dtype(dtype):
        vals = s.to_numpy(dtype=np.float64, na_value=np.nan).astype("<f8")
        vals[np.isnan(vals)] = np.nan  # one NaN bit pattern
        return "f", vals.tobytes()
    if pd.api.types.is_datetime64_any_dtype(dtype):
        vals = s.astype("datetime64[ns]").to_numpy().view("<i8").copy()
        vals[na] = np.iinfo(np.int64).min
        return "t", vals.tobytes()
    out = bytearray()
    for v, missing in zip(s.tolist(), na):
        if missing:
            out += b"\x00N"
        else:
            b = str(v).encode("utf-8")
            out += len(b).to_bytes(8, "little") + b
    return "s", bytes(out)


def content_hash(data: pd.DataFrame | pa.Table, sort_by: str | Sequence[str] | None = None,
                 exclude: Sequence[str] = ()) -> str:
    """SHA-256 of a table's content, independent of row order (if ``sort_by``), column order
    and the index.

    Columns are hashed in sorted name order with a type tag (bool, int, uint, float,
    datetime, string); floats bit-exact except that all NaNs are equal; integers of any
    width hash alike. Use ``sort_by=["scenario", "run_id"]`` to compare runs tables built
    with different chunkings; ``exclude`` drops columns (e.g. timings).
    """
    df = data.to_pandas() if isinstance(data, pa.Table) else data
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"expected a pandas DataFrame or a pyarrow Table, got {type(data).__name__}")
    df = df.drop(columns=list(exclude))
    if sort_by is not None:
        keys = [sort_by] if isinstance(sort_by, str) else list(sort_by)
        df = df.sort_values(keys, kind="mergesort")
    df = df.reset_index(drop=True)
    h = hashlib.sha256()
    cols = sorted(map(str, df.columns))
    if len(cols) != df.shape[1]:
        raise ValueError("content_hash: duplicate column names")
    h.update(f"lunarmc-content-v1;rows={len(df)};cols={len(cols)};".encode())
    for c in cols:
        tag, payload = _column_bytes(df[c])
        h.update(len(c.encode()).to_bytes(8, "little") + c.encode() + tag.encode()
                 + len(payload).to_bytes(8, "little"))
        h.update(payload)
    return h.hexdigest()


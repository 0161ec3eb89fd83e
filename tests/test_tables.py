"""Parquet tables: units and provenance round trip, hive datasets (pandas and DuckDB), content hash."""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import lunarmc
from lunarmc.tables import (
    TABLES_SCHEMA_VERSION,
    config_hash,
    content_hash,
    git_commit,
    read_dataset,
    read_metadata,
    read_table,
    write_dataset_partition,
    write_table,
)

CONFIG = {"study": {"name": "t", "seed": 5}, "montecarlo": {"error_sources": [{"name": "a", "params": {"high": math.inf}}]}}


def _runs(n=6, offset=0):
    rng = np.random.default_rng(offset)
    return pd.DataFrame({
        "run_id": np.arange(offset, offset + n, dtype=np.int64),
        "seed": rng.integers(0, 2**63 - 1, n, dtype=np.int64),
        "fuel_used_kg": rng.normal(300, 5, n),
        "safe": rng.random(n) > 0.2,
        "status": ["ok"] * (n - 1) + ["failed"],
        "reason": [None] * (n - 1) + ["fuel_exhausted"],
    })


def test_round_trip_units_and_metadata(tmp_path):
    df = _runs()
    units = {"run_id": "1", "seed": "1", "fuel_used_kg": "kg"}
    meta = {"config": CONFIG, "base_seed": 5, "mission": "descent", "scenario": "nominal", "git_commit": "abc"}
    path = write_table(df, tmp_path / "sub" / "runs.parquet", units=units, metadata=meta,
                       descriptions={"fuel_used_kg": "propellant used"})
    back, m = read_table(path)
    pd.testing.assert_frame_equal(back, df)
    assert m["units"] == units and m["descriptions"] == {"fuel_used_kg": "propellant used"}
    assert m["config"] == CONFIG and m["base_seed"] == 5 and m["mission"] == "descent"
    assert m["scenario"] == "nominal" and m["git_commit"] == "abc"
    assert m["package_version"] == lunarmc.__version__ and m["schema_version"] == TABLES_SCHEMA_VERSION
    # independent recomputation of the hash: sha256 of sorted-key compact JSON
    ref = hashlib.sha256(json.dumps(CONFIG, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    assert m["config_hash"] == ref == config_hash(CONFIG)
    assert config_hash(json.loads(json.dumps(CONFIG))) == config_hash(dict(reversed(list(CONFIG.items()))))
    # field metadata as stored by pyarrow, and the plain pandas reader
    field = pq.read_schema(path).field("fuel_used_kg")
    assert field.metadata[b"unit"] == b"kg"
    pd.testing.assert_frame_equal(pd.read_parquet(path), df)
    assert read_metadata(path)["units"] == units
    assert not [p for p in path.parent.iterdir() if p.name != "runs.parquet"]  # no temp files left


def test_git_commit_and_unit_checks(tmp_path):
    sha = git_commit()
    assert sha == "unknown" or (len(sha) == 40 and int(sha, 16) >= 0)
    assert read_metadata(write_table(_runs(), tmp_path / "a.parquet"))["git_commit"] == sha
    with pytest.raises(ValueError, match="not in the table"):
        write_table(_runs(), tmp_path / "b.parquet", units={"nope": "m"})
    with pytest.raises(ValueError, match="without a unit"):
        write_table(_runs(), tmp_path / "c.parquet", units={"run_id": "1"}, require_units=True)
    with pytest.raises(FileNotFoundError):
        read_table(tmp_path / "missing.parquet")


def _write_dataset(root):
    n_rows = 0
    for scen in ("nominal", "filter"):
        for chunk in range(3):
            ts = pd.DataFrame({"run_id": np.repeat(np.arange(chunk * 2, chunk * 2 + 2), 4),
                               "t_s": np.tile(np.arange(4.0), 2), "height_m": np.linspace(1000, 0, 8)})
            write_dataset_partition(ts, root, "descent", scen, chunk, units={"t_s": "s", "height_m": "m"},
                                    metadata={"config": CONFIG, "base_seed": 5})
            n_rows += len(ts)
    return n_rows


def test_hive_dataset_readable_by_pandas_and_duckdb(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    root = tmp_path / "timeseries"
    n_rows = _write_dataset(root)
    f = root / "mission=descent" / "scenario=filter" / "chunk=2" / "part-0.parquet"
    assert f.is_file()
    meta = read_metadata(f)
    assert meta["units"] == {"t_s": "s", "height_m": "m"} and meta["chunk"] == 2 and meta["scenario"] == "filter"
    df = read_dataset(root)
    assert len(df) == n_rows and set(df["scenario"]) == {"nominal", "filter"} and set(df["chunk"]) == {0, 1, 2}
    only = read_dataset(root, filters=[("scenario", "=", "nominal"), ("chunk", "=", 1)])
    assert len(only) == 8 and set(only["run_id"]) == {2, 3}
    glob = str(root / "**" / "*.parquet")
    res = duckdb.sql(
        f"select scenario, count(*) as n, count(distinct chunk) as c, max(run_id) as r "
        f"from read_parquet('{glob}', hive_partitioning=true) group by scenario order by scenario"
    ).fetchall()
    assert res == [("filter", n_rows // 2, 3, 5), ("nominal", n_rows // 2, 3, 5)]
    kv = duckdb.sql(f"select key, value from parquet_kv_metadata('{f}')").fetchall()
    kv = {bytes(k).decode() if not isinstance(k, str) else k: v for k, v in kv}
    assert json.loads(bytes(kv["lunarmc.units"]).decode() if not isinstance(kv["lunarmc.units"], str)
                      else kv["lunarmc.units"]) == {"t_s": "s", "height_m": "m"}
    # pandas / pyarrow directly on the root
    assert len(pd.read_parquet(root)) == n_rows


def test_partition_rules(tmp_path):
    df = pd.DataFrame({"run_id": [1, 2], "scenario": ["nominal", "nominal"], "x": [1.0, 2.0]})
    p = write_dataset_partition(df, tmp_path, "descent", "nominal", 0)
    assert "scenario" not in pq.read_schema(p).names
    with pytest.raises(ValueError, match="differs"):
        write_dataset_partition(df, tmp_path, "descent", "other", 0)
    with pytest.raises(ValueError, match="partition 'scenario'"):
        write_dataset_partition(df.drop(columns="scenario"), tmp_path, "descent", "a/b", 0)
    with pytest.raises(ValueError, match="chunk"):
        write_dataset_partition(df.drop(columns="scenario"), tmp_path, "descent", "nominal", -1)
    # re-writing a chunk replaces its file
    write_dataset_partition(df.assign(x=[5.0, 6.0]), tmp_path, "descent", "nominal", 0)
    assert list(pd.read_parquet(p)["x"]) == [5.0, 6.0]


def test_content_hash_order_invariant_and_sensitive():
    df = _runs(50)
    h = content_hash(df, sort_by="run_id")
    shuffled = df.sample(frac=1.0, random_state=3)[list(reversed(df.columns))]
    assert content_hash(shuffled, sort_by="run_id") == h
    assert content_hash(df.astype({"run_id": np.int32}), sort_by="run_id") == h
    chunks = pd.concat([df.iloc[30:], df.iloc[:30]])
    assert content_hash(chunks, sort_by=["run_id"]) == h
    bumped = df.copy()
    bumped.loc[7, "fuel_used_kg"] = np.nextafter(bumped.loc[7, "fuel_used_kg"], np.inf)  # one ulp
    assert content_hash(bumped, sort_by="run_id") != h
    renamed = df.rename(columns={"safe": "safe2"})
    assert content_hash(renamed, sort_by="run_id") != h
    swapped = df.copy()
    swapped.loc[[0, 1], "status"] = ["failed", "ok"]
    assert content_hash(swapped, sort_by="run_id") != h
    # all NaN bit patterns hash alike; exclude drops columns
    a = pd.DataFrame({"x": [np.nan, 1.0]})
    b = pd.DataFrame({"x": [np.frombuffer(np.uint64(0x7FF8000000000001).tobytes(), np.float64)[0], 1.0]})
    assert content_hash(a) == content_hash(b)
    assert content_hash(df.assign(wall_s=1.0), exclude=["wall_s"]) == content_hash(df)


def test_dataset_columns_are_the_union_of_its_chunks(tmp_path):
    """A chunk without sampled runs writes only run_id and t_s, and missions have their own
    columns; the dataset's columns are the union of all chunks', whichever file comes first (a
    dataset takes its first file's schema by default)."""
    root = tmp_path / "series"
    empty = pd.DataFrame({"run_id": np.zeros(0, dtype=np.int64), "t_s": np.zeros(0)})
    write_dataset_partition(empty, root, "descent", "a", 0, units={"t_s": "s"})
    full = pd.DataFrame({"run_id": np.array([3, 3]), "t_s": [0.0, 1.0], "east_m": [1.5, 2.5]})
    write_dataset_partition(full, root, "descent", "a", 1, units={"t_s": "s", "east_m": "m"})
    other = pd.DataFrame({"run_id": np.array([0]), "t_s": [0.0], "x_mci_m": [1.7e6]})
    write_dataset_partition(other, root, "rendezvous", "b", 0, units={"t_s": "s", "x_mci_m": "m"})
    df = read_dataset(root, filters=[("scenario", "=", "a")])
    assert {"east_m", "x_mci_m"} <= set(df.columns)
    np.testing.assert_array_equal(df["east_m"].to_numpy(), [1.5, 2.5])
    assert df["x_mci_m"].isna().all()

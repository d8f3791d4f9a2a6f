"""docs/reading.md recipes (issue 15): all cells of a results tree at once, Hive partitions
typed as numbers, one table at a time, not confused by the JSON files beside the tables."""

import glob
import json

import numpy as np
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from granular.contracts import TABLE_UNITS
from granular.tables import TableWriter, file_metadata

CELLS = [(0.5, 0.7, 0.01, 3), (0.5, 0.75, 0.01, 4), (0.25, 0.8, 0.002, 5)]


def _tree(root):
    """A results tree of three cells: series (n steps) and contacts tables, run.json and
    observables.json beside them, as the workflow writes them."""
    for e, nu, dt, n in CELLS:
        cell = root / "cells" / f"e={e:g}" / f"nu={nu:g}" / f"dt={dt:g}"
        cell.mkdir(parents=True)
        meta = file_metadata({"e": e, "nu": nu, "dt": dt}, 1)
        cols = {f.name: np.zeros(n, dtype=f.type.to_pandas_dtype())
                for f in TableWriter(cell / "x", "series", meta).schema}  # fmt: skip
        cols["step"] = np.arange(n)
        cols["t"] = cols["step"] * dt
        cols["strain"] = cols["t"]
        with TableWriter(cell / "series.parquet", "series", meta) as w:
            w.append(cols)
        k = {f.name: np.zeros(2, dtype=f.type.to_pandas_dtype())
             for f in TableWriter(cell / "x", "contacts", meta).schema}  # fmt: skip
        k["step"] = np.array([1, 2])
        with TableWriter(cell / "contacts.parquet", "contacts", meta) as w:
            w.append(k)
        (cell / "run.json").write_text(json.dumps({"steps": n}))
        (cell / "observables.json").write_text(json.dumps({"e": e}))
    return root / "cells"


PART = ds.partitioning(
    pa.schema([("e", pa.float64()), ("nu", pa.float64()), ("dt", pa.float64())]), flavor="hive"
)


def test_pyarrow_recipe(tmp_path):
    cells = _tree(tmp_path)
    files = sorted(glob.glob(str(cells / "*" / "*" / "*" / "series.parquet")))
    d = ds.dataset(files, format="parquet", partitioning=PART, partition_base_dir=str(cells))
    t = d.to_table(columns=["e", "nu", "dt", "step", "strain"]).to_pandas()
    assert len(t) == sum(c[3] for c in CELLS)
    assert t.e.dtype == np.float64 and t.nu.dtype == np.float64 and t.dt.dtype == np.float64
    assert sorted(set(zip(t.e, t.nu, t.dt, strict=True))) == sorted(c[:3] for c in CELLS)
    # the join of contacts with series on (cell, step) gives each contact its strain
    kfiles = sorted(glob.glob(str(cells / "*/*/*/contacts.parquet")))
    kd = ds.dataset(kfiles, format="parquet", partitioning=PART, partition_base_dir=str(cells))
    c = kd.to_table().to_pandas()
    j = c.merge(t, on=["e", "nu", "dt", "step"], how="left")
    assert len(j) == len(c) and j.strain.notna().all()
    np.testing.assert_allclose(j.strain, j.step * j.dt)


def test_a_plain_directory_read_picks_up_the_json_files(tmp_path):
    """Why the recipe globs one table: a dataset of the directory lists run.json and
    observables.json and mixes three tables (docs/reading.md says so)."""
    cells = _tree(tmp_path)
    d = ds.dataset(str(cells), format="parquet", partitioning=PART)
    assert any(f.endswith(".json") for f in d.files)


def test_duckdb_recipe(tmp_path):
    duckdb = pytest.importorskip("duckdb")
    cells = _tree(tmp_path)
    q = (f"SELECT e, nu, dt, count(*) AS n FROM read_parquet('{cells}/*/*/*/series.parquet', "
         "hive_partitioning = true, hive_types = {'e': DOUBLE, 'nu': DOUBLE, 'dt': DOUBLE}) "
         "GROUP BY ALL ORDER BY e, nu")  # fmt: skip
    rows = duckdb.sql(q).fetchall()
    assert rows == sorted((e, nu, dt, n) for e, nu, dt, n in CELLS)


def test_polars_recipe(tmp_path):
    pl = pytest.importorskip("polars")
    cells = _tree(tmp_path)
    df = pl.scan_parquet(
        f"{cells}/*/*/*/series.parquet", hive_partitioning=True,
        hive_schema={"e": pl.Float64, "nu": pl.Float64, "dt": pl.Float64},
    ).group_by(["e", "nu", "dt"]).len().sort(["e", "nu"]).collect()  # fmt: skip
    assert df.rows() == sorted((e, nu, dt, n) for e, nu, dt, n in CELLS)


def test_every_column_carries_its_unit(tmp_path):
    cells = _tree(tmp_path)
    for name in ("series", "contacts"):
        f = next(iter(sorted(glob.glob(str(cells / f"*/*/*/{name}.parquet")))))
        schema = pq.read_schema(f)
        for field in schema:
            assert field.metadata[b"unit"].decode() == TABLE_UNITS[name][field.name]

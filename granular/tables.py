"""Parquet tables of one cell: schemas, a buffered atomic writer and validating readers.

SPEC section 3. Three tables per cell:

``contacts.parquet``
    one row per contact with P > 0 at a sampled step.
``grains.parquet``
    one row per grain at a sampled step (pre-step velocities, lab frame).
``series.parquet``
    one row per step: time, strain, temperature, instantaneous stresses, solver statistics.

Every file carries key/value metadata ``granular.schema`` (:data:`SCHEMA_VERSION`),
``granular.version``, ``granular.threads`` and ``granular.sim.params`` (JSON of the run
parameters), and ``granular.run_id`` (the run identity, also in ``run.json``: a fresh
random hex string per run, kept across ``--resume``, so tables of different runs are never
mixed up, whatever their parameters). Files are written to ``<name>.parquet.part`` and
renamed on a clean close, so a killed run never leaves a file that looks complete.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from granular import __version__
from granular.atomic import remove_quietly, temporary
from granular.contracts import STRESS_COLUMNS, TABLE_UNITS
from granular.errors import UserError

SCHEMA_VERSION = "1"

CONTACTS = pa.schema(
    [
        ("step", pa.int64()),
        ("i", pa.int32()),
        ("j", pa.int32()),
        ("nx", pa.float64()),  # unit normal from i to j (to j's Lees-Edwards image)
        ("ny", pa.float64()),
        ("dist", pa.float64()),  # centre distance sigma_ij  [d]
        ("impulse", pa.float64()),  # P  [m gamma_dot d]
        ("force", pa.float64()),  # F = P / dt  [m gamma_dot^2 d]
        ("un_pre", pa.float64()),  # (v_j - v_i).n before the step  [gamma_dot d]
        ("un_post", pa.float64()),  # after the step
        ("f_bc", pa.float64()),  # (1 + e) mu max(0, -un_pre) / dt
        ("persistent", pa.bool_()),  # the pair also had P > 0 at the previous step
        ("image", pa.int8()),  # Lees-Edwards image of j seen from i: -1, 0, +1
        ("age", pa.int32()),  # consecutive steps up to this one with P > 0 (persistent: >= 2)
    ]
)

GRAINS = pa.schema(
    [
        ("step", pa.int64()),
        ("i", pa.int32()),
        ("x", pa.float64()),
        ("y", pa.float64()),
        ("vx", pa.float64()),
        ("vy", pa.float64()),
        ("d", pa.float64()),
        ("m", pa.float64()),
    ]
)

_SERIES_FIELDS = [
    ("step", pa.int64()),
    ("t", pa.float64()),
    ("strain", pa.float64()),
    ("T", pa.float64()),  # granular temperature, m T = <m_i |dv_i|^2>  (SPEC 4)
]
# sigma_{s,bc,kin}_{xx,yy,xy}: static, collisional, kinetic stress  [m tau^-2]
_SERIES_FIELDS += [(c, pa.float64()) for c in STRESS_COLUMNS]
_SERIES_FIELDS += [
    ("n_candidates", pa.int32()),  # candidate contacts entering the solver
    ("n_contacts", pa.int32()),  # contacts with P > 0
    ("n_persistent", pa.int32()),  # contacts with P > 0 at this and the previous step
    ("n_collisions", pa.int32()),  # contacts with P > 0 and un_pre < 0
    ("iterations", pa.int32()),  # Gauss-Seidel sweeps of the slowest cluster
    ("residual", pa.float64()),  # final dimensionless residual of the slowest cluster
    # |min(P/mu, W P + q)|_inf / v_ref of the step's answer (granular.sim.solver)
    ("complementarity", pa.float64()),
    ("near_rounds", pa.int32()),  # near-pair rounds of the solve
    ("near_capped", pa.bool_()),  # the near-pair rounds hit their cap
    ("converged", pa.bool_()),
    ("max_overlap", pa.float64()),  # max(-gap) / mean diameter before the step
    ("dissipated", pa.float64()),  # energy dissipated by the step's impulses  [m gamma_dot^2 d^2]
]
SERIES = pa.schema(_SERIES_FIELDS)

SCHEMAS = {"contacts": CONTACTS, "grains": GRAINS, "series": SERIES}


def _with_units(schema: pa.Schema, units: dict[str, str]) -> pa.Schema:
    """The schema with each field's unit (contracts.TABLE_UNITS) as field metadata ``unit``
    (read back with ``pyarrow.parquet.read_schema(path).field(name).metadata[b"unit"]``;
    docs/observables.md defines every column)."""
    return pa.schema(
        [f.with_metadata({b"unit": units[f.name].encode()}) if f.name in units else f
         for f in schema]
    )  # fmt: skip


SCHEMAS = {name: _with_units(s, TABLE_UNITS[name]) for name, s in SCHEMAS.items()}
CONTACTS, GRAINS, SERIES = SCHEMAS["contacts"], SCHEMAS["grains"], SCHEMAS["series"]

# integer ids are dictionary-encoded where that pays (SPEC 3)
_DICT_COLUMNS = {"contacts": ["i", "j", "image"], "grains": ["i"], "series": []}


def file_metadata(params: dict, threads: int, run_id: str | None = None) -> dict[bytes, bytes]:
    """Key/value metadata stored in every table of a run (``run_id``: see the module doc)."""
    meta = {
        b"granular.schema": SCHEMA_VERSION.encode(),
        b"granular.version": __version__.encode(),
        b"granular.threads": str(int(threads)).encode(),
        b"granular.sim.params": json.dumps(params, sort_keys=True, default=float).encode(),
    }
    if run_id is not None:
        meta[RUN_ID_KEY] = str(run_id).encode()
    return meta


RUN_ID_KEY = b"granular.run_id"


def table_run_id(pf: pq.ParquetFile) -> str | None:
    """The run identity stored in a table's metadata (None for tables written before it)."""
    v = (pf.schema_arrow.metadata or {}).get(RUN_ID_KEY)
    return None if v is None else v.decode()


class TableWriter:
    """Buffered, atomic Parquet writer for one table.

    Rows are appended as dicts of equal-length arrays (:meth:`append`); they are flushed as
    one row group once ``row_group_rows`` rows have accumulated, so row groups stay large.
    Use as a context manager: the file appears under its final name only on a clean exit;
    an exception (or a kill) leaves at most its temporary (:mod:`granular.atomic`), which is
    removed on exceptions.
    """

    def __init__(self, path, table: str, metadata: dict[bytes, bytes], row_group_rows=1 << 20):
        self.path = Path(path)
        self.table = table
        self.schema = SCHEMAS[table].with_metadata(metadata)
        self.row_group_rows = int(row_group_rows)
        self._tmp = temporary(self.path)
        self._buf: list[dict] = []
        self._nbuf = 0
        self._writer = None
        self.rows = 0

    def __enter__(self):
        try:
            self._writer = pq.ParquetWriter(
                self._tmp,
                self.schema,
                compression="zstd",
                use_dictionary=_DICT_COLUMNS[self.table] or False,
            )
        except BaseException:  # e.g. a full disk: no temporary left behind
            self._discard()
            raise
        return self

    def append(self, columns: dict) -> None:
        n = len(next(iter(columns.values())))
        if n == 0:
            return
        self._buf.append(columns)
        self._nbuf += n
        if self._nbuf >= self.row_group_rows:
            self.flush()

    def flush(self) -> None:
        if not self._buf:
            return
        arrays = []
        for f in self.schema:
            col = np.concatenate([np.asarray(b[f.name]) for b in self._buf])
            arrays.append(from_numpy(col, f.type))
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        self.rows += self._nbuf
        self._buf, self._nbuf = [], 0

    def _discard(self) -> None:
        """Close and remove the temporary file, whatever fails on the way (a full disk)."""
        try:
            if self._writer is not None:
                self._writer.close()
        except Exception:  # noqa: S110 - the original error is the one to report
            pass
        finally:
            remove_quietly(self._tmp)

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                self.flush()
                self._writer.close()
                os.replace(self._tmp, self.path)
            except BaseException:
                self._discard()
                raise
        else:
            self._discard()
        return False


def open_table(path, table: str) -> pq.ParquetFile:
    """Open a table for streaming reads, checking that it is one of ours and of this schema.

    Raises :class:`UserError` (one line) if the file is missing, truncated, not Parquet, or
    written with another schema version or other columns.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"{table} table {str(path)!r} does not exist")
    try:
        pf = pq.ParquetFile(path)
    except Exception as exc:  # pyarrow raises several types for corrupt files
        raise UserError(
            f"{str(path)!r} is not a readable Parquet file ({type(exc).__name__})"
        ) from None
    meta = pf.schema_arrow.metadata or {}
    ver = meta.get(b"granular.schema")
    if ver is None:
        raise UserError(f"{str(path)!r} was not written by granular (no granular.schema metadata)")
    if ver.decode() != SCHEMA_VERSION:
        raise UserError(
            f"{str(path)!r} has table schema version {ver.decode()!r}; "
            f"this granular reads version {SCHEMA_VERSION!r}"
        )
    want = SCHEMAS[table]
    have = pf.schema_arrow
    missing = [n for n in want.names if n not in have.names]
    if missing:
        raise UserError(f"{str(path)!r} is missing {table} columns {missing}")
    return pf


def table_params(pf: pq.ParquetFile) -> dict:
    """The run parameters stored in a table's metadata."""
    meta = pf.schema_arrow.metadata or {}
    return json.loads(meta.get(b"granular.sim.params", b"{}"))


# numpy dtypes of the primitive Arrow types the tables hold (see :func:`to_numpy`)
_NUMPY_TYPES = {
    pa.int8(): np.int8, pa.int16(): np.int16, pa.int32(): np.int32, pa.int64(): np.int64,
    pa.uint8(): np.uint8, pa.uint16(): np.uint16, pa.uint32(): np.uint32,
    pa.uint64(): np.uint64, pa.float32(): np.float32, pa.float64(): np.float64,
}  # fmt: skip


def to_numpy(arr) -> np.ndarray:
    """A numpy array of the values of an Arrow array (or chunked array) of the tables.

    Numbers without nulls come as a read-only view of the Arrow buffer (like
    ``Array.to_numpy``), booleans unpacked into a new ``bool`` array. Arrow's own
    ``to_numpy`` is avoided because its conversion imports pandas (0.2-0.4 s of CPU per
    process); other types, and arrays with nulls, still go through it.
    """
    if isinstance(arr, pa.ChunkedArray):
        parts = [to_numpy(c) for c in arr.chunks]
        if len(parts) == 1:
            return parts[0]
        if parts:
            return np.concatenate(parts)
        return arr.to_numpy()
    n, off = len(arr), arr.offset
    if arr.null_count == 0:
        if arr.type == pa.bool_():
            bits = np.frombuffer(arr.buffers()[1], np.uint8)
            return np.unpackbits(bits, count=off + n, bitorder="little")[off:].astype(bool)
        dtype = _NUMPY_TYPES.get(arr.type)
        if dtype is not None:
            item = np.dtype(dtype).itemsize
            return np.frombuffer(arr.buffers()[1], dtype, count=n, offset=off * item)
    return arr.to_numpy(zero_copy_only=False)


def from_numpy(col: np.ndarray, type_: pa.DataType) -> pa.Array:
    """The Arrow array of ``type_`` holding the values of the 1-D array ``col``.

    Numbers and booleans are wrapped from their buffers (the numbers converted to the
    column's dtype where that is exact, as ``pyarrow.array`` would); anything else, or a
    conversion that would change a value, goes through ``pyarrow.array`` (which raises on
    overflow). ``pyarrow.array`` itself is avoided because it imports pandas (see
    :func:`to_numpy`).
    """
    col = np.asarray(col)
    if col.ndim == 1:
        if type_ == pa.bool_() and col.dtype == np.bool_:
            bits = np.packbits(col, bitorder="little")
            return pa.Array.from_buffers(type_, col.size, [None, pa.py_buffer(bits)])
        dtype = _NUMPY_TYPES.get(type_)
        if dtype is not None and col.dtype.kind in "biuf":
            out = np.ascontiguousarray(col, dtype=dtype)
            if out.dtype == col.dtype or np.array_equal(out, col, equal_nan=True):
                return pa.Array.from_buffers(type_, out.size, [None, pa.py_buffer(out)])
    return pa.array(col, type=type_)


def iter_batches(pf: pq.ParquetFile, columns=None, batch_size=1 << 18):
    """Yield record batches (column subsets) of a table as dicts of numpy arrays."""
    for batch in pf.iter_batches(columns=columns, batch_size=batch_size):
        yield {name: to_numpy(batch.column(k)) for k, name in enumerate(batch.schema.names)}


def read_columns(path, table: str, columns=None) -> dict[str, np.ndarray]:
    """Read whole columns of a (small) table as numpy arrays. Validates like :func:`open_table`."""
    pf = open_table(path, table)
    try:
        t = pf.read(columns=columns)
    except Exception as exc:
        raise UserError(f"{str(path)!r} could not be read ({type(exc).__name__})") from None
    return {name: to_numpy(t.column(name)) for name in t.column_names}

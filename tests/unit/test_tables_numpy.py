"""granular.tables' numpy <-> Arrow conversions, which replace pyarrow's (they import pandas):
the same values, dtypes and errors as ``pyarrow.array`` / ``Array.to_numpy``."""

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest

from granular.tables import from_numpy, to_numpy

CASES = [
    (np.arange(5.0), pa.float64()),
    (np.array([np.nan, -0.0, np.inf, 1e-300]), pa.float64()),
    (np.arange(7), pa.int32()),  # int64 values narrowed exactly, as pyarrow.array does
    (np.arange(3, dtype=np.int32), pa.int64()),
    (np.array([-1, 0, 1]), pa.int8()),
    (np.arange(11) % 3 == 0, pa.bool_()),  # 11 bits: a partial last byte
    (np.zeros(0), pa.float64()),
    (np.zeros(0, bool), pa.bool_()),
    (np.arange(10.0)[::2], pa.float64()),  # not contiguous
]


@pytest.mark.parametrize("col,type_", CASES)
def test_from_numpy_equals_pyarrow_array(col, type_):
    got = from_numpy(col, type_)
    got.validate(full=True)
    want = pa.array(col, type=type_)
    assert got.type == want.type and len(got) == len(want)
    assert got.to_pylist() == want.to_pylist() or np.array_equal(
        got.to_numpy(zero_copy_only=False), want.to_numpy(zero_copy_only=False), equal_nan=True
    )


@pytest.mark.parametrize("col,type_", [(np.array([300]), pa.int8()), (np.array([1.5]), pa.int32())])
def test_from_numpy_refuses_a_lossy_conversion_like_pyarrow(col, type_):
    with pytest.raises(pa.ArrowInvalid):
        from_numpy(col, type_)


@pytest.mark.parametrize("col,type_", CASES)
def test_to_numpy_equals_arrow_to_numpy_with_offsets(col, type_):
    arr = pa.array(col, type=type_)
    for a in (arr, arr.slice(1), arr.slice(2, 3), arr.slice(0, 0)):
        got, want = to_numpy(a), a.to_numpy(zero_copy_only=False)
        assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True)


def test_to_numpy_of_chunked_arrays_and_nulls():
    ch = pa.chunked_array([pa.array([1.0, 2.0]), pa.array([3.0])])
    assert to_numpy(ch).tolist() == [1.0, 2.0, 3.0]
    assert to_numpy(pa.chunked_array([], pa.float64())).size == 0
    assert to_numpy(pa.array([True, None, False])).tolist() == [True, None, False]


def test_the_conversions_do_not_import_pandas():
    code = (
        "import sys, numpy as np, pyarrow as pa\n"
        "from granular.tables import from_numpy, to_numpy\n"
        "a = from_numpy(np.arange(4.0), pa.float64())\n"
        "b = from_numpy(np.ones(3, bool), pa.bool_())\n"
        "to_numpy(a); to_numpy(b); to_numpy(a.slice(1))\n"
        "print('pandas' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

"""The study's shared table readers (granular.study.tables_io): NaN for what is missing or
not numeric, one-line errors for a bad JSON file, and the largest-enough rule."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from granular.errors import UserError
from granular.study import tables_io as tio


def test_float_or_nan():
    assert tio.float_or_nan(2) == 2.0 and tio.float_or_nan("1.5") == 1.5
    assert tio.float_or_nan(True) == 1.0
    for v in (None, "abc", [1], {}):
        assert math.isnan(tio.float_or_nan(v))


def test_column():
    df = pd.DataFrame({"a": [1, "x", None], "b": ["2", "3", "4"]})
    a = tio.column(df, "a")
    assert a[0] == 1.0 and np.isnan(a[1:]).all()
    assert list(tio.column(df, "b")) == [2.0, 3.0, 4.0]
    assert tio.column(df, "missing").shape == (3,) and np.isnan(tio.column(df, "missing")).all()


def test_load_json_object(tmp_path):
    good = tmp_path / "good.json"
    good.write_text('{"chi": 7.5}')
    assert tio.load_json_object(good) == {"chi": 7.5}
    for name, text, msg in (("bad.json", "{not json", "is not readable JSON"),
                            ("list.json", "[1, 2]", "does not hold a JSON object")):  # fmt: skip
        f = tmp_path / name
        f.write_text(text)
        with pytest.raises(UserError, match=msg) as exc:
            tio.load_json_object(f)
        assert name in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(UserError, match="is not readable JSON"):
        tio.load_json_object(tmp_path / "absent.json")


def test_largest_enough():
    # unsorted input: 1e-3 and 2e-3 enough, 4e-3 not -> 2e-3
    assert tio.largest_enough([4e-3, 1e-3, 2e-3], [False, True, True]) == 2e-3
    # a coarser value that is enough again after a failure does not count
    assert tio.largest_enough([1, 2, 3], [True, False, True]) == 1.0
    assert tio.largest_enough([1, 2, 3], [True, True, True]) == 3.0
    assert math.isnan(tio.largest_enough([1, 2], [False, True]))
    assert math.isnan(tio.largest_enough([], []))

"""Small readers shared by the study's table modules (collect, convergence, figures_limit;
figures and speed_vs_error can switch to them): a JSON scalar as a float, a file holding one
JSON object, a table column as floats, and the "largest enough" rule of the speed advice.

Each lives here once so that a reader of observables.json or of a study CSV treats a
missing or non-numeric value the same way everywhere: as NaN.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from granular.errors import UserError


def float_or_nan(v) -> float:
    """A JSON scalar as a float: ``null`` and anything not numeric -> NaN, bool -> 0/1."""
    if v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def load_json_object(path) -> dict:
    """The JSON object in file ``path`` (observables.json, run.json).

    Raises :class:`UserError` with one line naming the file if it cannot be read, is not
    JSON, or holds something other than an object."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{str(path)!r} is not readable JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise UserError(f"{str(path)!r} does not hold a JSON object")
    return data


def column(df: pd.DataFrame, name: str) -> np.ndarray:
    """Column ``name`` of ``df`` as a float array, shape (len(df),): NaN where not numeric,
    all NaN when the table lacks the column."""
    if name in df.columns:
        return pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float)
    return np.full(len(df), math.nan)


def largest_enough(values, enough) -> float:
    """The largest of ``values`` whose ``enough`` holds together with that of every smaller
    value (NaN if the smallest already fails, or without values): the coarsest dt (or
    loosest tol) that is good enough with everything finer good enough too. ``values``,
    ``enough``: shape (n,)."""
    v = np.asarray(values, float).ravel()
    ok = np.asarray(enough, bool).ravel()
    order = np.argsort(v, kind="stable")
    v, ok = v[order], ok[order]
    n = len(ok) if ok.all() else int(np.argmin(ok))
    return float(v[n - 1]) if n else math.nan


#: the largest distance in (e, nu) at which one table's cell stands for another's (a replayed
#: cell for a study cell: the speed-vs-error tables)
CELL_MATCH = 0.02


def nearest_cell(have, e: float, nu: float, match: float = math.inf):
    """The row ``(e, nu)`` of ``have`` (shape (n, 2)) nearest to ``(e, nu)`` in the plane,
    or None when ``have`` is empty or the nearest is farther than ``match``."""
    have = np.asarray(have, float).reshape(-1, 2)
    if not len(have):
        return None
    d2 = (have[:, 0] - float(e)) ** 2 + (have[:, 1] - float(nu)) ** 2
    k = int(np.argmin(d2))
    return tuple(have[k]) if d2[k] <= match**2 else None


def parse_cells(specs, flag: str = "--cells") -> list[tuple[float, float]]:
    """``["0.5,0.7", ...]`` -> ``[(0.5, 0.7), ...]`` (the ``E,NU`` cell syntax of the command
    line); :class:`UserError` naming ``flag`` and the bad entry. Ranges are the caller's."""
    out = []
    for s in specs:
        parts = str(s).split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            out.append((float(parts[0]), float(parts[1])))
        except ValueError:
            raise UserError(f"{flag} {s!r} is not of the form E,NU (e.g. 0.5,0.7)") from None
    return out

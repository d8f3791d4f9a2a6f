"""Collect the reduced cells of the study into CSV tables (SPEC sections 6-8).

Three tables:

``observables.csv``
    one row per sheared cell, the keys of SPEC 8 as columns (each averaged quantity followed
    by its standard error ``<key>_err``), then any further scalar keys the reduction wrote,
    then ``path`` (the cell directory). A key a cell lacks is NaN, so the columns are always
    those of the contract.
``collapse.csv``
    one row per sheared cell: the three lhs of the force network model with errors, the rhs
    as reduced, and the rhs recomputed here for every force-network size estimator
    (``span``, ``chem``, ``corr``) and both real-L forms (closed-form geometric sums,
    ``rhs_<x>_<est>``, and linear interpolation between integer partial sums,
    ``rhs_<x>_<est>_lin``: the names of observables.json). Where the reduction wrote these
    (errors by the delta method with the inputs' covariances) they are copied; otherwise they
    are computed here from the cell's keys, with errors propagated from the inputs' standard
    errors as if independent. Both agree to round-off on the values.
``equilibrium.csv``
    one row per elastic equilibrium run (nu, omega, chi, chi_virial, xi_el_corr, ...).

The force network model (SPEC 6) is :mod:`granular.observables.network_model`, the one
implementation that reduce uses too; its forms and their column suffixes are
``granular.contracts.RHS_FORMS``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from granular.atomic import replacing
from granular.contracts import (
    EQUILIBRIUM_COLUMNS,
    ESTIMATORS,
    MODEL_INPUTS,
    OBSERVABLE_COLUMNS,
    RHS_FORMS,
    RHS_PARTS,
    XI_HEADLINE,
)
from granular.errors import UserError
from granular.observables.network_model import rhs_of_cell
from granular.study.tables_io import column as _column
from granular.study.tables_io import float_or_nan as _f
from granular.study.tables_io import load_json_object

# ---------------------------------------------------------------- the model ----------------


def network_rhs_with_errors(row: dict, estimator: str, method: str = "closed"):
    """rhs of one cell for one xi estimator, with errors propagated linearly.

    ``row`` maps the keys of SPEC 8 (and ``<key>_err``) to floats; the model is
    :func:`granular.observables.network_model.rhs_of_cell`, ``method`` one of
    ``granular.contracts.RHS_FORMS``. The error is the
    quadrature sum of (d rhs / d input) * input_err over z, Phi, Psi, the four anisotropies
    and xi_ratio_<estimator>, treated as independent (central differences).
    Returns ``(values, errors)``, each a 3-tuple (p, s, xx)."""
    names = list(MODEL_INPUTS) + [f"xi_ratio_{estimator}"]
    x = np.array([_f(row.get(k)) for k in names])
    base = np.array(rhs_of_cell(*x, method=method))
    var = np.zeros(3)
    for k, name in enumerate(names):
        err = _f(row.get(f"{name}_err"))
        if not math.isfinite(err) or err == 0.0:
            continue
        h = max(1e-6, 1e-4 * abs(x[k]), 1e-3 * err)
        hi, lo = x.copy(), x.copy()
        hi[k] += h
        lo[k] -= h
        deriv = (
            np.array(rhs_of_cell(*hi, method=method)) - np.array(rhs_of_cell(*lo, method=method))
        ) / (2 * h)
        var += (deriv * err) ** 2
    return tuple(base), tuple(np.sqrt(var) if np.all(np.isfinite(base)) else base * np.nan)


# ---------------------------------------------------------------- reading -----------------


_PATH_KEYS = re.compile(r"(e|nu|dt|tol)=([-+0-9.eE]+)")


def find_observables(paths) -> list[Path]:
    """Expand directories (searched recursively) and globs into observables.json files."""
    out = []
    for p in map(str, paths):
        hits = sorted(Path().glob(p)) if any(c in p for c in "*?[") else [Path(p)]
        for h in hits:
            if h.is_dir():
                out.extend(sorted(h.rglob("observables.json")))
            else:
                out.append(h)
    return out


def read_observables(path) -> dict:
    """One observables.json as a dict of scalars (lists and dicts dropped).

    e, nu, dt (and tol) missing from the file are taken from the path
    (``.../e=0.5/nu=0.7/dt=0.001/observables.json``). Raises :class:`UserError` on a
    missing or unreadable file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"observables file {str(path)!r} does not exist")
    data = load_json_object(path)
    row = {}
    for k, v in data.items():
        if isinstance(v, (list, dict)):
            continue
        row[k] = v if isinstance(v, str) else _f(v)
    for k, v in _PATH_KEYS.findall(str(path.parent)):
        row.setdefault(k, float(v))
    row["path"] = str(path.parent)
    return row


def _frame(rows: list[dict], columns: list[str], sort: list[str]) -> pd.DataFrame:
    extra = sorted({k for r in rows for k in r} - set(columns) - {"path"})
    cols = columns + extra + ["path"]
    df = pd.DataFrame([{c: r.get(c, math.nan) for c in cols} for r in rows], columns=cols)
    df = df.sort_values([c for c in sort if c in df.columns], kind="stable")
    return df.reset_index(drop=True)


def observables_table(paths) -> pd.DataFrame:
    """One row per sheared cell: the contract columns, extra scalar keys, ``path``."""
    rows = [read_observables(p) for p in find_observables(paths)]
    return _frame(rows, OBSERVABLE_COLUMNS, ["e", "nu", "dt"])


def equilibrium_table(paths) -> pd.DataFrame:
    """One row per elastic equilibrium run."""
    rows = [read_observables(p) for p in find_observables(paths)]
    return _frame(rows, EQUILIBRIUM_COLUMNS, ["nu"])


def collapse_table(obs: pd.DataFrame, estimator: str = XI_HEADLINE) -> pd.DataFrame:
    """The lhs/rhs table of the force network model, one row per cell of ``obs``.

    ``estimator`` is the headline xi estimator, stored in column ``xi_estimator`` so the
    figure and the table say the same thing."""
    if estimator not in ESTIMATORS:
        raise UserError(f"xi estimator {estimator!r} is not one of {', '.join(ESTIMATORS)}")
    out = []
    for row in obs.to_dict("records"):
        rec = {"e": row["e"], "nu": row["nu"], "dt": row["dt"], "xi_estimator": estimator}
        for part in ("p", "s", "xx"):
            for side in ("lhs", "rhs"):
                rec[f"{side}_{part}"] = _f(row.get(f"{side}_{part}"))
                rec[f"{side}_{part}_err"] = _f(row.get(f"{side}_{part}_err"))
        for est in ESTIMATORS:
            rec[f"xi_ratio_{est}"] = _f(row.get(f"xi_ratio_{est}"))
            rec[f"xi_ratio_{est}_err"] = _f(row.get(f"xi_ratio_{est}_err"))
            for method, suffix in RHS_FORMS.items():
                vals, errs = network_rhs_with_errors(row, est, method)
                for part, v, dv in zip(RHS_PARTS, vals, errs, strict=True):
                    # the reduction's value (its errors keep the inputs' covariances) when it
                    # wrote one; this module's recomputation otherwise
                    rv = _f(row.get(f"rhs_{part}_{est}{suffix}"))
                    if math.isfinite(rv):
                        v, dv = rv, _f(row.get(f"rhs_{part}_{est}{suffix}_err"))
                    rec[f"rhs_{part}_{est}{suffix}"] = v
                    rec[f"rhs_{part}_{est}{suffix}_err"] = dv
        # 1: xi_ratio_corr (and so rhs_*_corr) is an upper bound (docs/xi.md)
        rec["xi_ratio_corr_upper"] = _f(row.get("xi_ratio_corr_upper"))
        rec["path"] = row.get("path", "")
        out.append(rec)
    cols = ["e", "nu", "dt", "xi_estimator"]
    for part in ("p", "s", "xx"):
        cols += [f"lhs_{part}", f"lhs_{part}_err", f"rhs_{part}", f"rhs_{part}_err"]
    for est in ESTIMATORS:
        cols += [f"xi_ratio_{est}", f"xi_ratio_{est}_err"]
        for suffix in RHS_FORMS.values():
            for part in RHS_PARTS:
                cols += [f"rhs_{part}_{est}{suffix}", f"rhs_{part}_{est}{suffix}_err"]
    cols += ["xi_ratio_corr_upper", "path"]
    return pd.DataFrame(out, columns=cols)


def write_csv(df: pd.DataFrame, path) -> None:
    """Write a table atomically (granular.atomic); NaN as an empty field."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.10g")


# ---------------------------------------------------------------- collapse statistics -----


COLLAPSE_STATS_COLUMNS = [
    "estimator", "headline", "part", "cells", "cells_shown", "cells_upper_bound",
    "fraction_within_x2", "decades_lhs", "median_abs_log10",
]  # fmt: skip


def collapse_stats(col: pd.DataFrame, headline: str) -> pd.DataFrame:
    """How well the model collapses the data, per estimator and relation (docs/xi.md).

    From a :func:`collapse_table` (closed-form rhs), for each estimator in ESTIMATORS and part
    (p, s, xx): ``cells`` (rows), ``cells_shown`` (lhs > 0 and rhs > 0, both finite: the cells
    a log-log plot shows), ``cells_upper_bound`` (of those, corr cells whose xi is an upper
    bound), ``fraction_within_x2`` (shown cells with 1/2 <= lhs/rhs <= 2),
    ``decades_lhs`` (log10 of max lhs / min lhs over the shown) and ``median_abs_log10``
    (median |log10(lhs/rhs)| over the shown). No parameter: nothing here is tuned."""
    rows = []
    n = len(col)
    for est in ESTIMATORS:
        for part in ("p", "s", "xx"):
            lhs, rhs = _column(col, f"lhs_{part}"), _column(col, f"rhs_{part}_{est}")
            shown = np.isfinite(lhs) & np.isfinite(rhs) & (lhs > 0) & (rhs > 0)
            lr = np.log10(lhs[shown] / rhs[shown])
            upper = 0
            if est == "corr" and "xi_ratio_corr_upper" in col:
                flag = pd.to_numeric(col["xi_ratio_corr_upper"], errors="coerce").to_numpy()
                upper = int(np.sum(shown & (flag == 1)))
            k = int(shown.sum())
            nan = math.nan
            rows.append({
                "estimator": est, "headline": est == headline, "part": part, "cells": n,
                "cells_shown": k, "cells_upper_bound": upper,
                "fraction_within_x2": float(np.mean(np.abs(lr) <= math.log10(2))) if k else nan,
                "decades_lhs": float(np.log10(lhs[shown].max() / lhs[shown].min())) if k else nan,
                "median_abs_log10": float(np.median(np.abs(lr))) if k else nan,
            })  # fmt: skip
    return pd.DataFrame(rows, columns=COLLAPSE_STATS_COLUMNS)


# ---------------------------------------------------------------- N-dependence ------------

# "changes with N": the values at the smallest and largest N differ by more than
# BOX_SIGMAS combined standard errors AND by more than BOX_REL of the smaller-N value
# (docs/xi.md, fixed before the N series was run)
BOX_SIGMAS = 3.0
BOX_REL = 0.2


def _changes(a, ae, b, be) -> bool:
    if not all(math.isfinite(v) for v in (a, b)):
        return False
    sig = math.hypot(ae if math.isfinite(ae) else 0.0, be if math.isfinite(be) else 0.0)
    return abs(b - a) > BOX_SIGMAS * sig and abs(b - a) > BOX_REL * abs(a)


def size_table(obs: pd.DataFrame) -> pd.DataFrame:
    """The N-dependence of each force-network size estimator (issue 11 item 4).

    ``obs``: an :func:`observables_table` of the N series (cells at several ``n_grains``).
    One row per (e, nu, n_grains): ``xi_ratio_<est>`` and ``lhs_p`` with errors, and per
    (e, nu) the verdicts ``changes_lhs_p`` and ``box_limited_<est>``: the estimator changes
    with N (see BOX_SIGMAS, BOX_REL, between the smallest and the largest N) while lhs_p does
    not. A cell with a single N gets no verdict (NaN)."""
    keys = [f"xi_ratio_{e}" for e in ESTIMATORS] + ["lhs_p"]
    cols = ["e", "nu", "n_grains"]
    for k in keys:
        cols += [k, f"{k}_err"]
    cols += ["xi_ratio_corr_upper", "changes_lhs_p"] + [f"box_limited_{e}" for e in ESTIMATORS]
    out = []
    if len(obs) == 0:
        return pd.DataFrame(out, columns=cols)
    # cells are grouped by e and nu rounded to 3 decimals: nu is each run's actual packing
    # fraction, which differs between N in the last digits
    key = obs.assign(_e=obs["e"].astype(float).round(3), _nu=obs["nu"].astype(float).round(3))
    for (e, nu), g in key.groupby(["_e", "_nu"], sort=True):
        g = g.sort_values("n_grains")
        verdict: dict = {}
        if g["n_grains"].nunique() >= 2:
            lo, hi = g.iloc[0], g.iloc[-1]

            def ch(k, lo=lo, hi=hi):
                return _changes(
                    _f(lo.get(k)), _f(lo.get(f"{k}_err")), _f(hi.get(k)), _f(hi.get(f"{k}_err"))
                )

            verdict["changes_lhs_p"] = ch("lhs_p")
            for est in ESTIMATORS:
                verdict[f"box_limited_{est}"] = ch(f"xi_ratio_{est}") and not ch("lhs_p")
        for row in g.to_dict("records"):
            rec = {"e": e, "nu": nu, "n_grains": row["n_grains"]}
            for k in keys:
                rec[k], rec[f"{k}_err"] = _f(row.get(k)), _f(row.get(f"{k}_err"))
            rec["xi_ratio_corr_upper"] = _f(row.get("xi_ratio_corr_upper"))
            for k in cols[-1 - len(ESTIMATORS) :]:
                rec[k] = verdict.get(k, math.nan)
            out.append(rec)
    return pd.DataFrame(out, columns=cols)

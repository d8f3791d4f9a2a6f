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
    ``rhs_<x>_<est>_interp``). Where the reduction wrote these (``rhs_<x>_<est>`` and
    ``rhs_<x>_<est>_lin``, errors by the delta method with the inputs' covariances) they are
    copied; otherwise they are computed here, with errors propagated from the inputs'
    standard errors as if independent. Both agree to round-off on the values.
``equilibrium.csv``
    one row per elastic equilibrium run (nu, omega, chi, chi_virial, xi_el_corr, ...).

The force network model (SPEC 6), with r = min[Phi (z - 1), 1], q = Psi (z - 1) and
L = xi/xi_el - 1 (clipped at 0)::

    rhs_p  = S(r, L)
    rhs_s  = (1/2) [a_f S(q, L) + a_c D(q, r, L)]
    rhs_xx = S(r, L) + (a'_f / 2) S(q, L) + (a'_c / 2) D(q, r, L)

with S(x, L) = sum_{l=1..L} x^l and D(q, r, L) = sum_{l=1..L} sum_{i=0..l} q^i r^(l-i).
At real L the closed forms S = x (1 - x^L) / (1 - x) and D = [r S(r) - q S(q)] / (r - q)
are used (their limits at x = 1 and r = q). x^L is not real for x < 0 and non-integer L:
there, and only there, the closed form falls back to linear interpolation in L between the
integer partial sums, which is the alternative form of SPEC 6 everywhere.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from granular.contracts import (
    EQUILIBRIUM_COLUMNS,
    ESTIMATORS,
    MODEL_INPUTS,
    OBSERVABLE_COLUMNS,
)
from granular.errors import UserError

_MAX_TERMS = 100_000  # cap of the explicit partial sums (L beyond that is a box artefact)


# ---------------------------------------------------------------- the model's sums ----------


def partial_sum(x: float, n: int) -> float:
    """S(x, n) = sum_{l=1..n} x^l at integer n >= 0 (explicit)."""
    n = min(int(n), _MAX_TERMS)
    if n <= 0:
        return 0.0
    if x == 1.0:
        return float(n)
    return float(np.sum(x ** np.arange(1, n + 1, dtype=float)))


def partial_double_sum(q: float, r: float, n: int) -> float:
    """D(q, r, n) = sum_{l=1..n} sum_{i=0..l} q^i r^(l-i) at integer n >= 0 (explicit)."""
    n = min(int(n), _MAX_TERMS)
    total = 0.0
    for l in range(1, n + 1):
        i = np.arange(l + 1, dtype=float)
        total += float(np.sum(q**i * r ** (l - i)))
    return total


def _interp(fn, L: float) -> float:
    """Linear interpolation in L between the integer partial sums fn(floor L), fn(ceil L)."""
    if not math.isfinite(L):
        return math.nan
    L = max(L, 0.0)
    n = math.floor(L)
    lo = fn(n)
    if L == n:
        return lo
    return lo + (L - n) * (fn(n + 1) - lo)


def geometric_sum(x: float, L: float, form: str = "closed") -> float:
    """S(x, L) = sum_{l=1..L} x^l at real L >= 0 (L < 0 counts as 0).

    ``form="closed"``: x (1 - x^L) / (1 - x), equal to the explicit sum at integer L;
    ``form="interp"``: linear interpolation between integer partial sums.
    Negative x with non-integer L uses the interpolation (x^L is not real)."""
    if not (math.isfinite(x) and math.isfinite(L)):
        return math.nan
    L = max(L, 0.0)
    if form == "interp" or (x < 0 and L != math.floor(L)):
        return _interp(lambda n: partial_sum(x, n), L)
    if L == 0 or x == 0:
        return 0.0
    if abs(1.0 - x) < 1e-12:
        return L
    return x * (1.0 - x**L) / (1.0 - x)


def _d_x_xS(x: float, L: float) -> float:
    """d/dx [x S(x, L)] = sum_{l=1..L} (l + 1) x^l: D(q, r, L) at q = r = x."""
    if abs(1.0 - x) < 1e-7:
        return L * (L + 3.0) / 2.0
    xl = x**L
    return ((2 * x - (L + 2) * x * xl) * (1 - x) + x * x * (1 - xl)) / (1 - x) ** 2


def double_sum(q: float, r: float, L: float, form: str = "closed") -> float:
    """D(q, r, L) = sum_{l=1..L} sum_{i=0..l} q^i r^(l-i) at real L >= 0.

    Closed form [r S(r, L) - q S(q, L)] / (r - q), its limit at r = q; the interpolation
    form (and the fallback for negative q or r at non-integer L) as in :func:`geometric_sum`."""
    if not (math.isfinite(q) and math.isfinite(r) and math.isfinite(L)):
        return math.nan
    L = max(L, 0.0)
    if form == "interp" or ((q < 0 or r < 0) and L != math.floor(L)):
        return _interp(lambda n: partial_double_sum(q, r, n), L)
    if L == 0:
        return 0.0
    if abs(r - q) < 1e-9 * max(1.0, abs(r)):
        return _d_x_xS(r, L)
    return (r * geometric_sum(r, L) - q * geometric_sum(q, L)) / (r - q)


def network_rhs(z, Phi, Psi, a_c, a_c_prime, a_f, a_f_prime, xi_ratio, form="closed"):
    """The three rhs of the force network model (SPEC 6) for one cell.

    Returns ``(rhs_p, rhs_s, rhs_xx)``; NaN if an input is NaN. Dimensionless."""
    vals = (z, Phi, Psi, a_c, a_c_prime, a_f, a_f_prime, xi_ratio)
    if not all(v is not None and math.isfinite(v) for v in vals):
        return (math.nan, math.nan, math.nan)
    r = min(Phi * (z - 1.0), 1.0)
    q = Psi * (z - 1.0)
    L = max(xi_ratio - 1.0, 0.0)
    s_r = geometric_sum(r, L, form)
    s_q = geometric_sum(q, L, form)
    d = double_sum(q, r, L, form)
    return (s_r, 0.5 * (a_f * s_q + a_c * d), s_r + 0.5 * a_f_prime * s_q + 0.5 * a_c_prime * d)


def network_rhs_with_errors(row: dict, estimator: str, form: str = "closed"):
    """rhs of one cell for one xi estimator, with errors propagated linearly.

    ``row`` maps the keys of SPEC 8 (and ``<key>_err``) to floats. The error is the
    quadrature sum of (d rhs / d input) * input_err over z, Phi, Psi, the four anisotropies
    and xi_ratio_<estimator>, treated as independent (central differences).
    Returns ``(values, errors)``, each a 3-tuple (p, s, xx)."""
    names = list(MODEL_INPUTS) + [f"xi_ratio_{estimator}"]
    x = np.array([_f(row.get(k)) for k in names])
    base = np.array(network_rhs(*x, form=form))
    var = np.zeros(3)
    for k, name in enumerate(names):
        err = _f(row.get(f"{name}_err"))
        if not math.isfinite(err) or err == 0.0:
            continue
        h = max(1e-6, 1e-4 * abs(x[k]), 1e-3 * err)
        hi, lo = x.copy(), x.copy()
        hi[k] += h
        lo[k] -= h
        deriv = (np.array(network_rhs(*hi, form=form)) - np.array(network_rhs(*lo, form=form))) / (
            2 * h
        )
        var += (deriv * err) ** 2
    return tuple(base), tuple(np.sqrt(var) if np.all(np.isfinite(base)) else base * np.nan)


# ---------------------------------------------------------------- reading -----------------


def _f(v) -> float:
    """A JSON scalar as float (``null`` -> NaN, bool -> 0/1)."""
    if v is None:
        return math.nan
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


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
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{str(path)!r} is not readable JSON ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise UserError(f"{str(path)!r} does not hold a JSON object")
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


def collapse_table(obs: pd.DataFrame, estimator: str = "corr") -> pd.DataFrame:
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
            for form, suffix, reduced in (("closed", "", ""), ("interp", "_interp", "_lin")):
                vals, errs = network_rhs_with_errors(row, est, form)
                for part, v, dv in zip(("p", "s", "xx"), vals, errs, strict=True):
                    # the reduction's value (its errors keep the inputs' covariances) when it
                    # wrote one; this module's recomputation otherwise
                    rv = _f(row.get(f"rhs_{part}_{est}{reduced}"))
                    if math.isfinite(rv):
                        v, dv = rv, _f(row.get(f"rhs_{part}_{est}{reduced}_err"))
                    rec[f"rhs_{part}_{est}{suffix}"] = v
                    rec[f"rhs_{part}_{est}{suffix}_err"] = dv
        rec["path"] = row.get("path", "")
        out.append(rec)
    cols = ["e", "nu", "dt", "xi_estimator"]
    for part in ("p", "s", "xx"):
        cols += [f"lhs_{part}", f"lhs_{part}_err", f"rhs_{part}", f"rhs_{part}_err"]
    for est in ESTIMATORS:
        cols += [f"xi_ratio_{est}", f"xi_ratio_{est}_err"]
        for suffix in ("", "_interp"):
            for part in ("p", "s", "xx"):
                cols += [f"rhs_{part}_{est}{suffix}", f"rhs_{part}_{est}{suffix}_err"]
    cols.append("path")
    return pd.DataFrame(out, columns=cols)


def write_csv(df: pd.DataFrame, path) -> None:
    """Write a table atomically (``.part`` then rename); NaN as an empty field."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    df.to_csv(tmp, index=False, float_format="%.10g")
    tmp.replace(path)

"""The tolerance replay's tables (issue 16): the summary of the per-step table, the largest
tol that is enough, the errors that decide "enough", and their all-or-none writer.

Pandas and numpy only, apart from :mod:`granular.study.tolerance_replay` (which records and
replays steps with the engine's numba kernels): the figure (``figures_replay``) and the
summary read these without importing the engine, so editing them neither changes the
kernels' cache key (``granular.KERNEL_HASH``) nor the figures' source hash. Definitions:
the docstring of :mod:`granular.study.tolerance_replay`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from granular.atomic import replacing_all
from granular.study.tables_io import CELL_MATCH, largest_enough, nearest_cell

#: tolerances replayed (issue 16: 1e-2 ... 1e-8)
TOLS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
#: dilute, dense, near jamming: (e, nu), the cells of the speed-vs-error study
CELLS = ((0.5, 0.3), (0.5, 0.7), (0.0, 0.79))

STEP_COLUMNS = [
    "e", "nu", "dt", "N", "step", "tol", "run_tol", "K", "n_active", "imp_err_l2",
    "imp_err_max", "p_s", "s_s", "p_s_ref", "s_s_ref", "comp", "comp_ref_problem", "cpu_s",
    "sweeps", "updates", "rounds", "converged", "capped",
]  # fmt: skip
TABLE_COLUMNS = [
    "e", "nu", "dt", "N", "tol", "steps", "cpu_us_per_step", "sweeps_mean",
    "imp_err_l2_median", "imp_err_l2_max", "imp_err_max_median", "p_s_err", "s_s_err",
    "p_s_bias", "s_s_bias", "comp_median", "comp_max", "unconverged", "rel_err_one_run",
    "rel_err_one_run_s", "err_source", "enough",
]  # fmt: skip


def _rel(diff: float, ref: float) -> float:
    """``diff / ref``; 0 where both vanish (steps without any contact: every tol gives the
    exact P = 0), NaN where only ``ref`` does."""
    if ref == 0:
        return 0.0 if diff == 0 else math.nan
    return float(diff / ref)


def summarise(steps: pd.DataFrame, rel_err_one_run: dict | None = None) -> pd.DataFrame:
    """The summary table (:data:`TABLE_COLUMNS`) of the per-step table. ``rel_err_one_run``
    maps ``(e, nu)`` to ``(relative error of p^s of one default run, source)`` or to
    ``(error of p^s, error of s^s, source)`` (:func:`study_errors`); with one number it
    stands for both. Missing cells get NaN (then ``enough`` is False)."""
    rel_err_one_run = rel_err_one_run or {}
    rows = []
    for (e, nu, dt, n, tol), g in steps.groupby(["e", "nu", "dt", "N", "tol"]):
        pref = np.abs(g["p_s_ref"]).mean()
        sref = np.abs(g["s_s_ref"]).mean()
        got = rel_err_one_run.get((e, nu), (math.nan, ""))
        err, err_s, src = got if len(got) == 3 else (got[0], got[0], got[1])
        p_err, s_err = (
            _rel(np.abs(g["p_s"] - g["p_s_ref"]).mean(), pref),
            _rel(np.abs(g["s_s"] - g["s_s_ref"]).mean(), sref),
        )
        rows.append({
            "e": e, "nu": nu, "dt": dt, "N": n, "tol": tol, "steps": len(g),
            "cpu_us_per_step": 1e6 * g["cpu_s"].mean(), "sweeps_mean": g["sweeps"].mean(),
            "imp_err_l2_median": g["imp_err_l2"].median(), "imp_err_l2_max": g["imp_err_l2"].max(),
            "imp_err_max_median": g["imp_err_max"].median(), "p_s_err": p_err, "s_s_err": s_err,
            "p_s_bias": _rel((g["p_s"] - g["p_s_ref"]).mean(), pref),
            "s_s_bias": _rel((g["s_s"] - g["s_s_ref"]).mean(), sref),
            "comp_median": g["comp"].median(), "comp_max": g["comp"].max(),
            "unconverged": int((~g["converged"].astype(bool)).sum()),
            "rel_err_one_run": err, "rel_err_one_run_s": err_s, "err_source": src,
            "enough": bool(np.isfinite(err) and np.isfinite(err_s) and p_err < err
                           and s_err < err_s),
        })  # fmt: skip
    return pd.DataFrame(rows, columns=TABLE_COLUMNS)


def _cell_order(table: pd.DataFrame) -> list[tuple[float, float]]:
    """The table's cells: those of :data:`CELLS` first (dilute, dense, jamming), then others."""
    have = list(table.groupby(["e", "nu"]).groups) if len(table) else []
    return [c for c in CELLS if c in have] + sorted(c for c in have if c not in CELLS)


def largest_enough_tol(table: pd.DataFrame) -> pd.DataFrame:
    """Per cell, the largest tol that is ``enough`` together with every smaller tol
    (``tol_enough``; NaN if none), with its stress errors and cost."""
    rows = []
    for e, nu in _cell_order(table):
        g = table[(table["e"] == e) & (table["nu"] == nu)].sort_values("tol")  # smallest first
        tol = largest_enough(g["tol"], g["enough"].astype(bool))
        best = g[g["tol"] == tol].iloc[0] if math.isfinite(tol) else {}
        row = {"e": e, "nu": nu, "rel_err_one_run": g["rel_err_one_run"].iloc[0], "tol_enough": tol}
        for k in ("p_s_err", "s_s_err", "cpu_us_per_step"):
            row[k] = best[k] if len(best) else math.nan
        rows.append(row)
    return pd.DataFrame(rows)


def _nearest(values: np.ndarray, target: float) -> float:
    return float(values[int(np.argmin(np.abs(values - target)))])


def study_errors(points: pd.DataFrame, cells, dt: float, match: float = CELL_MATCH) -> dict:
    """Per cell, ``(rel. error of p^s, rel. error of s^s, source)`` of one default run
    from a ``convergence_points.csv`` table (module docstring: ``err_one_run / |value|``,
    seed-scaled), at the nearest study cell (at most ``match`` away in e and nu) and the
    nearest dt. Cells the table cannot match (none near, no p^s or s^s row) are left out."""
    out = {}
    if points is None or not len(points):
        return out
    have = points[["e", "nu"]].drop_duplicates().to_numpy(float)
    for e, nu in cells:
        near = nearest_cell(have, e, nu, match)
        if near is None:
            continue
        ce, cnu = near
        cell = points[np.isclose(points["e"], ce) & np.isclose(points["nu"], cnu)]
        errs = []
        for key in ("p_s", "s_s"):
            sub = cell[cell["observable"] == key]
            if not len(sub):
                break
            r = sub[np.isclose(sub["dt"], _nearest(sub["dt"].to_numpy(float), dt))].iloc[0]
            errs.append((float(r["err_one_run"]) / abs(float(r["value"])), float(r["dt"]),
                         float(r["error_scale"])))  # fmt: skip
        if len(errs) == 2:
            src = (
                f"one study run at e={ce:g} nu={cnu:g} dt={errs[0][1]:g}: block error x "
                f"seed scale ({errs[0][2]:.3g} p^s, {errs[1][2]:.3g} s^s)"
            )
            out[(e, nu)] = (errs[0][0], errs[1][0], src)
    return out


def own_errors(own: dict, scale_p: float = 1.0, scale_s: float = 1.0) -> dict:
    """:func:`summarise`'s errors from the recording runs' block errors of p^s (``own``),
    times the seed scales of p^s and s^s (1 when the study's are not given)."""
    src = f"recording run's block error of p^s x seed scale ({scale_p:.3g} p^s, {scale_s:.3g} s^s)"
    return {c: (v * scale_p, v * scale_s, src) for c, v in own.items()}


def write_tables(tables) -> list[Path]:
    """Write every ``(df, path, meta, float_format)`` of ``tables``: the CSV and the
    ``<stem>.json`` of ``meta`` beside it. All or none: every file goes to a temporary file
    first, then all are renamed into place (each JSON before its CSV; granular.atomic); on
    a failure before the renames no temporary file is left and nothing is replaced. Returns
    the paths written. Raises OSError."""
    import json

    tables = [(df, Path(path), meta, fmt) for df, path, meta, fmt in tables]
    finals = [p for _, path, _, _ in tables for p in (path.with_suffix(".json"), path)]
    for _, path, _, _ in tables:
        path.parent.mkdir(parents=True, exist_ok=True)
    with replacing_all(finals) as tmps:
        for (df, _, meta, fmt), tj, tc in zip(tables, tmps[0::2], tmps[1::2], strict=True):
            tj.write_text(json.dumps(meta, indent=1, default=str) + "\n")
            df.to_csv(tc, index=False, float_format=fmt)
    return finals

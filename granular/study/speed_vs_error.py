"""Speed against error (SPEC 7, issue 5): the table behind the speed-vs-error figure.

Each run of the sweep is one cell (e, nu) at one time step dt and solver tolerance tol, in
its own directory holding ``run.json`` (wall time, steps) and ``observables.json`` (the
reduction). For each cell the reference is its finest run: smallest dt, then smallest tol
(the sweep design puts a run at both). For the quantities of :data:`QUANTITIES` the table
gives the relative error against the reference,

    err_q = |q - q_ref| / |q_ref|,   err_q_err = sqrt(q_err^2 + q_ref_err^2) / |q_ref|,

where err_q_err is the statistical noise of the difference (an error below it is not
resolved by the run lengths), and the cost as wall time per unit strain, wall_s / (steps dt
gamma_dot) [s], the stepping's wall time from run.json over the total strain run.

Richardson extrapolation (columns ``q_richardson``, ``q_richardson_err``, the same on every
row of a cell): CD's time-stepping error is first order in dt (collisions resolved up to
``|u_n| dt`` early), so from the two smallest dt at the finest tol,
``q(0) ~ q(dt1) + (q(dt1) - q(dt2)) dt1 / (dt2 - dt1)``. It amplifies the statistical noise
(by ~1.4-2.5x for dt2 = 2 dt1), so it is reported beside the finest run but the errors are
taken against the finest run itself.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from granular.errors import UserError
from granular.study.tables_io import CELL_MATCH, largest_enough, nearest_cell
from granular.study.tables_io import float_or_nan as _f

QUANTITIES = ("p_s", "s_s", "z")
COLUMNS = [
    "e", "nu", "dt", "tol", "n_grains", "steps", "strain_total", "wall_s", "wall_per_strain",
    "threads", "iterations_mean", "unconverged_steps", "is_reference",
]  # fmt: skip
for _q in QUANTITIES:
    COLUMNS += [_q, f"{_q}_err", f"{_q}_ref", f"err_{_q}", f"err_{_q}_err"]
    COLUMNS += [f"{_q}_richardson", f"{_q}_richardson_err"]
COLUMNS.append("path")

_PATH_KEYS = re.compile(r"(e|nu|dt|tol)=([-+0-9.eE]+)")


def _load(path: Path, name: str) -> dict:
    f = path / name
    if not f.is_file():
        raise UserError(f"sweep run {str(path)!r} has no {name}")
    try:
        return json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"{str(f)!r} is not valid JSON ({exc.msg})") from None


def read_run(path) -> dict:
    """One sweep run as a row: parameters, cost and the quantities with their errors."""
    path = Path(path)
    run = _load(path, "run.json")
    obs = _load(path, "observables.json")
    params = run.get("params", {})
    from_path = {k: float(v) for k, v in _PATH_KEYS.findall(str(path))}
    row = {}
    for k in ("e", "nu", "dt", "tol"):
        row[k] = _f(params.get(k, from_path.get(k)))
        if not math.isfinite(row[k]):
            row[k] = from_path.get(k, math.nan)
    steps = _f(run.get("steps"))
    shear = _f(params.get("shear_rate", 1.0))
    row["n_grains"] = _f(run.get("n_grains", params.get("n_grains")))
    row["steps"] = steps
    row["strain_total"] = steps * row["dt"] * shear
    row["wall_s"] = _f(run.get("wall_s"))
    row["wall_per_strain"] = (
        row["wall_s"] / row["strain_total"] if row["strain_total"] else math.nan
    )
    row["threads"] = _f(run.get("threads", params.get("threads")))
    solver = run.get("solver", {})
    row["iterations_mean"] = _f(solver.get("iterations_mean"))
    row["unconverged_steps"] = _f(solver.get("unconverged_steps"))
    for q in QUANTITIES:
        row[q] = _f(obs.get(q))
        row[f"{q}_err"] = _f(obs.get(f"{q}_err"))
    row["path"] = str(path)
    return row


def speed_vs_error_table(dirs) -> pd.DataFrame:
    """The speed-vs-error table of the given sweep run directories (one row per run)."""
    rows = [read_run(d) for d in dirs]
    if not rows:
        raise UserError("no sweep runs given")
    df = pd.DataFrame(rows)
    df["is_reference"] = False
    for q in QUANTITIES:
        for c in (f"{q}_ref", f"err_{q}", f"err_{q}_err", f"{q}_richardson", f"{q}_richardson_err"):
            df[c] = math.nan
    for _, idx in df.groupby(["e", "nu"]).groups.items():
        sub = df.loc[idx].sort_values(["dt", "tol"])
        ref = sub.index[0]
        df.loc[ref, "is_reference"] = True
        for q in QUANTITIES:
            qref, qref_err = df.loc[ref, q], df.loc[ref, f"{q}_err"]
            df.loc[idx, f"{q}_ref"] = qref
            denom = abs(qref) if qref else math.nan
            df.loc[idx, f"err_{q}"] = (df.loc[idx, q] - qref).abs() / denom
            noise = (df.loc[idx, f"{q}_err"] ** 2 + qref_err**2) ** 0.5 / denom
            df.loc[idx, f"err_{q}_err"] = noise
            df.loc[ref, f"err_{q}_err"] = math.nan
        dts = sub[sub.tol == sub.tol.min()].sort_values("dt")
        if len(dts) >= 2:
            r1, r2 = dts.iloc[0], dts.iloc[1]
            a = r1["dt"] / (r2["dt"] - r1["dt"])
            for q in QUANTITIES:
                df.loc[idx, f"{q}_richardson"] = r1[q] + a * (r1[q] - r2[q])
                df.loc[idx, f"{q}_richardson_err"] = math.hypot(
                    (1 + a) * r1[f"{q}_err"], a * r2[f"{q}_err"]
                )
    df = df.sort_values(["e", "nu", "dt", "tol"]).reset_index(drop=True)
    return df[COLUMNS]


# ---------------------------------------------------------------- the advice ---------------

#: the regimes of the advice (config ``speed_vs_error.cells``; the same three cells as the
#: tolerance replay and the dt-bias table)
REGIMES = {(0.5, 0.3): "dilute", (0.5, 0.7): "dense", (0.0, 0.79): "near jamming"}
ADVICE_COLUMNS = [
    "regime", "e", "nu", "dt_values", "dt_enough", "dt_enough_p_s", "dt_enough_s_s",
    "dt_enough_z", "dt_enough_lhs_p", "dt_not_excluded", "dt_rel_err_p_s", "dt_rel_err_s_s",
    "tol_values", "tol_enough", "tol_p_s_err", "tol_s_s_err", "tol_rel_err_p_s", "tol_rel_err_s_s",
    "tol_cpu_us_per_step", "err_source",
]  # fmt: skip


def advice_table(dt_bias: pd.DataFrame, tol_table: pd.DataFrame) -> pd.DataFrame:
    """The advice derived from the speed-vs-error study (issue 16 item 5), one row per cell
    of ``dt_bias`` (``dt_bias.csv``, granular.study.convergence) matched to the nearest cell
    of ``tol_table`` (``tolerance_replay.csv``, granular.study.tolerance_replay):

    ``dt_enough_<q>``  the largest dt whose relative bias |q(dt) - q(0)| / |q(0)| against
                       the dt -> 0 extrapolation is below one default run's relative
                       statistical error of q at that dt (``rel_err_one_run``: the block
                       error times the seeds' scale, ``convergence.error_scale``), every
                       smaller dt also below (NaN: not even the smallest);
    ``dt_enough``      the smaller of ``dt_enough_p_s`` and ``dt_enough_s_s`` (the stresses;
                       z and lhs_p are listed but do not enter, their bias being mostly
                       the dt dependence of the long-lived contacts' definition);
    ``dt_not_excluded`` the largest dt (every smaller also) at which the bias of neither
                       p^s nor s^s is shown to exceed that error at two of its own standard
                       errors, ``|rel_bias| - 2 rel_bias_err < rel_err_one_run``: where it is
                       larger than ``dt_enough`` the seeds do not resolve the bias there;
    ``dt_rel_err_*``   that one-run error at ``dt_enough`` (at the smallest dt if none);
    ``tol_enough``     the largest replayed tol whose stress errors (and every smaller
                       tol's) are below one default run's seed-scaled error of p^s and
                       s^s (``tol_rel_err_*``); ``tol_p_s_err, tol_s_s_err`` its errors and
                       ``tol_cpu_us_per_step`` its solve's CPU time;
    ``dt_values, tol_values``  what was measured, ``;``-joined, increasing."""
    rows = []
    cells = list(dt_bias.groupby(["e", "nu"]).groups) if len(dt_bias) else []
    order = list(REGIMES)
    cells.sort(key=lambda c: (order.index(c) if c in order else len(order), c))
    have = tol_table[["e", "nu"]].drop_duplicates().to_numpy(float) if len(tol_table) else None
    for e, nu in cells:
        cell = dt_bias[(dt_bias["e"] == e) & (dt_bias["nu"] == nu)]
        row = {"regime": REGIMES.get((float(e), float(nu)), ""), "e": e, "nu": nu}
        dts = sorted(cell["dt"].unique())
        row["dt_values"] = ";".join(f"{d:g}" for d in dts)
        for q in ("p_s", "s_s", "z", "lhs_p"):
            sub = cell[cell["observable"] == q]
            row[f"dt_enough_{q}"] = (
                largest_enough(sub["dt"], sub["enough"]) if len(sub) else math.nan
            )
        st = cell[cell["observable"].isin(["p_s", "s_s"])]
        below = (
            (st["rel_bias"].abs() - 2 * st["rel_bias_err"] < st["rel_err_one_run"])
            .groupby(st["dt"])
            .all()
        )
        row["dt_not_excluded"] = (
            largest_enough(below.index.to_numpy(float), below.to_numpy()) if len(st) else math.nan
        )
        both = (row["dt_enough_p_s"], row["dt_enough_s_s"])  # NaN (none enough) wins
        row["dt_enough"] = min(both) if all(map(math.isfinite, both)) else math.nan
        at = row["dt_enough"] if math.isfinite(row["dt_enough"]) else (dts[0] if dts else math.nan)
        for q in ("p_s", "s_s"):
            sub = cell[(cell["observable"] == q) & np.isclose(cell["dt"], at)]
            row[f"dt_rel_err_{q}"] = float(sub["rel_err_one_run"].iloc[0]) if len(sub) else math.nan
        row.update({k: math.nan for k in ADVICE_COLUMNS if k.startswith("tol_")})
        row["tol_values"], row["err_source"] = "", ""
        near = nearest_cell(have, e, nu, CELL_MATCH) if have is not None else None
        if near is not None:  # a replay of this cell
            te, tnu = near
            g = tol_table[(tol_table["e"] == te) & (tol_table["nu"] == tnu)].sort_values("tol")
            row["tol_values"] = ";".join(f"{t:g}" for t in g["tol"])
            row["tol_enough"] = largest_enough(g["tol"], g["enough"])
            row["tol_rel_err_p_s"] = float(g["rel_err_one_run"].iloc[0])
            row["tol_rel_err_s_s"] = float(g["rel_err_one_run_s"].iloc[0])
            row["err_source"] = str(g["err_source"].iloc[0])
            if math.isfinite(row["tol_enough"]):
                r = g[np.isclose(g["tol"], row["tol_enough"])].iloc[0]
                row["tol_p_s_err"], row["tol_s_s_err"] = r["p_s_err"], r["s_s_err"]
                row["tol_cpu_us_per_step"] = r["cpu_us_per_step"]
        rows.append(row)
    return pd.DataFrame(rows, columns=ADVICE_COLUMNS)

"""The tolerance-replay figure (issue 16): a replayed step's errors against one solve's CPU
time, per cell and tol, with the advice table beside it. Kept apart from
:mod:`granular.study.tolerance_replay`, which holds numba kernels: editing a figure then
neither reruns the replay nor invalidates the kernel cache (``granular.KERNEL_HASH``)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from granular.study.replay_tables import _cell_order, largest_enough_tol
from granular.study.speed_vs_error import REGIMES

_MARKERS = "osD^vph*<>"


def fig_tolerance_replay(table: pd.DataFrame, advice: pd.DataFrame | None = None):
    """Three panels against one solve's CPU time per step (log-log), one colour per cell,
    one marker per tol: the impulses' relative error (median over the recorded steps, bar
    to the largest), the stress error of p^s (filled) and s^s (open, dashed) with each
    cell's one-run statistical error of p^s (dotted segment: below it, that tol is enough),
    and the engine's complementarity residual (median, bar to the largest). Errors below
    ``1e-13`` (the exact reference's own accuracy; exact zeros where every cluster is a
    binary collision, solved in closed form) are drawn at ``1e-13``. Right: the legend, the
    table of the numbers and the advice: the largest enough tol per cell, or, with
    ``advice`` (``speed_advice.csv``, granular.study.speed_vs_error.advice_table), the
    table of the largest enough dt and tol per regime."""
    import matplotlib.pyplot as plt

    from granular.study.figures import _readable_log_axis
    from granular.study.tables_io import column as col

    fig = plt.figure(figsize=(18, 8.6), constrained_layout=True)
    gs = fig.add_gridspec(1, 4, width_ratios=[1, 1, 1, 1.25])
    cells = _cell_order(table)
    colour = {c: f"C{i % 10}" for i, c in enumerate(cells)}
    tols = sorted({t for t in col(table, "tol") if np.isfinite(t)}, reverse=True)
    markers = dict(zip(tols, _MARKERS, strict=False))
    floor = 1e-13

    def _rows(cell):
        e, nu = cell
        return table[(table["e"] == e) & (table["nu"] == nu)].sort_values("tol", ascending=False)

    def _panel(ax, ykey, yhi=None, ls="-", fill=True):
        for cell in cells:
            g = _rows(cell)
            x = col(g, "cpu_us_per_step")
            y = np.maximum(np.nan_to_num(col(g, ykey), nan=floor), floor)
            hi = None if yhi is None else np.maximum(np.nan_to_num(col(g, yhi), nan=floor), floor)
            c = colour[cell]
            ax.plot(x, y, color=c, ls=ls, lw=1.0)
            for k, t in enumerate(col(g, "tol")):
                yerr = None if hi is None else [[0.0], [max(hi[k] - y[k], 0.0)]]
                ax.errorbar([x[k]], [y[k]], yerr=yerr, color=c, marker=markers.get(t, "o"),
                            ms=6, ls="none", mfc=c if fill else "white", capsize=2,
                            lw=0.7)  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"CPU time of one step's solve  [$\mu$s]")
        ax.grid(True, which="major", lw=0.3, alpha=0.5)

    ax1 = fig.add_subplot(gs[0, 0])
    _panel(ax1, "imp_err_l2_median", yhi="imp_err_l2_max")
    ax1.set_ylabel(r"impulse error $|P - P_{ref}|_2\, /\, |P_{ref}|_2$  [-]")
    ax1.set_title("impulses (median over steps, bar: largest)", fontsize=9)
    ax2 = fig.add_subplot(gs[0, 1])
    _panel(ax2, "p_s_err")
    _panel(ax2, "s_s_err", ls="--", fill=False)
    for cell in cells:
        g = _rows(cell)
        err, x = col(g, "rel_err_one_run"), col(g, "cpu_us_per_step")
        if np.isfinite(err).any() and np.isfinite(x).any():
            ax2.hlines(np.nanmax(err), np.nanmin(x) / 1.6, np.nanmax(x) * 1.6,
                       color=colour[cell], ls=":", lw=1.6)  # fmt: skip
    ax2.set_ylabel(r"stress error $\langle|p_k - p_{k,ref}|\rangle_k\, /\, "
                   r"\langle p_{k,ref}\rangle_k$  [-]")  # fmt: skip
    ax2.set_title(r"static stress: $p^s$ (filled), $s^s$ (open, dashed);"
                  "\ndotted: one default run's statistical error of $p^s$", fontsize=9)  # fmt: skip
    ax3 = fig.add_subplot(gs[0, 2])
    _panel(ax3, "comp_median", yhi="comp_max")
    ax3.set_ylabel(r"complementarity residual $|\min(P/\mu,\, w)|_\infty\, /\, v_{ref}$  [-]")
    ax3.set_title("true complementarity residual (median, bar: largest)", fontsize=9)
    lo = min(ax.get_ylim()[0] for ax in (ax1, ax2, ax3))
    for ax in (ax1, ax2, ax3):
        ax.set_ylim(bottom=max(lo, floor / 3))
        _readable_log_axis(ax.xaxis)  # plain numbers where the times span under a decade

    side = fig.add_subplot(gs[0, 3])
    side.axis("off")
    handles = [plt.Line2D([], [], color=colour[c], lw=3,
                          label=f"{REGIMES.get(c, '')} e = {c[0]:g}, nu = {c[1]:g}")
               for c in cells]  # fmt: skip
    handles += [plt.Line2D([], [], color="k", marker=m, ls="none", label=f"tol = {t:g}")
                for t, m in markers.items()]  # fmt: skip
    side.legend(handles=handles, loc="upper left", fontsize=8, frameon=False, ncol=2,
                bbox_to_anchor=(0.0, 1.0))  # fmt: skip
    text = []
    for cell in cells:
        for _, r in _rows(cell).iterrows():
            text.append([f"{r['e']:g}, {r['nu']:g}", f"{r['tol']:.0e}",
                         f"{r['cpu_us_per_step']:.3g}", f"{r['sweeps_mean']:.3g}",
                         f"{r['imp_err_l2_median']:.1e}", f"{r['p_s_err']:.1e}",
                         f"{r['s_s_err']:.1e}", f"{r['comp_median']:.1e}"])  # fmt: skip
    has_advice = advice is not None and len(advice) > 0
    # the side column from the top: legend, the numbers, the advice, the notes
    top = 0.84
    if text:
        h = min(0.5 if has_advice else 0.7, 0.024 * (len(text) + 1))
        t = side.table(cellText=text, colLabels=["e, nu", "tol", "CPU µs", "sweeps", "imp err",
                                                 "p^s err", "s^s err", "compl."],
                       cellLoc="center", bbox=[0.0, top - h, 1.0, h])  # fmt: skip
        t.auto_set_font_size(False)
        t.set_fontsize(7)
        top -= h + 0.03
    best_tol = largest_enough_tol(table) if len(table) else None
    if has_advice:
        top = _advice_table(side, advice, top=top)
        lines = []
    else:
        lines = ["largest tol whose p^s and s^s errors (and every smaller tol's)",
                 "are below one default run's statistical error:"]  # fmt: skip
        for _, r in (best_tol if best_tol is not None else largest_enough_tol(table)).iterrows():
            best = "none" if not np.isfinite(r["tol_enough"]) else f"{r['tol_enough']:g}"
            lines.append(f"  e = {r['e']:g}, nu = {r['nu']:g}: tol = {best}"
                         f"  (one-run error {r['rel_err_one_run']:.2g})")  # fmt: skip
    if tols and best_tol is not None and (best_tol["tol_enough"] == max(tols)).any():
        lines.append(f"tol = {max(tols):g} is the largest replayed: larger may be enough")
    lines += [f"points at {floor:.0e}: below the exact reference's accuracy (e.g.",
              "steps of binary collisions only, solved in closed form)"]  # fmt: skip
    side.text(0.0, top - 0.01, "\n".join(lines), fontsize=8, va="top",
              transform=side.transAxes)  # fmt: skip
    n = int(table["steps"].max()) if len(table) else 0
    N = int(table["N"].max()) if len(table) else 0
    dt = float(table["dt"].max()) if len(table) else math.nan
    fig.suptitle(f"Solver tolerance on the same problems: {n} recorded steps per cell "
                 f"(N = {N}, dt = {dt:g}), each solved at every tol and exactly",
                 fontsize=10)  # fmt: skip
    return fig


def _advice_table(ax, advice: pd.DataFrame, top: float) -> float:
    """The advice (``speed_advice.csv``) as a heading and a table on ``ax`` from ``top``
    (axes units) down; returns the height left below it."""

    def _g(r, key, f="g"):
        v = r.get(key, math.nan)
        return "none" if not np.isfinite(v) else format(v, f)

    rows = [[str(r["regime"]) if isinstance(r["regime"], str) and r["regime"]
             else f"{r['e']:g}, {r['nu']:g}", _g(r, "dt_enough"), _g(r, "dt_not_excluded"),
             _g(r, "tol_enough"), _g(r, "dt_rel_err_p_s", ".2g"),
             _g(r, "tol_rel_err_p_s", ".2g")] for _, r in advice.iterrows()]  # fmt: skip
    ax.text(0.0, top, "advice: the largest dt and tol whose bias of p^s and s^s (and every\n"
            "smaller value's) is below one default run's seed-scaled statistical error\n"
            "(dt 2σ: the largest dt whose bias is not shown above it at 2 sigma;\n"
            "err: that relative error of p^s at the dt, at the replay's dt)",
            fontsize=8, va="top", transform=ax.transAxes)  # fmt: skip
    top -= 0.105
    h = 0.04 * (len(rows) + 1)
    t = ax.table(cellText=rows, colLabels=["regime", "dt", "dt (2σ)", "tol", "err (dt)",
                                           "err (tol)"],
                 colWidths=[0.26, 0.14, 0.14, 0.14, 0.16, 0.16],
                 cellLoc="center", bbox=[0.0, top - h, 1.0, h])  # fmt: skip
    t.auto_set_font_size(False)
    t.set_fontsize(8)
    return top - h - 0.03


def make_figure(table, out) -> list:
    """Draw :func:`fig_tolerance_replay` from the summary table (a DataFrame or a CSV path)
    and write ``out`` (.png) and its .pdf. Returns the written paths."""
    from granular.study.figures import read_table, save

    if not isinstance(table, pd.DataFrame):
        table = read_table(table, "tolerance-replay")
    return save(fig_tolerance_replay(table), out)

"""Figures of the converged study (SPEC 7, issues 12 and 16): the observables at dt -> 0.

Drawn from the tables of :mod:`granular.study.convergence` (``convergence.csv``,
``convergence_points.csv``, ``collapse_limit.csv``, ``dt_bias.csv``):

``collapse_limit``
    the force network model's collapse (lhs against the closed-form rhs of the headline xi
    estimator, log-log, every cell) at dt -> 0 (top row, the headline) and at each cell's
    finest dt, seeds combined (bottom row), each panel titled with its statistics.
``network_limit``
    z(dt -> 0) against nu, one line per e, the finest-dt z beside it (open), and z_tau
    (contacts that lasted a fixed time) at dt -> 0; every limit is drawn, a cross marking
    one without an error (its fit had fewer than two dt with a valid error), and the title
    counts those and the cells with a value at fewer than two dt (no limit). Right: z
    against dt at three packing fractions, one line per e, with the first-order fit and its
    limit; a point left out of the fit (no valid error) is open.
``dt_bias``
    issue 16 item 2: the relative bias of p^s, s^s, z and lhs_p at each dt against the
    dt -> 0 limit, with its error, against wall time per unit strain, for the chosen cells;
    the band is one run's statistical error (inside it, that dt is enough); a table gives
    each cell's largest such dt.

Conventions as in :mod:`granular.study.figures` (stresses in m gamma_dot^2, theta
clockwise). z counts long-lived contacts as the reduction defines them (``persistent``:
P > 0 at this step and the previous one), a definition that depends on dt.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
import pandas as pd

from granular.contracts import RHS_PARTS, XI_HEADLINE
from granular.errors import UserError
from granular.study.convergence import BIAS_OBSERVABLES, limit_and_finest
from granular.study.figures import e_colours, no_data, read_table, save
from granular.study.tables_io import column as col
from granular.study.tables_io import largest_enough

LIMIT_FIGURES = ("collapse_limit", "network_limit", "dt_bias")
_PART_LABEL = {
    "p": r"$(p^s - p^{bc})/p^{bc}$",
    "s": r"$(s^s - s^{bc})/p^{bc}$",
    "xx": r"$(\Sigma^s_{11} - \Sigma^{bc}_{11})/p^{bc}$",
}
_OBS_LABEL = {"p_s": r"$p^s$", "s_s": r"$s^s$", "z": r"$z$", "lhs_p": r"lhs$_p$"}


# ---------------------------------------------------------------- collapse at the limit ----


def _stat_title(stats: pd.DataFrame, version: str, part: str) -> str:
    if stats is None or stats.empty:
        return ""
    m = stats[(stats["version"] == version) & (stats["part"] == part)]
    if m.empty:
        return ""
    r = m.iloc[0]
    frac = r["frac_within_factor_2"]
    med = r["median_log10_lhs_over_rhs"]
    txt = f"{int(r['n_shown'])} of {int(r['n_cells'])} shown"
    if np.isfinite(frac):
        txt += f", {100 * frac:.0f}% within x2, median log10(lhs/rhs) = {med:+.2f}"
    return txt


def fig_collapse_limit(conv, points, stats=None, estimator: str = XI_HEADLINE):
    """lhs against rhs_<part>_<estimator> (log-log, y = x) at dt -> 0 (top) and at the
    finest dt (bottom), for p, s, xx; error bars from the extrapolation / the seeds;
    panel titles: cells shown (lhs > 0 and rhs > 0), fraction within a factor 2, median
    offset (``stats`` = collapse_limit.csv)."""
    keys = [f"lhs_{p}" for p in RHS_PARTS] + [f"rhs_{p}_{estimator}" for p in RHS_PARTS]
    tabs = limit_and_finest(conv, points, keys)
    fig, axes = plt.subplots(2, 3, figsize=(14, 9.2), constrained_layout=True)
    e_all = np.concatenate([col(t, "e") for t in tabs.values()])
    colours = e_colours(sorted({e for e in e_all if np.isfinite(e)}))
    for i, version in enumerate(("dt -> 0", "finest dt")):
        df = tabs[version]
        for j, part in enumerate(RHS_PARTS):
            ax = axes[i, j]
            lhs, le = col(df, f"lhs_{part}"), col(df, f"lhs_{part}_err")
            rhs, re_ = col(df, f"rhs_{part}_{estimator}"), col(df, f"rhs_{part}_{estimator}_err")
            e = col(df, "e")
            pos = np.isfinite(lhs) & np.isfinite(rhs) & (lhs > 0) & (rhs > 0)
            for ev in sorted(set(e[pos]), reverse=True):
                m = pos & np.isclose(e, ev)
                ax.errorbar(
                    rhs[m], lhs[m], xerr=np.nan_to_num(re_[m]), yerr=np.nan_to_num(le[m]),
                    ls="none", marker="o" if i == 0 else "s", ms=4, color=colours[ev],
                    mfc=colours[ev] if i == 0 else "white", elinewidth=0.6,
                    label=f"e = {ev:g}",
                )  # fmt: skip
            ax.set_xscale("log")
            ax.set_yscale("log")
            for axis in (ax.xaxis, ax.yaxis):  # minor labels overlap over a short range
                axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            if pos.any():
                lo = min(np.min(lhs[pos]), np.min(rhs[pos])) / 1.5
                hi = max(np.max(lhs[pos]), np.max(rhs[pos])) * 1.5
                ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="y = x")
                ax.set_xlim(lo, hi)
                ax.set_ylim(lo, hi)
                if j == 0:
                    ax.legend(fontsize=7, loc="upper left")
            else:
                no_data(ax, "no cell with lhs > 0 and rhs > 0")
            ax.set_xlabel(f"rhs ({part}, estimator '{estimator}')")
            ax.set_ylabel("lhs " + _PART_LABEL[part])
            head = "dt -> 0 (Richardson, first order)" if i == 0 else "finest dt, seeds combined"
            ax.set_title(f"{head}\n{_stat_title(stats, version, part)}", fontsize=8)
    fig.suptitle(
        "Force network model at the time-step limit (top, the headline) and at the finest dt "
        "(bottom); no fitted parameter",
        fontsize=10,
    )
    return fig


# ---------------------------------------------------------------- z at the limit ----------


def pick_nu(nus, n: int = 3) -> list[float]:
    """Up to ``n`` packing fractions spread over the dense ones (nu >= 0.7; all if none)."""
    nus = sorted({float(x) for x in nus if np.isfinite(x)})
    dense = [x for x in nus if x >= 0.7] or nus
    if len(dense) <= n:
        return dense
    idx = np.unique(np.round(np.linspace(0, len(dense) - 1, n)).astype(int))
    return [dense[k] for k in idx]


def fig_network_limit(conv, points, nu_values=None):
    """(a) z(dt -> 0) against nu, one line per e (filled), and z at the finest dt (open,
    dashed); (b-d) z against dt at up to three nu (``nu_values``, default
    :func:`pick_nu`), one line per e: the seed-combined points with errors, the first-order
    fit and its limit at dt = 0 (star)."""
    fig = plt.figure(figsize=(13, 5.2), constrained_layout=True)
    gs = fig.add_gridspec(3, 2, width_ratios=[1.6, 1])
    ax = fig.add_subplot(gs[:, 0])
    tabs = limit_and_finest(conv, points, ["z", "z_tau"])
    lim, fine = tabs["dt -> 0"], tabs["finest dt"]
    es = sorted({e for e in col(lim, "e") if np.isfinite(e)}, reverse=True)
    colours = e_colours(es)
    drew = have_tau = False
    n_open = {"z": 0, "z_tau": 0}  # limits without an error, drawn as crosses
    n_none = {"z": 0, "z_tau": 0}  # cells with a value at some dt but no limit (< 2 dt)
    shown = []  # every drawn value, for the axis range
    for e in es:
        for df, filled, ls, key, marker in (
            (lim, True, "-", "z", "o"), (fine, False, "--", "z", "o"),
            (lim, True, ":", "z_tau", "^"),
        ):  # fmt: skip
            sub = df[np.isclose(col(df, "e"), e)].sort_values("nu")
            nu, z, ze = col(sub, "nu"), col(sub, key), col(sub, f"{key}_err")
            ok = np.isfinite(nu) & np.isfinite(z)
            if df is lim:
                # every limit is drawn: with its error bar where it has one (however large:
                # the axis follows the values, so a wide bar runs off it), as a cross where
                # the fit had fewer than two dt with a valid error (richardson: no error)
                kp = points[(points["observable"] == key) & np.isclose(col(points, "e"), e)]
                at = {round(x, 9) for x in col(kp, "nu")[np.isfinite(col(kp, "value"))]}
                n_none[key] += len(at - {round(x, 9) for x in nu[ok]})
                bare = ok & ~np.isfinite(ze)
                n_open[key] += int(bare.sum())
                if bare.any():
                    ax.plot(nu[bare], z[bare], ls="none", marker="x", ms=6, mew=1.2,
                            color=colours[e])  # fmt: skip
            if ok.any():
                drew = True
                have_tau |= key == "z_tau"
                shown.extend(z[ok])
                ax.errorbar(
                    nu[ok], z[ok], yerr=np.nan_to_num(ze[ok]), color=colours[e], ls=ls, lw=0.9,
                    marker=marker, ms=4, mfc=colours[e] if filled else "white",
                    label=f"e = {e:g}" if (filled and key == "z") else None,
                )  # fmt: skip
    ax.plot([], [], "k-o", ms=4, label="dt -> 0 (persistent: two consecutive steps)")
    ax.plot([], [], "k--o", ms=4, mfc="white", label="finest dt")
    if have_tau:
        ax.plot([], [], "k:^", ms=4, label="dt -> 0, lasted 0.01/gamma_dot (z_tau)")
    if sum(n_open.values()):
        ax.plot([], [], "kx", ms=6, label="limit without an error (< 2 dt with a valid error)")
    if shown:
        lo, hi = float(np.min(shown)), float(np.max(shown))
        pad = 0.08 * max(hi - lo, 0.1)
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel(r"packing fraction $\nu$")
    ax.set_ylabel(r"coordination $z$ of long-lived contacts  [-]")
    notes = [
        f"{key}: {n_open[key]} limits without an error (x), {n_none[key]} cells with < 2 dt "
        "(no limit)"
        for key in ("z", "z_tau")
        if n_open[key] or n_none[key]
    ]
    ax.set_title("(a) z at the time-step limit" + ("\n" + "; ".join(notes) if notes else ""),
                 fontsize=8)  # fmt: skip
    if drew:
        ax.legend(fontsize=7, loc="upper left")
    else:
        no_data(ax)
    zp = points[points["observable"] == "z"] if len(points) else points
    zc = conv[conv["observable"] == "z"] if len(conv) else conv
    chosen = nu_values or pick_nu(col(zc, "nu"))
    for k in range(3):
        a = fig.add_subplot(gs[k, 1])
        if k >= len(chosen):
            a.axis("off")
            continue
        nu = chosen[k]
        any_line = False
        for e in es:
            sub = zp[np.isclose(col(zp, "e"), e) & np.isclose(col(zp, "nu"), nu)].sort_values("dt")
            row = zc[np.isclose(col(zc, "e"), e) & np.isclose(col(zc, "nu"), nu)]
            dt, z, ze = col(sub, "dt"), col(sub, "value"), col(sub, "err")
            ok = np.isfinite(dt) & np.isfinite(z)
            if not ok.any():
                continue
            any_line = True
            c = colours[e]
            # a point left out of the fit (its error is no estimate) is drawn open
            out = ok & (col(sub, "in_fit") == 0)
            a.errorbar(dt[ok & ~out] * 1e3, z[ok & ~out], yerr=np.nan_to_num(ze[ok & ~out]),
                       color=c, ls="none", marker="o", ms=3.5, label=f"e = {e:g}")  # fmt: skip
            if out.any():
                a.plot(dt[out] * 1e3, z[out], ls="none", marker="o", ms=3.5, mfc="white",
                       color=c)  # fmt: skip
            if len(row) and np.isfinite(row["extrapolated"].iloc[0]):
                z0, z0e = float(row["extrapolated"].iloc[0]), row["extrapolated_err"].iloc[0]
                # the fit line through the limit and the fitted values at the dt
                fitted = col(sub, "fit")
                if np.isfinite(fitted).any():
                    xs = np.concatenate([[0.0], dt[ok] * 1e3])
                    a.plot(xs, np.concatenate([[z0], fitted[ok]]), color=c, lw=0.8)
                a.errorbar([0.0], [z0], yerr=[np.nan_to_num(z0e)], color=c, marker="*", ms=8)
        a.set_xlim(left=-0.1)
        a.set_ylabel("z", fontsize=8)
        a.tick_params(labelsize=7)
        a.set_title(f"({'bcd'[k]}) nu = {nu:g}: z against dt", fontsize=8, pad=2)
        if k == len(chosen) - 1 or k == 2:
            a.set_xlabel(r"$dt$  [$10^{-3}/\dot\gamma$]  (star: dt -> 0)", fontsize=8)
        if any_line and k == 0:
            a.legend(fontsize=6, ncol=3, loc="best")
        if not any_line:
            no_data(a, "no cell at this nu")
    fig.suptitle(
        "Long-lived contacts at the time-step limit: persistent over two consecutive steps "
        "(a dt-dependent definition)" + ("; triangles: lasted a fixed time" if have_tau else
        "; the fixed-time z_tau has no usable limit here (too few such contacts, or no age "
        "column)"),
        fontsize=10,
    )  # fmt: skip
    return fig


# ---------------------------------------------------------------- dt bias -----------------


def largest_enough_dt(bias: pd.DataFrame) -> pd.DataFrame:
    """Per cell and observable, the largest dt whose bias is below one run's statistical
    error with every smaller dt also below it (NaN if none); columns e, nu, observable,
    dt_enough."""
    rows = []
    for (e, nu, key), sub in bias.groupby(["e", "nu", "observable"]):
        dt_enough = largest_enough(sub["dt"], sub["enough"].astype(bool))
        rows.append({"e": e, "nu": nu, "observable": key, "dt_enough": dt_enough})
    return pd.DataFrame(rows, columns=["e", "nu", "observable", "dt_enough"])


def fig_dt_bias(bias: pd.DataFrame):
    """Relative bias (value - limit)/|limit| of p^s, s^s, z, lhs_p at each dt against wall
    time per unit strain, one colour per cell, one marker per dt, error bars the bias's
    error (seeds and fit); the shaded band is +- one run's relative statistical error at
    that cell (where a point sits inside, a single run cannot see the bias: that dt is
    enough). Right: each cell's largest enough dt per observable."""
    fig = plt.figure(figsize=(15, 7.4), constrained_layout=True)
    gs = fig.add_gridspec(2, 3, width_ratios=[1, 1, 0.8])
    cells = list(bias.groupby(["e", "nu"]).groups) if len(bias) else []
    dts = sorted({d for d in col(bias, "dt") if np.isfinite(d)})
    markers = dict(zip(dts, "osD^vp<>h*", strict=False))
    for k, key in enumerate(BIAS_OBSERVABLES):
        ax = fig.add_subplot(gs[k // 2, k % 2])
        drew = False
        for c_idx, (e, nu) in enumerate(cells):
            sub = bias[(bias["e"] == e) & (bias["nu"] == nu) & (bias["observable"] == key)]
            sub = sub.sort_values("wall_per_strain")
            w, b, be = col(sub, "wall_per_strain"), col(sub, "rel_bias"), col(sub, "rel_bias_err")
            one = col(sub, "rel_err_one_run")
            ok = np.isfinite(w) & np.isfinite(b) & (w > 0)
            if not ok.any():
                continue
            drew = True
            colour = f"C{c_idx % 10}"
            ax.plot(w[ok], b[ok], color=colour, lw=0.8)
            if np.isfinite(one[ok]).any():
                ax.fill_between(w[ok], -one[ok], one[ok], color=colour, alpha=0.12, lw=0)
            for x, y, ye, d in zip(w[ok], b[ok], be[ok], col(sub, "dt")[ok], strict=True):
                ax.errorbar([x], [y], yerr=[np.nan_to_num(ye)], color=colour,
                            marker=markers.get(d, "o"), ms=5, ls="none")  # fmt: skip
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_xscale("log")
        ax.set_xlabel(r"wall time per unit strain  [s / $\dot\gamma t$]")
        ax.set_ylabel(f"relative bias of {_OBS_LABEL.get(key, key)} vs dt -> 0  [-]")
        if not drew:
            no_data(ax, f"no {key} in the dt-bias table")
    # one legend for the figure: colours = cells, markers = dt
    handles = [plt.Line2D([], [], color=f"C{i % 10}", lw=3, label=f"e = {e:g}, nu = {nu:g}")
               for i, (e, nu) in enumerate(cells)]  # fmt: skip
    handles += [plt.Line2D([], [], color="k", marker=m, ls="none", label=f"dt = {d:g}")
                for d, m in markers.items()]  # fmt: skip
    handles.append(plt.Rectangle((0, 0), 1, 1, color="0.5", alpha=0.25,
                                 label="+- one run's statistical error"))  # fmt: skip
    tab_ax = fig.add_subplot(gs[:, 2])
    tab_ax.axis("off")
    tab_ax.legend(handles=handles, loc="upper left", fontsize=8, frameon=False)
    enough = largest_enough_dt(bias) if len(bias) else pd.DataFrame()
    if len(enough):
        # unstack keeps the cells present and their NaN (pivot_table would drop or cross them)
        wide = enough.set_index(["e", "nu", "observable"])["dt_enough"].unstack("observable")
        keys = [k for k in BIAS_OBSERVABLES if k in wide.columns]
        text = [[f"{e:g}, {nu:g}"] + [
            "-" if not np.isfinite(wide.loc[(e, nu), k]) else f"{wide.loc[(e, nu), k]:g}"
            for k in keys] for e, nu in wide.index]  # fmt: skip
        if text:
            t = tab_ax.table(cellText=text, colLabels=["e, nu", *keys], cellLoc="center",
                             bbox=[0.0, 0.05, 1.0, 0.06 * (len(text) + 1)])  # fmt: skip
            t.auto_set_font_size(False)
            t.set_fontsize(8)
            tab_ax.text(0.0, 0.07 + 0.06 * (len(text) + 1),
                        "largest dt whose bias is below one run's error\n"
                        "(and every smaller dt's; '-': none)", fontsize=8,
                        transform=tab_ax.transAxes, va="bottom")  # fmt: skip
    fig.suptitle("Time step: bias against the dt -> 0 limit, against cost", fontsize=10)
    return fig


# ---------------------------------------------------------------- dispatch ----------------


def make_limit_figure(
    name, out, convergence=None, points=None, collapse_limit=None, dt_bias=None,
    xi_estimator=XI_HEADLINE,
):  # fmt: skip
    """Draw ``name`` (one of :data:`LIMIT_FIGURES`) from the convergence tables and write
    ``out`` (.png) and its .pdf. Returns the written paths."""
    if name == "collapse_limit":
        stats = read_table(collapse_limit, "collapse-limit") if collapse_limit else None
        fig = fig_collapse_limit(
            read_table(convergence, "convergence"),
            read_table(points, "convergence-points"),
            stats,
            xi_estimator,
        )
    elif name == "network_limit":
        fig = fig_network_limit(
            read_table(convergence, "convergence"), read_table(points, "convergence-points")
        )
    elif name == "dt_bias":
        fig = fig_dt_bias(read_table(dt_bias, "dt-bias"))
    else:
        raise UserError(f"unknown figure {name!r}; one of {', '.join(LIMIT_FIGURES)}")
    return save(fig, out)

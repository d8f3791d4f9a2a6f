"""The study's figures (SPEC section 7), drawn from the collected CSV tables.

Each ``fig_<name>`` function takes pandas tables and returns a matplotlib Figure; :func:`save`
writes it as PNG and PDF. Figures are robust to NaN and to missing cells: a panel with no
finite data says so instead of failing, so the coarse quick configuration draws every figure.

Conventions (SPEC 4): stresses in units of m gamma_dot^2 (gamma_dot = 1), p = (Sigma_11 +
Sigma_22)/2, s = -Sigma_12 > 0, theta measured clockwise from the flow axis (so contacts
gather near theta = +45 deg and a_c > 0). Where a cell was run at several dt, the stress,
anisotropy and network figures show the finest dt; the network figure's panel (b) shows z
at the coarser dt against z at the finest.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from granular.atomic import replacing  # noqa: E402
from granular.contracts import ESTIMATORS, FIGURES, XI_FIGURES  # noqa: E402
from granular.errors import UserError  # noqa: E402
from granular.study.tables_io import column as col  # noqa: E402
from granular.study.tables_io import float_or_nan as _num  # noqa: E402

PHI_PAPER = 0.83  # the paper's Phi for all (e, nu)
CV_UNCORRELATED = -0.25  # collision-weighted C_v of uncorrelated Maxwellian velocities
LARGE_E = (0.92, 0.75, 0.5)
SMALL_E = (0.25, 0.1, 0.0)


# ---------------------------------------------------------------- helpers -----------------


def save(fig, out) -> list[Path]:
    """Write ``fig`` as ``out`` (.png) and the same stem as .pdf; return both paths."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    paths = [out.with_suffix(".png"), out.with_suffix(".pdf")]
    for p in paths:
        with replacing(p, keep_suffix=True) as tmp:  # savefig reads the format off the suffix
            fig.savefig(tmp, dpi=150, bbox_inches="tight")
    plt.close(fig)
    return paths


def read_table(path, what: str) -> pd.DataFrame:
    """Read a CSV table of the study; :class:`UserError` if it is missing or unreadable."""
    if path is None:
        raise UserError(f"this figure needs the {what} table")
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} table {str(path)!r} does not exist")
    try:
        return pd.read_csv(path)
    except Exception as exc:  # pandas raises several types
        raise UserError(f"{str(path)!r} is not a readable CSV ({type(exc).__name__})") from None


def finest_dt(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (e, nu): the smallest dt."""
    if df.empty or "dt" not in df.columns:
        return df
    idx = df.groupby(["e", "nu"])["dt"].idxmin()
    return df.loc[idx.to_numpy()].sort_values(["e", "nu"]).reset_index(drop=True)


def e_colours(values) -> dict:
    """A colour per restitution value (viridis, e = 0 dark, e = 1 light)."""
    cmap = plt.get_cmap("viridis")
    return {e: cmap(0.05 + 0.85 * float(e)) for e in values}


def no_data(ax, what: str = "no finite data") -> None:
    ax.text(0.5, 0.5, what, transform=ax.transAxes, ha="center", va="center", color="0.4")


def _ratio_err(num, num_err, den, den_err):
    """Error of num/den from independent relative errors (NaN errors count as 0)."""
    r = num / den
    rel = np.sqrt(
        np.nan_to_num(num_err / num, nan=0.0) ** 2 + np.nan_to_num(den_err / den, nan=0.0) ** 2
    )
    return np.abs(r) * rel


def _errorbar(ax, x, y, yerr, filled, colour, marker, label):
    """Error bars with markers filled where ``filled`` and open elsewhere (NaN-safe)."""
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return False
    yerr = np.where(np.isfinite(yerr), yerr, 0.0)
    ax.errorbar(x[ok], y[ok], yerr=yerr[ok], color=colour, ls="-", lw=0.8, marker="none")
    for fill in (True, False):
        m = ok & (filled == fill)
        if m.any():
            ax.plot(
                x[m],
                y[m],
                ls="none",
                marker=marker,
                mec=colour,
                mfc=colour if fill else "white",
                ms=5,
            )
    mfc = colour if filled[ok].any() else "white"
    ax.plot([], [], ls="-", marker=marker, color=colour, mfc=mfc, label=label)
    return True


# ---------------------------------------------------------------- stress (figs 1-2) --------


def fig_stress(obs, e_values, eq=None, xi_estimator="corr", xi_threshold=1.25, title=None):
    """Normalised pressure p/p0 and shear stress s/(gamma_dot eta0) against nu.

    Static (circles) and collisional (squares) stresses for each e in ``e_values``, with the
    2D Enskog pressure (1 + e) chi nu and both kinetic-theory shear forms (seed: dashed,
    2D Garzo-Dufty: dotted). Markers are filled where xi_ratio_<xi_estimator> >
    ``xi_threshold``. Insets: C_v against nu with the uncorrelated baseline -1/4 (and the
    equilibrium runs' C_v if ``eq`` has a C_v column)."""
    df = finest_dt(obs)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    colours = e_colours(e_values)
    drew = [False, False]
    for e in e_values:
        sub = df[np.isclose(col(df, "e"), float(e))].sort_values("nu") if len(df) else df
        if sub.empty:
            continue
        nu = col(sub, "nu")
        xi = col(sub, f"xi_ratio_{xi_estimator}")
        filled = np.isfinite(xi) & (xi > xi_threshold)
        p0, p0e = col(sub, "p0"), col(sub, "p0_err")
        eta0, eta0e = col(sub, "eta0"), col(sub, "eta0_err")
        c = colours[e]
        for k, (norm, norme, keys, preds) in enumerate(
            [
                (p0, p0e, ("p_s", "p_bc"), [("p_pred", "--")]),
                (eta0, eta0e, ("s_s", "s_bc"), [("s_pred_seed", "--"), ("s_pred_2d", ":")]),
            ]
        ):
            ax = axes[k]
            for key, marker, kind in zip(keys, ("o", "s"), ("static", "collisional"), strict=True):
                y = col(sub, key) / norm
                yerr = _ratio_err(col(sub, key), col(sub, f"{key}_err"), norm, norme)
                drew[k] |= _errorbar(ax, nu, y, yerr, filled, c, marker, f"e = {e:g}, {kind}")
            for key, ls in preds:
                y = col(sub, key) / norm
                ok = np.isfinite(nu) & np.isfinite(y)
                if ok.any():
                    ax.plot(nu[ok], y[ok], ls=ls, color=c, lw=1.2)
    axes[0].set_ylabel(r"$p / p_0$   ($p_0 = n m T / 2$)")
    axes[1].set_ylabel(r"$s / (\dot\gamma\,\eta_0)$   ($\eta_0 = (m/\sigma)\sqrt{T/2\pi}$)")
    for k, ax in enumerate(axes):
        ax.set_xlabel(r"packing fraction $\nu$")
        ax.set_yscale("log")
        if not drew[k]:
            no_data(ax, f"no cells with e in {list(e_values)}")
    # legend entries for the line styles and markers
    h = [
        plt.Line2D([], [], color="k", marker="o", ls="none", mfc="white", label="static"),
        plt.Line2D([], [], color="k", marker="s", ls="none", mfc="white", label="collisional"),
        plt.Line2D(
            [], [], color="k", marker="o", ls="none", label=rf"$\xi/\xi_{{el}} > {xi_threshold:g}$"
        ),
        plt.Line2D([], [], color="k", ls="--", label="kinetic theory (seed form)"),
        plt.Line2D([], [], color="k", ls=":", label="kinetic theory (2D Garzo-Dufty)"),
    ]
    have = set(col(df, "e")[np.isfinite(col(df, "e"))]) if len(df) else set()
    h += [
        plt.Line2D([], [], color=colours[e], lw=3, label=f"e = {e:g}")
        for e in e_values
        if any(np.isclose(float(e), x) for x in have)
    ]
    axes[0].plot([], [])
    axes[0].legend(handles=[h[0], h[1], h[2], h[3]] + h[5:], fontsize=7, loc="upper left")
    axes[1].legend(handles=[h[0], h[1], h[2], h[3], h[4]], fontsize=7, loc="upper left")
    # C_v insets
    for ax in axes:
        ins = ax.inset_axes([0.6, 0.08, 0.37, 0.33])
        any_cv = False
        for e in e_values:
            sub = df[np.isclose(col(df, "e"), float(e))].sort_values("nu") if len(df) else df
            if sub.empty:
                continue
            nu, cv, cve = col(sub, "nu"), col(sub, "C_v"), col(sub, "C_v_err")
            ok = np.isfinite(nu) & np.isfinite(cv)
            if ok.any():
                any_cv = True
                ins.errorbar(
                    nu[ok],
                    cv[ok],
                    yerr=np.nan_to_num(cve[ok]),
                    color=colours[e],
                    marker=".",
                    lw=0.8,
                )
        ins.axhline(CV_UNCORRELATED, color="0.3", ls="--", lw=0.8, label="uncorrelated, -1/4")
        if eq is not None and "C_v" in eq.columns:
            ok = np.isfinite(col(eq, "C_v"))
            if ok.any():
                ins.plot(col(eq, "nu")[ok], col(eq, "C_v")[ok], "k+", label="e = 1 equilibrium")
        ins.set_xlabel(r"$\nu$", fontsize=7, labelpad=1)
        ins.set_ylabel(r"$C_v$", fontsize=7, labelpad=1)
        ins.tick_params(labelsize=6)
        ins.legend(fontsize=5, loc="upper left")
        if not any_cv:
            no_data(ins, "no C_v")
    fig.suptitle(
        title
        or f"Static vs collisional stress, e in {{{', '.join(f'{e:g}' for e in e_values)}}}"
        f" (filled: xi/xi_el > {xi_threshold:g}, estimator {xi_estimator})",
        fontsize=10,
    )
    return fig


# ---------------------------------------------------------------- polar (fig 3) -----------


def cell_angular(cell, nbins: int = 36) -> dict:
    """Angular data of one cell directory for the polar figure.

    Uses the reduction's histograms if present (``observables.distributions.json`` keys
    ``theta_edges``, ``C_theta``, ``Fbc_theta_over_mean``, or observables.json keys
    ``hist_theta``, ``hist_C``, ``hist_Fbc``); otherwise histograms ``contacts.parquet``
    here: theta clockwise from the flow axis, both ends of every contact (n and -n),
    C(theta) normalised to integrate to 1 over [0, 2 pi), F_bc(theta)/<F_bc> the mean
    collisional force per bin over the mean.
    Returns a dict with ``theta`` [rad, bin centres], ``C``, ``Fbc`` (arrays, shape
    (nbins,)), ``theta_edges`` (shape (nbins + 1,); absent for the observables.json keys),
    the fit coefficients ``a_c, a_c_prime, a_f, a_f_prime`` (from the reduction
    when present, else from the fabric tensors of the same contacts), ``e``, ``nu``, ``dt``,
    ``source`` and ``n_contacts``."""
    cell = Path(cell)
    obs = {}
    obs_path = cell / "observables.json"
    if obs_path.is_file():
        try:
            obs = json.loads(obs_path.read_text())
        except json.JSONDecodeError:
            obs = {}
    out = {k: obs.get(k) for k in ("e", "nu", "dt", "a_c", "a_c_prime", "a_f", "a_f_prime")}
    dist_path = cell / "observables.distributions.json"
    if dist_path.is_file():
        try:
            dist = json.loads(dist_path.read_text())
        except json.JSONDecodeError:
            dist = {}
        if all(dist.get(k) is not None for k in ("theta_edges", "C_theta", "Fbc_theta_over_mean")):
            edges = np.asarray(dist["theta_edges"], float)
            out.update(
                theta=0.5 * (edges[1:] + edges[:-1]),
                theta_edges=edges,
                C=np.asarray(dist["C_theta"], float),
                Fbc=np.asarray(dist["Fbc_theta_over_mean"], float),
                source="reduced histograms",
                n_contacts=obs.get("n_contacts", "all sampled"),
            )
            return out
    if all(k in obs and obs[k] is not None for k in ("hist_theta", "hist_C", "hist_Fbc")):
        out.update(
            theta=np.asarray(obs["hist_theta"], float),
            C=np.asarray(obs["hist_C"], float),
            Fbc=np.asarray(obs["hist_Fbc"], float),
            source="observables.json histograms",
            n_contacts=obs.get("n_contacts"),
        )
        return out
    from granular.tables import read_columns

    path = cell / "contacts.parquet"
    if not path.is_file():
        raise UserError(
            f"cell {str(cell)!r} has neither hist_theta/hist_C/hist_Fbc in observables.json "
            "nor contacts.parquet; the polar figure needs one of them"
        )
    t = read_columns(path, "contacts", ["nx", "ny", "f_bc"])
    nx, ny, fbc = t["nx"], t["ny"], t["f_bc"]
    theta = np.mod(np.concatenate([-np.arctan2(ny, nx), -np.arctan2(-ny, -nx)]), 2 * np.pi)
    f2 = np.concatenate([fbc, fbc])
    edges = np.linspace(0.0, 2 * np.pi, nbins + 1)
    counts, _ = np.histogram(theta, edges)
    fsum, _ = np.histogram(theta, edges, weights=f2)
    width = edges[1] - edges[0]
    total = max(counts.sum(), 1)
    mean_f = f2.mean() if len(f2) else np.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        fbin = np.where(counts > 0, fsum / counts, np.nan) / mean_f
    out.update(
        theta=0.5 * (edges[1:] + edges[:-1]),
        theta_edges=edges,
        C=counts / (total * width),
        Fbc=fbin,
        source="contacts.parquet (histogrammed by the figure)",
        n_contacts=len(nx),
    )
    if len(nx) and any(out.get(k) is None for k in ("a_c", "a_c_prime", "a_f", "a_f_prime")):
        phi11, phi22, phi12 = np.mean(nx * nx), np.mean(ny * ny), np.mean(nx * ny)
        mf = np.mean(fbc)
        if mf > 0:
            chi11, chi22 = np.mean(fbc * nx * nx) / mf, np.mean(fbc * ny * ny) / mf
            chi12 = np.mean(fbc * nx * ny) / mf
        else:
            chi11 = chi22 = chi12 = np.nan
        out.setdefault("a_c", None)
        out["a_c"] = out["a_c"] if out["a_c"] is not None else -4 * phi12
        if out.get("a_c_prime") is None:
            out["a_c_prime"] = 2 * (phi11 - phi22)
        if out.get("a_f") is None:
            out["a_f"] = -4 * (chi12 - phi12)
        if out.get("a_f_prime") is None:
            out["a_f_prime"] = 2 * ((chi11 - chi22) - (phi11 - phi22))
    if out.get("e") is None:
        params = _cell_params(cell)
        for k in ("e", "nu", "dt"):
            out[k] = params.get(k)
    return out


def _cell_params(cell: Path) -> dict:
    run = cell / "run.json"
    if run.is_file():
        try:
            return json.loads(run.read_text()).get("params", {})
        except json.JSONDecodeError:
            return {}
    return {}


def fourier_fit(edges, y, weights, harmonics=(2,)) -> np.ndarray:
    """Weighted least-squares fit of bin averages ``y`` (shape (n_bins,)) over bins ``edges``
    (radians, shape (n_bins + 1,)) by ``A0 (1 + sum_k [s_k sin k theta + c_k cos k theta])``,
    k in ``harmonics``: the bin-averaged basis of :func:`granular.observables.fabric.
    fit_contact_histogram` extended to any order, so binning does not bias the fit. Bins
    with non-finite ``y`` or weight <= 0 are left out; squared residuals are weighted by
    ``weights`` (the contact counts, as the reduction's force fit). Returns
    ``[A0, s_k1, c_k1, s_k2, c_k2, ...]`` (NaN if the bins do not determine the fit)."""
    a, b = np.asarray(edges[:-1], float), np.asarray(edges[1:], float)
    w = b - a
    cols = [np.ones_like(a)]
    for k in harmonics:
        cols.append((np.cos(k * a) - np.cos(k * b)) / (k * w))  # bin average of sin k theta
        cols.append((np.sin(k * b) - np.sin(k * a)) / (k * w))  # and of cos k theta
    B = np.stack(cols, axis=1)
    y, wt = np.asarray(y, float), np.asarray(weights, float)
    ok = np.isfinite(y) & np.isfinite(wt) & (wt > 0)
    if ok.sum() <= B.shape[1]:
        return np.full(B.shape[1], np.nan)
    sw = np.sqrt(wt[ok])
    coef, *_ = np.linalg.lstsq(B[ok] * sw[:, None], y[ok] * sw, rcond=None)
    return np.concatenate([coef[:1], coef[1:] / coef[0]])


def _fourier_curve(coef, theta, harmonics):
    """``A0 (1 + sum_k ...)`` of :func:`fourier_fit` coefficients at ``theta`` [rad]."""
    out = np.ones_like(theta)
    for n, k in enumerate(harmonics):
        out += coef[1 + 2 * n] * np.sin(k * theta) + coef[2 + 2 * n] * np.cos(k * theta)
    return coef[0] * out


def fig_polar(data: dict):
    """Polar plots of C(theta) and F_bc(theta)/<F_bc> over the full circle.

    The reduction histograms theta over [0, pi) (a contact's two ends, n and -n, are the
    same contact), so the data are drawn at theta and theta + pi. Three curves each: the
    paper's first-order form with the fabric-tensor coefficients of the reduction
    ((1 + a_c sin 2theta + a'_c cos 2theta)/2pi and 1 + a_f sin 2theta + a'_f cos 2theta),
    and weighted least-squares fits of the histogram to first order (2theta) and to second
    order (2theta and 4theta, coefficients b, b'). A first-order series in 2theta has one
    maximum and one minimum per half-turn, so it cannot follow data that bend away from that
    shape (a shoulder, such as F_bc near 150 deg); the 4theta fit shows how much of the shape
    the next order takes up (the fabric-tensor and first-order least-squares curves differ
    only at second order in the anisotropies)."""
    fig, axes = plt.subplots(
        1, 2, figsize=(11, 6), subplot_kw={"projection": "polar"}, constrained_layout=True
    )
    th = np.asarray(data["theta"], float)
    edges = data.get("theta_edges")
    if edges is None:  # uniform bins from their centres
        w = np.diff(th).mean() if th.size > 1 else 2 * np.pi
        edges = np.concatenate([th - w / 2, th[-1:] + w / 2])
    edges = np.asarray(edges, float)
    half = edges[-1] <= np.pi + 1e-9
    c_hist = np.asarray(data["C"], float)
    counts = c_hist * np.diff(edges)  # proportional to the contacts per bin
    fine = np.linspace(0, 2 * np.pi, 721)
    a_c, a_cp = _num(data.get("a_c")), _num(data.get("a_c_prime"))
    a_f, a_fp = _num(data.get("a_f")), _num(data.get("a_f_prime"))
    panels = [
        (
            axes[0],
            c_hist,
            (1 + a_c * np.sin(2 * fine) + a_cp * np.cos(2 * fine)) / (2 * np.pi),
            r"(a) contact probability $C(\theta)$",
            rf"fabric tensor (paper): $a_c$ = {a_c:.3f}, $a'_c$ = {a_cp:.3f}",
            np.ones_like(c_hist),
        ),
        (
            axes[1],
            np.asarray(data["Fbc"], float),
            1 + a_f * np.sin(2 * fine) + a_fp * np.cos(2 * fine),
            r"(b) collisional force $F_{bc}(\theta)/\langle F_{bc}\rangle$",
            rf"fabric tensors (paper): $a_f$ = {a_f:.3f}, $a'_f$ = {a_fp:.3f}",
            counts,
        ),
    ]
    for ax, y, fit, title, fitlabel, weights in panels:
        # theta is clockwise from the flow axis: draw it clockwise
        ax.set_theta_direction(-1)
        ax.set_theta_zero_location("E")
        ok = np.isfinite(y)
        th_all, y_all = (np.concatenate([th, th + np.pi]), np.tile(y, 2)) if half else (th, y)
        ok_all = np.tile(ok, 2) if half else ok
        if ok.any():
            ax.plot(th_all[ok_all], y_all[ok_all], "o", ms=3.5, color="C0", label="data")
        else:
            no_data(ax)
        curves = [fit] if np.all(np.isfinite(fit)) else []
        if np.all(np.isfinite(fit)):
            ax.plot(fine, fit, "-", color="C3", lw=1.4, label=fitlabel)
        c1 = fourier_fit(edges, y, weights, (2,))
        c2 = fourier_fit(edges, y, weights, (2, 4))
        if np.all(np.isfinite(c1)):
            curves.append(_fourier_curve(c1, fine, (2,)))
            ax.plot(fine, curves[-1], "--", color="0.3", lw=1.1,
                    label=rf"fit $2\theta$: {c1[1]:.3f}, {c1[2]:.3f}")  # fmt: skip
        if np.all(np.isfinite(c2)):
            curves.append(_fourier_curve(c2, fine, (2, 4)))
            ax.plot(fine, curves[-1], "-", color="C2", lw=1.4,
                    label=rf"fit $2\theta+4\theta$: {c2[1]:.3f}, {c2[2]:.3f}; "
                    rf"$b$ = {c2[3]:.3f}, $b'$ = {c2[4]:.3f}")  # fmt: skip
        # radial axis from 0, 4 labelled rings, labels along the direction where the
        # curves come closest to the centre (clear of the data)
        tops = [np.nanmax(c) for c in curves] + ([np.nanmax(y_all[ok_all])] if ok.any() else [])
        top = max(tops) if tops else 1.0
        ax.set_ylim(0, 1.08 * top)
        ax.tick_params(axis="y", labelsize=7)
        if curves:
            low = fine[np.argmin(np.nanmax(np.stack(curves), axis=0))] + np.radians(15)
            ax.set_rlabel_position(np.degrees(low))
            # radius of the curves and data within 15 deg of the labels: a ring label there
            # would sit on them, so it is left blank (the ring is still drawn)
            near_f = np.abs(np.angle(np.exp(1j * (fine - low)))) < np.radians(15)
            near_d = np.abs(np.angle(np.exp(1j * (th_all - low)))) < np.radians(15)
            here = [c[near_f] for c in curves] + [y_all[ok_all & near_d]]
            here = np.concatenate(here)
            ticks = matplotlib.ticker.MaxNLocator(4).tick_values(0, 1.08 * top)
            ticks = ticks[(ticks > 0) & (ticks <= 1.08 * top)]
            clear = [np.all(np.abs(here - t) > 0.1 * top) for t in ticks]
            ax.set_yticks(ticks, [f"{t:g}" if c else "" for t, c in zip(ticks, clear, strict=True)])
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.06))
    fig.suptitle(
        f"Angular distributions at e = {_num(data.get('e')):g}, nu = {_num(data.get('nu')):g}, "
        f"dt = {_num(data.get('dt')):g}  (theta clockwise from the flow direction; "
        f"{data.get('source')}, {data.get('n_contacts')} contacts)\n"
        "fits: coefficients of sin 2theta, cos 2theta (and b, b' of sin 4theta, cos 4theta); "
        "data at theta + 180 deg repeat theta",
        fontsize=9,
    )
    return fig


# ---------------------------------------------------------------- anisotropy (fig 4) ------


def fig_anisotropy(obs):
    """a_c, a'_c, a_f, a'_f against nu, one line per e (finest dt), with standard errors."""
    df = finest_dt(obs)
    fig, axes = plt.subplots(2, 2, figsize=(9, 7), sharex=True, constrained_layout=True)
    es = sorted(set(col(df, "e")[np.isfinite(col(df, "e"))]), reverse=True)
    colours = e_colours(es)
    labels = {
        "a_c": r"$a_c$ (contacts, $\sin 2\theta$)",
        "a_c_prime": r"$a'_c$ (contacts, $\cos 2\theta$)",
        "a_f": r"$a_f$ (collisional force, $\sin 2\theta$)",
        "a_f_prime": r"$a'_f$ (collisional force, $\cos 2\theta$)",
    }
    for ax, key in zip(axes.flat, labels, strict=True):
        drew = False
        for e in es:
            sub = df[np.isclose(col(df, "e"), e)].sort_values("nu")
            nu, y, ye = col(sub, "nu"), col(sub, key), col(sub, f"{key}_err")
            drew |= _errorbar(ax, nu, y, ye, np.ones(len(nu), bool), colours[e], "o", f"e = {e:g}")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_ylabel(labels[key] + "  [-]")
        if not drew:
            no_data(ax)
    for ax in axes[1]:
        ax.set_xlabel(r"packing fraction $\nu$")
    if axes[0, 0].get_legend_handles_labels()[0]:
        axes[0, 0].legend(fontsize=7)
    fig.suptitle("Fourier components of C(theta) and F_bc(theta) (theta clockwise from flow)")
    return fig


# ---------------------------------------------------------------- network (fig 5) ---------


def fig_network(obs):
    """(a) z against nu (finest dt); (b) z(dt) - z(finest dt) against nu for the coarser time
    steps of each cell (markers by dt / finest dt), which tests that z does not depend on the
    time step; (c) Phi and Psi against nu with the paper's Phi = 0.83 line. Legends sit below
    the panels, so no point is hidden."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 5), constrained_layout=True)
    df = finest_dt(obs)
    es = sorted(set(col(df, "e")[np.isfinite(col(df, "e"))]), reverse=True)
    colours = e_colours(es)
    drew = [False, False, False]
    for e in es:
        sub = df[np.isclose(col(df, "e"), e)].sort_values("nu")
        nu = col(sub, "nu")
        ones = np.ones(len(nu), bool)
        drew[0] |= _errorbar(
            axes[0], nu, col(sub, "z"), col(sub, "z_err"), ones, colours[e], "o", f"e = {e:g}"
        )
        drew[2] |= _errorbar(
            axes[2], nu, col(sub, "Phi"), col(sub, "Phi_err"), ones, colours[e], "o", f"e = {e:g}"
        )
        drew[2] |= _errorbar(
            axes[2], nu, col(sub, "Psi"), col(sub, "Psi_err"), ~ones, colours[e], "s", None
        )
    # (b): every coarser dt of a cell against the cell's finest dt (independent runs)
    ratio_markers = {}
    rows = []
    if len(obs) and "dt" in obs.columns:
        for (e, nu), sub in obs.groupby(["e", "nu"]):
            dt, z, ze = col(sub, "dt"), col(sub, "z"), col(sub, "z_err")
            ok = np.isfinite(dt) & np.isfinite(z)
            if ok.sum() < 2:
                continue
            k0 = np.flatnonzero(ok)[np.argmin(dt[ok])]
            for k in np.flatnonzero(ok):
                if k != k0:
                    err = np.hypot(np.nan_to_num(ze[k]), np.nan_to_num(ze[k0]))
                    rows.append((e, nu, round(dt[k] / dt[k0], 2), z[k] - z[k0], err))
    markers = iter("^vDPX*")
    for ratio in sorted({r[2] for r in rows}):
        ratio_markers[ratio] = next(markers, "o")
    for e in es:
        for ratio, marker in ratio_markers.items():
            pts = np.array([r[1:] for r in rows if np.isclose(r[0], e) and r[2] == ratio])
            if len(pts):
                pts = pts[np.argsort(pts[:, 0])]
                axes[1].errorbar(pts[:, 0], pts[:, 2], yerr=pts[:, 3], color=colours[e],
                                 marker=marker, ms=5, lw=0.8, ls="-", capsize=2,
                                 label=f"e = {e:g}, dt = {ratio:g} x finest")  # fmt: skip
                drew[1] = True
    axes[1].axhline(0, color="0.5", lw=0.8)
    axes[0].set_ylabel(r"coordination $z$ of long-lived contacts  [-]")
    axes[1].set_ylabel(r"$z(dt) - z(\mathrm{finest}\ dt)$  [-]")
    axes[2].set_ylabel(r"$\Phi = 2\langle\cos x\rangle$ (circles),  $\Psi$ (open squares)  [-]")
    axes[2].axhline(PHI_PAPER, color="k", ls="--", lw=0.8, label=r"paper: $\Phi = 0.83$")
    titles = ("(a) coordination, finest dt", "(b) time-step dependence of z",
              r"(c) deflection-angle moments, finest dt")  # fmt: skip
    for k, ax in enumerate(axes):
        ax.set_xlabel(r"packing fraction $\nu$")
        ax.set_title(titles[k], fontsize=10)
        if not drew[k]:
            no_data(ax, "no cell with 2 dt" if k == 1 else "no finite data")
        handles = ax.get_legend_handles_labels()[0]
        if handles:
            ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13),
                      ncol=2 if len(handles) > 4 else 1, frameon=False)  # fmt: skip
    fig.suptitle("Long-lived contact network: coordination and deflection-angle moments")
    return fig


# ---------------------------------------------------------------- collapse (fig 6) --------

_PARTS = (
    ("p", r"$(p^s - p^{bc})/p^{bc}$"),
    ("s", r"$(s^s - s^{bc})/p^{bc}$"),
    ("xx", r"$(\Sigma^s_{11} - \Sigma^{bc}_{11})/p^{bc}$"),
)


def _loglog_panel(ax, lhs, lhs_err, rhs, rhs_err, colours, e, filled=True, label=True):
    """lhs against rhs on log-log axes; returns (shown, hidden) counts (non-positive hidden)."""
    ok = np.isfinite(lhs) & np.isfinite(rhs)
    pos = ok & (lhs > 0) & (rhs > 0)
    shown = 0
    for ev in sorted(set(e[pos]), reverse=True):
        m = pos & np.isclose(e, ev)
        ax.errorbar(
            rhs[m],
            lhs[m],
            xerr=np.nan_to_num(rhs_err[m]),
            yerr=np.nan_to_num(lhs_err[m]),
            ls="none",
            marker="o" if filled else "s",
            ms=4,
            color=colours[ev],
            mfc=colours[ev] if filled else "white",
            elinewidth=0.6,
            label=f"e = {ev:g}" if label else None,
        )
        shown += int(m.sum())
    return shown, int(ok.sum() - pos.sum())


def _finish_loglog(ax, shown, hidden, xlabel, ylabel):
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if shown:
        lo, hi = ax.get_xlim()
        lo2, hi2 = ax.get_ylim()
        lo, hi = min(lo, lo2), max(hi, hi2)
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="y = x")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
    else:
        no_data(ax, "no cell with lhs > 0 and rhs > 0")
    if hidden:
        ax.text(
            0.98, 0.02, f"{hidden} cells with lhs or rhs <= 0 not shown",
            transform=ax.transAxes, ha="right", va="bottom", fontsize=7, color="0.4",
        )  # fmt: skip


def fig_collapse(col_df, xi_estimator="corr"):
    """Three-panel test of the force network model: lhs against rhs (log-log) for the
    pressure, shear and normal-stress relations, every cell, error bars, y = x."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8), constrained_layout=True)
    e = col(col_df, "e")
    colours = e_colours(sorted(set(e[np.isfinite(e)])))
    for ax, (part, lab) in zip(axes, _PARTS, strict=True):
        key = f"rhs_{part}_{xi_estimator}"
        rhs = col(col_df, key)
        if not np.isfinite(rhs).any():  # a table without the recomputed rhs: the reduced one
            key = f"rhs_{part}"
            rhs = col(col_df, key)
        shown, hidden = _loglog_panel(
            ax, col(col_df, f"lhs_{part}"), col(col_df, f"lhs_{part}_err"),
            rhs, col(col_df, f"{key}_err"), colours, e,
        )  # fmt: skip
        if xi_estimator == "corr":  # cells whose ell is an upper bound: so is their rhs
            lhs, up = col(col_df, f"lhs_{part}"), col(col_df, "xi_ratio_corr_upper") == 1
            m = up & np.isfinite(lhs) & np.isfinite(rhs) & (lhs > 0) & (rhs > 0)
            if m.any():
                ax.plot(rhs[m], lhs[m], "v", mfc="none", mec="k", ms=8, label="rhs: upper bound")
        _finish_loglog(ax, shown, hidden, f"rhs (force network model, {part})", "lhs " + lab)
        if shown:
            ax.legend(fontsize=7, loc="upper left")
    what = {
        "corr": "corr (xi/xi_el = 1 + ell, ell the grain-force correlation length; docs/xi.md)",
        "span": "span (cluster diameter in links)",
        "chem": "chem (1 + mean chemical distance)",
    }.get(xi_estimator, xi_estimator)
    fig.suptitle(
        f"Force network model, no fitted parameter: headline xi estimator {what}; "
        r"L = xi/xi_el - 1 at real L (closed-form geometric sums)",
        fontsize=10,
    )
    return fig


def fig_collapse_estimators(col_df):
    """The collapse under each xi estimator (columns) for each relation (rows); closed-form
    real-L sums filled circles, linear interpolation between integer partial sums open
    squares."""
    from granular.study.collect import collapse_stats  # the statistics of collapse_stats.csv

    fig, axes = plt.subplots(3, 3, figsize=(13, 12), constrained_layout=True)
    e = col(col_df, "e")
    colours = e_colours(sorted(set(e[np.isfinite(e)])))
    names = col_df["xi_estimator"].dropna() if "xi_estimator" in col_df else []
    headline = str(names.iloc[0]) if len(names) else None
    stats = collapse_stats(col_df, headline)
    for i, (part, lab) in enumerate(_PARTS):
        for j, est in enumerate(ESTIMATORS):
            ax = axes[i, j]
            lhs, lhs_err = col(col_df, f"lhs_{part}"), col(col_df, f"lhs_{part}_err")
            shown = hidden = 0
            for suffix, filled in (("", True), ("_lin", False)):
                key = f"rhs_{part}_{est}{suffix}"
                s, h = _loglog_panel(
                    ax, lhs, lhs_err, col(col_df, key), col(col_df, f"{key}_err"),
                    colours, e, filled=filled, label=filled,
                )  # fmt: skip
                shown, hidden = shown + s, max(hidden, h)
            _finish_loglog(ax, shown, hidden, f"rhs ({est})", "lhs " + lab)
            st = stats[(stats.estimator == est) & (stats.part == part)].iloc[0]
            if st.cells_shown:
                ax.text(
                    0.98, 0.10,
                    f"{st.cells_shown} shown, {100 * st.fraction_within_x2:.0f}% within x2,\n"
                    f"{st.decades_lhs:.1f} decades, median |log10| {st.median_abs_log10:.2f}",
                    transform=ax.transAxes, ha="right", va="bottom", fontsize=7,
                )  # fmt: skip
            if i == 0:
                ax.set_title(f"estimator '{est}'" + (" (headline)" if est == headline else ""))
            if shown and i == 0 and j == 0:
                ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(
        "Collapse under each force-network size estimator; filled: closed-form real-L sums, "
        "open: linear interpolation between integer partial sums",
        fontsize=10,
    )
    return fig


# ---------------------------------------------------------------- xi (issue 11) -----------


def read_distributions(cell) -> tuple[dict, dict]:
    """``(observables, distributions)`` of a reduced cell directory (its observables.json and
    observables.distributions.json); :class:`UserError` if either is missing or unreadable."""
    cell = Path(cell)
    out = []
    for name in ("observables.json", "observables.distributions.json"):
        path = cell / name
        try:
            out.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError):
            raise UserError(f"{str(path)!r} is missing or unreadable (reduce the cell)") from None
    return out[0], out[1]


def fig_deflection(cells: list):
    """Measured P_C(x) of the long-lived network (SPEC 4 normalisation: integral 2 over
    x <= 2 pi/3) of each reduced cell directory in ``cells``, against the uniform angle
    (3/pi on [0, 2 pi/3], i.e. x uniform on [-2 pi/3, 2 pi/3] folded) whose Phi is
    3 sqrt(3)/(2 pi) = 0.827: the paper's 0.83."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4), constrained_layout=True)
    for k, cell in enumerate(cells):
        obs, dist = read_distributions(cell)
        edges = np.asarray(dist.get("x_edges", []), dtype=float)
        pc = np.asarray([math.nan if v is None else v for v in dist.get("P_C_x", [])], float)
        if edges.size < 2 or pc.size != edges.size - 1:
            raise UserError(f"{str(cell)!r} has no P_C(x) histogram (reduce it again)")
        deg = np.degrees(edges)
        phi = obs.get("Phi")
        phi = math.nan if phi is None else float(phi)
        lab = f"e = {obs.get('e'):g}, nu = {obs.get('nu'):.3g}: Phi = {phi:.2f}"
        ax.stairs(pc * math.pi / 180.0, deg, color=f"C{k}", lw=1.5, label=lab)
    ax.plot([0, 120], [3 / 180.0] * 2, "k--", lw=1, label="uniform: Phi = 3 sqrt(3)/(2 pi) = 0.83")
    ax.axvline(120, color="0.6", lw=0.8)
    ax.set_xlabel("deflection angle x [deg] (x = 0: straight chain)")
    ax.set_ylabel(r"$P_C(x)$ per degree ($\int_0^{120} P_C\,dx = 2$)")
    ax.set_xlim(0, 180)
    ax.legend(fontsize=8)
    ax.set_title(
        "Deflection angles against the uniform angle (the paper's Phi = 0.83 is its value)",
        fontsize=9,
    )
    return fig


def fig_xi_vs_n(size_df):
    """Each force-network size estimator's xi/xi_el (top) and lhs_p (bottom) against N, one
    column per (e, nu) of the N series; an estimator that changes with N while lhs_p does
    not is labelled box-limited (granular.study.collect.size_table)."""
    cells = size_df[["e", "nu"]].drop_duplicates().sort_values(["e", "nu"]).to_numpy()
    if len(cells) == 0:
        raise UserError("the N-series table has no rows")
    fig, axes = plt.subplots(
        2, len(cells), figsize=(3.6 * len(cells) + 0.5, 6.4), constrained_layout=True,
        squeeze=False, sharex=True,
    )  # fmt: skip
    markers = {"span": "s", "chem": "^", "corr": "o"}
    for j, (e, nu) in enumerate(cells):
        g = size_df[np.isclose(size_df["e"], e) & np.isclose(size_df["nu"], nu)]
        g = g.sort_values("n_grains")
        n = col(g, "n_grains")
        top, bot = axes[0, j], axes[1, j]
        for k, est in enumerate(ESTIMATORS):
            box = col(g, f"box_limited_{est}")
            tag = " (box-limited)" if np.any(box == 1) else ""
            top.errorbar(
                n, col(g, f"xi_ratio_{est}"), yerr=np.nan_to_num(col(g, f"xi_ratio_{est}_err")),
                marker=markers.get(est, "o"), color=f"C{k}", capsize=2, label=est + tag,
            )  # fmt: skip
        bot.errorbar(
            n, col(g, "lhs_p"), yerr=np.nan_to_num(col(g, "lhs_p_err")), marker="o",
            color="k", capsize=2,
        )  # fmt: skip
        top.set_title(f"e = {e:g}, nu = {nu:g}", fontsize=9)
        top.set_yscale("log")
        top.legend(fontsize=7)
        bot.set_xscale("log")
        bot.set_xlabel("N")
        changes = col(g, "changes_lhs_p")
        if np.any(np.isfinite(changes)):
            word = "changes" if np.any(changes == 1) else "does not change"
            bot.text(0.03, 0.95, f"lhs_p {word} with N", transform=bot.transAxes,
                     va="top", fontsize=8)  # fmt: skip
    axes[0, 0].set_ylabel(r"$\xi/\xi_{el}$")
    axes[1, 0].set_ylabel(r"lhs$_p = (p^s - p^{bc})/p^{bc}$")
    fig.suptitle(
        "N-dependence of the force-network size estimators\nbox-limited: changes with N "
        "(> 3 sigma and > 20 %) while lhs_p does not",
        fontsize=9,
    )
    return fig


# ---------------------------------------------------------------- speed vs error ----------


def _readable_log_axis(axis) -> None:
    """Log axis labels that never overlap: minor ticks unlabelled, and where the data span
    less than a decade (no power of ten in view) four plain-number major ticks instead."""
    axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    lo, hi = sorted(axis.get_view_interval())
    if lo > 0 and hi / lo < 10:
        axis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
        axis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:.3g}"))


#: columns of the soft-contact peer's table (benchmarks/peer_lammps.py, issue 16 item 3)
PEER_COLUMNS = ("e", "nu", "engine", "k", "wall_s_per_strain", "observable",
                "dev_from_limit", "dev_from_limit_err")  # fmt: skip
_SVE_MARKERS = "o^sDvp<>h*X"


def _wall_time_axes(ax, ylabel: str) -> None:
    """Log-log axes of an error against wall time per unit strain (the speed-vs-error and
    peer panels), with readable log ticks."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):
        _readable_log_axis(axis)
    ax.set_xlabel(r"wall time per unit strain  [s / $\dot\gamma t$]")
    ax.set_ylabel(ylabel)


def peer_table(path):
    """The peer's table, or the sentence its panel says instead: ``(DataFrame | None,
    message)``. No ``path``: ``(None, None)`` (no peer row). A missing file is no failure
    (the peer is measured apart, benchmarks/peer_lammps.py); an unreadable one or one
    without :data:`PEER_COLUMNS` is a :class:`UserError`."""
    if path is None:
        return None, None
    if not Path(path).is_file():
        return None, (f"no peer table {str(path)!r}:\nbenchmarks/peer_lammps.py writes it "
                      "(LAMMPS is not a study dependency)")  # fmt: skip
    df = read_table(path, "peer")
    missing = [c for c in PEER_COLUMNS if c not in df.columns]
    if missing:
        raise UserError(f"peer table {str(path)!r} lacks the columns {', '.join(missing)}")
    if not len(df):
        return None, f"the peer table {str(path)!r} has no rows"
    return df, None


def _peer_panel(ax, sub: pd.DataFrame, k_markers: dict) -> None:
    """One cell of the peer: |dev_from_limit| against wall time per unit strain, colour
    per observable, marker per stiffness k (LAMMPS), a star for granular (rigid)."""
    obs = [o for o in ("p_s", "s_s", "T") if o in set(sub["observable"])]
    obs += sorted(set(sub["observable"]) - set(obs))
    colours = {o: f"C{i}" for i, o in enumerate(obs)}
    drew = False
    for o in obs:
        g = sub[sub["observable"] == o]
        w, d, de = (
            col(g, "wall_s_per_strain"),
            np.abs(col(g, "dev_from_limit")),
            col(g, "dev_from_limit_err"),
        )
        eng = g["engine"].astype(str).str.lower().to_numpy()
        k = col(g, "k")
        ok = np.isfinite(w) & np.isfinite(d) & (w > 0) & (d > 0)
        lam = ok & (eng == "lammps") & np.isfinite(k)
        if lam.any():
            order = np.argsort(w[lam])
            ax.plot(w[lam][order], d[lam][order], color=colours[o], lw=0.8)
        for i in np.flatnonzero(ok):
            m = "*" if eng[i] == "granular" else k_markers.get(k[i], "o")
            ax.errorbar([w[i]], [d[i]], yerr=[[min(np.nan_to_num(de[i]), 0.9 * d[i])],
                        [np.nan_to_num(de[i])]], color=colours[o], marker=m,
                        ms=11 if m == "*" else 6, ls="none", capsize=2, lw=0.8)  # fmt: skip
            drew = True
    _wall_time_axes(ax, r"|deviation from the stiff limit|  (relative)  [-]")
    e, nu = float(sub["e"].iloc[0]), float(sub["nu"].iloc[0])
    ax.set_title(f"soft-contact peer, e = {e:g}, nu = {nu:g}", fontsize=9)
    ax.grid(True, which="major", lw=0.3, alpha=0.5)
    if not drew:
        no_data(ax, "no point with a finite time and a nonzero deviation")
    handles = [plt.Line2D([], [], color=colours[o], lw=3, label=o) for o in obs]
    ax.legend(handles=handles, fontsize=7, loc="best", title="observable", title_fontsize=7)


def fig_speed_vs_error(sve, peer=(None, None)):
    """Top: relative error of p^s, s^s and z against the finest (dt, tol) run of each cell,
    against wall time per unit strain, error bars the noise of the difference; one colour
    per cell, one marker per (dt, tol) setting, named in the legend and the table on the
    right (no text on the points). Bottom (when ``peer = (table, message)`` is given,
    :func:`peer_table`): the soft-contact peer (LAMMPS) at each finite stiffness and the
    rigid-contact granular run, |deviation from LAMMPS's infinite-stiffness limit| against
    wall time per unit strain, a panel per cell of the peer table."""
    peer_df, peer_msg = peer
    with_peer = peer_df is not None or peer_msg is not None
    rows = ([1.0, 0.9] if peer_df is not None else [1.0, 0.12]) if with_peer else [1.0]
    fig = plt.figure(figsize=(17, 5.6 * sum(rows)), constrained_layout=True)
    gs = fig.add_gridspec(len(rows), 4, width_ratios=[1, 1, 1, 1.45], height_ratios=rows)
    keys = (("p_s", r"$p^s$"), ("s_s", r"$s^s$"), ("z", r"$z$"))
    cells = list(sve.groupby(["e", "nu"]).groups) if len(sve) else []
    colour = {c: f"C{i % 10}" for i, c in enumerate(cells)}
    pairs = zip(col(sve, "dt"), col(sve, "tol"), strict=True)
    settings = {(d, t) for d, t in pairs if np.isfinite(d) and np.isfinite(t)}
    settings = sorted(settings, key=lambda x: (-x[0], -x[1]))
    marker = {st: _SVE_MARKERS[i % len(_SVE_MARKERS)] for i, st in enumerate(settings)}
    for j, (key, lab) in enumerate(keys):
        ax = fig.add_subplot(gs[0, j])
        drew = False
        for c in cells:
            sub = sve[(sve["e"] == c[0]) & (sve["nu"] == c[1])].sort_values("wall_per_strain")
            w, err = col(sub, "wall_per_strain"), col(sub, f"err_{key}")
            errerr = np.nan_to_num(col(sub, f"err_{key}_err"))
            ok = np.isfinite(w) & np.isfinite(err) & (err > 0) & (w > 0)
            if not ok.any():
                continue
            ax.plot(w[ok], err[ok], color=colour[c], lw=0.6, alpha=0.6)
            for x, y, ye, d, t in zip(w[ok], err[ok], errerr[ok], col(sub, "dt")[ok],
                                      col(sub, "tol")[ok], strict=True):  # fmt: skip
                ax.errorbar([x], [y], yerr=[[min(ye, 0.9 * y)], [ye]], color=colour[c],
                            marker=marker.get((d, t), "o"), ms=6, ls="none", capsize=2,
                            lw=0.7)  # fmt: skip
            drew = True
        _wall_time_axes(ax, f"relative error of {lab} vs finest (dt, tol)  [-]")
        ax.grid(True, which="major", lw=0.3, alpha=0.5)
        if not drew:
            no_data(ax, "no run with a positive error")
    side = fig.add_subplot(gs[0, 3])
    side.axis("off")
    handles = [plt.Line2D([], [], color=colour[c], lw=3, label=f"e = {c[0]:g}, nu = {c[1]:g}")
               for c in cells]  # fmt: skip
    handles += [plt.Line2D([], [], color="k", marker=m, ls="none",
                           label=f"dt = {d:g}, tol = {t:g}")
                for (d, t), m in marker.items()]  # fmt: skip
    side.legend(handles=handles, loc="upper left", fontsize=7, frameon=False, ncol=2)

    def _err(r, k):
        v, ve = r[f"err_{k}"], r[f"err_{k}_err"]
        if bool(r.get("is_reference", False)):  # older tables lack the column
            return "ref"
        return "-" if not np.isfinite(v) else f"{v:.2g} ± {ve:.1g}"

    text = [[f"{r['e']:g}, {r['nu']:g}", f"{r['dt']:g}", f"{r['tol']:g}",
             f"{r['wall_per_strain']:.3g}"] + [_err(r, k) for k, _ in keys]
            for _, r in sve.iterrows()]  # fmt: skip
    if text:
        h = min(0.62, 0.036 * (len(text) + 1))
        t = side.table(cellText=text, colLabels=["e, nu", "dt", "tol", "s/strain", "err p^s",
                                                 "err s^s", "err z"],
                       colWidths=[0.12, 0.11, 0.1, 0.1, 0.19, 0.19, 0.19],
                       cellLoc="center", bbox=[0.0, 0.02, 1.0, h])  # fmt: skip
        t.auto_set_font_size(False)
        t.set_fontsize(6.5)
    if with_peer:
        if peer_df is None:
            ax = fig.add_subplot(gs[1, :3])
            ax.axis("off")
            ax.text(0.5, 0.5, peer_msg, ha="center", va="center", fontsize=10,
                    transform=ax.transAxes)  # fmt: skip
        else:
            pcells = list(peer_df.groupby(["e", "nu"]).groups)[:3]
            ks = sorted({k for k in col(peer_df, "k") if np.isfinite(k)})
            k_markers = {k: "osD^vph<>"[i % 9] for i, k in enumerate(ks)}
            for j, (e, nu) in enumerate(pcells):
                ax = fig.add_subplot(gs[1, j])
                _peer_panel(ax, peer_df[(peer_df["e"] == e) & (peer_df["nu"] == nu)], k_markers)
            pside = fig.add_subplot(gs[1, 3])
            pside.axis("off")
            ph = [plt.Line2D([], [], color="k", marker=m, ls="none",
                             label=f"LAMMPS, k = {k:g}") for k, m in k_markers.items()]  # fmt: skip
            ph.append(plt.Line2D([], [], color="k", marker="*", ms=11, ls="none",
                                 label="granular (rigid contacts)"))  # fmt: skip
            pside.legend(handles=ph, loc="upper left", fontsize=8, frameon=False,
                         title="peer: marker = engine, stiffness", title_fontsize=8)  # fmt: skip
            pside.text(0.0, 0.45, "y: |value - LAMMPS's k -> inf limit| / limit,\n"
                       "error bar: its error (seeds and the limit's fit);\n"
                       "x: wall time per unit strain of one run\n(both engines on one core "
                       "of one machine, interleaved:\nbenchmarks/peer_lammps.py; not the "
                       "study's machine time above)", fontsize=8, va="top",
                       transform=pside.transAxes)  # fmt: skip
    fig.suptitle("Speed against error: the sweep's error against the finest (dt, tol) run "
                 "(reference runs have error 0, not shown)" + ("; below: soft contacts"
                 if with_peer else ""), fontsize=10)  # fmt: skip
    return fig


# ---------------------------------------------------------------- dispatch ----------------


def make_figure(
    name: str,
    out,
    observables=None,
    collapse=None,
    equilibrium=None,
    cell=None,
    speed_vs_error=None,
    e_values=None,
    peer=None,
    tolerance_replay=None,
    advice=None,
    xi_estimator: str = "corr",
    xi_threshold: float = 1.25,
    cells=None,
    size=None,
) -> list[Path]:
    """Draw figure ``name`` (one of :data:`granular.contracts.FIGURES`) from the given table
    paths and write ``out`` (.png) and its .pdf. Returns the written paths."""
    if name not in FIGURES + XI_FIGURES:
        raise UserError(f"unknown figure {name!r}; one of {', '.join(FIGURES + XI_FIGURES)}")
    if name in ("stress_large_e", "stress_small_e"):
        obs = read_table(observables, "observables")
        eq = read_table(equilibrium, "equilibrium") if equilibrium else None
        if e_values is None:
            e_values = LARGE_E if name == "stress_large_e" else SMALL_E
        fig = fig_stress(obs, list(e_values), eq, xi_estimator, xi_threshold)
    elif name == "polar":
        if cell is None:
            raise UserError("the polar figure needs --cell DIR (a reduced cell directory)")
        fig = fig_polar(cell_angular(cell))
    elif name == "anisotropy":
        fig = fig_anisotropy(read_table(observables, "observables"))
    elif name == "network":
        fig = fig_network(read_table(observables, "observables"))
    elif name == "collapse":
        fig = fig_collapse(read_table(collapse, "collapse"), xi_estimator)
    elif name == "collapse_estimators":
        fig = fig_collapse_estimators(read_table(collapse, "collapse"))
    elif name == "deflection":
        if not cells:
            raise UserError("the deflection figure needs --cells DIR [DIR ...] (reduced cells)")
        fig = fig_deflection(list(cells))
    elif name == "xi_vs_n":
        fig = fig_xi_vs_n(read_table(size, "N-series"))
    elif name == "tolerance_replay":
        from granular.study.figures_replay import fig_tolerance_replay

        adv = read_table(advice, "speed-advice") if advice else None
        fig = fig_tolerance_replay(read_table(tolerance_replay, "tolerance-replay"), adv)
    else:
        fig = fig_speed_vs_error(read_table(speed_vs_error, "speed-vs-error"), peer_table(peer))
    return save(fig, out)

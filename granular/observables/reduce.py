"""Reduce one cell's exported tables to its observables (SPEC sections 4, 5, 6, 8).

:func:`reduce_cell` reads ``run.json`` and the three tables of a cell directory, streaming
record batches of the needed columns only, each table once (memory bounded by the batch size,
the per-step sums and the contact forces kept for P(f), at most :data:`FORCE_KEEP_ROWS`, not
by the table size), and returns ``(observables, distributions)``:

* ``observables``: every key of SPEC 8 for the run's mode ("shear" or "equilibrium"), each
  averaged quantity with a standard error under ``<key>_err``, plus documented extras;
* ``distributions``: histograms for figures (polar C(theta), F_bc(theta), P(f), C(r)).

Averaging. Series rows with ``step < transient_steps`` are discarded (the contacts and grains
tables of sheared runs start after the transient; the same cut is applied to them anyway).
Stresses, temperature and solver statistics come from the per-step series table; network,
fabric, cluster and correlation observables from the sampled steps. Every observable is a
function of the means of per-step sums and gets its error from :func:`.stats.delta_method`
(block averaging of the influence series, block length from its autocorrelation), so paired
noise cancels, e.g. ``lhs_p = <p_s - p_bc> / <p_bc>``. Errors of chi and xi_el from the
equilibrium run are independent and added in quadrature.

Units: ``nu`` is the run's actual packing fraction, ``sigma`` its mean diameter, ``m`` its mean
mass, ``n = N / L^2``; stresses in m gamma_dot^2 (sheared) or m T0 (unsheared).

Headline force-network size: ``rhs_p, rhs_s, rhs_xx`` use ``L = xi_ratio_corr - 1`` with
``xi_ratio_corr = 1 + ell``, ell the fitted decay length of the grain-force correlation in
shells of reduced distance (docs/xi.md, fixed in advance; ``xi_headline`` says so; an upper
bound where ``xi_corr_upper = 1``), with the closed-form sums; ``rhs_*_{span,chem,corr}``
and ``rhs_*_{...}_lin`` give every estimator and the linear-interpolation alternative,
``rhs_*_cw`` the contact-weighted constraint form.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from granular.contracts import (
    EQUILIBRIUM_EXACT,
    EQUILIBRIUM_KEYS,
    ESTIMATORS,
    RHS_FORMS,
    SHEAR_EXACT,
    SHEAR_KEYS,
    STRESS_COLUMNS,
    XI_HEADLINE,
)
from granular.errors import UserError
from granular.lees_edwards import offset_array
from granular.observables import fabric, kinetic_theory, network, stats, stress
from granular.observables import force_correlation as forces
from granular.observables import network_model as force_network
from granular.tables import iter_batches, open_table, table_params, table_run_id

# the series, contacts and grains columns reduce reads (a subset of granular.tables' schemas)
SERIES_COLUMNS = [
    "step",
    "t",
    "strain",
    "T",
    *STRESS_COLUMNS,
    "n_contacts",
    "n_persistent",
    "n_collisions",
    "iterations",
    "converged",
    "max_overlap",
]
CONTACT_COLUMNS = ["step", "i", "j", "nx", "ny", "dist", "force", "un_pre", "f_bc", "persistent"]
GRAIN_COLUMNS = ["step", "i", "x", "y", "vx", "vy", "d", "m"]
N_THETA_BINS = 36
N_X_BINS = 36  # deflection-angle bins on [0, pi]: 2 pi/3 is an edge
BATCH_ROWS = 1 << 18  # rows per streamed record batch (bounds memory)
# contact forces kept in memory for P(f), which needs <F> over the whole run before binning:
# up to this many (8 bytes each); beyond it the force column is read a second time
FORCE_KEEP_ROWS = 1 << 23
NU_MATCH_TOL = 2e-3  # |nu_cell - nu_equilibrium| allowed for --equilibrium

# ----------------------------------------------------------------------------- input


def read_run(directory) -> dict:
    """``run.json`` of a cell directory, with the keys reduce needs checked."""
    path = Path(directory) / "run.json"
    if not Path(directory).is_dir():
        raise UserError(f"cell directory {str(directory)!r} does not exist")
    if not path.exists():
        raise UserError(f"{str(path)!r} does not exist (is {str(directory)!r} a simulate output?)")
    try:
        run = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{str(path)!r} is not valid JSON ({type(exc).__name__})") from None
    for key in ("mode", "box", "n_grains", "nu", "mass_mean", "steps", "transient_steps", "params"):
        if key not in run:
            raise UserError(f"{str(path)!r} lacks the key {key!r}")
    for key in ("e", "dt"):
        if key not in run["params"]:
            raise UserError(f"{str(path)!r} lacks params[{key!r}]")
    return run


def _open_tables(directory, run) -> dict:
    """The three tables, each checked to belong to the run of ``run.json``: the same run
    identity (``run_id``, granular.tables) and box. A run from before run identities (no
    ``run_id`` in run.json nor in any table) is checked by its box only."""
    out = {}
    rid = run.get("run_id")
    for name in ("series", "contacts", "grains"):
        path = Path(directory) / f"{name}.parquet"
        pf = open_table(path, name)
        tid = table_run_id(pf)
        if tid != rid:
            raise UserError(
                f"{str(path)!r} belongs to another run (run_id {tid} != run.json run_id "
                f"{rid}); valid: the tables written by the run of run.json"
            )
        meta = table_params(pf)
        box = meta.get("box")
        if box is not None and not math.isclose(float(box), float(run["box"]), rel_tol=1e-9):
            raise UserError(
                f"{str(path)!r} belongs to another run (box {box} != run.json box {run['box']})"
            )
        out[name] = pf
    return out


def _batches(pf, columns, path):
    """iter_batches, with read failures of a damaged file turned into a UserError."""
    try:
        yield from iter_batches(pf, columns, batch_size=BATCH_ROWS)
    except UserError:
        raise
    except Exception as exc:  # corrupt pages surface only while reading
        raise UserError(f"{str(path)!r} could not be read ({type(exc).__name__})") from None


def read_series(
    pf, path, first_step: int, n_steps: int | None = None, start_step: int = 0
) -> dict[str, np.ndarray]:
    """Steady-state rows (``step >= first_step``) of the needed series columns.

    The series must hold one row per step: steps ``start_step .. n_steps - 1`` in order with
    none missing (``n_steps`` from run.json; unchecked when None; ``start_step`` > 0 for a
    ``--continue`` run, run.json ``continued_from.step``), and finite values in the rows
    used. Otherwise a UserError names the first bad step or value.
    """
    parts: dict[str, list] = {c: [] for c in SERIES_COLUMNS}
    expect = start_step  # the next step of a contiguous series
    for b in _batches(pf, SERIES_COLUMNS, path):
        s = b["step"]
        if s.size == 0:
            continue
        want = np.arange(expect, expect + s.size)
        if not np.array_equal(s, want):
            k = int(np.flatnonzero(s != want)[0])
            prev = f"step {int(s[k - 1])}" if k else ("the start" if expect == start_step
                                                      else f"step {expect - 1}")  # fmt: skip
            raise UserError(
                f"{str(path)!r} is not a contiguous series: step {int(s[k])} follows {prev} "
                f"(valid: every step {start_step} .. {'N' if n_steps is None else n_steps}-1 "
                "once, in order)"
            )
        expect += s.size
        keep = s >= first_step
        for c in SERIES_COLUMNS:
            parts[c].append(np.asarray(b[c])[keep])
    if n_steps is not None and expect != int(n_steps):
        raise UserError(
            f"{str(path)!r} has {expect - start_step} steps; run.json says "
            f"{int(n_steps) - start_step} (a truncated or "
            "foreign series)"
        )
    out = {c: (np.concatenate(v) if v else np.zeros(0)) for c, v in parts.items()}
    if out["step"].size == 0:
        raise UserError(f"{str(path)!r} has no steps at or after transient_steps = {first_step}")
    for c, v in out.items():
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            k = int(np.flatnonzero(~np.isfinite(v))[0])
            raise UserError(
                f"{str(path)!r} has {c} = {v[k]} at step {int(out['step'][k])}; valid: finite "
                "values (a damaged table, or a run that blew up)"
            )
    return out


class _StepStream:
    """Buffered reader of a table that hands out complete steps (rows are in step order).

    With a ``force`` column it also sums the forces of the rows at or after ``first_step``
    batch by batch (``force_sum``, ``force_rows``): the mean contact force <F> that
    normalises P(f), without a second read of the table.
    """

    def __init__(self, pf, columns, path, first_step):
        self.it = _batches(pf, columns, path)
        self.columns = columns
        self.path = path
        self.first = first_step
        self.buf: list[dict] = []
        self.done = False
        self.last = -(2**62)
        self.force_sum, self.force_rows = 0.0, 0

    def fill(self):
        try:
            b = next(self.it)
        except StopIteration:
            self.done = True
            return
        s = b["step"]
        if s.size == 0:
            return
        if s[0] < self.last or np.any(np.diff(s) < 0):
            raise UserError(f"{str(self.path)!r} is not in step order")
        self.last = int(s[-1])
        keep = s >= self.first
        if "force" in b:  # <F> (normalises P(f)): summed batch by batch, in table order
            self.force_sum += float(np.sum(b["force"][keep]))
            self.force_rows += int(np.count_nonzero(keep))
        if np.any(keep):
            self.buf.append({c: np.asarray(b[c])[keep] for c in self.columns})

    def bound(self) -> float:
        """Largest step known to be complete in the buffer."""
        return math.inf if self.done else self.last - 1

    def take(self, upto) -> dict:
        """Rows with ``step <= upto``, removed from the buffer."""
        if not self.buf:
            return {c: np.zeros(0) for c in self.columns}
        cat = {c: np.concatenate([b[c] for b in self.buf]) for c in self.columns}
        k = int(np.searchsorted(cat["step"], upto, side="right"))
        rest = {c: v[k:] for c, v in cat.items()}
        self.buf = [rest] if rest["step"].size else []
        return {c: v[:k] for c, v in cat.items()}


def iter_step_chunks(contacts_pf, grains_pf, paths, first_step, streams=None):
    """Yield ``(contacts, grains)`` dicts holding the same complete set of sampled steps.

    The set of sampled steps is the grains table's (a step may have no contact with P > 0).
    ``streams``: a dict that receives the two :class:`_StepStream` (keys ``contacts``,
    ``grains``), e.g. for the contacts' force sum once the iteration has ended.
    """
    cs = _StepStream(contacts_pf, CONTACT_COLUMNS, paths["contacts"], first_step)
    gs = _StepStream(grains_pf, GRAIN_COLUMNS, paths["grains"], first_step)
    if streams is not None:
        streams.update(contacts=cs, grains=gs)
    while True:
        if cs.done and gs.done:
            upto = math.inf
        else:
            (gs if (not gs.done and (cs.done or gs.bound() <= cs.bound())) else cs).fill()
            upto = min(cs.bound(), gs.bound())
            if upto == -math.inf or (upto != math.inf and upto < first_step):
                continue
        g = gs.take(upto)
        c = cs.take(upto)
        if g["step"].size or c["step"].size:
            yield c, g
        if cs.done and gs.done and not gs.buf and not cs.buf:
            return


# ----------------------------------------------------------------------------- sampled steps


def largest_diameter(params: dict) -> float:
    """An upper bound of a run's largest grain diameter [mean diameter d]: diameters drawn on
    [1 - p, 1 + p] (p the polydispersity of ``params``, run.json's) and rescaled to mean 1,
    with a 2 % margin for the rescaling. Sets the reach of the force-correlation shells."""
    return 1.02 * (1.0 + float(params.get("polydispersity", 0.2) or 0.0))


def _sampled_sums(tables, paths, run, series, warnings):
    """Per-sampled-step sums of every sampled observable, concatenated over all chunks."""
    N = int(run["n_grains"])
    box = float(run["box"])
    vol = box * box
    shear = float(run["params"].get("shear_rate", 0.0) or 0.0)
    first = int(run["transient_steps"])
    dt = float(run["params"]["dt"])
    mass_mean = float(run["mass_mean"])
    theta_edges = fabric.angular_bins(N_THETA_BINS)
    d_max = largest_diameter(run["params"])
    redges = forces.shell_edges(box, d_max=d_max)
    fedges = forces.force_bins()
    forces_kept: list | None = []  # each chunk's F, binned once <F> is known (after the loop)
    n_kept = 0
    streams: dict = {}
    pc_counts = np.zeros(N_X_BINS)  # deflection angles x in [0, pi] (P_C figure)
    acc: dict[str, list] = {
        k: [] for k in ("steps", "fabric", "hist", "network", "cluster", "pairs", "cv", "stress")
    }
    for c, g in iter_step_chunks(tables["contacts"], tables["grains"], paths, first, streams):
        steps, local_g, counts = np.unique(g["step"], return_inverse=True, return_counts=True)
        if np.any(counts != N):
            bad = steps[np.nonzero(counts != N)[0][0]]
            raise UserError(
                f"{str(paths['grains'])!r}: step {bad} has {counts[counts != N][0]} grain rows, "
                f"expected n_grains = {N}"
            )
        S = steps.size
        gi = np.asarray(g["i"], np.int64)
        if gi.size and (gi.min() < 0 or gi.max() >= N):
            raise UserError(f"{str(paths['grains'])!r} has grain ids outside 0..{N - 1}")
        flat = local_g * N + gi

        X, Y, VX, VY, D, M = (_grid(g[k], flat, S, N) for k in ("x", "y", "vx", "vy", "d", "m"))
        # contacts: local step index into this chunk's grain steps
        cstep = c["step"]
        loc = np.searchsorted(steps, cstep)
        if cstep.size and (np.any(loc >= S) or np.any(steps[np.minimum(loc, S - 1)] != cstep)):
            raise UserError(
                f"{str(paths['contacts'])!r} has sampled steps that the grains table lacks"
            )
        ci = np.asarray(c["i"], np.int64)
        cj = np.asarray(c["j"], np.int64)
        if ci.size and (min(ci.min(), cj.min()) < 0 or max(ci.max(), cj.max()) >= N):
            raise UserError(f"{str(paths['contacts'])!r} has grain ids outside 0..{N - 1}")
        nx, ny = c["nx"], c["ny"]
        F, fbc = c["force"], c["f_bc"]
        ptr = np.zeros(S + 1, np.int64)
        ptr[1:] = np.cumsum(np.bincount(loc, minlength=S))
        acc["steps"].append(steps)
        acc["fabric"].append(fabric.step_sums(loc, S, nx, ny, fbc))
        hc, hf = fabric.angular_step_histograms(loc, S, nx, ny, fbc, theta_edges)
        acc["hist"].append(np.hstack([hc, hf]))
        acc["network"].append(network.network_step_stats(ptr, ci, cj, nx, ny, c["persistent"], N))
        _, h = network.deflection_histogram(ptr, ci, cj, nx, ny, c["persistent"], N, N_X_BINS)
        pc_counts += h
        acc["cluster"].append(network.cluster_step_stats(ptr, ci, cj, N, steps))
        acc["stress"].append(stress.contact_stress_per_step(loc, S, nx, ny, c["dist"], F, vol))
        # grain forces and their radial correlations (Lees-Edwards offset of each step)
        w = np.abs(F)
        gf = np.bincount(loc * N + ci, weights=w, minlength=S * N) + np.bincount(
            loc * N + cj, weights=w, minlength=S * N
        )
        t = _times(steps, series, dt)
        deltas = offset_array(t, shear, box) if shear != 0.0 else np.zeros(S)
        acc["pairs"].append(forces.pair_step_sums(X, Y, gf.reshape(S, N), deltas, box, redges, D))
        # pre-collisional velocity correlation over colliding contacts (SPEC 4, Eq. precoll)
        DVX, _ = stress.fluctuation_velocity(Y, VX, VY, shear, box)
        coll = c["un_pre"] < 0
        li, lj = loc[coll], loc[coll]
        ui = DVX[li, ci[coll]] * nx[coll] + VY[li, ci[coll]] * ny[coll]
        uj = DVX[lj, cj[coll]] * nx[coll] + VY[lj, cj[coll]] * ny[coll]
        cv = np.zeros((S, 3))
        cv[:, 0] = np.bincount(li, weights=ui * uj, minlength=S)
        cv[:, 1] = np.bincount(li, minlength=S)
        cv[:, 2] = np.sum(M * (DVX * DVX + VY * VY), axis=1) / (N * mass_mean)
        acc["cv"].append(cv)
        if forces_kept is not None:
            forces_kept.append(F)
            n_kept += F.size
            if n_kept > FORCE_KEEP_ROWS:  # too many to hold: read the forces again below
                forces_kept = None
    if not acc["steps"]:
        raise UserError(f"{str(paths['grains'])!r} has no sampled steps after the transient")
    cs = streams["contacts"]
    n_contacts_total = cs.force_rows
    f_mean = cs.force_sum / n_contacts_total if n_contacts_total else math.nan
    pf_counts = np.zeros(fedges.size - 1)
    pf_over = 0
    if np.isfinite(f_mean) and f_mean > 0:
        if forces_kept is None:
            forces_kept = (
                b["force"][b["step"] >= first]
                for b in _batches(tables["contacts"], ["step", "force"], paths["contacts"])
            )
        for F in forces_kept:  # counts are integers: binning in any pieces gives the same sums
            h, o = forces.force_histogram(F, f_mean, fedges)
            pf_counts += h
            pf_over += o
    out = {k: np.concatenate(v) for k, v in acc.items()}
    out.update(
        theta_edges=theta_edges,
        r_edges=redges,
        f_edges=fedges,
        pf_counts=pf_counts,
        pf_over=pf_over,
        x_edges=np.linspace(0.0, math.pi, N_X_BINS + 1),
        pc_counts=pc_counts,
        f_mean=f_mean,
        n_contacts_total=n_contacts_total,
    )
    if out["steps"].size < 2 * stats.MIN_BLOCKS:
        warnings.append(
            f"only {out['steps'].size} sampled steps: errors of network observables are rough"
        )
    _check_stress(out, series, warnings)
    return out


def _grid(values, flat, S, N):
    """Scatter per-row grain values into an ``(S, N)`` array indexed by (step, grain id)."""
    a = np.zeros(S * N)
    a[flat] = values
    return a.reshape(S, N)


def _times(steps, series, dt):
    """Time at the start of each sampled step, from the series (fallback ``step * dt``)."""
    k = np.searchsorted(series["step"], steps)
    k = np.minimum(k, series["step"].size - 1)
    found = series["step"][k] == steps
    return np.where(found, series["t"][k], steps * dt)


def _check_stress(sampled, series, warnings):
    """Static stress recomputed from the contacts must match the series at the same steps."""
    k = np.searchsorted(series["step"], sampled["steps"])
    k = np.minimum(k, series["step"].size - 1)
    found = series["step"][k] == sampled["steps"]
    if not np.any(found):
        return
    p_tab = 0.5 * (sampled["stress"][found, 0] + sampled["stress"][found, 1])
    p_ser = 0.5 * (series["sigma_s_xx"][k[found]] + series["sigma_s_yy"][k[found]])
    scale = max(float(np.mean(np.abs(p_ser))), 1e-300)
    dev = float(np.max(np.abs(p_tab - p_ser))) / scale
    if dev > 1e-6:
        warnings.append(
            f"static pressure from contacts.parquet differs from series.parquet by {dev:.2e} "
            "(relative) at sampled steps"
        )


# ----------------------------------------------------------------------------- estimators


def _memo(func):
    """``func(m)``, computed once per distinct ``m`` (keyed on its bytes).

    The delta method evaluates a function of the means at the means and at two perturbed
    means per column; the keys of one group (the four fabric fits, the network ratios, the
    rhs of one estimator) are functions of the same sums, so they visit the same points:
    memoised, each point is computed once for the whole group, with the same numbers.
    """
    cache: dict = {}

    def f(m):
        key = np.asarray(m, dtype=float).tobytes()
        if key not in cache:
            cache[key] = func(m)
        return cache[key]

    return f


def _put(obs, key, value_err):
    v, e = value_err
    obs[key] = float(v)
    obs[key + "_err"] = float(e)


def _series_obs(series, obs, warnings=None):
    inv = stress.series_invariants(series)
    limited = []
    for k in ("p_s", "s_s", "sxx_s", "p_bc", "s_bc", "sxx_bc", "p_kin", "s_kin"):
        r = stats.block_average(inv[k])
        obs[k], obs[k + "_err"] = r.mean, r.err
        if r.limited:
            limited.append(k)
    _put(obs, "T", stats.mean_err(series["T"]))
    if limited and warnings is not None:
        warnings.append(
            "standard errors of " + ", ".join(limited) + " are likely underestimates: the "
            "blocking curve has no plateau (the run is short for its slowest fluctuations)"
        )
    return inv


# network ratio -> the column of network.NETWORK_STAT_NAMES that is its denominator
_NETWORK_DENOMINATOR = {
    "z": "n_deg1", "Phi": "n_kept", "Psi": "n_kept", "cos_x_mean": "n_kept",
    "Phi_cw": "n_long", "Psi_cw": "n_long", "constraint_cw": "n_long",
}  # fmt: skip
# a ratio without an error estimate (too few steps hold its events, or its influence series
# vanishes identically) gets a NaN error, not 0: stats.estimated_error


def _network_estimates(sampled, obs):
    X = sampled["network"]
    net = _memo(network.network_observables)
    for key, den in _NETWORK_DENOMINATOR.items():
        v, e = stats.delta_method(lambda m, key=key: net(m)[key], X)
        contributing = np.count_nonzero(X[:, network.NETWORK_STAT_NAMES.index(den)] > 0)
        _put(obs, key, (v, stats.estimated_error(v, e, contributing)))
    obs["deflection_dropped_fraction"] = network.network_observables(X.mean(axis=0))[
        "deflection_dropped"
    ]
    cl = sampled["cluster"]
    _put(obs, "xi_ratio_span", stats.ratio_of_means(cl[:, 1], cl[:, 0]))
    _put(obs, "xi_ratio_chem", stats.ratio_of_means(cl[:, 2], cl[:, 0]))
    obs["largest_cluster_fraction"] = float(cl[:, 3].sum() / max(cl[:, 0].sum(), 1.0))


def _fabric_estimates(sampled, obs, dists):
    X = sampled["fabric"]
    names = ("a_c", "a_c_prime", "a_f", "a_f_prime")
    for k, key in enumerate(names):
        _put(obs, key, stats.delta_method(lambda m, k=k: fabric.anisotropies_from_sums(m)[k], X))
    H = sampled["hist"]
    fits = _memo(lambda m: fabric.fits_from_sums(m, N_THETA_BINS))
    for k, key in enumerate(names):
        _put(obs, key + "_fit", stats.delta_method(lambda m, k=k: fits(m)[k], H))
    edges = sampled["theta_edges"]
    hc, hf = H[:, :N_THETA_BINS].sum(axis=0), H[:, N_THETA_BINS:].sum(axis=0)
    _, _, c_hist = fabric.fit_contact_histogram(edges, hc)
    _, _, f_hist = fabric.fit_force_histogram(edges, hc, hf)
    dists["theta_edges"] = edges
    dists["C_theta"] = c_hist
    dists["Fbc_theta_over_mean"] = f_hist
    _put(obs, "sbc_over_pbc_fabric", stats.delta_method(lambda m: _half_sum(m), X))


def _half_sum(m):
    """(a_c + a_f)/2, the fabric prediction of s_bc/p_bc (SPEC 4 check)."""
    a = fabric.anisotropies_from_sums(m)
    return 0.5 * (a[0] + a[2])


def _corr_estimates(sampled, obs, dists, prefix, warnings=None):
    """ell of the grain-force correlation (docs/xi.md) as ``<prefix>`` (+ ``_err``), with
    ``<prefix>_upper`` (1: an upper bound), ``<prefix>_n_shells`` (shells fitted) and, for
    the figures, ``C_r`` and ``C_r_err`` per shell at the shell centres ``r_centres``."""
    P = sampled["pairs"]
    edges = sampled["r_edges"]
    res = forces.EllResult(P, edges)
    obs[prefix], obs[prefix + "_err"] = res.ell, res.ell_err
    obs[prefix + "_upper"] = int(res.upper)
    obs[prefix + "_n_shells"] = int(res.n_fit)
    obs[prefix + "_at_last_shell"] = int(res.at_last_shell)
    if warnings is not None:
        if res.blocks < forces.N_BLOCKS:
            warnings.append(f"{prefix}: errors from only {res.blocks} time blocks")
        elif res.limited:
            warnings.append(
                f"{prefix}: its error is likely an underestimate: the time blocks are not long "
                "against the correlation time of the force sums"
            )
        if res.at_last_shell:
            warnings.append(
                f"{prefix}: C_k > 3 sigma up to the last shell (rho = {res.kstar:g}): ell is "
                "limited by the shell range"
            )
        if not math.isfinite(res.ell):
            warnings.append(f"{prefix}: ell undefined (no decay, or no bounding shell)")
    dists["r_edges"] = edges
    dists["r_centres"] = res.centres
    dists["C_r"] = res.C
    dists["C_r_err"] = res.C_err
    sampled["ell_" + prefix] = res
    dists["f_edges"] = sampled["f_edges"]
    dists["P_f"] = forces.force_density(
        sampled["f_edges"], sampled["pf_counts"], sampled["pf_over"]
    )
    dists["P_f_overflow_fraction"] = sampled["pf_over"] / max(sampled["n_contacts_total"], 1)
    # P_C(x) of the long-lived network, normalised to 2 over x <= 2 pi/3 (SPEC 4)
    dists["x_edges"] = sampled["x_edges"]
    dists["P_C_x"] = network.pc_density(sampled["x_edges"], sampled["pc_counts"])
    pf = dists["P_f"]
    centres = 0.5 * (sampled["f_edges"][:-1] + sampled["f_edges"][1:])
    obs["Pf_mode"] = float(centres[int(np.nanargmax(pf))]) if np.any(np.isfinite(pf)) else math.nan


def _cv_estimate(sampled, obs):
    _put(
        obs,
        "C_v",
        stats.delta_method(lambda m: (m[0] / m[1]) / m[2] if m[1] > 0 else math.nan, sampled["cv"]),
    )


def _solver_obs(series, obs):
    _put(obs, "iterations_mean", stats.mean_err(series["iterations"].astype(float)))
    obs["iterations_max"] = int(np.max(series["iterations"]))
    obs["unconverged_steps"] = int(np.count_nonzero(~series["converged"].astype(bool)))
    obs["max_overlap"] = float(np.max(series["max_overlap"]))


def _quad(*terms):
    return float(math.sqrt(sum(t * t for t in terms)))


def _equilibrium_inputs(eqdir, nu):
    path = Path(eqdir) / "observables.json"
    if not path.exists():
        raise UserError(
            f"{str(path)!r} does not exist: "
            f"run 'granular reduce {eqdir}' on the equilibrium run first"
        )
    try:
        eq = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"{str(path)!r} is not valid JSON ({type(exc).__name__})") from None
    if eq.get("mode") != "equilibrium":
        raise UserError(
            f"{str(path)!r} is not an elastic equilibrium run (mode {eq.get('mode')!r})"
        )
    if eq.get("nu") is None or abs(float(eq["nu"]) - nu) > NU_MATCH_TOL:
        raise UserError(
            f"equilibrium run {str(eqdir)!r} has nu = {eq.get('nu')}, the cell has nu = {nu:.6g} "
            f"(must agree within {NU_MATCH_TOL})"
        )

    def num(k):
        v = eq.get(k)
        return math.nan if v is None else float(v)

    out = {k: num(k) for k in ("chi", "chi_err", "xi_el_corr", "xi_el_corr_err", "C_v", "C_v_err")}
    out["n_grains"] = eq.get("n_grains")
    return out


def _rhs_estimates(sampled, obs):
    """lhs/rhs inputs are all functions of sampled-step sums; rhs for every estimator.
    corr: ``xi/xi_el = 1 + ell`` (docs/xi.md), ell's shell choice held fixed."""
    nf, nn, nc = 8, len(network.NETWORK_STAT_NAMES), len(network.CLUSTER_STAT_NAMES)
    ell = sampled["ell_xi_corr"].func
    X = np.hstack([sampled["fabric"], sampled["network"], sampled["cluster"], sampled["pairs"]])

    def inputs(m, xi_name):
        a = fabric.anisotropies_from_sums(m[:nf])
        net = network.network_observables(m[nf : nf + nn])
        cl = m[nf + nn : nf + nn + nc]
        if xi_name == "span":
            ratio = cl[1] / cl[0]
        elif xi_name == "chem":
            ratio = cl[2] / cl[0]
        else:
            ratio = 1.0 + ell(m[nf + nn + nc :])
        return a, net, ratio - 1.0

    # every rhs key of one estimator visits the same points (_memo)
    memo = {x: _memo(lambda m, x=x: inputs(m, x)) for x in ESTIMATORS}

    def rhs(m, which, xi_name, method, cw=False):
        a, net, L = memo[xi_name](m)
        if cw:  # contact-weighted constraint form: r = min(<S_c>, 1), q = <S'_c>
            z = net["z"]
            phi, psi = net["Phi_cw"], net["Psi_cw"]
        else:
            z, phi, psi = net["z"], net["Phi"], net["Psi"]
        if not all(math.isfinite(v) for v in (z, phi, psi, L)):
            if math.isfinite(L) and L <= 0:
                return 0.0
            if math.isfinite(z) and z <= 1.0 and math.isfinite(L):
                return 0.0  # no long-lived chains: no network excess
            return math.nan
        if which == "p":
            return force_network.rhs_p(phi, z, L, method)
        if which == "s":
            return force_network.rhs_s(phi, psi, z, a[0], a[2], L, method)
        return force_network.rhs_xx(phi, psi, z, a[1], a[3], L, method)

    # the corr columns only matter for the corr estimator: drop them otherwise (speed)
    ncore = nf + nn + nc
    for xi_name in ESTIMATORS:
        Xs = X if xi_name == "corr" else X[:, :ncore]
        for method, suffix in RHS_FORMS.items():
            for which in ("p", "s", "xx"):
                key = f"rhs_{which}_{xi_name}{suffix}"
                v, e = stats.delta_method(
                    lambda m, w=which, x=xi_name, me=method: rhs(m, w, x, me), Xs
                )
                obs[key], obs[key + "_err"] = float(v), float(e)
    for which in ("p", "s", "xx"):
        obs[f"rhs_{which}"] = obs[f"rhs_{which}_{XI_HEADLINE}"]
        obs[f"rhs_{which}_err"] = obs[f"rhs_{which}_{XI_HEADLINE}_err"]
        key = f"rhs_{which}_cw"
        Xs = X if XI_HEADLINE == "corr" else X[:, :ncore]
        _put(
            obs,
            key,
            stats.delta_method(lambda m, w=which: rhs(m, w, XI_HEADLINE, "closed", cw=True), Xs),
        )
    obs["xi_headline"] = XI_HEADLINE


def _lhs_estimates(inv, obs):
    pbc = inv["p_bc"]
    _put(obs, "lhs_p", stats.ratio_of_means(inv["p_s"] - pbc, pbc))
    _put(obs, "lhs_s", stats.ratio_of_means(inv["s_s"] - inv["s_bc"], pbc))
    _put(obs, "lhs_xx", stats.ratio_of_means(inv["sxx_s"] - inv["sxx_bc"], pbc))
    _put(obs, "sbc_over_pbc", stats.ratio_of_means(inv["s_bc"], pbc))


def _kinetic_predictions(series, obs, run, chi, chi_err):
    """p0, eta0 and the kinetic-theory predictions, errors from T (series) and chi (quadrature)."""
    e = float(run["params"]["e"])
    nu = float(run["nu"])
    n = obs["n"]
    m = float(run["mass_mean"])
    sigma = float(run.get("diameter_mean", 1.0))
    gd = float(run["params"].get("shear_rate", 1.0) or 0.0)
    T = series["T"]
    _put(obs, "p0", stats.delta_method(lambda x: kinetic_theory.p0(n, m, x[0]), T))
    _put(obs, "eta0", stats.delta_method(lambda x: kinetic_theory.eta0(m, sigma, x[0]), T))

    def preds(Tm, ch):
        p0_ = kinetic_theory.p0(n, m, Tm)
        return (
            kinetic_theory.p_pred(e, nu, ch, p0_),
            kinetic_theory.s_pred_seed(e, nu, ch, kinetic_theory.eta0(m, sigma, Tm), gd),
            kinetic_theory.s_pred_2d(e, nu, ch, kinetic_theory.eta_boltzmann(m, sigma, Tm), gd),
        )

    for k, key in enumerate(("p_pred", "s_pred_seed", "s_pred_2d")):
        v, err_T = stats.delta_method(lambda x, k=k: float(preds(x[0], chi)[k]), T)
        h = 1e-6 * max(abs(chi), 1e-12)
        d_chi = (float(preds(T.mean(), chi + h)[k]) - float(preds(T.mean(), chi - h)[k])) / (2 * h)
        obs[key] = float(v)
        obs[key + "_err"] = _quad(err_T, d_chi * chi_err)


def _common(run, series, obs):
    p = run["params"]
    obs["mode"] = run["mode"]
    obs["e"] = float(p["e"])
    obs["nu"] = float(run["nu"])
    obs["dt"] = float(p["dt"])
    obs["n_grains"] = int(run["n_grains"])
    obs["steps"] = int(run["steps"])
    obs["steps_averaged"] = int(series["step"].size)
    obs["n"] = float(run["n_grains"]) / float(run["box"]) ** 2
    obs["wall_s"] = float(run.get("wall_s", math.nan))


def _equilibrium_obs(run, series, sampled, obs, dists, warnings=None):
    """Elastic equilibrium run: omega, chi (collisions), chi_virial, xi_el_corr (SPEC 4, 8)."""
    N = float(run["n_grains"])
    dt = float(run["params"]["dt"])
    n = obs["n"]
    sigma = float(run.get("diameter_mean", 1.0))
    m = float(run["mass_mean"])
    nu = float(run["nu"])
    obs["time"] = float(run["params"].get("time", math.nan) or math.nan)
    inv = _series_obs(series, obs)
    ncol = series["n_collisions"].astype(float)
    # omega = 2 * collisions per unit time / N: each collision involves two grains
    _put(obs, "omega", stats.mean_err(2.0 * ncol / (dt * N)))
    XT = np.column_stack([2.0 * ncol / (dt * N), series["T"]])
    _put(
        obs,
        "chi",
        stats.delta_method(
            lambda x: kinetic_theory.chi_from_collision_rate(x[0], x[1], n, sigma), XT
        ),
    )
    XP = np.column_stack([inv["p_s"], inv["p_kin"], series["T"]])
    _put(
        obs,
        "chi_virial",
        stats.delta_method(
            lambda x: kinetic_theory.chi_from_pressure(
                x[0], x[1], kinetic_theory.p0(n, m, x[2]), nu
            ),
            XP,
        ),
    )
    _put(obs, "p0", stats.delta_method(lambda x: kinetic_theory.p0(n, m, x[0]), series["T"]))
    obs["chi_henderson"] = float(kinetic_theory.henderson_chi(nu))
    _corr_estimates(sampled, obs, dists, "xi_el_corr", warnings)
    _cv_estimate(sampled, obs)
    _network_estimates(sampled, obs)
    _solver_obs(series, obs)


def _shear_obs(run, series, sampled, obs, dists, eq, warnings):
    p = run["params"]
    obs["strain"] = float(p.get("strain", math.nan) or math.nan)
    obs["strain_averaged"] = float(series["strain"][-1] - series["strain"][0])
    inv = _series_obs(series, obs, warnings)
    if eq is not None and math.isfinite(eq["chi"]):
        chi, chi_err, obs["chi_source"] = eq["chi"], eq["chi_err"], "equilibrium"
    else:
        chi, chi_err, obs["chi_source"] = (
            float(kinetic_theory.henderson_chi(obs["nu"])),
            0.0,
            "henderson",
        )
    obs["chi"], obs["chi_err"] = chi, chi_err
    _kinetic_predictions(series, obs, run, chi, chi_err)
    _cv_estimate(sampled, obs)
    obs["C_v_el"] = eq["C_v"] if eq is not None else math.nan
    obs["C_v_el_err"] = eq["C_v_err"] if eq is not None else math.nan
    _network_estimates(sampled, obs)
    _fabric_estimates(sampled, obs, dists)
    _corr_estimates(sampled, obs, dists, "xi_corr", warnings)
    # the elastic run's ell, for reference only: xi/xi_el = 1 + ell (docs/xi.md)
    obs["xi_el_corr"] = eq["xi_el_corr"] if eq is not None else math.nan
    obs["xi_el_corr_err"] = eq["xi_el_corr_err"] if eq is not None else math.nan
    obs["xi_ratio_corr"] = 1.0 + obs["xi_corr"]
    obs["xi_ratio_corr_err"] = obs["xi_corr_err"]
    obs["xi_ratio_corr_upper"] = obs["xi_corr_upper"]
    _lhs_estimates(inv, obs)
    _rhs_estimates(sampled, obs)
    _solver_obs(series, obs)


def reduce_cell(directory, equilibrium=None) -> tuple[dict, dict]:
    """Reduce the cell in ``directory`` (a ``granular simulate`` output).

    ``equilibrium``: directory of the reduced elastic equilibrium run at the same nu (its
    ``observables.json`` gives chi and xi_el); without it chi falls back to Henderson's
    formula and ``xi_ratio_corr`` is NaN. Returns ``(observables, distributions)``: flat dict
    of floats/ints/strings (SPEC 8 keys first) and a dict of numpy arrays for figures.
    Raises :class:`UserError` for missing, truncated or foreign inputs and unsupported modes.
    """
    directory = Path(directory)
    run = read_run(directory)
    mode = run["mode"]
    if mode not in ("shear", "equilibrium"):
        raise UserError(
            f"{str(directory)!r} is a {mode!r} run; reduce handles 'shear' and 'equilibrium' runs"
        )
    if mode == "equilibrium" and equilibrium is not None:
        raise UserError("--equilibrium applies to sheared cells only; this is an equilibrium run")
    if mode == "shear" and float(run["params"]["e"]) >= 1.0:
        raise UserError("a sheared run with e = 1 has no steady state; refusing to reduce it")
    eq = _equilibrium_inputs(equilibrium, float(run["nu"])) if equilibrium is not None else None
    tables = _open_tables(directory, run)
    paths = {k: directory / f"{k}.parquet" for k in tables}
    first = int(run["transient_steps"])
    start = int((run.get("continued_from") or {}).get("step", 0))  # > 0: a --continue run
    series = read_series(tables["series"], paths["series"], first, run["steps"], start)
    warnings: list[str] = []
    if (
        eq is not None
        and eq["n_grains"] is not None
        and int(eq["n_grains"]) != int(run["n_grains"])
    ):
        # chi and C_v_el depend on N a little; xi_ratio_corr does not use this run
        warnings.append(
            f"equilibrium run has N = {eq['n_grains']}, the cell N = {run['n_grains']}: "
            "chi and C_v_el come from a run of another size"
        )
    sampled = _sampled_sums(tables, paths, run, series, warnings)
    obs: dict = {}
    dists: dict = {}
    _common(run, series, obs)
    if mode == "shear":
        _shear_obs(run, series, sampled, obs, dists, eq, warnings)
    else:
        _equilibrium_obs(run, series, sampled, obs, dists, warnings)
    obs["sampled_steps_averaged"] = int(sampled["steps"].size)
    obs["warnings"] = "; ".join(list(run.get("warnings", [])) + warnings)
    keys, exact = (
        (SHEAR_KEYS, SHEAR_EXACT) if mode == "shear" else (EQUILIBRIUM_KEYS, EQUILIBRIUM_EXACT)
    )
    ordered = {}
    for k in keys:
        ordered[k] = obs.get(k, math.nan)
        if k not in exact:
            ordered[k + "_err"] = obs.get(k + "_err", math.nan)
    for k, v in obs.items():
        ordered.setdefault(k, v)
    return ordered, dists

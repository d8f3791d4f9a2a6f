"""The converged study (SPEC 7, issues 12 and 16): seeds, the dt -> 0 limit, and the tables
built from them.

A *run* is one ``granular simulate`` + ``granular reduce`` of a cell (e, nu) at a time step
dt with a random seed: a directory holding ``run.json`` and ``observables.json``. The study
runs every cell at three or more dt and the dense cells at several seeds (at the finest dt);
this module turns those runs into the limit dt -> 0, per (e, nu) and per observable of
:data:`FIT_OBSERVABLES`, in three steps.

1. **Error scale from the seeds.** The reduction's standard errors come from block averages
   of one run (SPEC 4); the study found them 1.5-2x too small (issue 12). Where a cell was
   run at k >= 2 seeds at one dt, the seeds' scatter measures the true error. For each
   observable the pooled Birge ratio over every such group,

       R^2 = sum_groups sum_i (x_i - xbar_w)^2 / s_i^2  /  sum_groups (k - 1),

   (xbar_w the inverse-variance weighted mean of the group, s_i the block errors) is 1 in
   expectation if the block errors are right. Every block error of that observable is then
   multiplied by ``scale = max(1, R)`` (:func:`error_scale`) -- the same factor for every
   run, since one run's blocking cannot know it, and never below 1 (a scatter smaller than
   the block errors is, with 2 dof per cell, most likely chance). Without multi-seed groups
   the scale is 1.

2. **Seeds of one (e, nu, dt)** (:func:`combine_seeds`). The value is the plain mean of the
   k seeds (equal weights: the runs have comparable lengths and their block errors are the
   quantity under suspicion). Its error is

       err = max( sd(x) / sqrt(k),  scale * sqrt(sum_i s_i^2) / k ),

   the larger of the seed-scatter standard error (k - 1 dof: with k = 3 it falls below a
   third of the truth in about 1 cell in 10) and the scaled block error of the mean. Each
   guards against the other's failure: a chance-small scatter, or block errors too small
   for a reason the pooled scale does not capture. With k = 1 it is ``scale * s``.

3. **Richardson extrapolation** (:func:`richardson`). Contact Dynamics resolves a collision
   up to |u_n| dt early, so its error is first order in dt: a weighted least-squares fit
   ``y(dt) = y0 + b dt`` (weights 1/err^2) over the dt of the cell; y0 is the limit, its
   error the fit's covariance (not rescaled by chi^2), and chi^2/dof (dof = n_dt - 2) the
   test of the first-order form. With three dt, dof = 1: chi^2/dof follows the chi^2_1
   distribution (p < 0.01 beyond 6.6). Where the first order is rejected a quadratic is
   needed, which three dt cannot test (it fits exactly): :func:`convergence_tables`
   reports the count, and ``richardson(..., order=2)`` is there for four dt or more.
   Two dt give the line through them (dof 0, chi2_dof NaN); one dt gives no limit (NaN).

Elastic equilibrium runs among the runs (``mode`` equilibrium: e = 1, no shear; config
``equilibrium_dt``, ``results/equilibrium_dt/nu={nu}/dt={dt}/``) are extrapolated the same
way for :data:`EQUILIBRIUM_FIT_OBSERVABLES` (chi from the collision rate, chi_virial from
the virial pressure, their ratio): the rows of e = 1 in ``convergence.csv`` (no sheared
cell has e = 1); they enter no other table.

Tables (``granular collect --runs ... --out-convergence ...``; lists in a CSV cell are
``;``-joined numbers, ``%.10g``, in increasing dt):

``convergence.csv``  (:data:`CONVERGENCE_COLUMNS`, exactly)
    one row per (e, nu, observable): ``dt_values`` (the dt that entered the fit),
    ``values`` (the seed-combined value at each), ``extrapolated``, ``extrapolated_err``,
    ``chi2_dof``.
``convergence_points.csv``  (:data:`POINT_COLUMNS`)
    one row per (e, nu, observable, dt): the seed combination (value, err and its two
    candidates, n_seeds, the scale), ``in_fit`` (the point entered the limit's fit; False
    where its error is no estimate, see :func:`richardson`), a single run's error, wall
    time per unit strain, the fit at that dt, the pull (value - fit)/err, and the bias
    value - extrapolated with its error (the point is one of the fit's inputs: var = err^2 +
    var(y0) - 2 c err^2, c the point's coefficient in y0).
``seed_consistency.csv``  (:data:`SEED_COLUMNS`)
    per observable: how often two seeds of one (e, nu, dt) differ by more than 2 and 3
    sigma, against the expected count, with the raw block errors and with the scaled ones.
``dt_bias.csv``  (:data:`BIAS_COLUMNS`; issue 16 item 2)
    for chosen cells and :data:`BIAS_OBSERVABLES`: relative bias at each dt against the
    limit, its error, the relative statistical error of one run at that dt, wall time per
    unit strain, and whether the bias is below that statistical error (the dt is enough).
``collapse_limit.csv``  (:data:`COLLAPSE_STAT_COLUMNS`)
    statistics of the collapse lhs against rhs, at dt -> 0 and at the finest dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from granular.contracts import ESTIMATORS, RHS_PARTS
from granular.errors import UserError
from granular.observables import stats
from granular.study.collect import collapse_table, read_observables
from granular.study.tables_io import column as _num
from granular.study.tables_io import load_json_object, nearest_cell, parse_cells

# Every observable a figure draws (stress figures, anisotropy, network, collapse with each
# estimator's closed-form rhs, speed vs error), and z_tau, z of the contacts that lasted
# TAU_LONG_LIVED (:func:`z_fixed_time`, from contacts.parquet's age column). Each is
# extrapolated on its own: a ratio of two extrapolations equals the extrapolation of the
# ratio to first order in dt.
FIT_OBSERVABLES = (
    "T", "chi", "p_s", "s_s", "sxx_s", "p_bc", "s_bc", "sxx_bc", "p_kin", "s_kin", "p0",
    "eta0", "p_pred", "s_pred_seed", "s_pred_2d", "C_v", "z", "Phi", "Psi", "a_c",
    "a_c_prime", "a_f", "a_f_prime", "z_tau", "xi_ratio_span", "xi_ratio_chem", "xi_ratio_corr",
    "lhs_p", "lhs_s", "lhs_xx", "rhs_p", "rhs_s", "rhs_xx",
    *(f"rhs_{part}_{est}" for est in ESTIMATORS for part in RHS_PARTS),
)  # fmt: skip
# the observables extrapolated from the elastic runs at several dt (config equilibrium_dt;
# rows e = 1 of convergence.csv, a restitution no sheared cell has): chi from the collision
# rate, chi from the virial pressure, and their ratio (error: the two relative errors in
# quadrature, an upper bound as both rise with the collision count of the same run)
EQUILIBRIUM_FIT_OBSERVABLES = ("chi", "chi_virial", "chi_virial_over_chi")
# the observables of the dt-bias table and figure (issue 16 item 2)
BIAS_OBSERVABLES = ("p_s", "s_s", "z", "lhs_p")

CONVERGENCE_COLUMNS = [
    "e", "nu", "observable", "dt_values", "values", "extrapolated", "extrapolated_err",
    "chi2_dof",
]  # fmt: skip
POINT_COLUMNS = [
    "e", "nu", "observable", "dt", "n_seeds", "in_fit", "value", "err", "err_seeds", "err_blocks",
    "error_scale", "err_one_run", "wall_per_strain", "fit", "pull", "bias", "bias_err",
]  # fmt: skip
SEED_COLUMNS = [
    "observable", "n_groups", "n_pairs", "birge_ratio", "error_scale",
    "n_gt2", "n_gt3", "n_gt2_scaled", "n_gt3_scaled", "expected_gt2", "expected_gt3",
]  # fmt: skip
BIAS_COLUMNS = [
    "e", "nu", "observable", "dt", "wall_per_strain", "value", "extrapolated", "rel_bias",
    "rel_bias_err", "rel_err_one_run", "enough",
]  # fmt: skip
COLLAPSE_STAT_COLUMNS = [
    "version", "part", "estimator", "n_cells", "n_shown", "frac_within_factor_2",
    "median_log10_lhs_over_rhs", "n_within_2sigma",
]  # fmt: skip

P_GT2 = math.erfc(2.0 / math.sqrt(2.0))  # P(|N(0,1)| > 2) = 0.0455
P_GT3 = math.erfc(3.0 / math.sqrt(2.0))  # P(|N(0,1)| > 3) = 0.0027
FIRST_ORDER_REJECT_P = 0.01  # chi^2 p-value below which the first-order fit is rejected
# a standard error at or below this fraction of |value| is no estimate (valid_errors)
ERR_ROUNDOFF = stats.ERR_ROUNDOFF


# ---------------------------------------------------------------- fits --------------------


@dataclass
class Fit:
    """A weighted polynomial fit y(dt) = sum_k beta_k dt^k, extrapolated to dt = 0.

    ``extrapolated`` = beta_0 and ``err`` its standard error (from the covariance, not
    rescaled by chi^2); ``slope`` = beta_1 (NaN for order 0); ``chi2`` and ``dof`` = n -
    order - 1 (``chi2_dof`` NaN when dof = 0); ``coef`` the weights c_i with beta_0 =
    sum_i c_i y_i over the points that entered (``used``), for the covariance of a point
    with the limit."""

    extrapolated: float
    err: float
    slope: float
    chi2: float
    dof: int
    coef: np.ndarray
    order: int
    higher: tuple = ()  # beta_2, beta_3, ... of a fit above first order
    # over the n inputs, the points that entered the fit (shape (n,)); None: no fit
    used: np.ndarray | None = None

    @property
    def chi2_dof(self) -> float:
        return self.chi2 / self.dof if self.dof > 0 else math.nan

    @property
    def p_value(self) -> float:
        """Probability of a chi^2 this large or larger if the model holds (NaN at dof 0)."""
        if self.dof <= 0 or not math.isfinite(self.chi2):
            return math.nan
        from scipy.stats import chi2

        return float(chi2.sf(self.chi2, self.dof))

    def __call__(self, dt) -> np.ndarray:
        """The fitted y at ``dt`` (NaN where the fit has no slope and dt != 0)."""
        dt = np.asarray(dt, float)
        if self.order == 0:
            return np.full(dt.shape, self.extrapolated)
        rest = sum(c * dt ** (k + 2) for k, c in enumerate(self.higher))
        return self.extrapolated + self.slope * dt + rest


_NAN_FIT = Fit(math.nan, math.nan, math.nan, math.nan, 0, np.zeros(0), 1)


def valid_errors(values, errs) -> np.ndarray:
    """Mask, shape (n,), of the standard errors that are estimates: finite and above
    :data:`ERR_ROUNDOFF` |value|. A block error at or below that is zero by construction,
    not by measurement: the estimator's influence series vanishes identically (every sampled
    step gives the same ratio, e.g. z = 1 where every long-lived contact is an isolated
    pair), up to round-off. It says nothing of the run-to-run spread."""
    x = np.asarray(values, float).ravel()
    s = np.asarray(errs, float).ravel()
    with np.errstate(invalid="ignore"):
        return np.isfinite(s) & (s > ERR_ROUNDOFF * np.nan_to_num(np.abs(x)))


def richardson(dt, y, err, order: int = 1) -> Fit:
    """Extrapolate y(dt) to dt = 0 by a weighted least-squares polynomial of ``order`` in dt.

    ``dt``, ``y``, ``err``: arrays of shape (n,), dt > 0. Points with a non-finite y are
    dropped. The fit is weighted by 1/err^2 over the points whose error is an estimate
    (:func:`valid_errors`); beta_0's error is sqrt(Cov_00) with Cov = (A^T W A)^-1 (A the
    Vandermonde matrix 1, dt, ...); chi^2 = sum ((y - fit)/err)^2. A point without a valid
    error (NaN, 0, or round-off) is left out while two or more points with valid errors
    remain: an unknown error is treated as an infinite one (weight 0), since any finite
    weight would invent its precision and a zero error would force the fit through it.
    ``Fit.used`` marks, over the n inputs, the points that entered. With fewer than two
    valid errors: identical y whose errors are all exactly 0 give that value with error 0
    (a quantity clipped to a bound at every dt, e.g. rhs = 0 where xi/xi_el <= 1); else
    the unweighted fit through every finite point with error NaN (a limit without an
    error: undetermined). Fewer points than order + 1: the fit drops to the highest order
    they allow (two points: the line through them; one: NaN, as a single dt says nothing of
    the limit)."""
    dt, y, err = (np.asarray(a, float).ravel() for a in (dt, y, err))
    if not dt.shape == y.shape == err.shape:
        raise ValueError("dt, y and err must have the same length")
    finite = np.isfinite(dt) & np.isfinite(y)
    valid = finite & valid_errors(y, err)
    weighted = int(valid.sum()) >= 2
    used = valid if weighted else finite
    dt, y, err = dt[used], y[used], err[used]
    n = len(y)
    if n < 2:
        return _NAN_FIT
    order = min(int(order), n - 1)
    if not weighted and np.all(y == y[0]) and np.all(err == 0.0):
        coef = np.zeros(n)
        coef[0] = 1.0
        return Fit(float(y[0]), 0.0, 0.0, math.nan, n - order - 1, coef, order, (), used)
    # Solved through the SVD of sqrt(W) A with dt in units of its largest value, which stays
    # well conditioned when the errors differ by many decades.
    scale = float(np.max(np.abs(dt))) or 1.0
    A = np.vander(dt / scale, order + 1, increasing=True)  # columns 1, dt, dt^2, ...
    sw = 1.0 / err if weighted else np.ones(n)
    U, S, Vt = np.linalg.svd(A * sw[:, None], full_matrices=False)
    keep = S > S[0] * 1e-14
    pinv = (Vt[keep].T / S[keep]) @ U[:, keep].T  # (order + 1, n): beta = pinv (sw y)
    beta = pinv @ (sw * y)
    cov = (Vt[keep].T / S[keep] ** 2) @ Vt[keep]
    coef = pinv[0] * sw
    resid = y - A @ beta
    dof = n - order - 1
    chi2 = float(np.sum((resid * sw) ** 2)) if weighted else math.nan
    e0 = math.sqrt(max(cov[0, 0], 0.0)) if weighted else math.nan
    beta = beta / scale ** np.arange(order + 1)
    higher = tuple(float(b) for b in beta[2:])
    return Fit(float(beta[0]), e0, float(beta[1]), chi2, dof, coef, order, higher, used)


# ---------------------------------------------------------------- seeds -------------------


@dataclass
class SeedMean:
    """Seeds of one (e, nu, dt) combined (module docstring, step 2)."""

    value: float
    err: float
    err_seeds: float  # sd / sqrt(k), NaN for k = 1
    err_blocks: float  # scale * sqrt(sum s_i^2) / k
    n: int


def combine_seeds(values, errs, scale: float = 1.0) -> SeedMean:
    """Mean of k seeds' values with error max(seed-scatter SE, scaled block SE of the mean).

    ``values``, ``errs``: shape (k,), the runs' values and block standard errors; non-finite
    values are dropped; an error that is no estimate (:func:`valid_errors`: NaN, 0 or
    round-off) makes the block term NaN, and the seed term alone is used. ``scale``
    multiplies the block errors (see :func:`error_scale`). Neither term valid: error 0 if
    the seeds agree exactly and every block error is exactly 0 (a quantity clipped to a
    bound), else NaN (unknown)."""
    x = np.asarray(values, float).ravel()
    s = np.asarray(errs, float).ravel()
    ok = np.isfinite(x)
    x, s = x[ok], s[ok]
    k = len(x)
    if k == 0:
        return SeedMean(math.nan, math.nan, math.nan, math.nan, 0)
    mean = float(np.mean(x))
    seed_se = float(np.std(x, ddof=1) / math.sqrt(k)) if k >= 2 else math.nan
    block_ok = bool(np.all(valid_errors(x, s)))
    block_se = float(scale * math.sqrt(np.sum(s**2)) / k) if block_ok else math.nan
    cands = [v for v in (seed_se, block_se) if valid_errors([mean], [v])[0]]
    if cands:
        err = max(cands)
    elif np.all(s == 0.0) and np.all(x == x[0]):
        err = 0.0
    else:
        err = math.nan
    return SeedMean(mean, err, seed_se, block_se, k)


def pair_pulls(values, errs) -> np.ndarray:
    """(x_i - x_j) / sqrt(s_i^2 + s_j^2) for every pair i < j of one group, shape
    (k (k - 1) / 2,); pairs with a non-finite value or error, or zero combined error, are
    left out, as are pairs where either error is no estimate (:func:`valid_errors`)."""
    x = np.asarray(values, float).ravel()
    s = np.asarray(errs, float).ravel()
    good = np.isfinite(x) & valid_errors(x, s)
    out = []
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            den = math.hypot(s[i], s[j])
            if good[i] and good[j] and den > 0:
                out.append((x[i] - x[j]) / den)
    return np.asarray(out, float)


def birge(groups) -> tuple[float, int]:
    """Pooled chi^2 / dof of the groups' scatter about their weighted means, and the dof.

    ``groups``: iterable of (values, errs), each of shape (k,); groups with fewer than two
    usable points (finite value, an error that is an estimate: :func:`valid_errors`) add
    nothing (one round-off error, 1e-10, would otherwise set the ratio to 1e8). Returns
    (NaN, 0) without any usable group. Expectation 1 when the errors are the true standard
    deviations."""
    chi2, dof = 0.0, 0
    for values, errs in groups:
        x = np.asarray(values, float).ravel()
        s = np.asarray(errs, float).ravel()
        ok = np.isfinite(x) & valid_errors(x, s)
        x, s = x[ok], s[ok]
        if len(x) < 2:
            continue
        w = 1.0 / s**2
        mean = np.sum(w * x) / np.sum(w)
        chi2 += float(np.sum(w * (x - mean) ** 2))
        dof += len(x) - 1
    return (chi2 / dof if dof else math.nan), dof


def error_scale(groups) -> float:
    """The factor applied to every block error: max(1, sqrt(Birge ratio)); 1 without
    multi-seed groups."""
    r2, dof = birge(groups)
    return max(1.0, math.sqrt(r2)) if dof else 1.0


# ---------------------------------------------------------------- long-lived at fixed time --

TAU_LONG_LIVED = 0.01  # [1/gamma_dot]: a contact is long-lived once it has lasted this long


def min_age(tau: float, dt: float) -> int:
    """Least contact ``age`` (consecutive steps with P > 0, this one included) of a contact
    that has lasted at least ``tau``: (age - 1) dt >= tau, i.e. 1 + ceil(tau / dt). At
    tau = dt it is 2, the reduction's ``persistent`` (P > 0 at this step and the last)."""
    return 1 + int(math.ceil(float(tau) / float(dt) - 1e-9))


def z_fixed_time(contacts: dict, n_grains: int, dt: float, tau: float = TAU_LONG_LIVED):
    """z of the network of contacts that have lasted at least ``tau`` (SPEC 4's z with the
    dt-independent definition of issue 12: long-lived = persisted for a fixed time, not for
    one step): per sampled step the graph of grains joined by contacts of ``age`` >=
    :func:`min_age`, z = (sum of degrees) / (grains of degree >= 1) as a ratio of the
    steps' mean sums, its error by the delta method with block averaging
    (:func:`granular.observables.stats.delta_method`).

    ``contacts``: columns ``step, i, j, nx, ny, age`` (arrays of one length, rows grouped by
    step, as contacts.parquet holds them); the sampled steps are those with a contact.
    Returns ``(z, z_err)``; z NaN when no step has such a contact. z_err is NaN (no
    estimate, not 0) where the block error is zero by construction: fewer than
    :data:`granular.observables.stats.MIN_CONTRIBUTING_STEPS` steps hold a long-lived
    contact (the reduction's rule for its network ratios), or every such step has the same
    z (z = 1: only isolated pairs lasted tau), when the influence series vanishes."""
    from granular.observables import network

    step = np.asarray(contacts["step"], np.int64)
    if step.size == 0:
        return math.nan, math.nan
    starts = np.flatnonzero(np.r_[True, step[1:] != step[:-1]])
    ptr = np.r_[starts, step.size].astype(np.int64)
    use = np.asarray(contacts["age"]) >= min_age(tau, dt)
    X = network.network_step_stats(ptr, contacts["i"], contacts["j"], contacts["nx"],
                                   contacts["ny"], use, int(n_grains))  # fmt: skip
    z, err = stats.delta_method(lambda m: network.network_observables(m)["z"], X)
    names = network.NETWORK_STAT_NAMES
    deg, n1 = X[:, names.index("deg_sum")], X[:, names.index("n_deg1")]
    has = n1 > 0
    per_step = deg[has] / n1[has]
    if per_step.size and np.ptp(per_step) <= ERR_ROUNDOFF * abs(z):
        err = 0.0  # the same z at every step: the influence series vanishes identically
    return z, stats.estimated_error(z, err, int(has.sum()))


# ---------------------------------------------------------------- reading runs -------------


def _z_tau(d: Path, row: dict, run: dict) -> tuple[float, float]:
    """:func:`z_fixed_time` of run ``d`` (NaN without contacts.parquet or its ``age``)."""
    path = d / "contacts.parquet"
    if not path.is_file():
        return math.nan, math.nan
    import pyarrow.parquet as pq

    if "age" not in pq.read_schema(path).names:
        return math.nan, math.nan
    from granular.tables import read_columns

    c = read_columns(path, "contacts", ["step", "i", "j", "nx", "ny", "age"])
    n = int(run.get("n_grains", row.get("n_grains", 0)) or 0)
    return z_fixed_time(c, n, float(row["dt"])) if n > 0 else (math.nan, math.nan)


def read_runs(dirs) -> pd.DataFrame:
    """One row per run directory (``run.json`` + ``observables.json``): e, nu, dt, seed,
    wall_per_strain (wall_s over the strain run [s]), ``z_tau`` and ``z_tau_err``
    (:func:`z_fixed_time`; NaN without an ``age`` column), every scalar of observables.json, the
    closed-form rhs of every xi estimator (``rhs_<part>_<est>`` and ``_err``, from
    :func:`granular.study.collect.collapse_table`), and ``path``.

    Raises :class:`UserError` naming a directory without either file."""
    rows = []
    for d in map(Path, dirs):
        obs_path, run_path = d / "observables.json", d / "run.json"
        for f in (obs_path, run_path):
            if not f.is_file():
                raise UserError(f"run {str(d)!r} has no {f.name}")
        row = read_observables(obs_path)
        run = load_json_object(run_path)
        params = run.get("params", {}) if isinstance(run.get("params"), dict) else {}
        # the cell's nominal (e, nu, dt), as run, to 12 digits: runs of one cell group
        # together whatever nu the packer reached or observables.json rounds to
        for k in ("e", "nu", "dt"):
            v = params.get(k, row.get(k))
            try:
                row[k] = float(f"{float(v):.12g}")
            except (TypeError, ValueError):
                raise UserError(f"run {str(d)!r} does not say its {k}") from None
        row["seed"] = int(params.get("seed", 0))
        if row.get("mode") == "equilibrium":
            # an elastic run of the time-step series: chi, chi_virial and their ratio
            row.update(_chi_ratio(row))
            rows.append(row)
            continue
        steps = float(run.get("steps", math.nan))
        strain = steps * float(row["dt"]) * float(params.get("shear_rate", 1.0))
        wall = float(run.get("wall_s", math.nan))
        row["wall_per_strain"] = wall / strain if strain > 0 else math.nan
        # z with the dt-independent long-lived definition, where the tables have the age
        row["z_tau"], row["z_tau_err"] = _z_tau(d, row, run)
        rows.append(row)
    if not rows:
        raise UserError("no runs given")
    df = pd.DataFrame(rows)
    if "mode" not in df.columns:
        df["mode"] = "shear"
    # the reduction's rhs per estimator where it wrote them, else collect's recomputation
    rhs = collapse_table(df)
    for part in RHS_PARTS:
        for est in ESTIMATORS:
            for c in (f"rhs_{part}_{est}", f"rhs_{part}_{est}_err"):
                df[c] = rhs[c].to_numpy()
    return df


def _chi_ratio(row: dict) -> dict:
    """chi_virial / chi of an elastic run and its error (relative errors in quadrature)."""
    try:
        cv, cc = float(row["chi_virial"]), float(row["chi"])
        ev, ec = float(row["chi_virial_err"]), float(row["chi_err"])
    except (KeyError, TypeError, ValueError):
        return {"chi_virial_over_chi": math.nan, "chi_virial_over_chi_err": math.nan}
    r = cv / cc if cc else math.nan
    return {
        "chi_virial_over_chi": r,
        "chi_virial_over_chi_err": abs(r) * math.hypot(ev / cv, ec / cc) if cv and cc else math.nan,
    }


def is_equilibrium(runs: pd.DataFrame) -> np.ndarray:
    """Mask of the elastic equilibrium runs (``mode`` = equilibrium) among ``runs``."""
    if "mode" not in runs.columns:
        return np.zeros(len(runs), bool)
    return (runs["mode"] == "equilibrium").to_numpy()


# ---------------------------------------------------------------- tables ------------------


def _mean(x: np.ndarray) -> float:
    """Mean of the finite entries (NaN if none, without numpy's warning)."""
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if len(x) else math.nan


def _join(xs) -> str:
    return ";".join(f"{float(x):.10g}" for x in xs)


def split_list(text) -> np.ndarray:
    """A ``;``-joined list cell of convergence.csv back to a float array (empty -> shape (0,))."""
    if text is None or (isinstance(text, float) and math.isnan(text)) or str(text) == "":
        return np.zeros(0)
    return np.array([float(v) for v in str(text).split(";")])


def _groups(runs: pd.DataFrame, key: str):
    """(values, block errors) of each (e, nu, dt) with two or more runs."""
    for _, sub in runs.groupby(["e", "nu", "dt"]):
        if len(sub) >= 2:
            yield _num(sub, key), _num(sub, f"{key}_err")


def error_scales(runs: pd.DataFrame, observables=FIT_OBSERVABLES) -> dict[str, float]:
    """:func:`error_scale` of every observable from the multi-seed groups of ``runs``."""
    return {k: error_scale(_groups(runs, k)) for k in observables}


def convergence_tables(
    runs: pd.DataFrame, observables=FIT_OBSERVABLES, eq_observables=EQUILIBRIUM_FIT_OBSERVABLES
):
    """(convergence, points) tables of the runs (module docstring; columns
    :data:`CONVERGENCE_COLUMNS`, :data:`POINT_COLUMNS`), rows sorted by e, nu, observable
    (and dt). An observable absent from every run is skipped. Elastic equilibrium runs
    (:func:`is_equilibrium`) give ``eq_observables`` only, in convergence rows of e = 1;
    the points table holds the sheared runs only (its readers pick cells by nearest e)."""
    eq = is_equilibrium(runs)
    conv, points = _convergence_rows(runs[~eq], observables)
    if eq.any():
        conv_eq, _ = _convergence_rows(runs[eq], eq_observables)
        conv = pd.concat([conv, conv_eq], ignore_index=True) if len(conv) else conv_eq
    return conv, points


def _convergence_rows(runs: pd.DataFrame, observables):
    observables = [k for k in observables if k in runs.columns]
    scales = error_scales(runs, observables)
    conv, points = [], []
    for (e, nu), cell in runs.groupby(["e", "nu"]):
        for key in observables:
            pts = []
            for dt, sub in cell.groupby("dt"):
                m = combine_seeds(_num(sub, key), _num(sub, f"{key}_err"), scales[key])
                raw = _num(sub, f"{key}_err").copy()
                raw[~valid_errors(_num(sub, key), raw)] = math.nan
                one = scales[key] * _mean(raw)
                wall = _mean(_num(sub, "wall_per_strain"))
                pts.append((float(dt), m, float(one), float(wall)))
            dts = np.array([p[0] for p in pts])
            ys = np.array([p[1].value for p in pts])
            es = np.array([p[1].err for p in pts])
            fit = richardson(dts, ys, es)
            used = fit.used if fit.used is not None else np.isfinite(ys)
            conv.append({
                "e": e, "nu": nu, "observable": key,
                "dt_values": _join(dts[used]), "values": _join(ys[used]),
                "extrapolated": fit.extrapolated, "extrapolated_err": fit.err,
                "chi2_dof": fit.chi2_dof,
            })  # fmt: skip
            coef = np.zeros(len(pts))
            if fit.coef.size:
                coef[used] = fit.coef
            for i, (dt, m, one, wall) in enumerate(pts):
                fv = float(fit(dt)) if math.isfinite(fit.extrapolated) else math.nan
                var_b = m.err**2 + fit.err**2 - 2 * coef[i] * m.err**2
                points.append({
                    "e": e, "nu": nu, "observable": key, "dt": dt, "n_seeds": m.n,
                    "in_fit": bool(used[i]) and math.isfinite(fit.extrapolated),
                    "value": m.value, "err": m.err, "err_seeds": m.err_seeds,
                    "err_blocks": m.err_blocks, "error_scale": scales[key],
                    "err_one_run": one, "wall_per_strain": wall, "fit": fv,
                    "pull": (m.value - fv) / m.err if m.err > 0 else math.nan,
                    "bias": m.value - fit.extrapolated,
                    "bias_err": math.sqrt(var_b) if var_b >= 0 else math.nan,
                })  # fmt: skip
    conv_df = pd.DataFrame(conv, columns=CONVERGENCE_COLUMNS)
    pts_df = pd.DataFrame(points, columns=POINT_COLUMNS)
    return conv_df, pts_df


def first_order_rejected(conv: pd.DataFrame, p: float = FIRST_ORDER_REJECT_P) -> pd.DataFrame:
    """Rows of convergence.csv whose first-order fit has a chi^2 p-value below ``p``
    (dof = number of dt - 2): there the data ask for a higher order."""
    from scipy.stats import chi2

    keep = []
    for row in conv.to_dict("records"):
        dof = len(split_list(row["dt_values"])) - 2
        c = float(row["chi2_dof"])
        keep.append(dof > 0 and math.isfinite(c) and chi2.sf(c * dof, dof) < p)
    return conv[np.array(keep, bool)] if len(conv) else conv


def seed_consistency_table(runs: pd.DataFrame, observables=FIT_OBSERVABLES) -> pd.DataFrame:
    """Per observable: pairs of seeds of one (e, nu, dt) that differ by more than 2 and 3
    sigma, with the block errors as reduced (``n_gt2``, ``n_gt3``) and scaled by
    :func:`error_scale` (``_scaled``), against the expected counts n_pairs P(|N| > 2) and
    n_pairs P(|N| > 3) of correct Gaussian errors (pairs of one group share a run, so the
    counts are not independent, but their expectation is still this)."""
    rows = []
    for key in observables:
        if key not in runs.columns:
            continue
        groups = list(_groups(runs, key))
        pulls = [pair_pulls(x, s) for x, s in groups]
        z = np.abs(np.concatenate(pulls)) if pulls else np.zeros(0)
        r2, _ = birge(groups)
        scale = error_scale(groups)
        rows.append({
            "observable": key, "n_groups": len(groups), "n_pairs": len(z),
            "birge_ratio": math.sqrt(r2) if math.isfinite(r2) else math.nan,
            "error_scale": scale, "n_gt2": int(np.sum(z > 2)), "n_gt3": int(np.sum(z > 3)),
            "n_gt2_scaled": int(np.sum(z / scale > 2)),
            "n_gt3_scaled": int(np.sum(z / scale > 3)),
            "expected_gt2": len(z) * P_GT2, "expected_gt3": len(z) * P_GT3,
        })  # fmt: skip
    return pd.DataFrame(rows, columns=SEED_COLUMNS)


def dt_bias_table(points: pd.DataFrame, cells=None, observables=BIAS_OBSERVABLES) -> pd.DataFrame:
    """The dt part of speed against error (issue 16 item 2): for each cell (e, nu) of
    ``cells`` (all when None; the nearest grid cell of each requested one) and observable,
    one row per dt: the relative bias (value - limit)/|limit| and its error, the relative
    error of one run at that dt (what a default, single-seed run can resolve), wall time per
    unit strain, and ``enough`` = |rel_bias| < rel_err_one_run."""
    if points.empty:
        return pd.DataFrame(columns=BIAS_COLUMNS)
    have = points[["e", "nu"]].drop_duplicates().to_numpy(float)
    if cells is None:
        chosen = [tuple(c) for c in have]
    else:
        chosen = []
        for e, nu in cells:
            c = nearest_cell(have, e, nu)
            if c not in chosen:
                chosen.append(c)
    rows = []
    for e, nu in chosen:
        cell = points[np.isclose(points["e"], e) & np.isclose(points["nu"], nu)]
        for key in observables:
            sub = cell[cell["observable"] == key].sort_values("dt")
            for r in sub.to_dict("records"):
                lim = r["value"] - r["bias"]
                den = abs(lim) if lim else math.nan
                rb, rbe = r["bias"] / den, r["bias_err"] / den
                one = r["err_one_run"] / den
                rows.append({
                    "e": e, "nu": nu, "observable": key, "dt": r["dt"],
                    "wall_per_strain": r["wall_per_strain"], "value": r["value"],
                    "extrapolated": lim, "rel_bias": rb, "rel_bias_err": rbe,
                    "rel_err_one_run": one,
                    "enough": bool(math.isfinite(rb) and abs(rb) < one),
                })  # fmt: skip
    return pd.DataFrame(rows, columns=BIAS_COLUMNS)


def limit_and_finest(conv: pd.DataFrame, points: pd.DataFrame, keys) -> dict[str, pd.DataFrame]:
    """Wide tables, one row per (e, nu), columns ``<key>`` and ``<key>_err`` for ``keys``:
    ``"dt -> 0"`` from the extrapolation, ``"finest dt"`` from the seed-combined points at
    each cell's smallest dt (with a ``dt`` column)."""
    lim = conv[conv["observable"].isin(keys)]
    a = lim.pivot_table(index=["e", "nu"], columns="observable", values="extrapolated")
    ae = lim.pivot_table(index=["e", "nu"], columns="observable", values="extrapolated_err")
    pts = points[points["observable"].isin(keys)]
    if len(pts):
        fine = pts.loc[pts.groupby(["e", "nu", "observable"])["dt"].idxmin()]
    else:
        fine = pts
    b = fine.pivot_table(index=["e", "nu"], columns="observable", values="value")
    be = fine.pivot_table(index=["e", "nu"], columns="observable", values="err")
    out = {}
    for name, v, ve in (("dt -> 0", a, ae), ("finest dt", b, be)):
        v.columns.name = ve.columns.name = None
        df = pd.concat([v, ve.add_suffix("_err")], axis=1).reset_index() if len(v) else v
        for k in keys:
            for c in (k, f"{k}_err"):
                if c not in df.columns:
                    df[c] = np.nan
        out[name] = df
    if len(fine):
        dts = fine.groupby(["e", "nu"])["dt"].min().reset_index()
        out["finest dt"] = out["finest dt"].merge(dts, on=["e", "nu"], how="left")
    return out


def collapse_statistics(conv: pd.DataFrame, points: pd.DataFrame, estimator: str) -> pd.DataFrame:
    """Statistics of the collapse (SPEC 6) at dt -> 0 and at the finest dt, per part (p, s,
    xx), lhs against the closed-form rhs of ``estimator``: cells with both finite, shown
    (both > 0, the log plot), fraction of the shown within a factor 2, median of
    log10(lhs/rhs) over the shown, and cells whose lhs - rhs is within 2 combined sigma."""
    if estimator not in ESTIMATORS:
        raise UserError(f"xi estimator {estimator!r} is not one of {', '.join(ESTIMATORS)}")
    keys = [f"lhs_{p}" for p in RHS_PARTS] + [f"rhs_{p}_{estimator}" for p in RHS_PARTS]
    rows = []
    for version, df in limit_and_finest(conv, points, keys).items():
        for part in RHS_PARTS:
            lhs, le = _num(df, f"lhs_{part}"), _num(df, f"lhs_{part}_err")
            rhs, re_ = _num(df, f"rhs_{part}_{estimator}"), _num(df, f"rhs_{part}_{estimator}_err")
            fin = np.isfinite(lhs) & np.isfinite(rhs)
            pos = fin & (lhs > 0) & (rhs > 0)
            ratio = np.log10(lhs[pos] / rhs[pos]) if pos.any() else np.zeros(0)
            sig = np.hypot(np.nan_to_num(le), np.nan_to_num(re_))
            rows.append({
                "version": version, "part": part, "estimator": estimator,
                "n_cells": int(fin.sum()), "n_shown": int(pos.sum()),
                "frac_within_factor_2": float(np.mean(np.abs(ratio) < math.log10(2)))
                if len(ratio) else math.nan,
                "median_log10_lhs_over_rhs": float(np.median(ratio)) if len(ratio) else math.nan,
                "n_within_2sigma": int(np.sum(fin & (np.abs(lhs - rhs) <= 2 * sig))),
            })  # fmt: skip
    return pd.DataFrame(rows, columns=COLLAPSE_STAT_COLUMNS)


# ---------------------------------------------------------------- the command --------------


def write_convergence_tables(args) -> None:
    """``granular collect --runs RUN... --out-convergence CSV [...]``: read the runs, write
    every table asked for (module docstring), print a summary (the scales, the first-order
    fits the data reject). Every input is read and checked before anything is written."""
    from granular.study.collect import write_csv

    if not args.out_convergence:
        raise UserError("--runs needs --out-convergence CSV")
    cells = parse_cells(args.dt_bias_cells, "--dt-bias-cells") if args.dt_bias_cells else None
    runs = read_runs(args.runs)
    conv, pts = convergence_tables(runs)
    eq = is_equilibrium(runs)
    tables = [(args.out_convergence, conv)]
    if args.out_convergence_points:
        tables.append((args.out_convergence_points, pts))
    if args.out_seed_consistency:
        tables.append((args.out_seed_consistency, seed_consistency_table(runs[~eq])))
    if args.out_dt_bias:
        tables.append((args.out_dt_bias, dt_bias_table(pts, cells)))
    if args.out_collapse_limit:
        tables.append((args.out_collapse_limit, collapse_statistics(conv, pts, args.xi_estimator)))
    for path, df in tables:
        write_csv(df, path)
        print(f"{path}: {len(df)} rows")
    sheared = runs[~eq]
    n_cells = len(sheared.groupby(["e", "nu"]))
    multi = sum(len(s) >= 2 for _, s in sheared.groupby(["e", "nu", "dt"]))
    print(f"{len(sheared)} runs, {n_cells} cells, {multi} (e, nu, dt) with several seeds")
    if eq.any():
        r = conv[(conv["e"] == 1.0) & (conv["observable"] == "chi_virial_over_chi")]
        print(f"{int(eq.sum())} elastic runs at several dt; chi_virial / chi at dt -> 0: "
              + ", ".join(f"nu {x.nu:g}: {x.extrapolated:.4f} +- {x.extrapolated_err:.4f}"
                          for x in r.itertuples()))  # fmt: skip
    scales = pts.drop_duplicates("observable").set_index("observable")["error_scale"]
    big = scales[scales > 1.0].sort_values(ascending=False)
    if len(big):
        print("block errors scaled by the seeds' scatter: "
              + ", ".join(f"{k} x{v:.2f}" for k, v in big.head(8).items()))  # fmt: skip
    lim, err = conv["extrapolated"].to_numpy(float), conv["extrapolated_err"].to_numpy(float)
    bare = conv[np.isfinite(lim) & ~np.isfinite(err)]
    left = pts[~pts["in_fit"].astype(bool) & np.isfinite(pts["value"].to_numpy(float))]
    print(f"{len(left)} (e, nu, dt) points left out of their fit (no valid error); "
          f"{len(bare)} of {int(np.isfinite(lim).sum())} limits without an error"
          + (" (" + ", ".join(f"{k} {v}" for k, v in
                               bare["observable"].value_counts().head(6).items()) + ")"
             if len(bare) else ""))  # fmt: skip
    bad = first_order_rejected(conv)
    fitted = int(np.sum([len(split_list(x)) >= 3 for x in conv["dt_values"]]))
    print(
        f"first-order dt fits rejected (chi^2 p < {FIRST_ORDER_REJECT_P:g}): {len(bad)} of "
        f"{fitted} with >= 3 dt; there a quadratic would be needed, which needs >= 4 dt"
    )

"""Contact-force distribution and the spatial correlation of grain forces (SPEC section 4,
xi (c); definitions fixed in advance in docs/xi.md, issue 11).

* ``P(f)``: histogram of ``f = F / <F>`` over all contacts with P > 0 of the sampled steps
  (``<F>`` the mean over the same contacts); density normalised over all contacts (the
  fraction beyond the last edge is returned separately).
* Grain force ``f_i = sum_j |F_ij|`` over the contacts of grain i at that step (a scalar sum
  of magnitudes: the vector sum is the grain's momentum change per step and vanishes for a
  grain squeezed in a chain, which is exactly where forces are large). Grains without a
  contact have ``f_i = 0`` and are included.
* Fluctuations about each step's own mean, ``df_i = f_i - mean_g f_g(t)``.
* Shells of the reduced distance ``rho = r_ij / sigma_ij`` (``sigma_ij = (d_i + d_j)/2``,
  Lees-Edwards minimum image), unit width, centred on integers: shell k holds
  ``k - 1/2 <= rho < k + 1/2`` (no edge at contact, rho = 1). :func:`shell_edges` also makes
  shifted or narrower shells, for the robustness tests.
* ``C_k = <A_k> / (<n_k> <V> / N) + 1/(N - 1)`` with the per-step sums ``A_k = sum over pairs
  in shell k of df_i df_j``, ``n_k`` their number, ``V = sum_i df_i^2``: the last term is the
  finite-N sum rule (``sum_i df_i = 0`` makes the all-pairs mean of ``df_i df_j`` exactly
  ``-<df^2>/(N-1)``), so an uncorrelated field gives ``C_k = 0``.
* Errors: delta method, each influence series in contiguous time blocks of the project's one
  blocking rule (granular.observables.stats), at least :data:`N_BLOCKS` of them
  (:func:`corr_errors`).
* The length ``ell`` (:class:`EllResult`): unweighted fit of ``ln C_k = a - rho_k / ell``
  over the shells of the fixed window ``1.5 <= rho < 5.5`` up to ``k*``, the last of the
  contiguous run with ``C_k > 3 sigma_k``; an upper bound when fewer than 3 shells qualify.
  ``xi/xi_el = 1 + ell`` (ell in units of sigma_ij).

All in units of the mean diameter (lengths) and m gamma_dot^2 d (forces).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from granular.observables import stats

# largest reduced distance of any shell: shells 1..6, one beyond the fit window (rho < 5.5),
# so that the pair sums visit only what ell reads (10.5 before issue 10; docs/xi.md)
K_MAX_RHO = 6.5
N_BLOCKS = stats.MIN_BLOCKS  # fewest contiguous time blocks of every corr error
FIT_LOWER_EDGE = 1.5  # fitted shells lie entirely beyond the contact shell [0.5, 1.5)
FIT_UPPER_EDGE = 5.5  # ... and entirely below rho = 5.5: a window fixed in rho (docs/xi.md)
SIGNIFICANCE = 3.0  # a shell qualifies while C_k > 3 sigma_k
MIN_FIT_SHELLS = 3  # fewer qualifying shells: an upper bound


def grain_forces(i, j, force, n_grains) -> np.ndarray:
    """``f_g = sum over contacts touching g of |F|`` for one step; shape ``(n_grains,)``."""
    w = np.abs(np.asarray(force, dtype=float))
    return np.bincount(np.asarray(i), weights=w, minlength=n_grains) + np.bincount(
        np.asarray(j), weights=w, minlength=n_grains
    )


def force_bins(f_max: float = 8.0, n_bins: int = 80) -> np.ndarray:
    """Bin edges of ``F / <F>`` for P(f)."""
    return np.linspace(0.0, f_max, n_bins + 1)


def force_histogram(force, f_mean, edges) -> tuple[np.ndarray, int]:
    """Counts of ``F / f_mean`` in ``edges`` and the number beyond the last edge."""
    x = np.asarray(force, dtype=float) / f_mean
    counts, _ = np.histogram(x, bins=edges)
    return counts.astype(float), int(np.count_nonzero(x >= edges[-1]))


def force_density(edges, counts, overflow=0) -> np.ndarray:
    """P(f) density from counts (normalised over all contacts, overflow included)."""
    counts = np.asarray(counts, dtype=float)
    total = counts.sum() + overflow
    return counts / (total * np.diff(edges)) if total > 0 else np.full(counts.size, math.nan)


# ----------------------------------------------------------------------------- shells


def shell_edges(
    box: float, d_max: float = 1.0, width: float = 1.0, offset: float = 0.0, rho_max=None
) -> np.ndarray:
    """Edges of the reduced-distance shells: shell k (k = 1, 2, ...) is
    ``[offset + width (k - 1/2), offset + width (k + 1/2))``, centred on ``offset + width k``.

    The standard shells (docs/xi.md) are ``width = 1, offset = 0``: unit width, centred on
    integers. The last edge is at most ``min(L / (2 d_max), rho_max)`` (``rho_max`` default
    :data:`K_MAX_RHO`): a pair with ``rho`` below ``L / (2 d_max)`` is at ``r < L/2``, where
    the minimum image is complete. Returns a 1-D array of ``n_shells + 1`` edges (possibly
    only one edge, i.e. no shell, for a tiny box).
    """
    top = min(0.5 * box / d_max, K_MAX_RHO if rho_max is None else rho_max)
    first = offset + 0.5 * width
    n = max(0, int(math.floor((top - first) / width + 1e-12)))
    return first + width * np.arange(n + 1)


def shell_centres(edges) -> np.ndarray:
    edges = np.asarray(edges, dtype=float)
    return 0.5 * (edges[:-1] + edges[1:])


@nb.njit(cache=True, inline="always")
def _add_pair(a, b, x, y, df, d, dlt, box, half2, e0, width, nsh, row):
    dy = y[b] - y[a]
    k = math.floor(dy / box + 0.5)
    dy -= k * box
    dx = x[b] - x[a] - k * dlt  # Lees-Edwards: the image across y shifts by k delta
    dx -= box * math.floor(dx / box + 0.5)
    r2 = dx * dx + dy * dy
    if r2 < half2:
        q = math.floor((math.sqrt(r2) / (0.5 * (d[a] + d[b])) - e0) / width)
        if q >= 0 and q < nsh:
            row[q] += df[a] * df[b]
            row[nsh + q] += 1.0


# cells of the pair sums are >= rcut / CELL_SPLIT wide: finer cells fit the disc of radius
# rcut more closely (fewer pairs beyond rcut to test) but cut the runs of grains in memory
# shorter; 3 was the fastest of 2..6 on the study's dense and dilute runs (N = 1000)
CELL_SPLIT = 3


@nb.njit(cache=True, inline="always", error_model="numpy")
def _run_sums(
    lo, hi, xs, ys, ds, dfs, xsh, ysh, da, dfa, box, inv_box, rc2, e0, width, nsh, row, qb
):
    """Add the pairs of grain a (at ``(xsh, ysh)``, the image of a seen by this run; diameter
    ``da``, fluctuation ``dfa``) with the grains ``lo:hi`` of the cell-ordered arrays to
    ``row`` (:func:`_shell_sums`' columns). Two passes: the first, free of branches and of
    writes to ``row``, is vectorised (the numpy error model lets the division vectorise);
    ``qb`` holds its shell index (-1: outside every shell) for the second, the scatter."""
    xv = xs[lo:hi]
    yv = ys[lo:hi]
    dv = ds[lo:hi]
    for k in range(hi - lo):
        dy = yv[k] - ysh
        dx = xv[k] - xsh
        # |dx| near L/2 only for pairs beyond rcut (<= L/2): multiplying by 1/L instead of
        # dividing changes no wrap that matters
        dx -= box * math.floor(dx * inv_box + 0.5)
        r2 = dx * dx + dy * dy
        rho = math.sqrt(r2) / (0.5 * (da + dv[k]))
        qf = (rho - e0) / width
        qb[k] = qf if (r2 < rc2) & (rho >= e0) & (qf < nsh) else -1.0
    for k in range(hi - lo):
        if qb[k] >= 0.0:
            q = int(qb[k])
            row[q] += dfa * dfs[lo + k]
            row[nsh + q] += 1.0


@nb.njit(cache=True, error_model="numpy")
def _shell_sums(X, Y, DF, D, deltas, box, e0, width, nsh, rcut, use_cells, out):
    """Per step: ``out[t, q] += df_a df_b``, ``out[t, nsh + q] += 1`` over unordered pairs in
    shell q (``rho = r / (0.5 (d_a + d_b))`` in ``[e0 + q width, e0 + (q + 1) width)``,
    Lees-Edwards minimum image, ``r < rcut``).

    With ``use_cells``, a cell list: rows of cells ``>= rcut / K`` high and wide
    (``K =`` :data:`CELL_SPLIT`), where the box holds ``>= 2K + 1`` of them (rows -K..K
    about a grain's are distinct: ``L >= 7 rcut / 3``). Each grain a looks only upwards, at
    its own row and the K rows above it (across the y boundary: the image shifted by the
    Lees-Edwards offset), and in each row only at the columns within
    ``sqrt(rcut^2 - gap^2)`` in x, gap the distance from a up to that row: every pair closer
    than rcut is found once, from its lower grain, or in one row from the grain earlier in
    cell order. The grains are copied in cell order so that each row's columns are one or
    two contiguous runs (:func:`_run_sums`). Without
    ``use_cells`` (or in a box too small for cells) all pairs, the reference of the tests."""
    n_steps, n = X.shape
    half2 = 0.25 * box * box
    nc = int(CELL_SPLIT * box // rcut) if rcut > 0 else 0
    K = CELL_SPLIT if use_cells and nc >= 2 * CELL_SPLIT + 1 else 0
    rc2 = rcut * rcut
    inv_box = 1.0 / box
    tol = 1e-9 * box  # safety margin of the column ranges (cell assignment rounds)
    for t in range(n_steps):
        x = X[t]
        y = Y[t]
        df = DF[t]
        d = D[t]
        dlt = deltas[t]
        row = out[t]
        if K == 0:
            for a in range(n):
                for b in range(a + 1, n):
                    _add_pair(a, b, x, y, df, d, dlt, box, half2, e0, width, nsh, row)
            continue
        cw = box / nc
        cell = np.empty(n, np.int64)
        start = np.zeros(nc * nc + 1, np.int64)
        xw = np.empty(n)
        yw = np.empty(n)
        for a in range(n):
            xw[a] = x[a] - box * math.floor(x[a] / box)
            yw[a] = y[a] - box * math.floor(y[a] / box)
            cx = min(int(xw[a] / cw), nc - 1)
            cy = min(int(yw[a] / cw), nc - 1)
            cell[a] = cy * nc + cx
            start[cell[a] + 1] += 1
        for c in range(nc * nc):
            start[c + 1] += start[c]
        fill = start[:-1].copy()
        xs = np.empty(n)
        ys = np.empty(n)
        ds = np.empty(n)
        dfs = np.empty(n)
        rows = np.empty(n, np.int64)
        qb = np.empty(n)
        for a in range(n):
            p = fill[cell[a]]
            fill[cell[a]] += 1
            xs[p] = xw[a]
            ys[p] = yw[a]
            ds[p] = d[a]
            dfs[p] = df[a]
            rows[p] = cell[a] // nc
        for pa in range(n):
            xa = xs[pa]
            ya = ys[pa]
            for dcy in range(K + 1):
                r = rows[pa] + dcy
                w = rcut + tol  # half-width in x of the columns to visit
                if dcy > 0:
                    gap = r * cw - ya - tol  # from a up to the row's lower edge
                    if gap >= rcut:
                        break
                    if gap > 0.0:
                        w = math.sqrt(rc2 - gap * gap) + tol
                kimg = 0
                if r >= nc:
                    r -= nc
                    kimg = -1  # b across the top edge: its image is (x_b + delta, y_b + L)
                # from a's image (x_a + kimg delta, y_a + kimg L) to b: a to b's image
                xsh = xa + kimg * dlt
                ysh = ya + kimg * box
                c0 = int(math.floor((xsh - w) / cw))
                ncol = min(int(math.floor((xsh + w) / cw)) - c0 + 1, nc)
                m0 = c0 % nc
                n1 = min(ncol, nc - m0)  # columns before the wrap in x
                for lo, hi in (
                    (start[r * nc + m0], start[r * nc + m0 + n1]),
                    (start[r * nc], start[r * nc + ncol - n1]),
                ):
                    if dcy == 0:
                        lo = max(lo, pa + 1)  # a's row: each pair once, from the earlier grain
                    if hi > lo:
                        _run_sums(
                            lo, hi, xs, ys, ds, dfs, xsh, ysh, ds[pa], dfs[pa], box, inv_box,
                            rc2, e0, width, nsh, row, qb,
                        )  # fmt: skip


def pair_step_sums(X, Y, F, deltas, box, edges, D=None, cells: bool = True) -> np.ndarray:
    """Per-step shell sums of grain-force fluctuations, shape ``(n_steps, 2 * n_shells + 2)``.

    ``X, Y, F``: positions (``0 <= y < L``, the box the simulation wraps them into; x
    periodic) and grain forces ``(n_steps, N)``; ``D`` diameters ``(n_steps, N)``
    (default 1: then rho = r); ``deltas``: Lees-Edwards offsets ``(n_steps,)``
    (``gamma_dot L t mod L``, 0 for unsheared runs); ``edges`` from :func:`shell_edges`
    (uniform). ``df = F - (that step's mean of F)``. Columns: ``A_k = sum df_a df_b`` per
    shell, pair count ``n_k`` per shell, then ``V = sum df^2`` and the grain count N. All
    linear in the data, so any function of their means gets a delta-method error.
    ``cells=False`` visits all pairs (the reference the cell list is tested against).
    """
    X = np.ascontiguousarray(X, dtype=float)
    F = np.asarray(F, dtype=float)
    S, n = X.shape
    edges = np.asarray(edges, dtype=float)
    nsh = edges.size - 1
    out = np.zeros((S, 2 * nsh + 2))
    DF = F - F.mean(axis=1, keepdims=True) if n else F
    D = np.ones_like(X) if D is None else np.ascontiguousarray(D, dtype=float)
    if nsh > 0 and S > 0 and n > 1:
        width = float(edges[1] - edges[0])
        rcut = float(edges[-1] * D.max())
        _shell_sums(
            X,
            np.ascontiguousarray(Y, dtype=float),
            np.ascontiguousarray(DF),
            D,
            np.ascontiguousarray(deltas, dtype=float),
            float(box),
            float(edges[0]),
            width,
            nsh,
            rcut,
            bool(cells),
            out,
        )
    out[:, 2 * nsh] = (DF * DF).sum(axis=1)
    out[:, 2 * nsh + 1] = n
    return out


def correlation_from_sums(m, n_shells: int) -> np.ndarray:
    """``C_k = A_k / (n_k V / N) + 1/(N - 1)`` from (mean) shell sums (:func:`pair_step_sums`
    column order); NaN in an empty shell or for a field without fluctuations."""
    m = np.asarray(m, dtype=float)
    A, K = m[:n_shells], m[n_shells : 2 * n_shells]
    V, N = m[2 * n_shells], m[2 * n_shells + 1]
    var = V / N if N > 0 else math.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = (K > 0) & (var > 0)
        c = np.where(ok, A / np.where(ok, K * var, 1.0) + 1.0 / (N - 1.0), math.nan)
    return c


# ----------------------------------------------------------------------------- errors, ell


def corr_errors(func, X, min_blocks: int = N_BLOCKS) -> tuple[np.ndarray, list]:
    """Value of ``func`` (column means of the per-step sums ``X`` ``(n, k)`` -> 1-D array)
    and one :class:`~granular.observables.stats.BlockResult` per output: the delta method of
    :func:`granular.observables.stats.delta_method_many`, each influence series in contiguous
    time blocks of the automatic length (long compared with its autocorrelation time),
    capped so that at least ``min_blocks`` (default :data:`N_BLOCKS`) blocks remain
    (``limited`` when ten autocorrelation times do not fit that often, or the blocking curve
    has not levelled off)."""
    return stats.delta_method_many(func, X, min_blocks=min_blocks)


def _ls_ell(c, centres) -> float:
    """``ell = -1/b`` of the unweighted least-squares fit ``ln c = a + b rho`` (docs/xi.md:
    every fitted shell, i.e. every stretch of reduced distance, counts the same); NaN unless
    it decays."""
    if np.any(~(c > 0)):
        return math.nan
    yv = np.log(c)
    x = centres - centres.mean()
    sxx = float(np.dot(x, x))
    if sxx <= 0:
        return math.nan
    slope = float(np.dot(x, yv - yv.mean())) / sxx
    return -1.0 / slope if slope < 0 else math.nan


def _ell_bound(c_a, rho_a, rho_k, noise) -> float:
    """Upper bound ``(rho_k - rho_a) / ln(c_a / noise)`` of ell (docs/xi.md step 4)."""
    if not math.isfinite(c_a):
        return math.nan
    if c_a <= 0:
        return 0.0
    if c_a <= noise:
        return math.nan
    return (rho_k - rho_a) / math.log(c_a / noise)


class EllResult:
    """ell of one run (docs/xi.md): value, error, kind and the function of mean sums behind it.

    Attributes: ``C, C_err`` per shell, ``centres``, ``ell, ell_err`` (units of sigma_ij),
    ``upper`` (True: ell is an upper bound), ``n_fit`` (qualifying shells), ``kstar`` (centre
    of the last qualifying shell, NaN if none), ``at_last_shell`` (True: k* is the last
    shell, so ell is limited by the shell range), ``blocks``, ``block`` (number and length,
    in sampled steps, of the time blocks of ell's error), ``limited`` (True: those blocks
    are not long compared with the correlation time, the error is likely an underestimate),
    ``func`` (mean sums -> ell with the fitted shells and the noise level held fixed; for the
    delta method of quantities built on it, e.g. the model's rhs). ``n_blocks``: the fewest
    time blocks of every error (default :data:`N_BLOCKS`).
    """

    def __init__(self, X, edges, n_blocks: int = N_BLOCKS):
        edges = np.asarray(edges, dtype=float)
        nsh = edges.size - 1
        self.centres = shell_centres(edges)
        X = np.asarray(X, dtype=float)
        self.C, cres = corr_errors(lambda m: correlation_from_sums(m, nsh), X, n_blocks)
        self.C_err = np.array([r.err for r in cres], dtype=float)
        fit = np.nonzero(
            (edges[:-1] >= FIT_LOWER_EDGE - 1e-9) & (edges[1:] <= FIT_UPPER_EDGE + 1e-9)
        )[0]
        run = []
        for k in fit:
            if np.isfinite(self.C[k]) and self.C[k] > SIGNIFICANCE * self.C_err[k]:
                run.append(k)
            else:
                break
        self.n_fit = len(run)
        self.kstar = float(self.centres[run[-1]]) if run else math.nan
        self.at_last_shell = bool(run) and run[-1] == nsh - 1
        self.upper = self.n_fit < MIN_FIT_SHELLS
        centres = self.centres
        noise_term = 0.0  # d ell_ub / d ln(sigma_k') * sd(ln sigma_k'), upper bounds only
        if not self.upper:
            sel = np.asarray(run)

            def func(m, sel=sel):
                return _ls_ell(correlation_from_sums(m, nsh)[sel], centres[sel])

        else:
            nxt = fit[self.n_fit] if self.n_fit < fit.size else None
            if run:
                anchor = run[-1]
            else:  # the contact shell: the one holding rho = 1
                inside = np.nonzero((edges[:-1] <= 1.0) & (edges[1:] > 1.0))[0]
                anchor = int(inside[0]) if inside.size else None
            if nxt is None or anchor is None:

                def func(m):
                    return math.nan

            else:
                noise = SIGNIFICANCE * float(self.C_err[nxt])

                def func(m, a=anchor, k=nxt, noise=noise):
                    c = correlation_from_sums(m, nsh)
                    return _ell_bound(float(c[a]), centres[a], centres[k], noise)

                # the bound uses the measured sigma_k', itself a noisy estimate from the
                # blocks: d ell_ub / d ln sigma = ell_ub^2 / (rho_k' - rho_a)
                ub = func(X.mean(axis=0)) if X.shape[0] else math.nan
                r = cres[nxt]
                if math.isfinite(ub) and ub > 0 and r.block > 0:
                    _, y = stats.influence(lambda m: correlation_from_sums(m, nsh)[[nxt]], X)
                    sd = stats.error_log_sd(stats.block_means(y[:, 0], r.block))
                    noise_term = ub * ub / (centres[nxt] - centres[anchor]) * sd

        self.func = func
        v, (res,) = corr_errors(lambda m: [func(m)], X, n_blocks)
        self.ell = float(v[0])
        self.ell_err = float(math.hypot(res.err, noise_term)) if math.isfinite(res.err) else res.err
        self.blocks, self.block, self.limited = res.n_blocks, res.block, res.limited

"""Grain forces, Lees-Edwards pair distances, shells, C_k and its sum rule, the cell list, block
errors and the ell fit (observables.force_correlation; docs/xi.md)."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from granular.observables import force_correlation as forces


def test_grain_forces_are_scalar_sums():
    f = forces.grain_forces([0, 1], [1, 2], [2.0, -3.0], 4)
    assert f.tolist() == [2.0, 5.0, 3.0, 0.0]


def shell_of(edges, rho):
    return int(np.searchsorted(edges, rho, side="right") - 1)


def test_pair_distance_across_lees_edwards_boundary():
    box, delta = 10.0, 3.0
    edges = forces.shell_edges(box, 1.0, width=0.25)
    nb = edges.size - 1
    # b's image below the box is at (x_b - delta, y_b - L) = (5, -0.6): 0.81 from a
    X, Y, F = np.array([[5.0, 8.0]]), np.array([[0.21, 9.4]]), np.array([[1.0, 2.0]])
    s = forces.pair_step_sums(X, Y, F, np.array([delta]), box, edges)
    k = int(np.nonzero(s[0, nb : 2 * nb])[0][0])
    assert k == shell_of(edges, 0.81)
    # df about the step's mean (1.5): -0.5 * 0.5; V = 0.5
    assert s[0, k] == pytest.approx(-0.25) and s[0, 2 * nb] == pytest.approx(0.5)
    # without the offset the nearest image is hypot(3, 0.81) away
    s0 = forces.pair_step_sums(X, Y, F, np.array([0.0]), box, edges)
    assert int(np.nonzero(s0[0, nb : 2 * nb])[0][0]) == shell_of(edges, np.hypot(3.0, 0.81))


def test_standard_shells_are_centred_on_integers():
    edges = forces.shell_edges(40.0, 1.2)
    assert edges[0] == 0.5 and np.all(np.diff(edges) == 1.0)
    assert forces.shell_centres(edges)[:3].tolist() == [1.0, 2.0, 3.0]
    assert edges[-1] <= min(20.0 / 1.2, forces.K_MAX_RHO)


def brute_correlation(X, Y, F, box, edges):
    """C_k by explicit loops (no Lees-Edwards offset): df about each step's mean, pooled
    sums, plus the finite-N sum rule 1/(N - 1)."""
    n = X.shape[1]
    num = np.zeros(edges.size - 1)
    cnt = np.zeros(edges.size - 1)
    var = 0.0
    for t in range(X.shape[0]):
        df = F[t] - F[t].mean()
        var += np.sum(df * df) / n
        for a, b in itertools.combinations(range(n), 2):
            dx = (X[t, b] - X[t, a] + box / 2) % box - box / 2
            dy = (Y[t, b] - Y[t, a] + box / 2) % box - box / 2
            k = shell_of(edges, np.hypot(dx, dy))
            if 0 <= k < edges.size - 1:
                num[k] += df[a] * df[b]
                cnt[k] += 1
    S = X.shape[0]
    return (num / S) / ((cnt / S) * (var / S)) + 1.0 / (n - 1)


def test_correlation_function_matches_brute_force():
    rng = np.random.default_rng(3)
    box, S, n = 8.0, 3, 25
    X, Y = rng.uniform(0, box, (S, n)), rng.uniform(0, box, (S, n))
    F = rng.exponential(1.0, (S, n)) * (rng.uniform(size=(S, n)) < 0.6)
    edges = forces.shell_edges(box, 1.0)
    m = forces.pair_step_sums(X, Y, F, np.zeros(S), box, edges).mean(axis=0)
    got = forces.correlation_from_sums(m, edges.size - 1)
    assert got == pytest.approx(brute_correlation(X, Y, F, box, edges), abs=1e-12)


def test_sum_rule_over_all_pairs():
    """sum_i df_i = 0 at every step, so the df_i df_j of all pairs add up to -V/2: with
    every pair inside the shells, sum_k n_k (C_k - 1/(N-1)) = -N/2."""
    rng = np.random.default_rng(5)
    box, n = 100.0, 64
    # a jittered 8 x 8 lattice of spacing 1: every pair at 0.6 < r < 11 (inside the shells)
    gx, gy = np.meshgrid(np.arange(8.0), np.arange(8.0))
    X = 40 + gx.ravel() + rng.uniform(-0.1, 0.1, (4, n))
    Y = 40 + gy.ravel() + rng.uniform(-0.1, 0.1, (4, n))
    F = rng.exponential(1.0, (4, n))
    edges = forces.shell_edges(box, 1.0, rho_max=15.5)
    sums = forces.pair_step_sums(X, Y, F, np.zeros(4), box, edges)
    nsh = edges.size - 1
    assert np.all(sums[:, nsh : 2 * nsh].sum(axis=1) == n * (n - 1) / 2)
    m = sums.mean(axis=0)
    C = forces.correlation_from_sums(m, nsh)
    K = m[nsh : 2 * nsh]
    ok = K > 0
    assert np.sum(K[ok] * (C[ok] - 1 / (n - 1))) == pytest.approx(-n / 2, rel=1e-10)


def _shell_sums_both_ways(X, Y, F, deltas, box, edges, D):
    """pair_step_sums with the cell list (asserted to be used) and over all pairs."""
    rcut = edges[-1] * D.max()
    assert int(forces.CELL_SPLIT * box // rcut) >= 2 * forces.CELL_SPLIT + 1
    a = forces.pair_step_sums(X, Y, F, deltas, box, edges, D, cells=True)
    b = forces.pair_step_sums(X, Y, F, deltas, box, edges, D, cells=False)
    return a, b


def _assert_same_sums(a, b, nsh):
    # pair counts exactly; the sums of df_a df_b up to the order of the additions
    assert np.array_equal(a[:, nsh : 2 * nsh], b[:, nsh : 2 * nsh])
    assert a == pytest.approx(b, rel=1e-10, abs=1e-9)


@pytest.mark.parametrize("box", [60.0, 19.0])  # many cells; the fewest (7 rows) for rcut 7.96
def test_cell_list_equals_all_pairs(box):
    """The cell list visits every pair within the last shell exactly once, across the
    Lees-Edwards boundary too."""
    rng = np.random.default_rng(9)
    S = 3
    n = int(box * box / 3)
    X, Y = rng.uniform(0, box, (S, n)), rng.uniform(0, box, (S, n))
    D = rng.uniform(0.8, 1.2, (S, n))
    F = rng.exponential(1.0, (S, n))
    deltas = np.array([0.0, 0.283 * box, 0.985 * box])
    edges = forces.shell_edges(box, 1.224)
    a, b = _shell_sums_both_ways(X, Y, F, deltas, box, edges, D)
    _assert_same_sums(a, b, edges.size - 1)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    box_over_rcut=st.floats(7.0 / 3.0 + 1e-6, 6.0),
    delta_frac=st.one_of(st.just(0.0), st.floats(0.0, 1.0)),
    width=st.sampled_from([1.0, 0.5, 0.25]),
    offset=st.sampled_from([0.0, 0.3]),
)
def test_cell_list_equals_all_pairs_property(seed, box_over_rcut, delta_frac, width, offset):
    """Any box the cell list takes, any Lees-Edwards offset, shifted or narrower shells:
    the same pair counts and sums as all pairs. A third of the grains sit in pairs that
    straddle the y boundary (b's Lees-Edwards image within rcut of a), some of them also
    across the x boundary; x is also given outside [0, L) (y stays in the box, as the
    simulation writes it: a y outside would need the Lees-Edwards shift of x with it)."""
    rng = np.random.default_rng(seed)
    rho_max = 4.5
    d_max = 1.2
    rcut = rho_max * d_max
    box = box_over_rcut * rcut
    delta = delta_frac * box
    n = int(min(box * box / 4, 300))
    X, Y = rng.uniform(0, box, (1, n)), rng.uniform(0, box, (1, n))
    D = rng.uniform(0.8, d_max, (1, n))
    D[0, 0] = d_max  # rcut = rho_max d_max exactly
    m = n // 6
    # pairs across the top edge: a near y = L, b near y = 0 at (x_a - delta + dx) mod L,
    # so that b's image (x_b + delta, y_b + L) is (dx, dy) from a, |(dx, dy)| < rcut
    ya = box - rng.uniform(0, 0.5 * rcut, m)
    yb = rng.uniform(0, 0.5 * rcut, m)
    xa = rng.uniform(0, box, m)
    xa[: m // 2] = rng.uniform(0, 0.5 * rcut, m // 2)  # near x = 0 too
    xb = (xa - delta + rng.uniform(-0.5 * rcut, 0.5 * rcut, m)) % box
    X[0, :m], Y[0, :m], X[0, m : 2 * m], Y[0, m : 2 * m] = xa, ya, xb, yb
    X = X + rng.integers(-1, 2, (1, n)) * box  # the same points, unwrapped in x
    F = rng.exponential(1.0, (1, n))
    edges = forces.shell_edges(box, d_max, width=width, offset=offset, rho_max=rho_max)
    rcut = edges[-1] * D.max()
    if not int(forces.CELL_SPLIT * box // rcut) >= 2 * forces.CELL_SPLIT + 1:
        return  # shells ending below rho_max: rcut shrank, the box still takes cells
    a, b = _shell_sums_both_ways(X, Y, F, np.array([delta]), box, edges, D)
    _assert_same_sums(a, b, edges.size - 1)
    assert b[0, edges.size - 1 : 2 * (edges.size - 1)].sum() > 0  # some pairs in the shells


def test_cell_list_counts_boundary_pairs_once():
    """Two grains close only through the Lees-Edwards image across the y boundary (and the x
    boundary): one pair, in the shell of their image distance, with the cell list used."""
    box, delta = 40.0, 13.0
    edges = forces.shell_edges(box, 1.0)
    nsh = edges.size - 1
    # a at (0.2, 39.9); b's image (x_b + delta, y_b + L) = (39.9 - 40 + ..., ) : put b at
    # y = 0.5, x = (0.2 - delta - 0.3) mod L, so that the image is (-0.3, 0.6) from a
    X = np.array([[0.2, (0.2 - delta - 0.3) % box, 20.0]])
    Y = np.array([[39.9, 0.5, 20.0]])
    F = np.array([[1.0, 2.0, 3.0]])
    D = np.ones_like(X)
    a, b = _shell_sums_both_ways(X, Y, F, np.array([delta]), box, edges, D)
    k = shell_of(edges, np.hypot(0.3, 0.6))
    assert a[0, nsh : 2 * nsh].tolist() == [1.0 if q == k else 0.0 for q in range(nsh)]
    assert a[0, k] == pytest.approx((1.0 - 2.0) * (2.0 - 2.0) + 0.0)
    _assert_same_sums(a, b, nsh)


def ar1(rng, n, phi, n_series=1):
    """AR(1) series x_t = phi x_{t-1} + sqrt(1 - phi^2) eps_t (unit variance, started in the
    stationary state), shape (n_series, n)."""
    eps = rng.standard_normal((n_series, n)) * np.sqrt(1.0 - phi * phi)
    x = np.empty((n_series, n))
    x[:, 0] = rng.standard_normal(n_series)
    for t in range(1, n):
        x[:, t] = phi * x[:, t - 1] + eps[:, t]
    return x


def test_corr_error_of_an_ar1_mean_is_the_exact_one_and_20_blocks_are_too_small():
    """The corr errors against an independent fact: for AR(1) with coefficient phi the
    variance of the mean of n samples is (1/n) (1 + phi)/(1 - phi) (large n; exact sum
    below). Per-step sums (A, n_pairs) with A an AR(1) series of tau_int = 19.5 samples and
    n = 8000: blocks of n/20 = 400 samples are long enough, n = 400 (blocks of 20 ~ tau) are
    not. The automatic blocks give the right error at n = 8000; with n = 400 they can only
    be flagged limited, while fixed 20 blocks silently give an error ~25 % low."""
    rng = np.random.default_rng(3)
    phi = 0.95
    for n, ok in ((8000, True), (400, False)):
        x = ar1(rng, n, phi, 200)
        k = np.arange(1, n)
        var_mean = (1.0 + 2.0 * np.sum((1.0 - k / n) * phi**k)) / n  # exact, finite n
        errs, fixed, limited = [], [], []
        for s in x:
            X = np.column_stack([s + 5.0, np.full(n, 2.0)])  # f = <A> / <n>
            v, (r,) = forces.corr_errors(lambda m: [m[0] / m[1]], X)
            assert v[0] == pytest.approx(np.mean(s + 5.0) / 2.0)
            errs.append(r.err)
            limited.append(r.limited)
            bm = (s[: n // 20 * 20] / 2.0).reshape(20, -1).mean(axis=1)
            fixed.append(bm.std(ddof=1) / np.sqrt(20))
            assert r.n_blocks >= forces.N_BLOCKS
        true = np.sqrt(var_mean) / 2.0
        rms = np.sqrt(np.mean(np.square(errs)))
        rms_fixed = np.sqrt(np.mean(np.square(fixed)))
        if ok:
            assert rms == pytest.approx(true, rel=0.08)
            assert np.mean(limited) < 0.05  # the rising-curve flag's false alarms only
        else:
            assert rms_fixed < 0.85 * true  # 20 blocks of ~tau: too small ...
            assert all(limited)  # ... and the automatic rule says so


def test_upper_bound_error_includes_the_noise_of_its_sigma():
    """ell_ub = drho / ln(C_a / (3 sigma_k')) uses the measured sigma_k': its spread over
    independent runs of a null field is what ell_err says (the noise level held fixed, as
    before, gave errors many times too small). Synthetic per-step sums: contact shell
    correlated, the other shells pure noise."""
    rng = np.random.default_rng(5)
    nsh, n = 4, 400
    edges = 0.5 + np.arange(nsh + 1.0)
    ells, errs = [], []
    for _ in range(60):
        A = rng.standard_normal((n, nsh)) * 2.0
        # C_k = A_k / n_k + 1/(N - 1) (V = N): shells 2.. at C = 0, the contact one at 0.06
        A -= 1000.0 / 199.0
        A[:, 0] += 60.0
        X = np.hstack(
            [A, np.full((n, nsh), 1000.0), np.full((n, 1), 200.0), np.full((n, 1), 200.0)]
        )
        r = forces.EllResult(X, edges)
        assert r.upper and r.n_fit == 0
        ells.append(r.ell)
        errs.append(r.ell_err)
    spread = np.std(ells, ddof=1)
    assert 0.7 < np.sqrt(np.mean(np.square(errs))) / spread < 1.4


def test_ell_upper_bound_formula():
    # C_a = 0.2 at the contact shell, C_2 below 3 sigma: ell < 1 / ln(0.2 / (3 sigma))
    assert forces._ell_bound(0.2, 1.0, 2.0, 0.002) == pytest.approx(1 / np.log(100.0))
    assert forces._ell_bound(-0.1, 1.0, 2.0, 0.002) == 0.0
    assert np.isnan(forces._ell_bound(0.001, 1.0, 2.0, 0.002))


def test_fit_of_an_exact_exponential():
    rho = np.arange(2.0, 6.0)
    assert forces._ls_ell(0.3 * np.exp(-rho / 1.7), rho) == pytest.approx(1.7)
    assert np.isnan(forces._ls_ell(0.3 * np.exp(rho / 1.7), rho))  # growth: no length


def test_force_histogram_density():
    edges = forces.force_bins(4.0, 4)
    counts, over = forces.force_histogram([0.5, 1.5, 1.5, 9.0], 1.0, edges)
    assert counts.tolist() == [1, 2, 0, 0] and over == 1
    dens = forces.force_density(edges, counts, over)
    assert np.sum(dens * np.diff(edges)) == pytest.approx(0.75)


def test_pairs_are_shelled_by_reduced_distance():
    # two small grains (d = 0.8) at r = 1.25: rho = 1.5625, shell 2 (it would be shell 1 by r)
    edges = forces.shell_edges(10.0, 1.0)
    X, Y, F, D = (np.array([v]) for v in ([1.0, 2.25], [1.0, 1.0], [1.0, 2.0], [0.8, 0.8]))
    s = forces.pair_step_sums(X, Y, F, np.zeros(1), 10.0, edges, D)
    nb = edges.size - 1
    assert int(np.nonzero(s[0, nb : 2 * nb])[0][0]) == 1

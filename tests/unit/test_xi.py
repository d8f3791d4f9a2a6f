"""The grain-force correlation length ell is neither noise nor a binning artefact (issue 11,
docs/xi.md): permuted null, split halves, shell shifts and widths, the dilute elastic gas, and
a synthetic Gaussian field of known correlation length."""

import subprocess
import sys

import numpy as np
import pytest

from benchmarks.xi_seed_consistency import load_run  # the tables, read without reduce
from granular.observables import force_correlation as fc
from granular.observables.reduce import largest_diameter

D_MAX = largest_diameter({"polydispersity": 0.2})  # the reduction's bound on the diameter


def simulate(out, *args):
    cmd = [sys.executable, "-m", "granular", "simulate", "--out", str(out), "--n-grains", "1000"]
    subprocess.run(cmd + [str(a) for a in args], check=True, capture_output=True)
    return out


@pytest.fixture(scope="module")
def dense(tmp_path_factory):
    """e = 0, nu = 0.79, N = 1000: near jamming, where correlations are longest."""
    out = tmp_path_factory.mktemp("xi") / "dense"
    simulate(out, "--e", 0, "--nu", 0.79, "--dt", 0.004, "--strain", 6, "--transient", 2)
    return load_run(out, 0.004, 1.0)


@pytest.fixture(scope="module")
def dense_sums(dense):
    X, Y, D, F, deltas, box = dense
    edges = fc.shell_edges(box, D_MAX)
    return fc.pair_step_sums(X, Y, F, deltas, box, edges, D), edges


def test_dense_run_has_a_resolved_length(dense_sums):
    # the other tests are meaningful only if the dense run gives a fitted ell
    sums, edges = dense_sums
    r = fc.EllResult(sums, edges)
    assert not r.upper and r.n_fit >= 3
    assert r.ell > 3 * r.ell_err > 0
    assert r.blocks >= fc.N_BLOCKS


def test_permuted_null_gives_no_correlation(dense):
    """Grain forces shuffled among the grains of each step: C_k ~ 0 in every shell."""
    X, Y, D, F, deltas, box = dense
    rng = np.random.default_rng(11)
    Fp = np.array([rng.permutation(f) for f in F])
    edges = fc.shell_edges(box, D_MAX)
    r = fc.EllResult(fc.pair_step_sums(X, Y, Fp, deltas, box, edges, D), edges)
    z = r.C / r.C_err
    assert np.all(np.abs(z) < 4.0), z
    # chi-square of K shells (their C_k are correlated a little through the common variance)
    assert np.sum(z**2) < z.size + 4 * np.sqrt(2 * z.size)
    assert r.n_fit == 0 and r.upper


def test_split_halves_agree(dense, dense_sums):
    sums, edges = dense_sums
    h = sums.shape[0] // 2
    a, b = fc.EllResult(sums[:h], edges), fc.EllResult(sums[h:], edges)
    assert np.isfinite(a.ell) and np.isfinite(b.ell)
    assert abs(a.ell - b.ell) < 2 * np.hypot(a.ell_err, b.ell_err)


@pytest.mark.parametrize("width, offset", [(1.0, 0.25), (1.0, -0.25), (0.5, 0.0)])
def test_shifted_or_narrower_shells_move_ell_within_errors(dense, dense_sums, width, offset):
    X, Y, D, F, deltas, box = dense
    sums, edges = dense_sums
    ref = fc.EllResult(sums, edges)
    e2 = fc.shell_edges(box, D_MAX, width=width, offset=offset)
    r = fc.EllResult(fc.pair_step_sums(X, Y, F, deltas, box, e2, D), e2)
    assert not r.upper
    # same data, so the two are strongly correlated: a 2 sigma band of one is generous
    assert abs(r.ell - ref.ell) < 2 * max(ref.ell_err, r.ell_err)


def test_dilute_elastic_gas_has_no_length(tmp_path):
    """Only colliding pairs share a force: nothing beyond the contact shell, ell ~ 0."""
    out = simulate(
        tmp_path / "gas",
        *("--e", 1, "--shear-rate", 0, "--nu", 0.1, "--dt", 0.002, "--time", 20),
        *("--transient", 1, "--sample-every", 0.2),
    )
    X, Y, D, F, deltas, box = load_run(out, 0.002, 0.0)
    edges = fc.shell_edges(box, D_MAX)
    r = fc.EllResult(fc.pair_step_sums(X, Y, F, deltas, box, edges, D), edges)
    assert r.C[0] > 3 * r.C_err[0]  # the contact shell is correlated (shared contact force)
    assert r.upper and r.n_fit == 0
    assert 0.0 <= r.ell < 0.5  # an upper bound below half a contact distance


def gaussian_field(rng, n, box, ell0, steps):
    """Gaussian field with covariance exp(-r/ell0) (periodic minimum-image r) on n uniform
    random points, plus a random constant per step that each step's own mean must remove."""
    x, y = rng.uniform(0, box, n), rng.uniform(0, box, n)
    dx = x[:, None] - x[None, :]
    dy = y[:, None] - y[None, :]
    dx -= box * np.round(dx / box)
    dy -= box * np.round(dy / box)
    w, v = np.linalg.eigh(np.exp(-np.hypot(dx, dy) / ell0))
    root = v * np.sqrt(np.clip(w, 0.0, None))
    F = (root @ rng.standard_normal((n, steps))).T + 10.0 * rng.standard_normal((steps, 1))
    return np.tile(x, (steps, 1)), np.tile(y, (steps, 1)), F


def test_synthetic_field_of_known_length_is_recovered():
    rng = np.random.default_rng(7)
    n, ell0, box = 1500, 1.0, np.sqrt(1500 / 0.5)
    edges = fc.shell_edges(box, 1.0)
    X, Y, F = gaussian_field(rng, n, box, ell0, 60)
    r = fc.EllResult(fc.pair_step_sums(X, Y, F, np.zeros(60), box, edges), edges)
    assert not r.upper and r.n_fit >= 3
    assert abs(r.ell - ell0) < 3 * r.ell_err and abs(r.ell - ell0) < 0.15 * ell0


def test_deflection_histogram_and_pc_normalisation():
    from granular.observables import network

    # chain 0-1-2 along x (x = 0 at grain 1, twice: ordered pairs) and a bend of 90 deg at
    # grain 4 (3-4 along x, 4-5 along y): counts 2 in the first bin, 2 at pi/2
    i, j = np.array([0, 1, 3, 4]), np.array([1, 2, 4, 5])
    nx, ny = np.array([1.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0])
    edges, counts = network.deflection_histogram([0, 4], i, j, nx, ny, np.ones(4, bool), 6)
    assert counts.sum() == 4 and counts[0] == 2
    assert counts[np.searchsorted(edges, np.pi / 2, side="right") - 1] == 2
    # uniform x on [0, 2 pi/3] (the folded uniform angle): P_C = 3/pi there, Phi = 0.827
    fake = np.where(0.5 * (edges[:-1] + edges[1:]) < 2 * np.pi / 3, 1.0, 0.0)
    pc = network.pc_density(edges, fake)
    assert pc[0] == pytest.approx(3 / np.pi)
    centres = 0.5 * (edges[:-1] + edges[1:])
    phi = np.sum(pc * np.cos(centres) * np.diff(edges))
    assert phi == pytest.approx(3 * np.sqrt(3) / (2 * np.pi), rel=2e-3)  # midpoint rule


def test_collapse_stats_by_hand():
    import pandas as pd

    from granular.study.collect import collapse_stats

    col = pd.DataFrame({"lhs_p": [1.0, 10.0, 100.0, -1.0], "xi_ratio_corr_upper": [0, 1, 0, 0]})
    for est in ("span", "chem", "corr"):
        col[f"rhs_p_{est}"] = [1.0, 25.0, 100.0, 1.0]
    st = collapse_stats(col, "corr")
    r = st[(st.estimator == "corr") & (st.part == "p")].iloc[0]
    assert r.cells == 4 and r.cells_shown == 3 and r.cells_upper_bound == 1 and r.headline
    assert r.fraction_within_x2 == pytest.approx(2 / 3)  # 10 / 25 is beyond a factor 2
    assert r.decades_lhs == pytest.approx(2.0) and r.median_abs_log10 == 0.0
    assert st[(st.estimator == "span") & (st.part == "s")].iloc[0].cells_shown == 0


def test_size_table_labels_box_limited_estimators():
    import pandas as pd

    from granular.study.collect import size_table

    obs = pd.DataFrame({
        "e": [0.0, 0.0], "nu": [0.79, 0.79], "n_grains": [1000, 4000],
        "xi_ratio_span": [20.0, 40.0], "xi_ratio_span_err": [1.0, 1.0],  # doubles with N
        "xi_ratio_chem": [10.0, 10.5], "xi_ratio_chem_err": [0.2, 0.2],  # 5 %: not material
        "xi_ratio_corr": [3.0, 3.1], "xi_ratio_corr_err": [0.1, 0.1],
        "lhs_p": [8.0, 8.2], "lhs_p_err": [0.3, 0.3],
    })  # fmt: skip
    t = size_table(obs)
    assert len(t) == 2 and bool(t.box_limited_span.iloc[0]) and not t.changes_lhs_p.iloc[0]
    assert not t.box_limited_chem.iloc[0] and not t.box_limited_corr.iloc[0]
    # the lhs changing too: nothing is labelled box-limited
    obs.loc[1, "lhs_p"] = 16.0
    assert not size_table(obs).box_limited_span.iloc[0]

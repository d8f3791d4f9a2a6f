"""Grain forces, Lees-Edwards pair distances, C(r) and xi (observables.force_correlation)."""

import itertools

import numpy as np
import pytest

from granular.observables import force_correlation as forces


def test_grain_forces_are_scalar_sums():
    f = forces.grain_forces([0, 1], [1, 2], [2.0, -3.0], 4)
    assert f.tolist() == [2.0, 5.0, 3.0, 0.0]


def test_pair_distance_across_lees_edwards_boundary():
    box, delta = 10.0, 3.0
    edges = forces.r_bins(box, 0.05)
    # b's image below the box is at (x_b - delta, y_b - L) = (5, -0.21): 0.42 from a
    X, Y, F = np.array([[5.0, 8.0]]), np.array([[0.21, 9.79]]), np.array([[1.0, 2.0]])
    s = forces.pair_step_sums(X, Y, F, np.array([delta]), box, edges)
    nb = edges.size - 1
    k = int(np.nonzero(s[0, 2 * nb : 3 * nb])[0][0])
    assert edges[k] <= 0.42 < edges[k + 1]
    assert s[0, k] == 2.0 and s[0, nb + k] == 3.0
    # without the offset the nearest image is hypot(3, 0.42) away
    s0 = forces.pair_step_sums(X, Y, F, np.array([0.0]), box, edges)
    k0 = int(np.nonzero(s0[0, 2 * nb : 3 * nb])[0][0])
    assert edges[k0] <= np.hypot(3.0, 0.42) < edges[k0 + 1]


def brute_correlation(X, Y, F, box, edges):
    """C(r) by explicit loops over steps and pairs (no Lees-Edwards offset)."""
    fbar = F.mean()
    var = F.var()
    num = np.zeros(edges.size - 1)
    cnt = np.zeros(edges.size - 1)
    for t in range(X.shape[0]):
        for a, b in itertools.combinations(range(X.shape[1]), 2):
            dx = (X[t, b] - X[t, a] + box / 2) % box - box / 2
            dy = (Y[t, b] - Y[t, a] + box / 2) % box - box / 2
            r = np.hypot(dx, dy)
            k = np.searchsorted(edges, r, side="right") - 1
            if k < edges.size - 1:
                num[k] += (F[t, a] - fbar) * (F[t, b] - fbar)
                cnt[k] += 1
    return np.where(cnt > 0, num / np.maximum(cnt, 1) / var, 0.0)


def test_correlation_function_matches_brute_force():
    rng = np.random.default_rng(3)
    box, S, n = 6.0, 3, 25
    X, Y = rng.uniform(0, box, (S, n)), rng.uniform(0, box, (S, n))
    F = rng.exponential(1.0, (S, n)) * (rng.uniform(size=(S, n)) < 0.6)
    edges = forces.r_bins(box, 0.25)
    m = forces.pair_step_sums(X, Y, F, np.zeros(S), box, edges).mean(axis=0)
    got = forces.correlation_from_sums(m, edges.size - 1)
    assert got == pytest.approx(brute_correlation(X, Y, F, box, edges), abs=1e-12)


def test_correlation_length_windows():
    edges = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    C = np.array([0.2, -0.1, 0.4, 0.1])
    assert forces.correlation_length(edges, C) == pytest.approx(0.5 * (0.2 + 0.4 + 0.1))
    assert forces.correlation_length(edges, C, 1.5) == pytest.approx(0.05)  # centre 1.75 only


def test_force_histogram_density():
    edges = forces.force_bins(4.0, 4)
    counts, over = forces.force_histogram([0.5, 1.5, 1.5, 9.0], 1.0, edges)
    assert counts.tolist() == [1, 2, 0, 0] and over == 1
    dens = forces.force_density(edges, counts, over)
    assert np.sum(dens * np.diff(edges)) == pytest.approx(0.75)


def test_pairs_are_binned_by_reduced_distance():
    # two small grains (d = 0.8) in contact at r = 0.8: rho = r / sigma_ij = 1
    edges = forces.r_bins(10.0, 0.1)
    X, Y, F, D = (np.array([v]) for v in ([1.0, 1.8], [1.0, 1.0], [1.0, 1.0], [0.8, 0.8]))
    s = forces.pair_step_sums(X, Y, F, np.zeros(1), 10.0, edges, D)
    nb = edges.size - 1
    k = int(np.nonzero(s[0, 2 * nb : 3 * nb])[0][0])
    assert edges[k] <= 1.0 + 1e-9 and edges[k + 1] > 1.0

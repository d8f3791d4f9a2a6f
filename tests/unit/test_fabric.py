"""Fabric anisotropies from drawn normals and forces with known a_c, a'_c, a_f, a'_f."""

import math

import numpy as np
import pytest

from granular.observables import fabric, stats


def draw_theta(rng, n, a, ap):
    """theta (clockwise) drawn from C(theta) = (1 + a sin 2t + ap cos 2t) / 2pi by rejection."""
    out = np.empty(0)
    top = 1 + abs(a) + abs(ap)
    while out.size < n:
        t = rng.uniform(0, 2 * np.pi, 2 * n)
        u = rng.uniform(0, top, 2 * n)
        out = np.concatenate([out, t[u < 1 + a * np.sin(2 * t) + ap * np.cos(2 * t)]])
    return out[:n]


def synthetic_steps(rng, a_c, a_cp, a_f, a_fp, n_steps=40, per_step=3000):
    """Per-step sums and angular histograms of drawn contacts."""
    sums, hist = [], []
    edges = fabric.angular_bins(36)
    for _ in range(n_steps):
        t = draw_theta(rng, per_step, a_c, a_cp)
        nx, ny = np.cos(t), -np.sin(t)  # clockwise theta -> lab axes
        mean_f = 1 + a_f * np.sin(2 * t) + a_fp * np.cos(2 * t)
        f = mean_f * rng.exponential(1.0, t.size)
        z = np.zeros(t.size, int)
        sums.append(fabric.step_sums(z, 1, nx, ny, f)[0])
        hc, hf = fabric.angular_step_histograms(z, 1, nx, ny, f, edges)
        hist.append(np.concatenate([hc[0], hf[0]]))
    return np.array(sums), np.array(hist)


def estimates(sums, hist):
    mom = [
        stats.delta_method(lambda m, k=k: fabric.anisotropies_from_sums(m)[k], sums)
        for k in range(4)
    ]
    fit = [
        stats.delta_method(lambda m, k=k: fabric.fits_from_sums(m, 36)[k], hist) for k in range(4)
    ]
    return mom, fit


def test_sign_convention_of_theta():
    s = 1 / math.sqrt(2)
    # contact at -45 deg in lab axes is at +45 deg clockwise: a_c > 0
    assert fabric.theta_cw(s, -s) == pytest.approx(math.pi / 4)
    phi = fabric.fabric_tensor(np.array([s]), np.array([-s]))
    assert phi[0, 1] == pytest.approx(-0.5)
    a = fabric.anisotropies(phi, fabric.force_fabric(np.array([s]), np.array([-s]), np.ones(1)))
    assert a[0] == pytest.approx(2.0) and a[1] == pytest.approx(0.0)


def test_isotropic_normals_give_zero_anisotropy():
    rng = np.random.default_rng(21)
    sums, hist = synthetic_steps(rng, 0, 0, 0, 0)
    mom, fit = estimates(sums, hist)
    for v, e in mom + fit:
        assert e > 0 and abs(v) < 3 * e


def test_known_anisotropies_are_recovered():
    a_c, a_cp, a_f, a_fp = 0.3, -0.15, 0.2, 0.1
    rng = np.random.default_rng(22)
    sums, hist = synthetic_steps(rng, a_c, a_cp, a_f, a_fp)
    mom, fit = estimates(sums, hist)
    # contact moments are exact: <sin 2t> = a_c / 2, <cos 2t> = a'_c / 2
    assert abs(mom[0][0] - a_c) < 3 * mom[0][1]
    assert abs(mom[1][0] - a_cp) < 3 * mom[1][1]
    # the force moments carry the second-order factor D = 1 + (a_c a_f + a'_c a'_f) / 2:
    # <F sin 2t>/<F> = (a_c + a_f) / (2 D), so -4 (chi_12 - phi_12) = (a_c + a_f) / D - a_c
    D = 1 + (a_c * a_f + a_cp * a_fp) / 2
    assert abs(mom[2][0] - ((a_c + a_f) / D - a_c)) < 3 * mom[2][1]
    assert abs(mom[3][0] - ((a_cp + a_fp) / D - a_cp)) < 3 * mom[3][1]
    # direct least-squares fits of the histograms recover the parameters themselves
    for (v, e), want in zip(fit, (a_c, a_cp, a_f, a_fp), strict=True):
        assert abs(v - want) < 3 * e


def test_histogram_fit_of_exact_density():
    edges = fabric.angular_bins(24)
    a, b = edges[:-1], edges[1:]
    # exact expected counts of C(theta) with a_c = 0.4, a'_c = 0.2, folded onto [0, pi)
    cnt = (
        (b - a)
        + 0.4 * (np.cos(2 * a) - np.cos(2 * b)) / 2
        + 0.2 * (np.sin(2 * b) - np.sin(2 * a)) / 2
    )
    ac, acp, dens = fabric.fit_contact_histogram(edges, cnt)
    assert (ac, acp) == pytest.approx((0.4, 0.2), rel=1e-10)
    assert np.sum(dens * np.diff(edges)) * 2 == pytest.approx(1.0)  # C integrates to 1 on 2pi

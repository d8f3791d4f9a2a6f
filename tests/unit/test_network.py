"""Hand-built networks: z, deflection angles, span and chem worked out by hand."""

import math

import numpy as np
import pytest

from granular.observables import network as nw
from granular.observables import stats


def chain(k):
    """Straight chain of k grains along x: contacts (g, g+1), normals (1, 0)."""
    i = np.arange(k - 1)
    return i, i + 1, np.ones(k - 1), np.zeros(k - 1)


def net_obs(i, j, nx, ny, n, persistent=None):
    pers = np.ones(len(i), bool) if persistent is None else persistent
    s = nw.network_step_stats(np.array([0, len(i)]), i, j, nx, ny, pers, n)
    return nw.network_observables(s[0])


def test_pair():
    i, j = np.array([0]), np.array([1])
    o = net_obs(i, j, np.array([0.6]), np.array([0.8]), 2)
    assert o["z"] == 1.0
    assert math.isnan(o["Phi"])  # no grain with two contacts
    assert nw.span_chem(i, j, 2) == (1.0, 1.0)


@pytest.mark.parametrize("k", [2, 3, 4, 5, 6])
def test_straight_chain(k):
    i, j, nx, ny = chain(k)
    span, chem = nw.span_chem(i, j, k)
    assert span == k - 1
    # chem of a chain of m = k-1 >= 2 contacts: 1 + sum_{a != b} |a - b| / (m (m - 1)) = 1 + k/3;
    # a lone pair has no other contact: 1 by definition
    assert chem == pytest.approx(1 + k / 3 if k >= 3 else 1.0)
    o = net_obs(i, j, nx, ny, k)
    assert o["z"] == pytest.approx(2 * (k - 1) / k)
    if k >= 3:
        assert o["Phi"] == pytest.approx(2.0)  # x = 0: cos x = 1
        assert o["Psi"] == pytest.approx(2.0)


def test_chem_hand_values():
    assert nw.span_chem(*chain(3)[:2], 3)[1] == pytest.approx(2.0)
    assert nw.span_chem(*chain(4)[:2], 4)[1] == pytest.approx(7 / 3)


def test_triangle():
    i, j = np.array([0, 1, 2]), np.array([1, 2, 0])
    ang = np.array(
        [0.0, 2 * np.pi / 3, 4 * np.pi / 3]
    )  # edge directions of an equilateral triangle
    nx, ny = np.cos(ang), np.sin(ang)
    c = nw.deflection_cosines(i, j, nx, ny, 3)
    assert c == pytest.approx(np.full(6, -0.5))  # x = 2 pi / 3 at every corner
    kept, dropped = nw.keep_angles(c)
    assert kept.size == 6 and dropped == 0  # the boundary case of equal disks is kept
    o = net_obs(i, j, nx, ny, 3)
    assert o["z"] == 2.0
    assert o["Phi"] == pytest.approx(-1.0)  # 2 cos(2pi/3)
    assert o["Psi"] == pytest.approx(0.5)  # 2 cos(2pi/3) cos(4pi/3)
    assert nw.span_chem(i, j, 3) == pytest.approx((1.0, 2.0))


def test_star_tree():
    # centre 0, leaves 1..3 at 0, 120, 240 degrees: x = pi/3 between any two
    ang = np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    i, j = np.zeros(3, int), np.array([1, 2, 3])
    o = net_obs(i, j, np.cos(ang), np.sin(ang), 4)
    assert o["z"] == pytest.approx(1.5)
    assert o["Phi"] == pytest.approx(1.0)  # 2 cos(pi/3)
    assert o["Psi"] == pytest.approx(-0.5)  # 2 cos(pi/3) cos(2pi/3)
    assert o["constraint_cw"] == pytest.approx(6 * 0.5 / 3)  # each contact sees 2 others
    assert nw.span_chem(i, j, 4) == pytest.approx((2.0, 2.0))


def test_branched_tree():
    # a-b-c-d with e on b: contacts ab, bc, cd, be
    i, j = np.array([0, 1, 2, 1]), np.array([1, 2, 3, 4])
    span, chem = nw.span_chem(i, j, 5)
    assert span == 3  # a..d and e..d
    # chem: ab 7/3, bc 2, cd 8/3, be 7/3 -> mean 7/3
    assert chem == pytest.approx(7 / 3)
    o = net_obs(i, j, np.ones(4), np.zeros(4), 5)
    assert o["z"] == pytest.approx(8 / 5)


def test_mixed_step_is_contact_weighted():
    # a pair (grains 0,1) and a chain of three (2,3,4): span (1 + 2 + 2) / 3
    i, j = np.array([0, 2, 3]), np.array([1, 3, 4])
    span, chem = nw.span_chem(i, j, 6)
    assert span == pytest.approx(5 / 3)
    assert chem == pytest.approx(5 / 3)


def test_only_persistent_contacts_count_for_z_and_angles():
    i, j, nx, ny = chain(4)
    o = net_obs(i, j, nx, ny, 4, persistent=np.array([True, True, False]))
    assert o["z"] == pytest.approx(4 / 3)  # grains 0,1,2 with degrees 1,2,1
    assert o["Phi"] == pytest.approx(2.0)


def test_steep_angles_are_dropped_and_counted():
    # grain 0 with neighbours at 0 and 30 degrees: x = 150 deg > 120 deg
    th = np.radians([0.0, 30.0])
    o = net_obs(np.array([0, 0]), np.array([1, 2]), np.cos(th), np.sin(th), 3)
    assert o["deflection_dropped"] == 1.0
    assert math.isnan(o["Phi"])


def test_uniform_deflection_gives_known_phi_psi():
    """x uniform on [0, 2pi/3]: Phi = 3 sqrt3 / (2 pi) = 0.827, Psi = Phi / 2."""
    rng = np.random.default_rng(11)
    n_v, n_steps = 2000, 20
    ptr = [0]
    I, J, NX, NY = [], [], [], []
    for _ in range(n_steps):
        x = rng.uniform(0, 2 * np.pi / 3, n_v)
        a = rng.uniform(0, 2 * np.pi, n_v)
        g = 3 * np.arange(n_v)
        # "V" at centre g: outward normals at angle a and a + pi - x (deflection x)
        I += [g, g]
        J += [g + 1, g + 2]
        NX += [np.cos(a), np.cos(a + np.pi - x)]
        NY += [np.sin(a), np.sin(a + np.pi - x)]
        ptr.append(ptr[-1] + 2 * n_v)
    cat = [np.concatenate(v) for v in (I, J, NX, NY)]
    # reorder into step-contiguous rows
    idx = np.concatenate(
        [
            np.r_[k * n_v : (k + 1) * n_v, (n_steps + k) * n_v : (n_steps + k + 1) * n_v]
            for k in range(n_steps)
        ]
    )
    i, j, nx, ny = (c[idx] for c in cat)
    S = nw.network_step_stats(np.array(ptr), i, j, nx, ny, np.ones(i.size, bool), 3 * n_v)
    phi, phi_err = stats.delta_method(lambda m: nw.network_observables(m)["Phi"], S)
    psi, psi_err = stats.delta_method(lambda m: nw.network_observables(m)["Psi"], S)
    want = 3 * math.sqrt(3) / (2 * math.pi)
    assert want == pytest.approx(0.827, abs=5e-4)
    assert abs(phi - want) < 3 * phi_err
    assert abs(psi - want / 2) < 3 * psi_err
    # the pooled helper on the same angles
    p2, s2, c2 = nw.phi_psi(np.cos(rng.uniform(0, 2 * np.pi / 3, 400000)))
    assert p2 == pytest.approx(want, abs=0.005) and s2 == pytest.approx(want / 2, abs=0.005)
    assert c2 == pytest.approx(p2 / 2)


def test_large_clusters_are_sampled_but_consistent():
    k = 600
    i, j, _, _ = chain(k)
    span, chem = nw.span_chem(i, j, k, exact_max=64, n_sources=32)
    assert span == k - 1  # double sweep is exact on a path
    assert chem == pytest.approx(1 + k / 3, rel=0.15)  # 32 sampled sources
    span_x, chem_x = nw.span_chem(i, j, k, exact_max=10_000)
    assert chem_x == pytest.approx(1 + k / 3)


def test_many_steps_in_csr_form():
    # step 0: pair; step 1: chain of 4; step 2: no contacts
    i = np.array([0, 0, 1, 2])
    j = np.array([1, 1, 2, 3])
    ptr = np.array([0, 1, 4, 4])
    s = nw.cluster_step_stats(ptr, i, j, 5)
    assert s[:, 0].tolist() == [1, 3, 0]
    assert s[0, 1] / s[0, 0] == 1.0
    assert s[1, 1] / s[1, 0] == 3.0
    assert s[1, 2] / s[1, 0] == pytest.approx(7 / 3)
    assert s[2].tolist() == [0, 0, 0, 0, 0]


def test_coordination_helper():
    i, j, _, _ = chain(5)
    assert nw.coordination(i, j, 7) == pytest.approx(8 / 5)

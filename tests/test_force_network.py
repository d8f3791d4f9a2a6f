"""Force-network model rhs: closed forms at real L against explicit sums."""

import itertools
import math

import numpy as np
import pytest

from granular.observables import network_model as fn

BASES = [0.0, 0.3, 0.5, 0.999999, 1.0, 1.0000003, 1.4, -0.3, -0.8]


@pytest.mark.parametrize("L", [1, 2, 3, 5, 8])
def test_closed_geometric_sum_equals_explicit(L):
    for r in BASES:
        assert fn.geometric_sum(r, L) == pytest.approx(fn.explicit_geometric_sum(r, L), abs=1e-9)
        want = float(sum(k * r**k for k in range(1, L + 1)))
        assert fn.weighted_geometric_sum(r, L) == pytest.approx(want, abs=1e-8)


@pytest.mark.parametrize("L", [1, 2, 3, 4, 7])
def test_closed_double_sum_equals_explicit(L):
    for r, q in itertools.product(BASES, BASES):
        want = fn.explicit_double_sum(r, q, L)
        assert fn.double_sum(r, q, L) == pytest.approx(want, rel=1e-7, abs=1e-8), (r, q)


def test_limits_by_hand():
    assert fn.geometric_sum(1.0, 4.5) == pytest.approx(4.5)  # r = 1: L
    assert fn.double_sum(1.0, 1.0, 3) == pytest.approx(2 + 3 + 4)  # sum (l + 1)
    assert fn.double_sum(0.5, 0.5, 2) == pytest.approx(2 * 0.5 + 3 * 0.25)
    assert fn.double_sum(0.0, 0.0, 5) == 0.0
    # q = 0: only the i = 0 terms, sum r^l
    assert fn.double_sum(0.4, 0.0, 3) == pytest.approx(0.4 + 0.16 + 0.064)


def test_continuous_in_r_and_q_at_real_L():
    L = 2.7
    for r0 in (1.0, 0.6):
        a = fn.geometric_sum(r0, L)
        assert fn.geometric_sum(r0 + 1e-5, L) == pytest.approx(a, rel=1e-4)
        assert fn.geometric_sum(r0 - 1e-5, L) == pytest.approx(a, rel=1e-4)
        h = fn.double_sum(r0, r0, L)
        assert fn.double_sum(r0 + 1e-5, r0 - 1e-5, L) == pytest.approx(h, rel=1e-6)
        assert fn.double_sum(r0 + 1e-3, r0, L) == pytest.approx(h, rel=1e-2)


def test_real_L_is_between_integer_sums_for_positive_base():
    for r in (0.3, 0.9, 1.0):
        for L in (1.2, 2.5, 3.9):
            lo = fn.explicit_geometric_sum(r, math.floor(L))
            hi = fn.explicit_geometric_sum(r, math.floor(L) + 1)
            assert lo <= fn.geometric_sum(r, L) <= hi


def test_rhs_zero_without_network():
    for method in ("closed", "linear"):
        # z = 1: r = q = 0
        assert fn.rhs_p(0.8, 1.0, 3.0, method) == 0.0
        assert fn.rhs_s(0.8, 0.4, 1.0, 0.3, 0.2, 3.0, method) == 0.0
        assert fn.rhs_xx(0.8, 0.4, 1.0, 0.3, 0.2, 3.0, method) == 0.0
        # L = 0 (and below): networks of two grains
        for L in (0.0, -0.5):
            assert np.all(fn.rhs_all(0.8, 0.4, 2.0, 0.3, -0.1, 0.2, 0.1, L, method) == 0.0)


def test_rhs_by_hand_at_integer_L():
    Phi, Psi, z, a_c, a_cp, a_f, a_fp = 0.8, 0.4, 1.5, 0.3, -0.1, 0.2, 0.05
    r, q = 0.4, 0.2
    L = 2
    h = (1 + 0) * 0 + (r + q) + (r * r + r * q + q * q)  # l = 1, 2 of sum_i q^i r^(l-i)
    want_p = r + r * r
    want_s = 0.5 * (a_f * (q + q * q) + a_c * h)
    want_xx = want_p + a_fp / 2 * (q + q * q) + a_cp / 2 * h
    for method in ("closed", "linear"):
        got = fn.rhs_all(Phi, Psi, z, a_c, a_cp, a_f, a_fp, L, method)
        assert got == pytest.approx([want_p, want_s, want_xx], rel=1e-12)


def test_energy_constraint_caps_r_at_one():
    # Phi (z - 1) = 1.6 > 1: r = 1 and rhs_p = L
    assert fn.rhs_p(0.8, 3.0, 2.5) == pytest.approx(2.5)


def test_linear_interpolation_between_integer_partial_sums():
    r = 0.5
    got = fn.rhs_p(0.5, 2.0, 1.25, method="linear")
    assert got == pytest.approx(0.75 * r + 0.25 * (r + r * r))
    with pytest.raises(ValueError):
        fn.rhs_p(0.5, 2.0, 1.25, method="floor")


def test_negative_base_real_continuation():
    # real part of the analytic continuation: |q|^L cos(pi L)
    q, L = -0.5, 1.5
    want = q * (1 - (0.5**L) * math.cos(math.pi * L)) / (1 - q)
    assert fn.geometric_sum(q, L) == pytest.approx(want)
    assert math.isfinite(fn.rhs_s(0.8, -0.3, 2.0, 0.3, 0.2, 2.3))


@pytest.mark.parametrize("r", [0.01, 0.1, 0.5, -0.5, 0.97])
@pytest.mark.parametrize("L", [0.02, 0.09, 0.5, 2.5])
def test_real_L_sums_match_closed_forms_at_small_L(r, L):
    """The dilute end of the collapse (z -> 1, L << 1): the real-L continuation equals the
    closed form r (1 - r^L) / (1 - r) (real part for r < 0) and its derivative form."""
    import cmath

    from granular.observables.network_model import geometric_sum, weighted_geometric_sum

    rl = cmath.exp(L * cmath.log(complex(r)))
    g = (r * (1 - rl) / (1 - r)).real
    k = (r * (1 - (L + 1) * rl + L * rl * r) / (1 - r) ** 2).real
    assert geometric_sum(r, L) == pytest.approx(g, rel=1e-9, abs=1e-14)
    assert weighted_geometric_sum(r, L) == pytest.approx(k, rel=1e-7, abs=1e-12)

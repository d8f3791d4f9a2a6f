"""Force-network model rhs: closed forms at real L against explicit sums."""

import itertools
import math

import numpy as np
import pytest

from granular.observables import network_model as fn

BASES = [0.0, 0.3, 0.5, 0.999999, 1.0, 1.0000003, 1.4, -0.3, -0.8]


def _geo(r, L):
    """sum_{l=1}^{L} r^l, term by term (the reference, written here, not the module's)."""
    return float(sum(r**l for l in range(1, int(L) + 1)))


def _double(r, q, L):
    """sum_{l=1}^{L} sum_{i=0}^{l} q^i r^(l-i), term by term."""
    return float(sum(q**i * r ** (l - i) for l in range(1, int(L) + 1) for i in range(l + 1)))


@pytest.mark.parametrize("L", [1, 2, 3, 5, 8])
def test_closed_geometric_sum_equals_explicit(L):
    for r in BASES:
        assert fn.geometric_sum(r, L) == pytest.approx(_geo(r, L), abs=1e-9)
        assert fn.explicit_geometric_sum(r, L) == pytest.approx(_geo(r, L), abs=1e-12)
        want = float(sum(k * r**k for k in range(1, L + 1)))
        assert fn.weighted_geometric_sum(r, L) == pytest.approx(want, abs=1e-8)


@pytest.mark.parametrize("L", [1, 2, 3, 4, 7])
def test_closed_double_sum_equals_explicit(L):
    for r, q in itertools.product(BASES, BASES):
        want = _double(r, q, L)
        assert fn.explicit_double_sum(r, q, L) == pytest.approx(want, abs=1e-12)
        assert fn.double_sum(r, q, L) == pytest.approx(want, rel=1e-7, abs=1e-8), (r, q)


@pytest.mark.parametrize("L", [12, 25, 40])
def test_explicit_double_sum_at_long_chains(L):
    """The module's recurrence against the term-by-term sum where the terms are many and,
    for negative bases, alternate in sign."""
    for r, q in itertools.product(BASES, BASES):
        want = _double(r, q, L)
        assert fn.explicit_double_sum(r, q, L) == pytest.approx(want, rel=1e-12, abs=1e-12)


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
            lo = _geo(r, math.floor(L))
            hi = _geo(r, math.floor(L) + 1)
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


# ---------------------------------------------------------------- one cell (collect) --------


@pytest.mark.parametrize("x", [0.0, 0.3, 0.99, 1.0, 1.7, -0.4])
@pytest.mark.parametrize("n", [0, 1, 2, 5, 11])
def test_both_forms_equal_the_explicit_sums_at_integer_L(x, n):
    ref = _geo(x, n)
    assert fn.geometric_sum(x, n) == pytest.approx(ref, rel=1e-9, abs=1e-12)
    for q in (x, 0.5 * x, x + 0.2, -0.3):
        ref2 = _double(x, q, n)
        assert fn.double_sum(x, q, n) == pytest.approx(ref2, rel=1e-7, abs=1e-10)
    # the linear form interpolates between explicit sums: exact at integer L
    Phi, z = x, 2.0  # r = min(x, 1)
    assert fn.rhs_p(Phi, z, n, "linear") == pytest.approx(
        _geo(min(x, 1.0), n), rel=1e-12, abs=1e-12
    )


def test_rhs_of_cell_limits():
    # a pair network (xi/xi_el = 1) has no excess force
    assert fn.rhs_of_cell(3, 0.8, 0.4, 0.2, 0.1, 0.1, 0.0, 1.0) == (0.0, 0.0, 0.0)
    # one link (L = 1): rhs_p = r, rhs_s = (a_f q + a_c (q + r)) / 2
    z, Phi, Psi, a_c, a_f = 1.5, 0.8, 0.4, 0.2, 0.1
    r, q = Phi * (z - 1), Psi * (z - 1)
    for method in ("closed", "linear"):
        p, s, xx = fn.rhs_of_cell(z, Phi, Psi, a_c, 0.0, a_f, 0.0, 2.0, method)
        assert p == pytest.approx(r)
        assert s == pytest.approx(0.5 * (a_f * q + a_c * (q + r)))
        assert xx == pytest.approx(r)
    # the energy constraint caps r at 1: rhs_p = L
    assert fn.rhs_of_cell(5, 0.8, 0.0, 0, 0, 0, 0, 4.0)[0] == pytest.approx(3.0)
    for missing in (math.nan, None):
        assert all(math.isnan(v) for v in fn.rhs_of_cell(missing, 0.8, 0.4, 0, 0, 0, 0, 2.0))


def test_collect_recomputes_the_rhs_reduce_would_write():
    """A cell without rhs keys: collect's closed and linear rhs are the model's, also for a
    negative q at non-integer L (where the closed form is the real continuation, not the
    linear form: the two forms differ there)."""
    import pandas as pd

    from granular.study.collect import collapse_table

    inputs = dict(z=2.2, Phi=0.7, Psi=-0.3, a_c=0.25, a_c_prime=0.04, a_f=0.12, a_f_prime=-0.02)
    row = dict(e=0.5, nu=0.8, dt=1e-3, **inputs, xi_ratio_span=3.4, xi_ratio_chem=2.0)
    col = collapse_table(pd.DataFrame([row]), "span").iloc[0]
    args = [inputs[k] for k in ("z", "Phi", "Psi", "a_c", "a_c_prime", "a_f", "a_f_prime")]
    for method, suffix in (("closed", ""), ("linear", "_lin")):
        p, s, xx = fn.rhs_of_cell(*args, 3.4, method)
        assert (col[f"rhs_p_span{suffix}"], col[f"rhs_s_span{suffix}"]) == (p, s)
        assert col[f"rhs_xx_span{suffix}"] == xx
    assert col["rhs_s_span"] != col["rhs_s_span_lin"]  # q = -0.36 < 0, L = 2.4
    assert math.isnan(col["rhs_p_corr"])  # no xi_ratio_corr

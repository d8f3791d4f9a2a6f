"""Right-hand sides of the force network model (SPEC section 6; paper Eqs. pconst-sxxconst).

With ``r = min(Phi (z - 1), 1)``, ``q = Psi (z - 1)`` and ``L = xi/xi_el - 1``:

* ``rhs_p  = sum_{l=1}^{L} r^l``
* ``rhs_s  = (1/2) sum_{l=1}^{L} (a_f q^l + a_c sum_{i=0}^{l} q^i r^(l-i))``
* ``rhs_xx = sum_{l=1}^{L} (r^l + (a'_f/2) q^l + (a'_c/2) sum_{i=0}^{l} q^i r^(l-i))``

L is real. The default ``method="closed"`` evaluates the closed-form geometric sums at real L,

* ``G(r, L) = sum_{l=1}^L r^l = r (1 - r^L) / (1 - r)``   (``= L`` at r = 1),
* ``H(r, q, L) = sum_{l=1}^L sum_{i=0}^l q^i r^(l-i) = (r G(r, L) - q G(q, L)) / (r - q)``
  (at r = q: ``sum_l (l + 1) r^l``),

which equal the explicit sums at integer L. A negative base (Psi < 0 for bent chains) has no
real power at non-integer L; we use the real part of the analytic continuation
``q^L = |q|^L exp(i pi L)``, which is exact at integer L and smooth in between.
``method="linear"`` interpolates linearly between the explicit partial sums at floor(L) and
floor(L) + 1 (the alternative SPEC 6 asks for). ``L <= 0`` gives 0 (networks of two grains).
The ``explicit_*`` functions are the plain integer sums, for tests.

Why the continuation and not a switch to the linear form for negative bases (what a second
copy of the model in ``study.collect`` once did): the closed form stays one function, smooth
in L (the linear form has kinks at integer L), and "closed" and "linear" stay two different
forms for every base, as the comparison of the two needs (SPEC 6: the collapse is not an
artefact of the choice); with one implementation, the rhs that collect recomputes for a cell
equal those reduce wrote.

This module is the only implementation of the model: ``observables.reduce`` evaluates it on
the per-step means (errors by the delta method), ``study.collect`` on the reduced keys of a
cell (:func:`rhs_of_cell`) where a reduction did not write them. ``method`` is one of the keys
of ``granular.contracts.RHS_FORMS``; its value is the suffix of the output keys.
"""

from __future__ import annotations

import math

import numpy as np

_NEAR = 1e-6  # |r - q| below this: midpoint formula (cancellation in the difference quotient)
_SERIES = 0.1  # L |r - 1| below this: binomial series (cancellation in the closed forms)


def _pow(r, L):
    """Real part of ``r**L`` continued analytically (principal branch) for negative r."""
    if r >= 0.0:
        return r**L
    return (abs(r) ** L) * math.cos(math.pi * L)


# the binomial series converges only for |eps| < 1; keep it to the neighbourhood of r = 1
_SERIES_EPS = 0.05


def _near_one(eps: float, L: float, nterms: int = 24) -> tuple[float, float]:
    """``S = ((1 + eps)^L - 1) / eps`` and ``dS/dr`` by the binomial series (real L).

    Used where ``L |eps| < _SERIES``: the terms fall like ``(L eps)^k / k!``, while the closed
    forms lose ``~ 1 / (L eps)^2`` of relative precision to cancellation there.
    """
    c = L  # C(L, k) eps^(k-1), k = 1
    d = L * (L - 1.0) / 2.0  # C(L, k) eps^(k-2), k = 2
    s = c
    ds = 0.0
    for k in range(2, nterms + 1):
        c *= (L - k + 1.0) / k * eps
        s += c
        ds += (k - 1.0) * d
        d *= (L - k) / (k + 1.0) * eps
    return s, ds


def geometric_sum(r: float, L: float) -> float:
    """``G(r, L) = sum_{l=1}^{L} r^l = r (1 - r^L) / (1 - r)`` continued to real ``L``.

    0 for L <= 0; ``L`` at r = 1.
    """
    r, L = float(r), float(L)
    if not (math.isfinite(r) and math.isfinite(L)):
        return math.nan
    if L <= 0.0 or r == 0.0:
        return 0.0
    eps = r - 1.0  # exact for r in [0.5, 2]
    if abs(eps) < _SERIES_EPS and abs(L * eps) < _SERIES:
        return r * _near_one(eps, L)[0]
    if r > 0.0:
        return r * math.expm1(L * math.log1p(eps)) / eps
    return r * (1.0 - _pow(r, L)) / (1.0 - r)


def weighted_geometric_sum(r: float, L: float) -> float:
    """``K(r, L) = sum_{l=1}^{L} l r^l = r dG/dr`` continued to real ``L`` (0 for L <= 0)."""
    r, L = float(r), float(L)
    if not (math.isfinite(r) and math.isfinite(L)):
        return math.nan
    if L <= 0.0 or r == 0.0:
        return 0.0
    eps = r - 1.0
    if abs(eps) < _SERIES_EPS and abs(L * eps) < _SERIES:
        s, ds = _near_one(eps, L)
        return r * (s + r * ds)
    rl = _pow(r, L)
    return r * (1.0 - (L + 1.0) * rl + L * rl * r) / (1.0 - r) ** 2


def double_sum(r: float, q: float, L: float) -> float:
    """``H(r, q, L) = sum_{l=1}^{L} sum_{i=0}^{l} q^i r^(l-i)`` continued to real ``L``.

    ``(r G(r) - q G(q)) / (r - q)``; H is symmetric in (r, q), so near r = q the value at the
    midpoint ``sum_l (l + 1) m^l`` is exact to O((r - q)^2).
    """
    r, q, L = float(r), float(q), float(L)
    if L <= 0.0:
        return 0.0
    if abs(r - q) < _NEAR * max(1.0, abs(r), abs(q)):
        m = 0.5 * (r + q)
        return weighted_geometric_sum(m, L) + geometric_sum(m, L)
    return (r * geometric_sum(r, L) - q * geometric_sum(q, L)) / (r - q)


def explicit_geometric_sum(r: float, L: int) -> float:
    """``sum_{l=1}^{L} r^l`` for integer L, term by term."""
    return float(sum(r**l for l in range(1, int(L) + 1)))


def explicit_double_sum(r: float, q: float, L: int) -> float:
    """``sum_{l=1}^{L} sum_{i=0}^{l} q^i r^(l-i)`` for integer L: the inner sums
    ``T_l = sum_{i=0}^{l} q^i r^(l-i)`` by their recurrence ``T_l = r T_{l-1} + q^l``
    (``T_0 = 1``), O(L) operations instead of the O(L^2) terms."""
    r, q = float(r), float(q)
    total = 0.0
    t = 1.0  # T_0
    ql = 1.0  # q^l
    for _ in range(int(L)):
        ql *= q
        t = r * t + ql
        total += t
    return total


def network_rates(Phi: float, Psi: float, z: float) -> tuple[float, float]:
    """``r = min(Phi (z - 1), 1)`` (energy constraint, Eq. constraintone), ``q = Psi (z - 1)``."""
    return min(Phi * (z - 1.0), 1.0), Psi * (z - 1.0)


def _sums(r, q, L, method):
    """(G(r), G(q), H(r, q)) at real L by the chosen method."""
    if not all(math.isfinite(float(v)) for v in (r, q, L)):
        return math.nan, math.nan, math.nan
    if L <= 0.0:
        return 0.0, 0.0, 0.0
    if method == "closed":
        return geometric_sum(r, L), geometric_sum(q, L), double_sum(r, q, L)
    if method == "linear":
        n = math.floor(L)
        w = L - n

        def lin(fn):
            return (1.0 - w) * fn(n) + w * fn(n + 1)

        return (
            lin(lambda k: explicit_geometric_sum(r, k)),
            lin(lambda k: explicit_geometric_sum(q, k)),
            lin(lambda k: explicit_double_sum(r, q, k)),
        )
    raise ValueError(f"method = {method!r}; valid: 'closed', 'linear'")


def rhs_p(Phi, z, L, method="closed") -> float:
    """Rhs of Eq. (pconst): ``sum_{l=1}^{L} r^l``, ``r = min(Phi (z-1), 1)``. Dimensionless."""
    r = min(Phi * (z - 1.0), 1.0)
    return _sums(r, 0.0, L, method)[0]


def rhs_s(Phi, Psi, z, a_c, a_f, L, method="closed") -> float:
    """Rhs of Eq. (sconst): ``(1/2) sum_l (a_f q^l + a_c sum_{i=0}^l q^i r^(l-i))``."""
    r, q = network_rates(Phi, Psi, z)
    _, gq, h = _sums(r, q, L, method)
    return 0.5 * (a_f * gq + a_c * h)


def rhs_xx(Phi, Psi, z, a_c_prime, a_f_prime, L, method="closed") -> float:
    """Rhs of Eq. (sxxconst): ``sum_l (r^l + (a'_f/2) q^l + (a'_c/2) sum_{i=0}^l q^i r^(l-i))``."""
    r, q = network_rates(Phi, Psi, z)
    gr, gq, h = _sums(r, q, L, method)
    return gr + 0.5 * a_f_prime * gq + 0.5 * a_c_prime * h


def rhs_all(Phi, Psi, z, a_c, a_c_prime, a_f, a_f_prime, L, method="closed") -> np.ndarray:
    """``[rhs_p, rhs_s, rhs_xx]`` in one call."""
    return np.array(
        [
            rhs_p(Phi, z, L, method),
            rhs_s(Phi, Psi, z, a_c, a_f, L, method),
            rhs_xx(Phi, Psi, z, a_c_prime, a_f_prime, L, method),
        ]
    )


def rhs_of_cell(z, Phi, Psi, a_c, a_c_prime, a_f, a_f_prime, xi_ratio, method="closed"):
    """``(rhs_p, rhs_s, rhs_xx)`` of one cell from its SPEC 8 keys, ``L = xi_ratio - 1``.

    The arguments are in the order of ``granular.contracts.MODEL_INPUTS`` followed by the
    cell's ``xi_ratio_<estimator>``; all dimensionless. NaN (all three) if any input is
    missing (None) or not finite. Same model as :func:`rhs_all`.
    """
    vals = (z, Phi, Psi, a_c, a_c_prime, a_f, a_f_prime, xi_ratio)
    if not all(v is not None and math.isfinite(float(v)) for v in vals):
        return (math.nan, math.nan, math.nan)
    out = rhs_all(Phi, Psi, z, a_c, a_c_prime, a_f, a_f_prime, float(xi_ratio) - 1.0, method)
    return tuple(float(v) for v in out)

"""Contact-force distribution and spatial correlations of grain forces (SPEC section 4, xi (c)).

* ``P(f)``: histogram of ``f = F / <F>`` over all contacts with P > 0 of the sampled steps
  (``<F>`` the mean over the same contacts); density normalised over all contacts (the
  fraction beyond the last edge is returned separately).
* Grain force ``f_i = sum_j |F_ij|`` over the contacts of grain i at that step (a scalar sum
  of magnitudes: the vector sum is the grain's momentum change per step and vanishes for a
  grain squeezed in a chain, which is exactly where forces are large). Grains without a
  contact have ``f_i = 0`` and are included.
* ``C(r) = <df_i df_j>_{pairs in bin} / <df^2>``, ``df = f - <f>`` with ``<f>`` the mean over
  all grains and sampled steps, unordered pairs of distinct grains, Lees-Edwards minimum image.
  Pairs are binned by the *reduced* distance ``rho = |r_ij| / sigma_ij``, with
  ``sigma_ij = (d_i + d_j) / 2`` the contact distance, so every contact falls at rho = 1
  whatever the two sizes (for the mean diameter 1, rho ~ r). Why: binned by r, the contacts of
  a polydisperse packing spread over r = 0.8 .. 1.2 where few pairs exist at all, the
  per-bin average then divides by tiny pair counts, and xi is dominated by rare small-small
  collisions (on a test equilibrium run xi_el tripled when the bin width went from 0.05 to
  0.2). With rho the contact shell is well populated and, for binary collisions, the peak
  area is ``~ 1 / (2 pi n g(1))``, independent of the bin width and of the collision rate.
* ``xi = integral of max(C, 0) drho`` over a window. Headline window ``[0, rho_max]``
  (``rho_max = (L/2) / d_max``, so every bin is complete under the minimum image): it
  includes the contact peak, so that for purely binary contacts ``xi`` is the area of that
  peak and ``xi / xi_el = 1`` means networks of two grains, as the paper states; longer
  networks add positive correlation at larger rho. The alternative ``tail`` window
  ``[1.5, rho_max]`` (SPEC's literal "beyond the contact peak": 1.5 is past the first minimum
  of g) is reported too; for a binary gas it is pure noise, so its ratio is ill-defined in
  the dilute limit. ``max(C, 0)`` of noise is positive on average, so both carry a small
  positive bias ~ ``sum_bins std(C) drho / sqrt(2 pi)``.

All in units of the mean diameter (lengths) and m gamma_dot^2 d (forces).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

XI_WINDOWS = {"full": 0.0, "tail": 1.5}  # lower ends; the upper end is L/2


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


def r_bins(box: float, dr: float = 0.1, d_max: float = 1.0) -> np.ndarray:
    """Bin edges of the reduced distance rho from 0 to ``(L/2) / d_max``: a pair with
    ``rho`` below that is at ``r < L/2``, where the minimum image is complete."""
    n = max(1, int(math.floor(0.5 * box / d_max / dr)))
    return np.arange(n + 1) * dr


@nb.njit(cache=True, parallel=True)
def _pair_sums(X, Y, F, D, deltas, box, dr, nbins, out):
    n_steps, n = X.shape
    half2 = 0.25 * box * box
    for t in nb.prange(n_steps):
        x = X[t]
        y = Y[t]
        f = F[t]
        d = D[t]
        dlt = deltas[t]
        for a in range(n):
            for b in range(a + 1, n):
                dy = y[b] - y[a]
                k = math.floor(dy / box + 0.5)
                dy -= k * box
                dx = x[b] - x[a] - k * dlt  # Lees-Edwards: the image across y shifts by k delta
                dx -= box * math.floor(dx / box + 0.5)
                r2 = dx * dx + dy * dy
                if r2 < half2:
                    q = int(math.sqrt(r2) / (0.5 * (d[a] + d[b])) / dr)
                    if q < nbins:
                        out[t, q] += f[a] * f[b]
                        out[t, nbins + q] += f[a] + f[b]
                        out[t, 2 * nbins + q] += 1.0


def pair_step_sums(X, Y, F, deltas, box, edges, D=None) -> np.ndarray:
    """Per-step radial pair sums of grain forces, shape ``(n_steps, 3 * n_bins + 3)``.

    ``X, Y, F``: positions and grain forces ``(n_steps, N)``; ``D`` diameters ``(n_steps, N)``
    (default 1: then rho = r); pairs binned by ``rho = r / sigma_ij``; ``deltas``: offsets
    ``(n_steps,)`` (``gamma_dot L t mod L``, 0 for unsheared runs); ``edges`` uniform from 0.
    Columns: ``sum f_a f_b`` per bin, ``sum (f_a + f_b)`` per bin, pair count per bin, then
    ``sum f``, ``sum f^2``, grain count of the step. All linear in the data, so any function
    of their means (C(r), xi) gets a delta-method error.
    """
    X = np.ascontiguousarray(X, dtype=float)
    nbins = edges.size - 1
    dr = float(edges[1] - edges[0])
    out = np.zeros((X.shape[0], 3 * nbins + 3))
    D = np.ones_like(X) if D is None else np.ascontiguousarray(D, dtype=float)
    _pair_sums(
        X,
        np.ascontiguousarray(Y, dtype=float),
        np.ascontiguousarray(F, dtype=float),
        D,
        np.ascontiguousarray(deltas, dtype=float),
        float(box),
        dr,
        nbins,
        out,
    )
    F = np.asarray(F, dtype=float)
    out[:, 3 * nbins] = F.sum(axis=1)
    out[:, 3 * nbins + 1] = (F * F).sum(axis=1)
    out[:, 3 * nbins + 2] = F.shape[1]
    return out


def correlation_from_sums(m, n_bins: int) -> np.ndarray:
    """C(r) per bin from (mean) pair sums (:func:`pair_step_sums` column order); 0 in empty bins."""
    m = np.asarray(m, dtype=float)
    A, B, K = m[:n_bins], m[n_bins : 2 * n_bins], m[2 * n_bins : 3 * n_bins]
    sf, sf2, ng = m[3 * n_bins], m[3 * n_bins + 1], m[3 * n_bins + 2]
    fbar = sf / ng
    var = sf2 / ng - fbar * fbar
    num = A - fbar * B + fbar * fbar * K
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(K > 0, num / np.where(K > 0, K, 1.0) / var, 0.0)
    return c


def correlation_length(edges, C, r_lo: float = 0.0, r_hi: float | None = None) -> float:
    """``xi = integral of max(C, 0) dr`` over bins whose centres lie in ``[r_lo, r_hi)``."""
    centres = 0.5 * (edges[:-1] + edges[1:])
    r_hi = edges[-1] if r_hi is None else r_hi
    sel = (centres >= r_lo) & (centres < r_hi)
    c = np.asarray(C, dtype=float)[sel]
    if not np.all(np.isfinite(c)):
        return math.nan
    return float(np.sum(np.maximum(c, 0.0) * np.diff(edges)[sel]))


def xi_from_sums(m, edges, window: str = "full") -> float:
    """xi of the named window (:data:`XI_WINDOWS`) from (mean) pair sums."""
    return correlation_length(edges, correlation_from_sums(m, edges.size - 1), XI_WINDOWS[window])

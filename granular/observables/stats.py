"""Means and honest standard errors of correlated time series (SPEC section 1, 4).

Every observable of a cell is a smooth function of the means of a few per-step series (a
stress component per step, or per sampled step a count and a sum over contacts). Successive
steps are correlated, so the naive ``std / sqrt(n)`` underestimates the error. This module:

* estimates the integrated autocorrelation time ``tau_int = 1/2 + sum_k rho(k)`` of a series
  with Sokal's automatic window (smallest ``M >= WINDOW_C * tau(M)``);
* block-averages with a block length chosen from it, ``b = ceil(BLOCK_TAU_FACTOR * tau_int)``,
  keeping at least ``MIN_BLOCKS`` blocks. For exponentially correlated noise the block
  variance underestimates the variance of the mean by a relative ``~ 2 tau_int / b``, i.e.
  about 5 % in the standard error at ``b = 10 tau_int``. When the series is too short for that
  block length (``limited=True``) the error is flagged: it is then an underestimate;
* gives paired estimators: a function ``f`` of several means gets its error from the delta
  method applied to the same blocks of all series at once. The per-step influence series
  ``y_t = sum_k df/dm_k (x_kt - m_k)`` is block-averaged as above (its own autocorrelation
  sets the block length). For ``(p_s - p_bc) / p_bc`` that is the ratio of means
  ``<p_s - p_bc> / <p_bc>`` with the correlated noise of numerator and denominator kept,
  which is what SPEC 4 asks for ("averaged from per-step differences"). The ratio of means is
  used rather than the mean of per-step ratios because ``p_bc`` of one step can be zero in a
  dilute cell. :func:`delta_method_many` does the same for a vector of functions (one
  influence series and block length each), optionally with at least ``min_blocks`` blocks
  (the force correlation's errors: >= 20 blocks, docs/xi.md).

Series are 1-D float arrays of shape ``(n,)``; a set of series is an array ``(n, k)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WINDOW_C = 6.0  # Sokal window constant
BLOCK_TAU_FACTOR = 10.0  # block length in units of tau_int
MIN_BLOCKS = 20  # fewest blocks an error is computed from before it is flagged as limited
CURVE_MIN_BLOCKS = 10  # fewest blocks of a blocking-curve point that may set the block length
# An error estimate needs the events to be spread over time: a ratio whose denominator is
# nonzero at fewer sampled steps has none (one step holding all the events makes its
# influence series vanish identically; seen: Phi_err = 5e-10 at e = 0.92, nu = 0.7).
MIN_CONTRIBUTING_STEPS = 20
# A standard error at or below this fraction of |value| is round-off on an influence series
# that vanishes identically (e.g. z = 1 at every step: only isolated pairs), not an
# estimate; a block error of a run of at most ~1e6 samples is never known to be this small.
ERR_ROUNDOFF = 1e-9


@dataclass(frozen=True)
class BlockResult:
    """Mean of a series and its block-averaging standard error.

    ``block`` is the block length (in samples), ``n_blocks`` the number of blocks used,
    ``tau_int`` the integrated autocorrelation time (samples), ``limited`` is True when the
    series held fewer than ``MIN_BLOCKS`` blocks of the wanted length (the error is then
    likely an underestimate).
    """

    mean: float
    err: float
    block: int
    n_blocks: int
    tau_int: float
    limited: bool


def autocorrelation(x) -> np.ndarray:
    """Normalised autocorrelation ``rho(k)``, k = 0..n-1, of a 1-D series (FFT, biased form)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    d = x - x.mean()
    var = np.dot(d, d)
    if n == 0 or var <= 0.0:
        out = np.zeros(n)
        if n:
            out[0] = 1.0
        return out
    m = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(d, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:n]
    return acf / acf[0]


def integrated_autocorr_time(x, c: float = WINDOW_C) -> float:
    """Integrated autocorrelation time ``tau_int = 1/2 + sum_{k=1}^{M} rho(k)`` (samples).

    The window M is the smallest with ``M >= c * tau_int(M)`` (Sokal, "Monte Carlo methods in
    statistical mechanics", 1996); ``tau_int = 0.5`` for uncorrelated data, and the variance of
    the mean is ``2 tau_int var / n``. Returns 0.5 for a constant series.
    """
    rho = autocorrelation(x)
    n = rho.size
    if n < 2:
        return 0.5
    tau = 0.5 + np.cumsum(rho[1:])  # tau[M-1] = tau_int with window M
    m = np.arange(1, n)
    ok = np.nonzero(m >= c * tau)[0]
    t = tau[ok[0]] if ok.size else tau[max(0, n // 2 - 1)]
    return float(max(t, 0.5))


def block_length(x, n_total: int | None = None) -> tuple[int, bool, float]:
    """Block length for ``x``, and whether its error is ``limited`` (likely an underestimate).

    ``b = max(ceil(BLOCK_TAU_FACTOR * tau_int), b_max)``, where ``b_max`` is the block size
    ``2^k`` (at least ``CURVE_MIN_BLOCKS`` blocks) of the largest error on the blocking curve.
    Why both: the Sokal window sees the fast decay of a per-step stress series and stops
    early, missing a slow mode of small amplitude (sheared dense flows fluctuate over ~1 strain
    unit; at (e, nu) = (0.5, 0.7) the tau-only error was 3x below the scatter of independent
    runs). Taking the curve's maximum is conservative for a plateaued curve (a few per cent to
    ~20 % high for AR(1), from the noise of the plateau). ``limited`` is True when the curve
    is still rising (by more than twice its noise) at its last admissible size (no plateau:
    the series is too short for its slowest correlations) or when the tau-based length
    exceeds ``n / MIN_BLOCKS``.

    Returns ``(b, limited, tau_int)``.
    """
    x = np.asarray(x, dtype=float)
    n = x.size if n_total is None else n_total
    tau = integrated_autocorr_time(x)
    want = max(1, math.ceil(BLOCK_TAU_FACTOR * tau))
    cap = max(1, n // MIN_BLOCKS)
    limited = want > cap
    want = min(want, cap)
    sizes, errs = blocking_curve(x)
    ok = x.size // sizes >= CURVE_MIN_BLOCKS
    if ok.sum() >= 2:
        sizes, errs = sizes[ok], errs[ok]
        k = int(np.argmax(errs))
        if k == errs.size - 1:
            nb = x.size // sizes[k]
            noise = 1.0 / math.sqrt(2.0 * (nb - 1))  # relative noise of a block error
            if errs[k] > errs[k - 1] * (1.0 + 2.0 * noise):
                limited = True
        want = max(want, int(sizes[k]))
    return want, limited, tau


def block_means(x, b: int) -> np.ndarray:
    """Means of consecutive blocks of ``b`` samples along axis 0 (the incomplete tail block is
    dropped). ``x`` of shape ``(n,)`` or ``(n, k)``; returns ``(n // b,)`` or ``(n // b, k)``."""
    x = np.asarray(x, dtype=float)
    nb = x.shape[0] // b
    return x[: nb * b].reshape((nb, b) + x.shape[1:]).mean(axis=1)


def block_average(x, block: int | None = None, min_blocks: int | None = None) -> BlockResult:
    """Mean of the 1-D series ``x`` and its standard error by block averaging.

    The mean is over all samples; the error is ``std(block means, ddof=1) / sqrt(n_blocks)``
    with the block length of :func:`block_length` (or ``block`` if given). With
    ``min_blocks`` the automatic length is capped at ``n // min_blocks`` so that at least
    ``min_blocks`` contiguous blocks enter the error; ``limited`` is then also True when
    ``BLOCK_TAU_FACTOR tau_int`` exceeds the cap (blocks that short are not long compared
    with the correlation time: the error is likely an underestimate). NaN error for fewer
    than 2 blocks.
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    if n == 0:
        return BlockResult(math.nan, math.nan, 0, 0, math.nan, True)
    mean = float(x.mean())
    if block is None:
        b, limited, tau = block_length(x)
        if min_blocks is not None:
            # the tau-based length must fit min_blocks times; the curve's maximum may sit one
            # power of 2 beyond the cap by noise alone (a rising curve is already flagged)
            cap = max(1, n // int(min_blocks))
            limited = limited or math.ceil(BLOCK_TAU_FACTOR * tau) > cap
            b = min(b, cap)
    else:
        b, limited, tau = int(block), False, integrated_autocorr_time(x)
    bm = block_means(x, b)
    nb = bm.size
    if nb < 2:
        return BlockResult(mean, math.nan, b, nb, tau, True)
    err = float(bm.std(ddof=1) / math.sqrt(nb))
    floor = CURVE_MIN_BLOCKS if min_blocks is None else int(min_blocks)
    return BlockResult(mean, err, b, nb, tau, limited or nb < floor)


def error_log_sd(block_means_) -> float:
    """Standard deviation of ``ln(err)`` for the block error ``err = std(bm)/sqrt(nb)`` of
    ``nb`` block means ``bm``: ``var(s^2)/s^4 = (kappa - (nb - 3)/(nb - 1))/nb`` (the sampling
    variance of a sample variance, ``kappa`` the kurtosis of the block means, estimated from
    them), and ``var(ln s) = var(s^2)/(4 s^4)``; ``1/sqrt(2 (nb - 1))`` for Gaussian block
    means. NaN for fewer than 4 blocks. Used where an error itself enters a result (the upper
    bound of the force correlation length, docs/xi.md)."""
    bm = np.asarray(block_means_, dtype=float)
    nb = bm.size
    if nb < 4:
        return math.nan
    d = bm - bm.mean()
    m2 = float(np.mean(d * d))
    if m2 <= 0.0:
        return math.nan
    kappa = float(np.mean(d**4)) / (m2 * m2)
    var_rel = max(kappa - (nb - 3.0) / (nb - 1.0), 0.0) / nb
    return math.sqrt(var_rel / 4.0)


def mean_err(x) -> tuple[float, float]:
    """``(mean, standard error)`` of a correlated 1-D series (:func:`block_average`)."""
    r = block_average(x)
    return r.mean, r.err


def blocking_curve(x) -> tuple[np.ndarray, np.ndarray]:
    """Flyvbjerg-Petersen blocking transformation, for diagnostics and figures.

    Returns block sizes ``2^k`` and the naive standard error of the mean computed from blocks
    of that size; the curve rises and plateaus at the true error once ``2^k >> tau_int``.
    """
    x = np.asarray(x, dtype=float)
    sizes, errs = [], []
    b = 1
    while x.size // b >= 4:
        bm = block_means(x, b)
        sizes.append(b)
        errs.append(bm.std(ddof=1) / math.sqrt(bm.size))
        b *= 2
    return np.asarray(sizes), np.asarray(errs)


def jacobian(func, m: np.ndarray, scale: np.ndarray, n_out: int | None = None) -> np.ndarray:
    """Central-difference Jacobian ``(n_out, k)`` of ``func`` (length-k means -> 1-D array of
    n_out values) at ``m``; steps ``1e-6 (|m_k| + scale_k)``. A column with a zero step (a
    constant series) stays 0: it contributes nothing to the influence series. ``n_out``, if
    the caller knows it, spares the evaluation of ``func(m)`` that only counts the outputs."""
    if n_out is None:
        n_out = np.atleast_1d(np.asarray(func(m), dtype=float)).size
    J = np.zeros((n_out, m.size))
    for k in range(m.size):
        h = 1e-6 * (abs(m[k]) + scale[k])
        if h == 0.0 or not np.isfinite(h):
            continue
        mp = m.copy()
        mm = m.copy()
        mp[k] += h
        mm[k] -= h
        fp = np.atleast_1d(np.asarray(func(mp), dtype=float))
        fm = np.atleast_1d(np.asarray(func(mm), dtype=float))
        J[:, k] = (fp - fm) / (2.0 * h)
    return J


def _gradient(func, m: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Central-difference gradient of the scalar ``func`` at ``m`` (:func:`jacobian`)."""
    return jacobian(lambda v: [float(func(v))], m, scale, n_out=1)[0]


def influence(func, X) -> tuple[np.ndarray, np.ndarray]:
    """Values ``func(m)`` at the column means ``m`` of ``X`` ``(n, k)`` and the influence
    series ``Y = (X - m) J^T`` ``(n, n_out)`` of the linearised estimator (:func:`jacobian`):
    the variance of the mean of ``Y[:, o]`` is the delta-method variance of output o."""
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    m = X.mean(axis=0) if X.shape[0] else np.full(X.shape[1], math.nan)
    value = np.atleast_1d(np.asarray(func(m), dtype=float))
    if X.shape[0] < 2 or not np.any(np.isfinite(value)):
        return value, np.full((X.shape[0], value.size), math.nan)
    J = jacobian(func, m, X.std(axis=0), n_out=value.size)
    return value, (X - m) @ J.T


def delta_method_many(func, X, min_blocks: int | None = MIN_BLOCKS):
    """Delta method for a vector-valued ``func`` of the column means of ``X`` ``(n, k)``.

    Each output's influence series (:func:`influence`) is block-averaged on its own with the
    automatic block length (:func:`block_average`), capped so that at least ``min_blocks``
    contiguous blocks remain. Returns ``(value (n_out,), [BlockResult per output])``; an
    output whose value is not finite gets a NaN error.
    """
    value, Y = influence(func, X)
    res = []
    for o in range(value.size):
        if not np.isfinite(value[o]) or not np.all(np.isfinite(Y[:, o])) or Y.shape[0] < 2:
            res.append(BlockResult(0.0, math.nan, 0, 0, math.nan, True))
        else:
            res.append(block_average(Y[:, o], min_blocks=min_blocks))
    return value, res


def delta_method(func, X, grad=None) -> tuple[float, float]:
    """Value ``func(m)`` at the column means ``m`` of ``X`` and its standard error.

    ``X`` has shape ``(n, k)``: k series sampled at the same n steps. ``func`` maps a length-k
    array of means to a float. The error is the block-averaging error (block length from
    the autocorrelation of the influence series) of ``y_t = grad . (X_t - m)``, the linearised
    estimator, so correlations between the k series are kept. ``grad`` may be given as a
    callable ``grad(m) -> (k,)``; otherwise central differences are used (fine for kinks
    such as ``max(C, 0)``, which are of measure zero).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        X = X[:, None]
    n = X.shape[0]
    if n == 0:
        return math.nan, math.nan
    m = X.mean(axis=0)
    value = float(func(m))
    if n < 2 or not np.isfinite(value):
        return value, math.nan
    g = np.asarray(grad(m), dtype=float) if grad is not None else _gradient(func, m, X.std(axis=0))
    if not np.all(np.isfinite(g)):
        return value, math.nan
    y = (X - m) @ g
    return value, block_average(y).err


def ratio_of_means(num, den) -> tuple[float, float]:
    """``<num> / <den>`` and its delta-method error from the paired series (same steps)."""
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    mn, md = num.mean() if num.size else math.nan, den.mean() if den.size else math.nan
    if num.size == 0 or md == 0.0:
        return math.nan, math.nan
    r = mn / md
    y = (num - r * den) / md  # influence series of the ratio
    return float(r), block_average(y).err


def estimated_error(value: float, err: float, contributing_steps: int | None = None) -> float:
    """``err`` where it is an estimate, else NaN: fewer than :data:`MIN_CONTRIBUTING_STEPS`
    sampled steps contribute to the estimator (``contributing_steps``, if given), or
    ``err <= ERR_ROUNDOFF |value|`` (zero by construction, not by measurement)."""
    if contributing_steps is not None and contributing_steps < MIN_CONTRIBUTING_STEPS:
        return math.nan
    if not err > ERR_ROUNDOFF * abs(value):
        return math.nan
    return float(err)

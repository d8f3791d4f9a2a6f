"""Block averaging and paired estimators against analytic standard errors (observables.stats)."""

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from granular.observables import stats


def ar1(rng, a, n, sigma=1.0):
    """Stationary AR(1) series with unit-variance marginal: x_t = a x_{t-1} + sqrt(1-a^2) eps."""
    eps = rng.standard_normal(n) * math.sqrt(1 - a * a) * sigma
    x0 = rng.standard_normal() * sigma
    y, _ = lfilter([1.0], [1.0, -a], eps, zi=[a * x0])
    return y


def test_iid_error_is_sigma_over_sqrt_n():
    rng = np.random.default_rng(1)
    errs = [stats.block_average(rng.standard_normal(4000)).err for _ in range(50)]
    # conservative by design (the blocking curve's maximum, see stats.block_length): at most
    # ~15 % above the exact 1/sqrt(n), never below it by more than the noise
    ratio = np.mean(errs) * math.sqrt(4000)
    assert 0.95 < ratio < 1.15


def test_tau_int_of_ar1():
    a = 0.8
    rng = np.random.default_rng(2)
    taus = [stats.integrated_autocorr_time(ar1(rng, a, 1 << 15)) for _ in range(20)]
    # tau_int = 1/2 + sum_k a^k = (1 + a) / (2 (1 - a)) = 4.5; the window cut biases low slightly
    assert np.mean(taus) == pytest.approx((1 + a) / (2 * (1 - a)), rel=0.05)


def test_ar1_block_error_matches_analytic_over_seeds():
    a, n, n_seeds = 0.8, 1 << 14, 200
    analytic = 1 / math.sqrt(n) * math.sqrt((1 + a) / (1 - a))
    rng = np.random.default_rng(3)
    means, errs = [], []
    for _ in range(n_seeds):
        r = stats.block_average(ar1(rng, a, n))
        means.append(r.mean)
        errs.append(r.err)
        assert not r.limited
    means, errs = np.array(means), np.array(errs)
    # the analytic formula itself describes the scatter of the means (checks the generator)
    assert means.std(ddof=1) == pytest.approx(analytic, rel=0.15)
    # block error: conservative by design (the maximum of the plateaued blocking curve is a
    # few per cent to ~15 % high), never the tau-only underestimate
    ratio = errs.mean() / analytic
    assert 0.95 < ratio < 1.15
    # and honest coverage of the 2-sigma interval (expected ~95 %)
    cover = np.mean(np.abs(means) < 2 * errs)
    assert 0.90 < cover < 0.99


def test_slow_mode_of_small_amplitude_is_not_missed():
    """A fast AR(1) plus a slow one carrying 6 % of the variance but ~90 % of the variance of
    the mean (like a sheared dense flow's stress): the Sokal-window tau alone misses the
    slow mode; the blocking-curve length recovers the analytic error."""
    n, a1, a2, s2 = 1 << 16, 0.5, 0.995, 0.25
    # variance of the mean of a stationary AR(1) with marginal variance v: v (1 + a)/(1 - a)/n
    analytic = math.sqrt((1 * (1 + a1) / (1 - a1) + s2**2 * (1 + a2) / (1 - a2)) / n)
    rng = np.random.default_rng(11)
    new, old, means = [], [], []
    for _ in range(30):
        x = ar1(rng, a1, n) + ar1(rng, a2, n, sigma=s2)
        r = stats.block_average(x)
        new.append(r.err)
        means.append(r.mean)
        b = math.ceil(stats.BLOCK_TAU_FACTOR * stats.integrated_autocorr_time(x))
        bm = stats.block_means(x, b)
        old.append(bm.std(ddof=1) / math.sqrt(bm.size))
    assert np.std(means, ddof=1) == pytest.approx(analytic, rel=0.3)  # checks the generator
    assert np.mean(old) / analytic < 0.75  # what the tau-only rule reported
    assert 0.85 < np.mean(new) / analytic < 1.2


def test_short_series_is_flagged_limited():
    rng = np.random.default_rng(4)
    r = stats.block_average(ar1(rng, 0.99, 500))
    assert r.limited
    assert r.n_blocks >= 2


def test_constant_series_has_zero_error():
    r = stats.block_average(np.full(100, 3.0))
    assert r.mean == 3.0 and r.err == 0.0


def test_ratio_of_means_keeps_paired_noise():
    """num = 2 den + small noise: the ratio's error is set by the small noise, not by den's."""
    rng = np.random.default_rng(5)
    n, vals, errs = 5000, [], []
    for _ in range(100):
        den = 1.0 + 0.5 * ar1(rng, 0.9, n)
        num = 2.0 * den + 0.01 * rng.standard_normal(n)
        r, e = stats.ratio_of_means(num, den)
        vals.append(r)
        errs.append(e)
    scatter = np.std(vals, ddof=1)
    assert scatter < 1e-3  # paired: far below the unpaired ~0.5 * sqrt(19 / n) * 2
    assert np.mean(errs) == pytest.approx(scatter, rel=0.2)


def test_delta_method_equals_ratio_of_means():
    rng = np.random.default_rng(6)
    den = 2.0 + ar1(rng, 0.5, 3000)
    num = 1.0 + 0.3 * den + 0.2 * rng.standard_normal(3000)
    v1, e1 = stats.ratio_of_means(num, den)
    v2, e2 = stats.delta_method(lambda m: m[0] / m[1], np.column_stack([num, den]))
    assert v1 == pytest.approx(v2, rel=1e-12)
    assert e1 == pytest.approx(e2, rel=1e-3)


def test_blocking_curve_plateaus_at_the_analytic_error():
    a, n = 0.9, 1 << 16
    x = ar1(np.random.default_rng(7), a, n)
    sizes, errs = stats.blocking_curve(x)
    analytic = 1 / math.sqrt(n) * math.sqrt((1 + a) / (1 - a))
    assert errs[0] < 0.4 * analytic  # naive error far too small
    plateau = errs[(sizes >= 256) & (sizes <= 2048)]
    assert np.all(np.abs(plateau / analytic - 1) < 0.35)


def test_error_log_sd_is_the_spread_of_ln_err():
    """sd(ln err) of a block error from nb block means: 1/sqrt(2 (nb - 1)) for Gaussian block
    means (chi-square with nb - 1 dof), larger for heavier tails (Laplace: kurtosis 6); both
    against the spread of ln(err) over many independent sets of block means."""
    rng = np.random.default_rng(8)
    nb = 40
    for draw, kurt in ((rng.standard_normal, 3.0), (lambda s: rng.laplace(size=s), 6.0)):
        bms = draw((4000, nb))
        spread = np.std(np.log(bms.std(axis=1, ddof=1)))
        est = np.array([stats.error_log_sd(b) for b in bms[:400]])
        exact = math.sqrt((kurt - (nb - 3) / (nb - 1)) / (4 * nb))
        assert spread == pytest.approx(exact, rel=0.1)
        # the kurtosis is estimated from the same 40 block means: a little low
        assert np.sqrt(np.mean(est**2)) == pytest.approx(spread, rel=0.2)
    assert math.isnan(stats.error_log_sd([1.0, 2.0, 3.0]))


def test_min_blocks_caps_the_block_length_and_flags_it():
    x = ar1(np.random.default_rng(9), 0.95, 400)  # tau_int ~ 19.5: 10 tau does not fit 20 times
    r = stats.block_average(x, min_blocks=20)
    assert r.n_blocks >= 20 and r.block == 20 and r.limited
    assert stats.block_average(x).n_blocks < 20  # without the cap: fewer, longer blocks


def test_a_ratio_that_is_the_same_at_every_step_has_no_error_estimate():
    """z = 1 at every sampled step (only isolated pairs): the delta method's influence series
    vanishes identically and its block error is round-off, which is no estimate (NaN); a
    ratio that fluctuates keeps its error; too few contributing steps give NaN too."""
    rng = np.random.default_rng(10)
    n1 = rng.integers(1, 9, size=200).astype(float)
    const = np.column_stack([n1, n1])  # numerator = denominator at every step
    v, e = stats.delta_method(lambda m: m[0] / m[1], const)
    assert v == 1.0 and e < stats.ERR_ROUNDOFF  # round-off, not a measurement
    assert math.isnan(stats.estimated_error(v, e, 200))
    noisy = np.column_stack([n1 + rng.integers(0, 3, size=200), n1])
    v, e = stats.delta_method(lambda m: m[0] / m[1], noisy)
    assert stats.estimated_error(v, e, 200) == e > 0
    assert math.isnan(stats.estimated_error(v, e, stats.MIN_CONTRIBUTING_STEPS - 1))

"""The converged study's statistics (issue 12): Richardson extrapolation to dt -> 0, seeds
combined with block errors, the seed-consistency counts, the dt-bias table, and the
`granular collect --runs` command that writes them.

Every expected value is an independent fact: the exact limit of exact polynomial data, the
chi^2 distribution's mean, the normal distribution's tail probabilities, the sampling
spread of Monte Carlo draws of known sigma.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from granular.study import convergence as cv

DT = np.array([0.0005, 0.001, 0.002])


# ---------------------------------------------------------------- Richardson ---------------


@pytest.mark.parametrize("err", [np.array([0.1, 0.2, 0.05]), np.ones(3)])
def test_exact_linear_data_give_the_exact_limit(err):
    y = 3.0 - 40.0 * DT
    fit = cv.richardson(DT, y, err)
    assert fit.extrapolated == pytest.approx(3.0, abs=1e-12)
    assert fit.slope == pytest.approx(-40.0, rel=1e-9)
    assert fit.chi2 == pytest.approx(0.0, abs=1e-18)
    assert fit.dof == 1
    # beta_0 is a linear combination of the y whose weights sum to 1 (a constant is kept)
    assert fit.coef.sum() == pytest.approx(1.0)
    assert np.dot(fit.coef, y) == pytest.approx(3.0)
    assert fit(DT) == pytest.approx(y)


def test_unweighted_error_of_two_points_is_the_textbook_one():
    # two points, dt1 and dt2 = 2 dt1, equal errors s: y0 = 2 y1 - y2, err = s sqrt(5)
    fit = cv.richardson([0.001, 0.002], [1.0, 1.5], [0.1, 0.1])
    assert fit.extrapolated == pytest.approx(0.5)
    assert fit.err == pytest.approx(0.1 * math.sqrt(5))
    assert fit.dof == 0 and math.isnan(fit.chi2_dof)


def test_one_dt_gives_no_limit_and_nan_values_are_dropped():
    assert math.isnan(cv.richardson([0.001], [1.0], [0.1]).extrapolated)
    fit = cv.richardson(DT, [math.nan, 1.0, 1.5], [0.1, 0.1, 0.1])
    assert fit.extrapolated == pytest.approx(0.5) and fit.dof == 0


def test_identical_values_without_errors_are_exact():
    # rhs clipped at 0 (xi/xi_el <= 1) at every dt: error 0, limit 0
    fit = cv.richardson(DT, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert fit.extrapolated == 0.0 and fit.err == 0.0
    # differing values without usable errors: unweighted line, unknown error
    fit = cv.richardson(DT, [1.0, 1.1, 1.3], [0.0, math.nan, 0.1])
    assert math.isfinite(fit.extrapolated) and math.isnan(fit.err)


@pytest.mark.parametrize("bad", [0.0, math.nan, 1e-10])
def test_a_point_without_a_valid_error_is_left_out_of_the_fit(bad):
    """z_tau of issue 12: a point whose error is 0, NaN or round-off (an influence series
    that vanishes identically) has weight 0, not infinite. The other two, dt1 and
    dt2 = 2 dt1 with equal errors s, give the line through them: y0 = 2 y1 - y2 = 1.0,
    err = s sqrt(2^2 + 1^2) = 0.1 sqrt(5), dof 0."""
    fit = cv.richardson(DT, [1.0, 1.2, 1.4], [bad, 0.1, 0.1])
    assert list(fit.used) == [False, True, True]
    assert fit.extrapolated == pytest.approx(1.0)
    assert fit.err == pytest.approx(0.1 * math.sqrt(5))
    assert fit.dof == 0 and math.isnan(fit.chi2_dof)
    # the limit's coefficients act on the points that entered: 2 y1 - y2
    assert fit.coef == pytest.approx([2.0, -1.0])


def test_fewer_than_two_valid_errors_give_a_limit_without_an_error():
    """One valid error of three: the unweighted least-squares line through all three,
    by hand with x = dt / 1e-3 = (0.5, 1, 2), y = (1.0, 1.2, 1.4): xbar = 7/6, ybar = 1.2,
    Sxx = 7/6, Sxy = 0.3, slope = 9/35, y0 = ybar - slope xbar = 0.9; error NaN."""
    fit = cv.richardson(DT, [1.0, 1.2, 1.4], [0.0, math.nan, 0.1])
    assert fit.extrapolated == pytest.approx(0.9)
    assert fit.slope == pytest.approx(9 / 35 * 1e3)
    assert math.isnan(fit.err) and list(fit.used) == [True, True, True]
    # identical values: exact (error 0) only where every error is exactly 0 (a clipped
    # quantity); unknown errors leave the error unknown
    assert cv.richardson(DT, [1.0] * 3, [0.0] * 3).err == 0.0
    fit = cv.richardson(DT, [1.0] * 3, [math.nan] * 3)
    assert fit.extrapolated == pytest.approx(1.0) and math.isnan(fit.err)


def test_valid_errors_and_seeds_without_block_errors():
    assert list(cv.valid_errors([1.0, 1.0, 0.0, 2.0], [0.1, 1e-10, 0.0, math.nan])) == [
        True, False, False, False,
    ]  # fmt: skip
    # a seed whose block error is no estimate: the seed scatter alone, sd / sqrt(k)
    m = cv.combine_seeds([1.0, 1.1, 1.2], [0.0, 0.05, 0.05])
    assert math.isnan(m.err_blocks) and m.err == pytest.approx(0.1 / math.sqrt(3))
    # seeds that agree exactly with unknown block errors: unknown, not 0
    assert math.isnan(cv.combine_seeds([1.0, 1.0, 1.0], [math.nan] * 3).err)
    assert math.isnan(cv.combine_seeds([1.0, 1.0], [1e-11, 2e-11]).err)
    # ... with block errors exactly 0 (clipped at a bound): exact
    assert cv.combine_seeds([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]).err == 0.0


def test_birge_ignores_round_off_errors():
    """A group holding a round-off error (z = 1 +- 1e-10 beside 1.1 +- 0.05) adds nothing;
    the other, (1.0, 1.2) +- 0.1: weighted mean 1.1, chi^2 = 2 (0.1 / 0.1)^2 = 2, dof 1."""
    groups = [([1.0, 1.1], [1e-10, 0.05]), ([1.0, 1.2], [0.1, 0.1])]
    assert cv.birge(groups) == (pytest.approx(2.0), 1)
    assert cv.error_scale(groups) == pytest.approx(math.sqrt(2.0))
    assert cv.pair_pulls([1.0, 1.1], [1e-10, 0.05]).size == 0


def test_gaussian_noise_chi2_and_error_are_calibrated():
    """Noise of known sigma: over many draws chi^2/dof averages 1 (chi^2_1 has mean 1),
    the reported error equals the spread of the extrapolated values, pulls are N(0, 1)."""
    rng = np.random.default_rng(1)
    sigma = np.array([0.02, 0.015, 0.01])
    truth = 2.0 + 25.0 * DT
    n = 4000
    fits = [cv.richardson(DT, truth + sigma * rng.standard_normal(3), sigma) for _ in range(n)]
    chi2 = np.array([f.chi2_dof for f in fits])
    y0 = np.array([f.extrapolated for f in fits])
    err = fits[0].err
    assert all(f.err == pytest.approx(err) for f in fits[:10])  # errors do not depend on y
    # mean of chi^2_1 is 1 with sd sqrt(2/n) = 0.022
    assert chi2.mean() == pytest.approx(1.0, abs=4 * math.sqrt(2 / n))
    # sample sd of y0 against the reported error: relative spread 1/sqrt(2n) = 1.1 %
    assert y0.std(ddof=1) == pytest.approx(err, rel=4 / math.sqrt(2 * n))
    pulls = (y0 - 2.0) / err
    assert np.mean(np.abs(pulls) > 2) == pytest.approx(cv.P_GT2, abs=4 * math.sqrt(cv.P_GT2 / n))
    # the p-values of a correct model are uniform: about 1 % below 0.01
    p = np.array([f.p_value for f in fits])
    assert np.mean(p < 0.01) == pytest.approx(0.01, abs=4 * math.sqrt(0.01 / n))


def test_curved_data_reject_the_first_order_and_a_quadratic_recovers_them():
    dt = np.array([0.0005, 0.001, 0.002, 0.004])
    y = 1.0 + 10.0 * dt + 2.0e4 * dt**2  # curvature 0.32 at dt = 4e-3
    err = np.full(4, 0.002)
    lin = cv.richardson(dt, y, err)
    assert lin.p_value < 1e-6 and lin.chi2_dof > 50
    quad = cv.richardson(dt, y, err, order=2)
    assert quad.extrapolated == pytest.approx(1.0, abs=1e-10)
    assert quad.chi2 == pytest.approx(0.0, abs=1e-12)
    assert quad(dt) == pytest.approx(y)


# ---------------------------------------------------------------- seeds --------------------


def test_seed_mean_formula():
    m = cv.combine_seeds([1.0, 2.0, 3.0], [0.1, 0.1, 0.1])
    assert m.value == 2.0 and m.n == 3
    assert m.err_seeds == pytest.approx(1.0 / math.sqrt(3))  # sd 1 over sqrt 3
    assert m.err_blocks == pytest.approx(0.1 / math.sqrt(3))
    assert m.err == m.err_seeds
    # a chance-small scatter does not undercut the block errors
    m = cv.combine_seeds([1.0, 1.0, 1.0], [0.3, 0.3, 0.3], scale=2.0)
    assert m.err == pytest.approx(2.0 * 0.3 / math.sqrt(3))
    # one seed: the scaled block error
    m = cv.combine_seeds([5.0], [0.2], scale=1.5)
    assert m.err == pytest.approx(0.3) and math.isnan(m.err_seeds)


def _groups(rng, n_groups, k, sigma, reported):
    """n_groups groups of k draws of N(mu_g, sigma^2), each reported with error ``reported``."""
    mus = rng.uniform(1, 5, n_groups)
    return [(mu + sigma * rng.standard_normal(k), np.full(k, reported)) for mu in mus], mus


def test_birge_ratio_measures_underestimated_errors():
    rng = np.random.default_rng(2)
    groups, _ = _groups(rng, 2000, 3, sigma=0.2, reported=0.1)  # errors 2x too small
    r2, dof = cv.birge(groups)
    assert dof == 4000
    # E[R^2] = (sigma / reported)^2 = 4, sd 4 sqrt(2 / dof)
    assert r2 == pytest.approx(4.0, abs=4 * 4 * math.sqrt(2 / dof))
    assert cv.error_scale(groups) == pytest.approx(2.0, rel=0.05)
    good, _ = _groups(rng, 2000, 3, sigma=0.1, reported=0.1)
    assert cv.birge(good)[0] == pytest.approx(1.0, abs=4 * math.sqrt(2 / 4000))
    assert cv.error_scale([]) == 1.0


@pytest.mark.parametrize("reported", [0.1, 0.05])  # right, and 2x too small
def test_combined_error_covers_the_truth(reported):
    """3 seeds of known sigma = 0.1: with the pooled scale, the combined error of the mean
    covers the truth at least at the nominal 68 % (it is conservative by design: the
    larger of two estimates), while the raw block error alone covers ~38 % when 2x small."""
    rng = np.random.default_rng(3)
    groups, mus = _groups(rng, 3000, 3, sigma=0.1, reported=reported)
    scale = cv.error_scale(groups)
    hits_comb = hits_block = 0
    for (x, s), mu in zip(groups, mus, strict=True):
        m = cv.combine_seeds(x, s, scale)
        hits_comb += abs(m.value - mu) < m.err
        hits_block += abs(m.value - mu) < np.sqrt(np.sum(s**2)) / 3
    cover = hits_comb / len(groups)
    nominal = math.erf(1 / math.sqrt(2))  # 0.683
    assert cover >= nominal - 0.02
    assert cover < 0.95  # not absurdly wide
    if reported < 0.1:
        # block errors alone: 1 sigma_block = sigma / 2 -> P(|N| < 1/2) = 0.383
        assert hits_block / len(groups) == pytest.approx(math.erf(0.5 / math.sqrt(2)), abs=0.03)


def test_pair_pulls_tail_fractions():
    rng = np.random.default_rng(4)
    groups, _ = _groups(rng, 5000, 3, sigma=0.1, reported=0.1)
    z = np.abs(np.concatenate([cv.pair_pulls(x, s) for x, s in groups]))
    assert len(z) == 15000
    assert np.mean(z > 2) == pytest.approx(cv.P_GT2, abs=0.006)
    assert np.mean(z > 3) == pytest.approx(cv.P_GT3, abs=0.0015)
    assert cv.P_GT2 == pytest.approx(0.0455, abs=1e-4)
    assert cv.P_GT3 == pytest.approx(0.0027, abs=1e-4)


# ---------------------------------------------------------------- tables -------------------


def synthetic_runs(rng, cells, dts, seeds_dense, sigma_rel=0.01, under=1.0, slope=30.0):
    """A runs table like :func:`convergence.read_runs` gives: p_s = truth (1 + slope dt)
    plus noise of relative sd ``sigma_rel``, reported block errors ``sigma_rel / under``;
    dense cells (nu >= 0.7) get ``seeds_dense`` seeds at the finest dt."""
    rows = []
    for e, nu, truth in cells:
        for dt in dts:
            nseed = seeds_dense if (nu >= 0.7 and dt == min(dts)) else 1
            for seed in range(nseed):
                v = truth * (1 + slope * dt) * (1 + sigma_rel * rng.standard_normal())
                rows.append({
                    "e": e, "nu": nu, "dt": dt, "seed": seed, "p_s": v,
                    "p_s_err": truth * sigma_rel / under, "wall_per_strain": 0.01 / dt,
                    "z": 1.5 - 10 * dt, "z_err": 0.01,
                })  # fmt: skip
    return pd.DataFrame(rows)


CELLS = [(0.5, 0.3, 1.0), (0.5, 0.7, 3.0), (0.0, 0.79, 30.0)]


def test_convergence_tables_columns_and_limits():
    rng = np.random.default_rng(5)
    runs = synthetic_runs(rng, CELLS, list(DT), seeds_dense=3, sigma_rel=1e-9)
    conv, pts = cv.convergence_tables(runs, ["p_s", "z"])
    assert list(conv.columns) == cv.CONVERGENCE_COLUMNS == [
        "e", "nu", "observable", "dt_values", "values", "extrapolated", "extrapolated_err",
        "chi2_dof",
    ]  # fmt: skip
    assert len(conv) == 6 and list(pts.columns) == cv.POINT_COLUMNS
    for e, nu, truth in CELLS:
        row = conv[(conv.e == e) & (conv.nu == nu) & (conv.observable == "p_s")].iloc[0]
        assert row.extrapolated == pytest.approx(truth, rel=1e-7)
        assert list(cv.split_list(row.dt_values)) == pytest.approx(list(DT))
        assert cv.split_list(row["values"]) == pytest.approx(truth * (1 + 30 * DT), rel=1e-7)
        zrow = conv[(conv.e == e) & (conv.nu == nu) & (conv.observable == "z")].iloc[0]
        assert zrow.extrapolated == pytest.approx(1.5) and zrow.chi2_dof == pytest.approx(0)
    dense = pts[(pts.nu == 0.7) & (pts.observable == "p_s")]
    assert list(dense.n_seeds) == [3, 1, 1]
    # the bias of the point at dt is slope * dt (exact data)
    assert dense.bias.to_numpy() == pytest.approx(3.0 * 30 * DT, rel=1e-6)


def test_bias_error_matches_monte_carlo():
    """bias = value(dt) - y0 shares the point's noise with y0: its reported error equals
    the spread of the bias over draws."""
    rng = np.random.default_rng(6)
    biases, errs = [], None
    for _ in range(1500):
        runs = synthetic_runs(rng, [(0.5, 0.7, 3.0)], list(DT), seeds_dense=1, sigma_rel=0.01)
        _, pts = cv.convergence_tables(runs, ["p_s"])
        biases.append(pts.bias.to_numpy())
        errs = pts.bias_err.to_numpy()
    sd = np.std(np.array(biases), axis=0, ddof=1)
    assert sd == pytest.approx(errs, rel=4 / math.sqrt(2 * 1500))
    # and the bias averages to slope * dt
    assert np.mean(biases, axis=0) == pytest.approx(3.0 * 30 * DT, abs=4 * errs.max() / 38)


def test_chi2_of_the_tables_is_calibrated_once_errors_are_scaled():
    """Block errors 2x too small: the seeds' scale corrects them, so the first-order fits'
    chi^2/dof averages ~1 (not ~4) over many cells."""
    rng = np.random.default_rng(7)
    cells = [(0.5, 0.7 + 0.001 * k, 3.0) for k in range(300)]
    runs = synthetic_runs(rng, cells, list(DT), seeds_dense=3, under=2.0)
    conv, pts = cv.convergence_tables(runs, ["p_s"])
    scale = pts.error_scale.iloc[0]
    assert scale == pytest.approx(2.0, rel=0.1)
    # max(seed SE, block SE) at the finest dt makes that point conservative: mean chi2 <~ 1
    assert 0.6 < conv.chi2_dof.mean() < 1.2
    sc = cv.seed_consistency_table(runs, ["p_s"])
    row = sc.iloc[0]
    assert row.n_pairs == 900 and row.n_groups == 300
    assert row.birge_ratio == pytest.approx(2.0, rel=0.1)
    # raw errors: pairs beyond "2 sigma" are P(|N| > 1) = 32 %, far above the 4.55 % expected
    assert row.n_gt2 / row.n_pairs == pytest.approx(math.erfc(1 / math.sqrt(2)), abs=0.05)
    assert row.expected_gt2 == pytest.approx(900 * cv.P_GT2)
    assert row.n_gt2_scaled / row.n_pairs == pytest.approx(cv.P_GT2, abs=0.025)


def test_dt_bias_table_marks_where_dt_is_enough():
    rng = np.random.default_rng(8)
    runs = synthetic_runs(rng, CELLS, list(DT), seeds_dense=3, sigma_rel=1e-4, slope=30.0)
    _, pts = cv.convergence_tables(runs, ["p_s", "z"])
    tab = cv.dt_bias_table(pts, cells=[(0.5, 0.71)], observables=["p_s"])
    assert list(tab.columns) == cv.BIAS_COLUMNS
    assert set(tab.nu) == {0.7}  # the nearest grid cell
    # relative bias 30 dt = 1.5 %, 3 %, 6 % against a 0.01 % statistical error: never enough
    assert tab.rel_bias.to_numpy() == pytest.approx(30 * DT, rel=0.02)
    assert not tab.enough.any()
    assert tab.wall_per_strain.to_numpy() == pytest.approx(0.01 / DT)
    loose = cv.dt_bias_table(
        cv.convergence_tables(synthetic_runs(rng, CELLS, list(DT), 3, sigma_rel=0.2), ["p_s"])[1]
    )
    assert loose.enough.mean() > 0.5  # 20 % noise hides a 1.5-6 % bias


def test_collapse_statistics_from_exact_data():
    rows = []
    for k, (e, nu) in enumerate([(0.5, 0.7), (0.0, 0.79), (0.5, 0.3)]):
        for obs, v in (("lhs_p", 1.0 + k), ("rhs_p_corr", (1.0 + k) * (3.0 if k == 2 else 1.5))):
            rows.append({"e": e, "nu": nu, "observable": obs, "dt_values": "0.001",
                         "values": "1", "extrapolated": v, "extrapolated_err": 0.01,
                         "chi2_dof": math.nan})  # fmt: skip
    conv = pd.DataFrame(rows, columns=cv.CONVERGENCE_COLUMNS)
    pts = pd.DataFrame(columns=cv.POINT_COLUMNS)
    st = cv.collapse_statistics(conv, pts, "corr")
    row = st[(st.version == "dt -> 0") & (st.part == "p")].iloc[0]
    assert row.n_shown == 3
    assert row.frac_within_factor_2 == pytest.approx(2 / 3)  # ratios 1/1.5, 1/1.5, 1/3
    assert row.median_log10_lhs_over_rhs == pytest.approx(-math.log10(1.5))


# ---------------------------------------------------------------- the command --------------


def write_run(d, e, nu, dt, seed, values, wall=1.0, strain=4.0):
    d.mkdir(parents=True, exist_ok=True)
    run = {"params": {"e": e, "nu": nu, "dt": dt, "seed": seed, "shear_rate": 1.0},
           "steps": int(round(strain / dt)), "wall_s": wall}  # fmt: skip
    (d / "run.json").write_text(json.dumps(run))
    (d / "observables.json").write_text(json.dumps({"e": e, "nu": nu, "dt": dt, **values}))


def test_collect_runs_command_writes_every_table(tmp_path):
    dirs = []
    for dt in DT:
        for seed in (0, 1, 2) if dt == DT[0] else (0,):
            d = tmp_path / f"e=0.5/nu=0.7/dt={dt:g}" / (f"seed={seed}" if seed else "")
            v = 3.0 * (1 + 30 * dt) + 0.001 * seed
            write_run(d, 0.5, 0.7, float(dt), seed, {"p_s": v, "p_s_err": 0.003, "z": 1.4,
                                                     "z_err": 0.01, "lhs_p": 0.5,
                                                     "lhs_p_err": 0.02})  # fmt: skip
            dirs.append(str(d))
    # elastic runs at three dt (config equilibrium_dt): chi = 7.5 (1 + 20 dt) exactly and
    # chi_virial = 0.96 chi, so the limits are 7.5, 7.2 and 0.96, in rows e = 1
    for dt in DT:
        d = tmp_path / f"equilibrium_dt/nu=0.7/dt={dt:g}"
        chi = 7.5 * (1 + 20 * dt)
        write_run(d, 1.0, 0.7, float(dt), 0, {"mode": "equilibrium", "chi": chi,
                                              "chi_err": 0.01 * chi, "chi_virial": 0.96 * chi,
                                              "chi_virial_err": 0.0096 * chi})  # fmt: skip
        dirs.append(str(d))
    out = {k: tmp_path / "tables" / f"{k}.csv" for k in
           ("convergence", "points", "seeds", "bias", "collapse_limit")}  # fmt: skip
    r = subprocess.run(
        [sys.executable, "-m", "granular", "collect", "--runs", *dirs,
         "--out-convergence", str(out["convergence"]),
         "--out-convergence-points", str(out["points"]),
         "--out-seed-consistency", str(out["seeds"]),
         "--out-dt-bias", str(out["bias"]), "--dt-bias-cells", "0.5,0.7",
         "--out-collapse-limit", str(out["collapse_limit"])],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    conv = pd.read_csv(out["convergence"])
    assert list(conv.columns) == cv.CONVERGENCE_COLUMNS
    p = conv[conv.observable == "p_s"].iloc[0]
    assert p.dt_values == "0.0005;0.001;0.002"
    assert p.extrapolated == pytest.approx(3.0, abs=0.01)
    seeds = pd.read_csv(out["seeds"])
    assert seeds.set_index("observable").loc["p_s", "n_pairs"] == 3
    assert len(pd.read_csv(out["bias"])) == 4 * 3 - 3  # s_s is absent: 3 observables x 3 dt
    assert set(pd.read_csv(out["collapse_limit"]).version) == {"dt -> 0", "finest dt"}
    eq = conv[conv.e == 1.0].set_index("observable")
    assert sorted(eq.index) == ["chi", "chi_virial", "chi_virial_over_chi"]
    assert eq.loc["chi", "extrapolated"] == pytest.approx(7.5)
    assert eq.loc["chi_virial", "extrapolated"] == pytest.approx(7.2)
    assert eq.loc["chi_virial_over_chi", "extrapolated"] == pytest.approx(0.96)
    assert eq.loc["chi", "dt_values"] == "0.0005;0.001;0.002"
    # the ratio's error at each dt: 0.96 sqrt(0.01^2 + 0.01^2); its limit's error is the
    # fit's: equal errors s at x = (1, 2, 4) 5e-4, s sqrt(sum x^2 / (n Sxx)) = s sqrt(21/14)
    s_ratio = 0.96 * math.hypot(0.01, 0.01)
    assert eq.loc["chi_virial_over_chi", "extrapolated_err"] == pytest.approx(
        s_ratio * math.sqrt(1.5)
    )
    # the elastic runs enter no other table
    assert 1.0 not in set(pd.read_csv(out["points"]).e)
    assert 1.0 not in set(pd.read_csv(out["bias"]).e)
    assert "chi_virial / chi at dt -> 0: nu 0.7: 0.9600" in r.stdout


def test_collect_runs_bad_input_is_one_line(tmp_path):
    d = tmp_path / "e=0.5/nu=0.7/dt=0.001"
    d.mkdir(parents=True)
    out = tmp_path / "conv.csv"
    r = subprocess.run(
        [sys.executable, "-m", "granular", "collect", "--runs", str(d),
         "--out-convergence", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert "has no observables.json" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()
    r = subprocess.run(
        [sys.executable, "-m", "granular", "collect", "--runs", str(d)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode != 0 and "--runs needs --out-convergence" in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "granular", "collect", "--runs", str(d), "--out-convergence",
         str(out), "--dt-bias-cells", "0.5:0.7"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode != 0 and "'0.5:0.7'" in r.stderr and "Traceback" not in r.stderr


# ---------------------------------------------------------------- figures ------------------


@pytest.fixture
def limit_tables(tmp_path):
    from granular.study.collect import write_csv

    rng = np.random.default_rng(9)
    runs = synthetic_runs(rng, CELLS + [(0.92, 0.75, 5.0), (0.0, 0.7, 4.0)], list(DT), 3)
    for part in ("p", "s", "xx"):  # a collapse: lhs ~ rhs within noise, one cell rhs = 0
        runs[f"lhs_{part}"] = runs["p_s"] / 10
        runs[f"lhs_{part}_err"] = 0.01
        runs[f"rhs_{part}_corr"] = np.where(runs["nu"] < 0.5, 0.0, runs["p_s"] / 9)
        runs[f"rhs_{part}_corr_err"] = 0.01
    keys = ["p_s", "z", "lhs_p", "lhs_s", "lhs_xx", "rhs_p_corr", "rhs_s_corr", "rhs_xx_corr"]
    conv, pts = cv.convergence_tables(runs, keys)
    paths = {k: tmp_path / f"{k}.csv" for k in ("conv", "pts", "bias", "stats")}
    write_csv(conv, paths["conv"])
    write_csv(pts, paths["pts"])
    write_csv(cv.dt_bias_table(pts, [(0.5, 0.3), (0.5, 0.7), (0.0, 0.79)]), paths["bias"])
    write_csv(cv.collapse_statistics(conv, pts, "corr"), paths["stats"])
    return paths


@pytest.mark.parametrize("name", ["collapse_limit", "network_limit", "dt_bias"])
def test_limit_figures_are_drawn(tmp_path, limit_tables, name):
    from granular.study.figures_limit import make_limit_figure

    paths = make_limit_figure(
        name, tmp_path / "fig" / f"{name}.png", convergence=limit_tables["conv"],
        points=limit_tables["pts"], collapse_limit=limit_tables["stats"],
        dt_bias=limit_tables["bias"],
    )  # fmt: skip
    assert [p.suffix for p in paths] == [".png", ".pdf"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_network_limit_draws_and_counts_limits_without_an_error():
    """Issue 12: a z_tau limit without an error is drawn (a cross), not hidden, and the
    panel's title counts it and the cell with a single dt (no limit at all)."""
    import matplotlib.pyplot as plt

    from granular.study.figures_limit import fig_network_limit

    rows = []
    for nu in (0.7, 0.75, 0.8):
        for dt in DT:
            # z: exact lines with errors; z_tau: at nu = 0.75 only one dt has a valid error
            # (limit without an error), at nu = 0.8 a value at one dt only (no limit)
            rows.append({"e": 0.0, "nu": nu, "dt": dt, "seed": 0, "z": 1.5 - 10 * dt,
                         "z_err": 0.01,
                         "z_tau": 1.2 + 50 * dt if (nu < 0.8 or dt == DT[0]) else math.nan,
                         "z_tau_err": 0.0 if (nu == 0.75 and dt != DT[-1]) else 0.02})  # fmt: skip
    conv, pts = cv.convergence_tables(pd.DataFrame(rows), ["z", "z_tau"])
    zt = conv[conv.observable == "z_tau"].set_index("nu")
    assert math.isfinite(zt.loc[0.75, "extrapolated"]) and math.isnan(
        zt.loc[0.75, "extrapolated_err"]
    )
    assert math.isnan(zt.loc[0.8, "extrapolated"])
    fig = fig_network_limit(conv, pts)
    title = fig.axes[0].get_title()
    plt.close(fig)
    assert "z_tau: 1 limits without an error (x), 1 cells with < 2 dt (no limit)" in title


def test_limit_figures_survive_empty_tables(tmp_path):
    from granular.study.figures_limit import make_limit_figure

    empty = {
        "conv": pd.DataFrame(columns=cv.CONVERGENCE_COLUMNS),
        "pts": pd.DataFrame(columns=cv.POINT_COLUMNS),
        "bias": pd.DataFrame(columns=cv.BIAS_COLUMNS),
    }
    files = {}
    for k, df in empty.items():
        files[k] = tmp_path / f"{k}.csv"
        df.to_csv(files[k], index=False)
    for name in ("collapse_limit", "network_limit", "dt_bias"):
        paths = make_limit_figure(name, tmp_path / f"{name}.png", convergence=files["conv"],
                                  points=files["pts"], dt_bias=files["bias"])  # fmt: skip
        # a figure (saying there is no data) is written, PNG and PDF, not an exception
        assert sorted(p.suffix for p in map(Path, paths)) == [".pdf", ".png"]
        assert all(Path(p).stat().st_size > 1000 for p in paths)


def test_plot_command_draws_a_limit_figure(tmp_path, limit_tables):
    out = tmp_path / "network_limit.png"
    r = subprocess.run(
        [sys.executable, "-m", "granular", "plot", "network_limit", "--convergence",
         str(limit_tables["conv"]), "--convergence-points", str(limit_tables["pts"]),
         "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.with_suffix(".pdf").is_file()
    r = subprocess.run(
        [sys.executable, "-m", "granular", "plot", "dt_bias", "--dt-bias",
         str(tmp_path / "missing.csv"), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode != 0 and "does not exist" in r.stderr and "Traceback" not in r.stderr


def test_largest_enough_dt():
    from granular.study.figures_limit import largest_enough_dt

    bias = pd.DataFrame({
        "e": 0.5, "nu": 0.7, "observable": "z", "dt": [0.0005, 0.001, 0.002, 0.004],
        "enough": [True, True, False, True],  # 0.004 passes by chance: not counted
    })  # fmt: skip
    assert largest_enough_dt(bias)["dt_enough"].iloc[0] == 0.001
    bias["enough"] = False
    assert math.isnan(largest_enough_dt(bias)["dt_enough"].iloc[0])


# ---------------------------------------------------------------- long-lived at fixed time --


def test_min_age_is_a_fixed_time():
    assert cv.min_age(0.01, 0.0005) == 21  # lasted 20 steps = 0.01
    assert cv.min_age(0.01, 0.002) == 6
    assert cv.min_age(0.001, 0.001) == 2  # tau = dt: the reduction's `persistent`


def test_z_fixed_time_counts_only_contacts_that_lasted():
    """Two sampled steps, each: a chain 0-1-2 of old contacts (age 30) and a young pair 3-4
    (age 3). At tau = 0.01, dt = 1e-3 only the chain is long-lived: degrees 1, 2, 1 ->
    z = 4/3; at tau = dt every contact of age >= 2 is: degrees 1, 2, 1, 1, 1 -> z = 6/5."""
    one = {"i": [0, 1, 3], "j": [1, 2, 4], "nx": [1.0, 1.0, 0.0], "ny": [0.0, 0.0, 1.0],
           "age": [30, 30, 3]}  # fmt: skip
    c = {k: np.array(v * 2) for k, v in one.items()}
    c["step"] = np.array([10, 10, 10, 20, 20, 20])
    z, _ = cv.z_fixed_time(c, n_grains=8, dt=0.001, tau=0.01)
    assert z == pytest.approx(4 / 3)
    z, _ = cv.z_fixed_time(c, n_grains=8, dt=0.001, tau=0.001)
    assert z == pytest.approx(6 / 5)
    empty = {k: np.zeros(0) for k in ("step", "i", "j", "nx", "ny", "age")}
    assert math.isnan(cv.z_fixed_time(empty, 8, 0.001)[0])
    # two sampled steps are fewer than the reduction's 20: no error estimate (NaN, not 0)
    assert math.isnan(cv.z_fixed_time(c, n_grains=8, dt=0.001, tau=0.01)[1])


def test_z_fixed_time_of_isolated_pairs_has_no_error_estimate():
    """30 sampled steps, each with two old isolated pairs (0-1, 2-3): z = 4/4 = 1 at every
    step, so the influence series vanishes and the block error would be 0; it is NaN.
    Alternating a chain 0-1-2 (z = 4/3) with one pair (z = 1) gives a real error > 0."""
    n = 30
    pairs = {"i": [0, 2], "j": [1, 3], "nx": [1.0, 1.0], "ny": [0.0, 0.0], "age": [50, 50]}
    c = {k: np.array(v * n) for k, v in pairs.items()}
    c["step"] = np.repeat(np.arange(n) * 10, 2)
    z, err = cv.z_fixed_time(c, n_grains=8, dt=0.001, tau=0.01)
    assert z == 1.0 and math.isnan(err)
    chain = {"i": [0, 1], "j": [1, 2], "nx": [1.0, 1.0], "ny": [0.0, 0.0], "age": [50, 50]}
    one = {"i": [0, 4], "j": [1, 5], "nx": [1.0, 1.0], "ny": [0.0, 0.0], "age": [50, 1]}
    mixed = {k: np.array((chain[k] + one[k]) * (n // 2)) for k in chain}
    mixed["step"] = np.repeat(np.arange(n) * 10, 2)
    z, err = cv.z_fixed_time(mixed, n_grains=8, dt=0.001, tau=0.01)
    # mean degree sum (4 + 2) / 2 = 3 over mean grains (3 + 2) / 2 = 2.5: z = 6/5
    assert z == pytest.approx(6 / 5) and err > 0

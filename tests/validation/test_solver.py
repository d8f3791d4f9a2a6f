"""The impulse solve: accelerations must not change the converged answer (SPEC 2)."""

from __future__ import annotations

import numpy as np
import pytest

from granular.sim.engine import SF_S, Engine
from granular.sim.params import RunParams
from granular.sim.run import initial_state


@pytest.fixture(scope="module")
def dense_state():
    """A sheared e = 0 state at nu = 0.8 (N = 200): one large cluster, hundreds of sweeps."""
    p = RunParams(e=0.0, nu=0.8, dt=1e-3, n_grains=200, seed=5)
    st = initial_state(p)
    eng = Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], st["L"], 1.0, 1e-3, 0.0)
    eng.run(1500)
    return st, eng


def _one_step(st, eng, **kw):
    e2 = Engine(eng.x, eng.y, eng.vx, eng.vy, st["d"], st["L"], 1.0, 1e-3, 0.0,
                step=eng.step, max_iter=200000, **kw)  # fmt: skip
    e2.pi, e2.pj, e2.pairP = eng.pi.copy(), eng.pj.copy(), eng.pairP.copy()
    e2.disp, e2.since = eng.disp.copy(), eng.since.copy()
    f, i, smp = e2.run(1, sample_first=True)
    return f[0], i[0], smp, e2


@pytest.mark.parametrize(
    "variant",
    [dict(omega=1.5), dict(by_cluster=False), dict(warm_start=False), dict(omega=1.8)],
)
def test_accelerations_keep_the_converged_answer(dense_state, variant):
    st, eng = dense_state
    ref_f, ref_i, ref_s, ref_e = _one_step(st, eng, tol=1e-10, omega=1.0)
    assert ref_i[4] > 20 and ref_i[5] == 1  # a real multi-contact problem, converged
    f, i, s, e2 = _one_step(st, eng, tol=1e-10, **{"omega": 1.0, **variant})
    assert i[5] == 1
    stress = ref_f[SF_S : SF_S + 3]
    assert np.allclose(f[SF_S : SF_S + 3], stress, rtol=1e-6, atol=1e-6 * np.abs(stress).max())
    assert np.allclose(e2.vx, ref_e.vx, atol=1e-7) and np.allclose(e2.vy, ref_e.vy, atol=1e-7)


def test_solution_satisfies_the_contact_law(dense_state):
    """Every contact with P > 0 sits on its velocity law, w = u_n+ + b = 0 (SPEC 2), with b
    rebuilt independently from the exported gap and pre-step velocity."""
    from granular.sim.solver import OVERLAP_RELAX

    st, eng = dense_state
    dt, e = 1e-3, 0.0
    f, i, smp, e2 = _one_step(st, eng, tol=1e-10, omega=1.5)
    P = smp["impulse"]
    assert np.all(P > 0) and P.size > 10
    d = st["d"]
    g = smp["dist"] - 0.5 * (d[smp["i"]] + d[smp["j"]])
    un = smp["un_pre"]
    closing = (g <= 0) | (g + dt * un <= 0)
    b = np.where(closing, e * np.minimum(un, 0) + OVERLAP_RELAX * np.minimum(g, 0) / dt, g / dt)
    w = smp["un_post"] + b
    vref = np.sqrt(np.mean(un[un < 0] ** 2))
    assert np.all(np.abs(w) < 1e-6 * vref)


def _reference_lcp(st, eng, dt, e, gmax):
    """The step's complementarity problem over *all* pairs with gap < gmax, built here in
    numpy from the pre-step state (SPEC 2), independently of the engine's candidate code.

    Returns ``(pairs (K, 2), W (K, K), q (K,), mu (K,), vref)``: w = W P + q is u_n+ + b,
    with b Newton's law for a closed or closing pair and the gap law g/dt for an open one;
    vref is the RMS approach speed of the pairs the free motion closes (the engine's
    candidates, SPEC 2), the speed scale of the residuals.
    """
    from granular.lees_edwards import offset, separation
    from granular.sim.solver import OVERLAP_RELAX

    d, L = st["d"], st["L"]
    n = d.size
    m = d**2
    ii, jj = np.triu_indices(n, 1)
    dx, dy, k = separation(eng.x[ii], eng.y[ii], eng.x[jj], eng.y[jj], L, offset(eng.t, 1.0, L))
    dist = np.hypot(dx, dy)
    g = dist - 0.5 * (d[ii] + d[jj])
    sel = g < gmax
    ii, jj, dx, dy, k, dist, g = ii[sel], jj[sel], dx[sel], dy[sel], k[sel], dist[sel], g[sel]
    nx, ny = dx / dist, dy / dist
    un = (eng.vx[jj] + k * L - eng.vx[ii]) * nx + (eng.vy[jj] - eng.vy[ii]) * ny
    closing = (g <= 0) | (g + dt * un <= 0)
    b = np.where(closing, e * np.minimum(un, 0) + OVERLAP_RELAX * np.minimum(g, 0) / dt, g / dt)
    cand = g < dt * np.maximum(-un, 0) + 1e-9 * d.mean()
    vref = np.sqrt(np.mean(un[cand & (un < 0)] ** 2))
    K = ii.size
    H = np.zeros((K, 2 * n))  # u_n = H v (+ the image shift, a constant in q)
    rows = np.arange(K)
    H[rows, 2 * ii], H[rows, 2 * ii + 1] = -nx, -ny
    H[rows, 2 * jj], H[rows, 2 * jj + 1] = nx, ny
    W = H @ (H.T / np.repeat(m, 2)[:, None])
    return np.column_stack([ii, jj]), W, un + b, 1.0 / (1.0 / m[ii] + 1.0 / m[jj]), vref


def _exact_lcp(W, q):
    """Exact solution of w = W P + q >= 0, P >= 0, P w = 0 (W positive definite).

    The active set comes from scipy's bounded-variable least squares (an active-set method
    that terminates) on the equivalent problem min |B P + c|^2, P >= 0, with W = B^T B and
    B^T c = q; the impulses are then the direct solve W_AA P_A = -q_A, and complementarity
    is verified on every pair.
    """
    from scipy.optimize import lsq_linear

    B = np.linalg.cholesky(W).T  # W = B^T B
    c = np.linalg.solve(B.T, q)  # B^T c = q
    A = lsq_linear(B, -c, bounds=(0, np.inf), method="bvls", tol=1e-14).x > 0
    P = np.zeros_like(q)
    P[A] = np.linalg.solve(W[np.ix_(A, A)], -q[A])
    w = W @ P + q
    scale = np.abs(q).max()
    assert P.min() >= 0 and w.min() > -1e-12 * scale and np.abs(w[A]).max() < 1e-12 * scale
    return P


def test_solve_matches_an_exact_lcp_solve(dense_state):
    """The engine's impulses of a near-jamming step (e = 0, nu = 0.8: one large cluster that
    grows through near-pair rounds) equal an exact solve of the full problem to 1e-8, and
    the recorded complementarity residual is that of the engine's answer on that problem."""
    from granular.contracts import SF_COMP, SI_ROUNDS

    st, eng = dense_state
    dt, e = 1e-3, 0.0
    f, i, smp, _ = _one_step(st, eng, tol=1e-10, omega=1.5)
    assert i[SI_ROUNDS] >= 2 and smp["impulse"].size > 50  # near pairs had to join
    # every pair that could matter: gaps up to 0.02 d, 2.6x the engine's near-pair reach
    # dt (2 max|dv| + gamma_dot d_max) here (and few enough pairs for W to be regular)
    pairs, W, q, mu, vref = _reference_lcp(st, eng, dt, e, gmax=0.02)
    assert np.linalg.cond(W) < 1e4  # a unique answer
    P_ref = _exact_lcp(W, q)
    P_eng = np.zeros_like(P_ref)
    row = {(a, b): r for r, (a, b) in enumerate(pairs)}
    for a, b, p in zip(smp["i"], smp["j"], smp["impulse"], strict=True):
        P_eng[row[(a, b)]] = p
    assert np.array_equal(P_eng > 0, P_ref > 0)
    assert np.abs(P_eng - P_ref).max() < 1e-8 * P_ref.max()
    # |min(P/mu, W P + q)|_inf / v_ref of the engine's answer, from the exact W and q
    r = np.abs(np.minimum(P_eng / mu, W @ P_eng + q)).max() / vref
    print(f"complementarity: engine {f[SF_COMP]:.3g}, recomputed {r:.3g}; "
          f"max |dP| / max P = {np.abs(P_eng - P_ref).max() / P_ref.max():.3g}")  # fmt: skip
    assert f[SF_COMP] < 1e-8 and abs(f[SF_COMP] - r) < 1e-12


def test_simulate_records_the_complementarity_residual(tmp_path):
    """`granular simulate` writes the per-step complementarity residual and near-pair
    rounds to series.parquet and their summaries to run.json (issue 10 item 1)."""
    import json
    import subprocess
    import sys

    import pyarrow.parquet as pq

    out = tmp_path / "cell"
    cmd = [sys.executable, "-m", "granular", "simulate", "--e", "0", "--nu", "0.8", "--dt",
           "1e-3", "--n-grains", "100", "--strain", "0.3", "--transient", "0.1", "--out",
           str(out)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True)
    s = pq.read_table(out / "series.parquet").to_pandas()
    solver = json.loads((out / "run.json").read_text())["solver"]
    comp = s["complementarity"].to_numpy()
    assert np.all(np.isfinite(comp)) and np.all(comp >= 0) and comp.max() > 0
    assert s["near_rounds"].max() >= 1  # dense: near pairs join the problem
    assert solver["complementarity_max"] == comp.max()
    assert np.isclose(solver["complementarity_mean"], comp.mean(), rtol=1e-12)
    assert solver["near_capped_steps"] == int(s["near_capped"].sum())
    assert np.isclose(solver["near_rounds_mean"], s["near_rounds"].mean(), rtol=1e-12)


def test_contact_age_counts_consecutive_steps_with_impulse(dense_state):
    """``age`` (contacts table) is the number of consecutive steps up to and including this
    one with P > 0: checked step by step against the previous step's contact set, and
    ``persistent`` is age >= 2."""
    st, eng = dense_state
    e2 = Engine(eng.x, eng.y, eng.vx, eng.vy, st["d"], st["L"], 1.0, 1e-3, 0.0, step=eng.step,
                omega=1.5)  # fmt: skip
    prev = {}
    grew = 0
    for k in range(30):
        _, _, smp = e2.run(1, sample_first=True)
        now = {}
        for a, b, age, pers in zip(smp["i"], smp["j"], smp["age"], smp["persistent"],
                                   strict=True):  # fmt: skip
            assert pers == (age >= 2)
            if k > 0:  # the first step has no previous contact set here
                assert age == prev.get((a, b), 0) + 1
            grew += age > 1
            now[(a, b)] = age
        prev = now
    assert grew > 100  # long-lived contacts exist at nu = 0.8

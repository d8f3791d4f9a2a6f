"""Solver tolerance measured on the same problem: recorded steps replayed (issue 16 item 1).

A run's statistics cannot show the solver tolerance's error: two runs at different ``tol``
follow different trajectories, and their difference is the trajectories' noise. Here the
contact problem of one step (SPEC 2: the pre-step state, the candidate set and the near
pairs, the warm start) is recorded from a run and solved again at every tolerance, and once
exactly, so the only difference between two answers is the tolerance.

**Recording** (:func:`record_steps`). A sheared run (``granular.sim.run.initial_state``, an
:class:`~granular.sim.engine.Engine` set up as ``granular simulate`` sets it up) is advanced
past its transient; then every ``every`` steps the engine's full state before a step is
copied (:func:`snapshot`: positions, velocities, diameters, box, time step count -> the
Lees-Edwards offset, dt, e, the Verlet list with its previous impulses and contact ages, the
displacement since the last rebuild, tol, sweep cap, skin, omega) and the step is run by the
engine itself with its contacts sampled: the run's own impulses of that step.

**Replay** (:func:`prepare`, :func:`replay`). :func:`prepare` repeats what
``granular.sim.engine.run_steps`` does before the solve (peculiar velocities -> the near
reach ``skin_c``, the Verlet list check and rebuild, ``find_candidates``, ``v_ref``) with the
engine's own compiled functions, and keeps the problem: the candidates, near pairs, warm-start
impulses and free velocities. :func:`replay` restores that problem and calls
``granular.sim.solver.solve_step`` (near-pair rounds included) at a given ``tol``; the solve
alone is timed (:func:`time_solve`: CPU time of this thread, many repetitions per batch, the
median over batches, the cost of restoring the problem subtracted). At the run's own tol and
sweep cap the replay reproduces the run's impulses bit for bit (tests/unit/
test_tolerance_replay.py): the capture is faithful.

**Reference** (:func:`reference_solve`). The step's linear complementarity problem
``w = W P + q >= 0, P >= 0, w P = 0`` over *every* pair whose gap is below ``gmax`` (so it
does not depend on which near pairs the engine's rounds let in), built in numpy from the
recorded state: ``W = H M^-1 H^T`` (the Delassus operator), ``q = u_n- + b`` with ``b``
Newton's law ``e min(u_n-, 0)`` (plus ``OVERLAP_RELAX g / dt`` for an overlap) for a pair
that is closed or that the free motion closes, and the gap law ``g / dt`` for an open one.
It is solved exactly: the active set from scipy's bounded least squares (BVLS, an active-set
method that terminates) on ``min |B P + c|^2, P >= 0`` with ``W = B^T B``, ``B^T c = q``,
then the direct solve ``W_AA P_A = -q_A``; complementarity is then checked on every pair of
the box (those beyond ``gmax`` with ``P = 0``: the post-step velocities must not shut them),
and ``gmax`` doubled until it holds. W positive definite makes the answer unique.

**Measures** of one replay against the reference (:func:`measure_step`), one row per
recorded step and tol of the per-step table (:data:`STEP_COLUMNS`):

``e, nu, dt, N``            the cell; ``step``: the recorded step's index in its run
``tol``                     the replay's tolerance (``run_tol``: the recording run's)
``K``                       pairs of the reference problem; ``n_active``: its P > 0
``imp_err_l2``              ``|P - P_ref|_2 / |P_ref|_2`` over the reference's pairs
``imp_err_max``             ``max |P - P_ref| / max P_ref`` (both NaN for a step without
                            contacts, P_ref = 0: the summary's medians skip it)
``p_s, s_s``                the step's static stress ``p^s = (S_xx + S_yy)/2, s^s = -S_xy``
                            with ``S = (1/V) sum_{P>0} n n dist P / dt`` (m gamma_dot^2)
``p_s_ref, s_s_ref``        the same from ``P_ref``
``comp``                    the engine's complementarity residual of the replay
                            (``solver.complementarity``: candidates and near pairs)
``comp_ref_problem``        ``|min(P/mu, W P + q)|_inf / v_ref`` of the replay's impulses on
                            the reference problem (every pair below ``gmax``)
``cpu_s``                   CPU seconds of one solve (median over batches)
``sweeps, updates, rounds`` the solve's sweeps (slowest cluster, summed over rounds),
                            contact updates and near-pair rounds; ``converged``, ``capped``

The summary table (:func:`summarise`, :data:`TABLE_COLUMNS`), one row per cell and tol:
``steps`` recorded steps; ``cpu_us_per_step`` the mean over steps of one solve's CPU time
(microseconds); ``sweeps_mean``; ``imp_err_l2_median, imp_err_l2_max, imp_err_max_median``
over the steps; ``p_s_err, s_s_err`` the stress error ``mean_k |p_k - p_k,ref| /
mean_k |p_k,ref|`` (per-step error relative to the mean stress; an upper bound on the bias
of a run's average); ``p_s_bias, s_s_bias`` the signed ``mean_k (p_k - p_k,ref) / mean_k
|p_k,ref|``; ``comp_median, comp_max`` over the steps (engine's residual);
``unconverged`` steps; ``rel_err_one_run`` and ``rel_err_one_run_s`` the relative
statistical errors of p^s and s^s of one default run of that cell and ``err_source`` where
they came from; ``enough``: ``p_s_err < rel_err_one_run`` and ``s_s_err <
rel_err_one_run_s``.

**Which statistical error** (:func:`study_errors`). The errors that decide "enough" are
those of one run of the default study, as the seeds measured them: the study's
``convergence_points.csv`` gives per (e, nu, observable, dt) ``err_one_run``, the mean block
error of one run times the observable's seed scale (``granular.study.convergence.
error_scale``: max(1, sqrt of the pooled Birge ratio of the multi-seed groups), so 1.5-2x
the block error where the seeds found the block errors too small). The cell nearest each
replayed cell and the dt nearest the replay's dt are taken, relative to |value|. Without
that table (``granular tolerance-replay`` without ``--error-table``) the recording run's
own block error of p^s is used for both, times the seed scale (``error_scale``) of an
``--error-table`` where one is given, else 1; ``err_source`` says which.

**The command** (``granular tolerance-replay``, :func:`replay_cells`): records and replays
the cells, writes the per-step table and the summary table (CSV, atomically) and, beside
each, ``<name>.json``: the parameters, the library version, the numba thread count, the
CPU and wall time of the replay.

Caveat: each replay starts from the warm start of the recording run (at ``run_tol``); a run
at another tol carries its own, less or more accurate, warm start from step to step.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd
from numba import njit

from granular.lees_edwards import offset, separation
from granular.sim.engine import (
    Engine,
    _contact_reach,
    _list_is_stale,
    _peculiar,
    _reference_speed,
)
from granular.sim.neighbours import build_pairs, carry_over
from granular.sim.solver import OVERLAP_RELAX, candidate_arrays, find_candidates, solve_step
from granular.sim.solver import complementarity as engine_complementarity
from granular.study.replay_tables import (  # noqa: F401  (the module's tables, re-exported)
    CELLS,
    STEP_COLUMNS,
    TABLE_COLUMNS,
    TOLS,
    _cell_order,
    largest_enough_tol,
    own_errors,
    study_errors,
    summarise,
    write_tables,
)

#: sweep cap of the replays: large, so that tol alone decides where a solve stops
REPLAY_MAX_ITER = 200_000

STATE_FIELDS = ("x", "y", "vx", "vy", "d", "pi", "pj", "pairP", "pairAge", "disp", "since")


# ---------------------------------------------------------------- recording ---------------


def snapshot(eng: Engine) -> dict:
    """A copy of everything ``eng.run`` reads: the state before its next step."""
    snap = {k: np.array(getattr(eng, k), copy=True) for k in STATE_FIELDS}
    for k in ("L", "shear_rate", "dt", "e", "tol", "max_iter", "skin", "by_cluster",
              "warm_start", "omega", "step"):  # fmt: skip
        snap[k] = getattr(eng, k)
    return snap


def record_steps(e, nu, dt=1e-3, n_grains=500, seed=0, transient=5.0, k_steps=30, every=100,
                 tol=1e-4, log=None) -> tuple[list[dict], np.ndarray]:  # fmt: skip
    """Run the cell ``(e, nu)`` past ``transient`` (strain) and record ``k_steps`` steps,
    one every ``every`` steps. Each record is :func:`snapshot` of the state before the step
    plus the run's own answer for it: ``own_i, own_j, own_P`` (the contacts with P > 0, in
    the engine's candidate order), ``own_comp`` (its complementarity residual),
    ``own_sweeps`` and ``own_sigma_s`` (the series' static stress ``xx, yy, xy``). The
    engine is set up as ``granular simulate`` sets it up (defaults of
    :class:`granular.sim.params.RunParams` for everything not given).

    Returns ``(records, p_s)``: ``p_s`` the run's per-step static pressure after the
    transient (m gamma_dot^2), for its statistical error (:func:`one_run_error`)."""
    from granular.contracts import SF_COMP, SF_S, SI_ITER
    from granular.sim.params import RunParams
    from granular.sim.run import initial_state

    p = RunParams(e=e, nu=nu, dt=dt, n_grains=n_grains, seed=seed, tol=tol)
    st = initial_state(p)
    eng = Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], st["L"], st["shear_rate"],
                 p.dt, p.e, tol=p.tol, max_iter=p.max_iter, skin=p.skin,
                 omega=p.omega)  # fmt: skip
    left = int(round(transient / (st["shear_rate"] * dt)))
    while left > 0:  # in chunks: the series blocks stay small
        k = min(left, 5000)
        eng.run(k)
        left -= k
    recs = []
    p_s = []

    def _keep(f):
        p_s.append(0.5 * (f[:, SF_S] + f[:, SF_S + 1]))

    for k in range(k_steps):
        if k > 0 and every > 1:
            _keep(eng.run(every - 1)[0])
        snap = snapshot(eng)
        f, i, smp = eng.run(1, sample_first=True)
        _keep(f)
        snap.update(own_i=smp["i"], own_j=smp["j"], own_P=smp["impulse"],
                    own_comp=float(f[0, SF_COMP]), own_sweeps=int(i[0, SI_ITER]),
                    own_sigma_s=f[0, SF_S : SF_S + 3].copy(), nu=nu,
                    n_grains=n_grains)  # fmt: skip
        recs.append(snap)
        if log is not None:
            print(f"  e={e:g} nu={nu:g}: recorded step {snap['step']} "
                  f"({smp['impulse'].size} contacts)", file=log, flush=True)  # fmt: skip
    return recs, np.concatenate(p_s)


def one_run_error(p_s: np.ndarray) -> float:
    """Relative standard error of the mean of a per-step series, by the reduction's block
    averaging (``granular.observables.stats.block_average``)."""
    from granular.observables.stats import block_average

    r = block_average(np.asarray(p_s, dtype=float))
    if not (math.isfinite(r.mean) and r.mean != 0.0):
        return math.nan  # no stress to be relative to (e.g. a recording without contacts)
    return float(r.err / abs(r.mean))


# ---------------------------------------------------------------- the engine's solve ------


@njit(cache=True)
def _prepare(x, y, vx, vy, rad, m, inv_m, L, shear_rate, dt, e, step, pi, pj, pairP,
             pairAge, disp, since, skin, warm_start):  # fmt: skip
    """What ``run_steps`` does for one step before ``solve_step`` (same order, same calls).

    Returns ``(C, nc, nn, vref, pi, pj, pairP)``; ``disp`` and ``since`` are copies' to
    be passed (the rebuild resets them)."""
    n = x.shape[0]
    dmax = 2.0 * rad.max()
    dmean = 2.0 * rad.mean()
    rc = dmax + skin
    mtot = m.sum()
    C = candidate_arrays(pi.shape[0] + 16, n)
    t = step * dt
    delta = offset(t, shear_rate, L)
    ekin2, kxx, kyy, kxy, cmax2 = _peculiar(x, y, vx, vy, m, L, shear_rate)
    temp = ekin2 / mtot
    vscale, skin_c, eps_c = _contact_reach(cmax2, shear_rate, dt, dmax, dmean)
    if _list_is_stale(disp, since, shear_rate, rc, skin, skin_c):
        npi, npj = build_pairs(x, y, L, delta, rc)
        pairP = carry_over(pi, pj, pairP, npi, npj, n)
        pi = npi
        pj = npj
        disp[:, :] = 0.0
        since[0] = 0.0
        if pi.shape[0] + 16 > C.pair.shape[0]:
            C = candidate_arrays(2 * pi.shape[0] + 16, n)
    nc, nn = find_candidates(C, x, y, vx, vy, rad, inv_m, pi, pj, pairP, L, delta, shear_rate,
                             dt, e, eps_c, skin_c, vscale, warm_start)  # fmt: skip
    vref, maxovl = _reference_speed(C, nc, temp, shear_rate, dmean)
    return C, nc, nn, vref, pi, pj, pairP


@njit(cache=True)
def _solve_reps(reps, C, nc0, nn, P0, near0, vx0, vy0, vx, vy, inv_m, pairP, shear_rate, L,
                dt, tol, max_iter, vref, by_cluster, omega, solve):  # fmt: skip
    """Restore the recorded problem and (if ``solve``) solve it, ``reps`` times.

    The solve changes only ``C.P``, ``C.mark``, ``C.near``, the entries appended past
    ``nc0`` (rewritten when they join) and the scratch of the clustering, so restoring
    ``C.P[:nc0]``, ``C.mark[:nc0]``, ``C.near[:nn]`` and the free velocities gives the same
    problem again. Returns ``solve_step``'s tuple of the last solve (zeros if not solving).
    """
    out = (nc0, 0, 0.0, True, 0, 0, False)
    for _ in range(reps):
        vx[:] = vx0
        vy[:] = vy0
        C.P[:nc0] = P0
        C.mark[:nc0] = 0
        C.near[:nn] = near0
        if solve:
            out = solve_step(C, nc0, nn, vx, vy, inv_m, pairP, shear_rate, L, dt, tol,
                             max_iter, vref, by_cluster, omega)  # fmt: skip
    return out


class Problem:
    """One recorded step's contact problem as the engine poses it (:func:`prepare`)."""

    def __init__(self, snap: dict):
        self.snap = snap
        d = np.asarray(snap["d"], dtype=np.float64)
        self.rad = 0.5 * d
        self.m = d**2
        self.inv_m = 1.0 / self.m
        self.vx0 = np.array(snap["vx"], dtype=np.float64)
        self.vy0 = np.array(snap["vy"], dtype=np.float64)
        C, nc, nn, vref, pi, pj, pairP = _prepare(
            np.array(snap["x"]), np.array(snap["y"]), self.vx0.copy(), self.vy0.copy(),
            self.rad, self.m, self.inv_m, float(snap["L"]), float(snap["shear_rate"]),
            float(snap["dt"]), float(snap["e"]), int(snap["step"]), np.array(snap["pi"]),
            np.array(snap["pj"]), np.array(snap["pairP"]), np.array(snap["pairAge"]),
            np.array(snap["disp"]), np.array(snap["since"]), float(snap["skin"]),
            bool(snap["warm_start"]),
        )  # fmt: skip
        self.C, self.nc0, self.nn, self.vref = C, int(nc), int(nn), float(vref)
        self.pairP = pairP
        self.P0 = C.P[: self.nc0].copy()
        self.near0 = C.near[: self.nn].copy()
        self.vx = self.vx0.copy()
        self.vy = self.vy0.copy()

    def _run(self, reps, tol, max_iter, solve):
        s = self.snap
        return _solve_reps(reps, self.C, self.nc0, self.nn, self.P0, self.near0, self.vx0,
                           self.vy0, self.vx, self.vy, self.inv_m, self.pairP,
                           float(s["shear_rate"]), float(s["L"]), float(s["dt"]), float(tol),
                           int(max_iter), self.vref, bool(s["by_cluster"]), float(s["omega"]),
                           solve)  # fmt: skip

    def replay(self, tol, max_iter=REPLAY_MAX_ITER) -> dict:
        """Solve the recorded problem at ``tol``: the candidates' ``i, j, nx, ny, dist, P``
        (arrays over the final candidate set, in the engine's order), ``vx, vy`` after the
        solve (v+), the engine's complementarity residual ``comp`` and ``solve_step``'s
        ``sweeps, updates, rounds, converged, capped``."""
        s = self.snap
        nc, it, _res, ok, upd, rounds, capped = self._run(1, tol, max_iter, True)
        C = self.C
        comp = engine_complementarity(C, nc, self.nn, self.vx, self.vy,
                                      float(s["shear_rate"]), float(s["L"]), float(s["dt"]),
                                      self.vref)  # fmt: skip
        out = {k: getattr(C, k)[:nc].copy() for k in ("i", "j", "nx", "ny", "dist", "P")}
        out.update(vx=self.vx.copy(), vy=self.vy.copy(), comp=float(comp), sweeps=int(it),
                   updates=int(upd), rounds=int(rounds), converged=bool(ok),
                   capped=bool(capped))  # fmt: skip
        return out

    def time_solve(self, tol, max_iter=REPLAY_MAX_ITER, batch_s=0.02, batches=5) -> float:
        """CPU seconds of one solve at ``tol``: the median over ``batches`` batches of
        (solve + restore) minus (restore alone), each batch ``reps`` repetitions chosen to
        last about ``batch_s``. Thread CPU time, so that other processes on the machine
        do not count (they still share its caches)."""
        clock = time.thread_time
        t0 = clock()
        self._run(1, tol, max_iter, True)
        one = max(clock() - t0, 1e-7)
        reps = max(1, int(batch_s / one))
        per = []
        for _ in range(batches):
            t0 = clock()
            self._run(reps, tol, max_iter, True)
            t1 = clock()
            self._run(reps, tol, max_iter, False)
            t2 = clock()
            per.append(((t1 - t0) - (t2 - t1)) / reps)
        return float(np.median(per))


def prepare(snap: dict) -> Problem:
    """The recorded step's problem, posed by the engine's own code (module docstring)."""
    return Problem(snap)


# ---------------------------------------------------------------- the exact reference -----


def _all_pairs(snap):
    """Every pair (i < j) of the box at the recorded state: ``ii, jj, nx, ny, dist, g, un,
    k`` (k the Lees-Edwards image index of j seen from i)."""
    x, y, vx, vy = (np.asarray(snap[k], dtype=float) for k in ("x", "y", "vx", "vy"))
    d = np.asarray(snap["d"], dtype=float)
    L, gd = float(snap["L"]), float(snap["shear_rate"])
    t = int(snap["step"]) * float(snap["dt"])
    delta = float(offset.py_func(t, gd, L))
    ii, jj = np.triu_indices(d.size, 1)
    dx, dy, k = separation(x[ii], y[ii], x[jj], y[jj], L, delta)
    dist = np.hypot(dx, dy)
    g = dist - 0.5 * (d[ii] + d[jj])
    nx, ny = dx / dist, dy / dist
    un = (vx[jj] + k * gd * L - vx[ii]) * nx + (vy[jj] - vy[ii]) * ny
    return ii, jj, nx, ny, dist, g, un, k


def _exact_lcp(W, q):
    """Exact solution of ``w = W P + q >= 0, P >= 0, P w = 0`` (W positive definite).

    The active set ``A`` starts from BVLS's answer (which may stop with a violation of
    ~1e-6 near jamming); then the pairs that violate the conditions of the direct solve
    ``W_AA P_A = -q_A`` (``P_a < 0`` in A, ``w_a < 0`` outside) are flipped: all at once
    for 10 rounds, then by Murty's least-index rule (one at a time, finite for a positive
    definite W). Raises if
    complementarity fails at the end."""
    from scipy.optimize import lsq_linear

    if q.size == 0:  # no pair within the gap margin: nothing to solve
        return np.zeros(0)
    B = np.linalg.cholesky(W).T  # W = B^T B
    c = np.linalg.solve(B.T, q)  # B^T c = q
    A = lsq_linear(B, -c, bounds=(0, np.inf), method="bvls", tol=1e-14).x > 0
    scale = np.abs(q).max()
    for it in range(50 * q.size):
        P = np.zeros_like(q)
        if A.any():
            P[A] = np.linalg.solve(W[np.ix_(A, A)], -q[A])
        w = W @ P + q
        bad = np.flatnonzero((A & (P < 0)) | (~A & (w < -1e-13 * scale)))
        if bad.size == 0:
            break
        # a few block pivots (all violations at once: fast, may cycle), then Murty's rule
        if it < 10:
            A[bad] = ~A[bad]
        else:
            A[bad[0]] = not A[bad[0]]
    P[A] = np.maximum(P[A], 0.0)
    w = W @ P + q
    if not (w.min() > -1e-12 * scale and (not A.any() or np.abs(w[A]).max() < 1e-12 * scale)):
        raise ArithmeticError("the reference active set does not solve the problem")
    return P


def reference_solve(snap: dict, gmax: float | None = None, vref: float | None = None) -> dict:
    """The exact answer of the recorded step (module docstring).

    ``gmax`` (in d; default 3x the engine's near reach ``dt (2 max|v - u| + gamma_dot
    d_max)``) bounds the gaps of the pairs in the problem; it is doubled until no pair
    beyond it would be shut by the answer's post-step velocities. Returns ``i, j, nx, ny,
    dist, P`` (K,), ``W`` (K, K), ``q, mu`` (K,), ``gmax`` and ``cond`` (W's condition
    number). ``vref`` is unused here (kept for symmetry with the residuals)."""
    from granular.lees_edwards import streaming_velocity_array

    dt, e = float(snap["dt"]), float(snap["e"])
    d = np.asarray(snap["d"], dtype=float)
    n = d.size
    m = d**2
    ii, jj, nx, ny, dist, g, un, k = _all_pairs(snap)
    if gmax is None:
        cx = np.asarray(snap["vx"]) - streaming_velocity_array(
            np.asarray(snap["y"]), float(snap["shear_rate"]), float(snap["L"])
        )
        cmax = np.sqrt((cx**2 + np.asarray(snap["vy"]) ** 2).max())
        gmax = 3.0 * dt * (2.0 * cmax + float(snap["shear_rate"]) * d.max())
    gd_L = float(snap["shear_rate"]) * float(snap["L"])
    for _ in range(8):
        sel = g < gmax
        a_i, a_j, a_nx, a_ny, a_g, a_un = ii[sel], jj[sel], nx[sel], ny[sel], g[sel], un[sel]
        closing = (a_g <= 0) | (a_g + dt * a_un <= 0)
        b = np.where(closing, e * np.minimum(a_un, 0) + OVERLAP_RELAX * np.minimum(a_g, 0) / dt,
                     a_g / dt)  # fmt: skip
        K = a_i.size
        H = np.zeros((K, 2 * n))  # u_n = H v (+ the image shift, a constant in q)
        rows = np.arange(K)
        H[rows, 2 * a_i], H[rows, 2 * a_i + 1] = -a_nx, -a_ny
        H[rows, 2 * a_j], H[rows, 2 * a_j + 1] = a_nx, a_ny
        Minv = np.repeat(1.0 / m, 2)
        W = H @ (H.T * Minv[:, None])
        q = a_un + b
        P = _exact_lcp(W, q)
        # every pair beyond gmax is open under the free motion (gap law): check none is shut
        dv = Minv * (H.T @ P)
        vx = np.asarray(snap["vx"], dtype=float) + dv[0::2]
        vy = np.asarray(snap["vy"], dtype=float) + dv[1::2]
        out = ~sel
        unp = ((vx[jj[out]] + k[out] * gd_L - vx[ii[out]]) * nx[out]
               + (vy[jj[out]] - vy[ii[out]]) * ny[out])  # fmt: skip
        if np.all(g[out] + dt * unp >= 0.0):
            return {"i": a_i, "j": a_j, "nx": a_nx, "ny": a_ny, "dist": dist[sel], "P": P,
                    "W": W, "q": q, "mu": 1.0 / (1.0 / m[a_i] + 1.0 / m[a_j]),
                    "gmax": gmax, "cond": float(np.linalg.cond(W)) if K else 1.0}  # fmt: skip
        gmax *= 2.0
    raise ArithmeticError(f"no gap margin up to {gmax:g} d closes the reference problem")


# ---------------------------------------------------------------- measures ----------------


def step_stress(nx, ny, dist, P, dt, V) -> tuple[float, float]:
    """``(p^s, s^s)`` of one step: ``S = (1/V) sum_{P>0} n n dist P / dt``, ``p = (S_xx +
    S_yy)/2``, ``s = -S_xy`` (SPEC 4; lab axes, compression positive), m gamma_dot^2."""
    f = np.where(P > 0, P, 0.0) / dt * dist
    sxx, syy, sxy = (np.sum(f * nx * nx), np.sum(f * ny * ny), np.sum(f * nx * ny))
    return 0.5 * (sxx + syy) / V, -sxy / V


def on_reference(ref: dict, i, j, P) -> np.ndarray:
    """The impulses ``P`` of pairs ``(i, j)`` laid out on the reference's pairs; a pair with
    P > 0 that the reference lacks raises (its margin would be too small)."""
    pairs = zip(ref["i"].tolist(), ref["j"].tolist(), strict=True)
    row = {(a, b): r for r, (a, b) in enumerate(pairs)}
    out = np.zeros(ref["P"].size)
    mine = zip(np.asarray(i).tolist(), np.asarray(j).tolist(), np.asarray(P).tolist(), strict=True)
    for a, b, p in mine:
        r = row.get((a, b) if a < b else (b, a))
        if r is None:
            if p > 0:
                raise ArithmeticError(f"pair ({a}, {b}) with P > 0 is not in the reference")
            continue
        out[r] = p
    return out


def measure_step(problem: Problem, ref: dict, tols=TOLS, timing=True, **time_kw) -> list[dict]:
    """One row of :data:`STEP_COLUMNS` per tol for the recorded step ``problem``."""
    s = problem.snap
    dt, L = float(s["dt"]), float(s["L"])
    V = L * L
    Pr = ref["P"]
    p_ref, s_ref = step_stress(ref["nx"], ref["ny"], ref["dist"], Pr, dt, V)
    rows = []
    for tol in tols:
        r = problem.replay(tol)
        P = on_reference(ref, r["i"], r["j"], r["P"])
        p_s, s_s = step_stress(r["nx"], r["ny"], r["dist"], r["P"], dt, V)
        w = ref["W"] @ P + ref["q"]
        comp_ref = (
            float(np.abs(np.minimum(P / ref["mu"], w)).max() / problem.vref) if P.size else 0.0
        )
        ok = Pr.size > 0 and Pr.max() > 0  # a step without contacts: no relative impulse error
        rows.append({
            "e": float(s["e"]), "nu": float(s.get("nu", math.nan)), "dt": dt,
            "N": int(np.asarray(s["d"]).size), "step": int(s["step"]), "tol": float(tol),
            "run_tol": float(s["tol"]), "K": int(Pr.size), "n_active": int((Pr > 0).sum()),
            "imp_err_l2": float(np.linalg.norm(P - Pr) / np.linalg.norm(Pr)) if ok else math.nan,
            "imp_err_max": float(np.abs(P - Pr).max() / Pr.max()) if ok else math.nan,
            "p_s": p_s, "s_s": s_s, "p_s_ref": p_ref, "s_s_ref": s_ref, "comp": r["comp"],
            "comp_ref_problem": comp_ref,
            "cpu_s": problem.time_solve(tol, **time_kw) if timing else math.nan,
            "sweeps": r["sweeps"], "updates": r["updates"], "rounds": r["rounds"],
            "converged": r["converged"], "capped": r["capped"],
        })  # fmt: skip
    return rows


# ---------------------------------------------------------------- the command's pieces ---


def replay_cells(cells, tols=TOLS, steps=30, every=333, transient=5.0, dt=1e-3,
                 n_grains=500, seed=0, run_tol=1e-4, batches=5, batch_s=0.02,
                 log=None) -> tuple[pd.DataFrame, dict]:  # fmt: skip
    """Record ``steps`` steps of each cell (:func:`record_steps`), replay each at every tol
    and solve it exactly (:func:`measure_step`).

    Returns ``(steps_table, own)``: the per-step table (:data:`STEP_COLUMNS`) and, per
    cell, the recording run's relative block error of p^s (:func:`one_run_error`). Raises
    :class:`ArithmeticError` if a replay at the run's own tol does not reproduce the run's
    impulses bit for bit (the capture would not be faithful)."""
    rows, own = [], {}
    for e, nu in cells:
        t0 = time.time()
        recs, p_s = record_steps(e, nu, dt=dt, n_grains=n_grains, seed=seed,
                                 transient=transient, k_steps=steps, every=every,
                                 tol=run_tol)  # fmt: skip
        own[(e, nu)] = one_run_error(p_s)
        if log is not None:
            print(f"e={e:g} nu={nu:g}: recorded {len(recs)} steps in {time.time() - t0:.1f} s;"
                  f" recording run's block error of p^s {own[(e, nu)]:.3g}", file=log,
                  flush=True)  # fmt: skip
        for s in recs:
            s["nu"] = nu
            pb = prepare(s)
            r = pb.replay(s["tol"], max_iter=s["max_iter"])
            sel = r["P"] > 0
            if not (sel.sum() == s["own_P"].size and (r["P"][sel] == s["own_P"]).all()):
                raise ArithmeticError(f"e={e:g} nu={nu:g} step {s['step']}: the replay at "
                                      "the run's tol differs from the run")  # fmt: skip
            ref = reference_solve(s)
            rows += measure_step(pb, ref, tols=tols, batch_s=batch_s, batches=batches)
            if log is not None:
                last = rows[-1]
                print(f"  step {s['step']}: K = {ref['P'].size}, active {last['n_active']}, "
                      f"cond(W) {ref['cond']:.3g}; tol {last['tol']:g}: impulse error "
                      f"{last['imp_err_l2']:.2e}", file=log, flush=True)  # fmt: skip
    return pd.DataFrame(rows, columns=STEP_COLUMNS), own

"""Contact Dynamics (Moreau–Jean) for frictionless disks: candidates and impulse solve.

SPEC section 2. One step goes from (x, v-) to (x+, v+). Candidate contacts carry

- ``b``: the constant part of the local velocity law ``w = u_n+ + b >= 0``, ``P >= 0``,
  ``w P = 0``:

  * closed (g <= 0) or closed by the free motion (g + dt u_n- <= 0): Newton's law,
    ``b = e min(u_n-, 0)`` plus, for an overlap, ``beta g / dt`` (a gentle push apart at
    ``beta |g| / dt``; never a position jump);
  * open under the free motion: non-interpenetration, ``b = g / dt``.

  The classification is made once, from the pre-step state; a closing pair is never
  handed the gap law (that would lose its approach speed and dissipate even at e = 1).

- the reduced mass ``mu = m_i m_j / (m_i + m_j) = 1 / W_aa``, for which the local update
  ``P <- max(0, P - mu w)`` is the exact solution of the one-contact problem.

All candidate state lives in one :data:`Candidates` record of arrays (allocated by
:func:`candidate_arrays`), which the kernels unpack into plain local arrays before their
loops (an inlined helper taking many arrays keeps reference-count traffic in the loop).

**The solve** (:func:`solve_step`). Candidates are grouped into connected clusters
(union–find over grains). A cluster of one contact (an isolated binary collision) is solved
in closed form by a single update; larger clusters iterate projected Gauss–Seidel sweeps
(over-relaxed with ``omega`` if they have at least ``SOR_MIN_CLUSTER`` contacts) until their
sweep residual is below ``tol``.

Open pairs near contact (the ``near`` list) take no part in that first solve; those the
solved velocities would shut (``g + dt u_n+ < 0``) then join with the gap law
(:func:`add_violated`), a *near-pair round*. Near jamming the pushes propagate through a
chain of such pairs, one layer per round. Each round therefore sweeps only the clusters that
gained a contact (warm: the impulses found so far stay), and at most ``ROUND_SWEEPS`` sweeps
while pairs are still being added: intermediate problems are not converged, only the final
one is (a round that adds nothing sweeps the clusters left unconverged to ``tol``, then
looks for new violations again). At most ``ROUND_CAP`` rounds; a step that hits the cap is
counted and its leftover violations show in the complementarity residual. ``max_iter``
caps the sweeps of the whole step, rounds included: a step that spends it stops there,
counted as unconverged.

**Sweep residual** (the stopping test, dimensionless): ``max(max_a |dP_a| / mu_a / v_ref,
max_a |dP_a| / mean_a P_a)`` over a cluster's contacts — the largest velocity-law violation
corrected by the sweep relative to the typical approach speed ``v_ref``, and the largest
impulse change relative to the cluster's mean impulse. ``v_ref`` (per step, computed by
``granular.sim.engine._reference_speed`` before the solve) is the root-mean-square of
``u_n-`` over the step's candidates from :func:`find_candidates` that approach
(``u_n- < 0``), floored at ``1e-6 (sqrt(T) + gamma_dot d_mean)`` (T the pre-step granular
temperature) for a step with no approaching candidate. On clusters of at least
``SOR_MIN_CLUSTER`` contacts it is evaluated on every ``CHECK_EVERY``-th sweep (and the
last one allowed; the sweeps between run without bookkeeping), on smaller ones every sweep.

**Complementarity residual** (:func:`complementarity`, recorded per step, a statement about
the answer rather than about the last sweep): with the Delassus operator ``W = H M^-1 H^T``
and ``q`` the free relative normal velocity plus the law term ``b`` (so ``w = W P + q`` is
``u_n+ + b``), ``r = max_a |min(W_aa P_a, w_a)| / v_ref`` over all candidates and all
near pairs left out of the problem (``P = 0`` there, so they count only if violated,
``w < 0``). ``W_aa P_a = P_a / mu_a`` puts the impulse in velocity units (Jacobi scaling),
so ``r`` is zero exactly at a solution of the complementarity problem.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from granular.lees_edwards import pair_separation

# fraction of an overlap removed per step by the velocity bias (SPEC 2: "gently")
OVERLAP_RELAX = 0.1
# clusters of at least this many contacts are solved with over-relaxation omega (measured:
# omega = 1.5 cuts sweeps 2-3x near jamming, and does not help small clusters)
SOR_MIN_CLUSTER = 32
# sweeps per near-pair round while pairs are still being added (see the module docstring)
ROUND_SWEEPS = 4
# near-pair rounds per step before giving up (counted in the series: ``near_capped``)
ROUND_CAP = 200
# the sweep residual of a large cluster is evaluated on every CHECK_EVERY-th sweep
CHECK_EVERY = 4

#: Candidate contacts of one step (structure of arrays, ``cap`` entries unless noted).
Candidates = namedtuple(
    "Candidates",
    [
        "pair",  # Verlet pair index (int64)
        "i",  # grain i (int32)
        "j",  # grain j (int32)
        "nx",  # unit normal from i to j
        "ny",
        "dist",  # centre distance sigma_ij
        "gap",  # g = dist - R_i - R_j before the step
        "un",  # u_n- before the step (with the Lees-Edwards image velocity)
        "img",  # Lees-Edwards image index of j seen from i (int8)
        "gimg",  # img * gamma_dot * L: the image's x-velocity shift
        "mu",  # reduced mass 1 / W_aa
        "b",  # constant part of the velocity law
        "P",  # impulse
        "Pprev",  # previous step's impulse of the pair
        "age",  # consecutive steps up to this one with P > 0 (int32; set after the solve)
        "mark",  # 1: in a cluster that still needs sweeps (int8)
        "order",  # solve order: contacts grouped by cluster (int64)
        "root",  # cluster root grain of each contact (int64)
        "near",  # Verlet indices of open pairs near contact; -1 once added (int64)
        "near_un",  # their u_n- before the step
        # their geometry (positions do not move during the solve): i, j (int32), unit
        # normal, centre distance, gap, image index (int8)
        "near_i",
        "near_j",
        "near_nx",
        "near_ny",
        "near_dist",
        "near_g",
        "near_img",
        "link",  # next contact of the same cluster while grouping (int64)
        "parent",  # (N,) union-find over grains (int64)
        "head",  # (N,) first contact of each root grain's cluster while grouping (int64)
    ],
)


@njit(cache=True)
def candidate_arrays(cap, n):
    """Allocate a :data:`Candidates` record for ``cap`` candidates among ``n`` grains."""
    return Candidates(
        np.empty(cap, dtype=np.int64),
        np.empty(cap, dtype=np.int32),
        np.empty(cap, dtype=np.int32),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap, dtype=np.int8),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap, dtype=np.int32),
        np.zeros(cap, dtype=np.int8),
        np.empty(cap, dtype=np.int64),
        np.empty(cap, dtype=np.int64),
        np.empty(cap, dtype=np.int64),
        np.empty(cap),
        np.empty(cap, dtype=np.int32),
        np.empty(cap, dtype=np.int32),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap),
        np.empty(cap, dtype=np.int8),
        np.empty(cap, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
    )


@njit(inline="always", cache=True)
def _record(C, a, k, i, j, nx, ny, dist, g, un, img, gdL, mu, b, p_prev, p0):
    """Write candidate ``a`` (Verlet pair ``k``) into ``C``."""
    C.pair[a] = k
    C.i[a] = i
    C.j[a] = j
    C.nx[a] = nx
    C.ny[a] = ny
    C.dist[a] = dist
    C.gap[a] = g
    C.un[a] = un
    C.img[a] = img
    C.gimg[a] = img * gdL
    C.mu[a] = mu
    C.b[a] = b
    C.Pprev[a] = p_prev
    C.P[a] = p0
    C.mark[a] = 0


@njit(cache=True)
def find_candidates(
    C, x, y, vx, vy, rad, inv_m, pi, pj, pairP, L, delta, shear_rate, dt, e, eps_c, skin_c,
    vmax_rel, warm_start,
):  # fmt: skip
    """Fill ``C`` from the Verlet pairs; returns ``(nc, nn)``.

    A pair is a candidate if ``g < dt max(0, -u_n-) + eps_c``: the free motion closes it
    (or it is closed, or all but closed). Open pairs with ``g < skin_c`` go to the ``near``
    list (Verlet indices, ``nn`` of them): they take no part in the solve unless the solved
    velocities would shut them (:func:`add_violated`), which keeps clusters small.
    ``vmax_rel`` bounds any pair's relative speed (pairs out of reach are skipped early).
    ``pairP`` (P,) holds the previous step's impulse of each Verlet pair: the warm start and
    the ``persistent`` flag.
    """
    gdL = shear_rate * L
    near = C.near
    near_un = C.near_un
    nc = 0
    nn = 0
    # no pair farther than this can be a candidate or near: skip its sqrt and divisions
    reach = max(skin_c, eps_c + dt * vmax_rel)
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        dx, dy, img = pair_separation(x[i], y[i], x[j], y[j], L, delta)
        r2 = dx * dx + dy * dy
        lim = rad[i] + rad[j] + reach
        if r2 >= lim * lim:
            continue
        dist = np.sqrt(r2)
        g = dist - rad[i] - rad[j]
        nx = dx / dist
        ny = dy / dist
        un = (vx[j] + img * gdL - vx[i]) * nx + (vy[j] - vy[i]) * ny
        approach = -un if un < 0.0 else 0.0
        if g >= dt * approach + eps_c:
            if g < skin_c:
                near[nn] = k
                near_un[nn] = un
                C.near_i[nn] = i
                C.near_j[nn] = j
                C.near_nx[nn] = nx
                C.near_ny[nn] = ny
                C.near_dist[nn] = dist
                C.near_g[nn] = g
                C.near_img[nn] = img
                nn += 1
            continue
        if g <= 0.0 or g + dt * un <= 0.0:
            b = e * (un if un < 0.0 else 0.0)
            if g < 0.0:
                b += OVERLAP_RELAX * g / dt
        else:
            b = g / dt
        mu = 1.0 / (inv_m[i] + inv_m[j])
        _record(C, nc, k, i, j, nx, ny, dist, g, un, img, gdL, mu, b, pairP[k],
                pairP[k] if warm_start else 0.0)  # fmt: skip
        nc += 1
    return nc, nn


@njit(cache=True)
def add_violated(C, nc, nn, vx, vy, inv_m, pairP, shear_rate, L, dt):
    """Append near pairs that the current velocities would shut (``g + dt u_n+ < 0``).

    They enter with the gap law ``b = g / dt`` (they were open under the free motion),
    ``P = 0`` and ``mark = 1``; their entry in ``near`` is set to -1. The geometry is the
    one :func:`find_candidates` stored. Returns the new candidate count.
    """
    gdL = shear_rate * L
    near = C.near
    for q in range(nn):
        k = near[q]
        if k < 0:
            continue
        i = C.near_i[q]
        j = C.near_j[q]
        nx = C.near_nx[q]
        ny = C.near_ny[q]
        g = C.near_g[q]
        img = C.near_img[q]
        unp = (vx[j] + img * gdL - vx[i]) * nx + (vy[j] - vy[i]) * ny
        if g + dt * unp < 0.0:
            mu = 1.0 / (inv_m[i] + inv_m[j])
            _record(C, nc, k, i, j, nx, ny, C.near_dist[q], g, C.near_un[q], img, gdL, mu,
                    g / dt, pairP[k], 0.0)  # fmt: skip
            C.mark[nc] = 1
            near[q] = -1
            nc += 1
    return nc


@njit(cache=True)
def _find(parent, a):
    r = a
    while parent[r] != r:
        r = parent[r]
    while parent[a] != r:  # path compression
        nxt = parent[a]
        parent[a] = r
        a = nxt
    return r


@njit(cache=True)
def _clusters(C, nc, by_cluster, only_marked):
    """Group candidates ``0..nc-1`` by connected cluster into ``C.order``; returns the count.

    ``C.root[a]`` becomes the cluster's root grain (0 for all if not ``by_cluster``: one
    cluster). Contacts of a cluster are contiguous in ``C.order``, in increasing index
    within it; clusters come in the order of their first contact. With ``only_marked``,
    only the clusters holding a contact with ``C.mark == 1`` are listed. Listed contacts
    get ``mark = 1``. O(nc): the per-root lists touch only the roots in use.
    """
    ci = C.i
    cj = C.j
    root = C.root
    parent = C.parent
    head = C.head
    link = C.link
    order = C.order
    mark = C.mark
    if by_cluster:
        for a in range(nc):
            parent[ci[a]] = ci[a]
            parent[cj[a]] = cj[a]
        for a in range(nc):
            ri = _find(parent, ci[a])
            rj = _find(parent, cj[a])
            if ri != rj:
                if ri < rj:
                    parent[rj] = ri
                else:
                    parent[ri] = rj
        for a in range(nc):
            root[a] = _find(parent, ci[a])
    else:
        parent[0] = 0
        for a in range(nc):
            root[a] = 0
    # after the finds parent[r] == r for every root r: parent[r] = -1 flags a listed root
    if only_marked:
        for a in range(nc):
            if mark[a]:
                parent[root[a]] = -1
    else:
        for a in range(nc):
            parent[root[a]] = -1
    for a in range(nc):
        head[root[a]] = -1
    for a in range(nc - 1, -1, -1):  # backwards, so that each list runs in increasing a
        r = root[a]
        if parent[r] == -1:
            link[a] = head[r]
            head[r] = a
    m = 0
    for a in range(nc):
        r = root[a]
        h = head[r]
        if h < 0:  # -1: root not listed; -2: cluster already written
            continue
        while h >= 0:
            order[m] = h
            mark[h] = 1
            m += 1
            h = link[h]
        head[r] = -2
    return m


@njit(cache=True)
def _sweeps(order, s0, s1, ci, cj, cnx, cny, cgimg, cmu, cb, cP, vx, vy, inv_m, tol,
            max_sweeps, vref, omega, check):  # fmt: skip
    """Projected Gauss–Seidel sweeps over contacts ``order[s0:s1]`` until converged.

    Each local update is ``P_a <- max(0, P_a - omega mu_a w_a)`` with ``w_a = u_n+ + b_a``
    (exact for omega = 1), applied to ``vx, vy`` at once. The sweep residual (module
    docstring) is evaluated on every ``check``-th sweep and on sweep ``max_sweeps``.
    Returns ``(sweeps, residual, converged)``.
    """
    it = 0
    res = np.inf
    while it < max_sweeps:
        it += 1
        if it % check != 0 and it < max_sweeps:
            # a sweep without bookkeeping: plain local arrays, arithmetic written out
            for s in range(s0, s1):
                a = order[s]
                i = ci[a]
                j = cj[a]
                nx = cnx[a]
                ny = cny[a]
                un = (vx[j] + cgimg[a] - vx[i]) * nx + (vy[j] - vy[i]) * ny
                p_old = cP[a]
                p_new = p_old - omega * cmu[a] * (un + cb[a])
                if p_new < 0.0:
                    p_new = 0.0
                dp = p_new - p_old
                if dp != 0.0:
                    cP[a] = p_new
                    vx[i] -= dp * nx * inv_m[i]
                    vy[i] -= dp * ny * inv_m[i]
                    vx[j] += dp * nx * inv_m[j]
                    vy[j] += dp * ny * inv_m[j]
            continue
        maxv = 0.0
        maxdp = 0.0
        sump = 0.0
        for s in range(s0, s1):
            a = order[s]
            i = ci[a]
            j = cj[a]
            nx = cnx[a]
            ny = cny[a]
            un = (vx[j] + cgimg[a] - vx[i]) * nx + (vy[j] - vy[i]) * ny
            p_old = cP[a]
            p_new = p_old - omega * cmu[a] * (un + cb[a])
            if p_new < 0.0:
                p_new = 0.0
            dp = p_new - p_old
            if dp != 0.0:
                cP[a] = p_new
                vx[i] -= dp * nx * inv_m[i]
                vy[i] -= dp * ny * inv_m[i]
                vx[j] += dp * nx * inv_m[j]
                vy[j] += dp * ny * inv_m[j]
            adp = abs(dp)
            if adp > maxdp:
                maxdp = adp
            v = adp / cmu[a]
            if v > maxv:
                maxv = v
            sump += p_new
        res = maxv / vref
        if maxdp > 0.0:
            r2 = maxdp * (s1 - s0) / sump if sump > 0.0 else np.inf
            if r2 > res:
                res = r2
        if res < tol:
            return it, res, True
    return it, res, False


@njit(cache=True)
def _solve_listed(C, m, vx, vy, inv_m, tol, max_sweeps, vref, by_cluster, omega, check):
    """Solve each cluster listed in ``C.order[:m]`` (grouped by ``C.root``), warm.

    A one-contact cluster gets its closed-form update (if ``by_cluster``); others get
    :func:`_sweeps`. Converged clusters get ``mark = 0``; unconverged ones keep ``mark = 1``.
    Returns ``(max_sweeps, worst_residual, all_converged, contact_updates)``.
    """
    order = C.order
    root = C.root
    ci = C.i
    cj = C.j
    cnx = C.nx
    cny = C.ny
    cgimg = C.gimg
    cmu = C.mu
    cb = C.b
    cP = C.P
    mark = C.mark
    max_it = 0
    worst = 0.0
    all_ok = True
    updates = 0
    s0 = 0
    while s0 < m:
        s1 = s0 + 1
        r = root[order[s0]]
        while s1 < m and root[order[s1]] == r:
            s1 += 1
        if s1 - s0 == 1 and by_cluster:
            # isolated binary collision: one exact update is the closed-form solution
            # (written out: a call with a dozen array arguments costs more than the update)
            a = order[s0]
            i = ci[a]
            j = cj[a]
            nx = cnx[a]
            ny = cny[a]
            un = (vx[j] + cgimg[a] - vx[i]) * nx + (vy[j] - vy[i]) * ny
            p_new = cP[a] - cmu[a] * (un + cb[a])
            if p_new < 0.0:
                p_new = 0.0
            dp = p_new - cP[a]
            if dp != 0.0:
                cP[a] = p_new
                vx[i] -= dp * nx * inv_m[i]
                vy[i] -= dp * ny * inv_m[i]
                vx[j] += dp * nx * inv_m[j]
                vy[j] += dp * ny * inv_m[j]
            it, res, ok = 1, 0.0, True
        else:
            # over-relaxation and sparse residual checks pay only on large (dense,
            # percolating) clusters; a small one often converges in 2-3 sweeps
            big = s1 - s0 >= SOR_MIN_CLUSTER
            om = omega if big else 1.0
            it, res, ok = _sweeps(order, s0, s1, ci, cj, cnx, cny, cgimg, cmu, cb, cP, vx, vy,
                                  inv_m, tol, max_sweeps, vref, om,
                                  check if big else 1)  # fmt: skip
        updates += it * (s1 - s0)
        if it > max_it:
            max_it = it
        if res > worst:
            worst = res
        if ok:
            for s in range(s0, s1):
                mark[order[s]] = 0
        else:
            all_ok = False
        s0 = s1
    return max_it, worst, all_ok, updates


@njit(cache=True)
def apply_impulses(C, nc, vx, vy, inv_m):
    """``v <- v + M^-1 H^T P`` for the impulses ``C.P[:nc]`` (the warm start)."""
    for a in range(nc):
        p = C.P[a]
        if p != 0.0:
            i = C.i[a]
            j = C.j[a]
            vx[i] -= p * C.nx[a] * inv_m[i]
            vy[i] -= p * C.ny[a] * inv_m[i]
            vx[j] += p * C.nx[a] * inv_m[j]
            vy[j] += p * C.ny[a] * inv_m[j]


@njit(cache=True)
def solve_step(C, nc, nn, vx, vy, inv_m, pairP, shear_rate, L, dt, tol, max_iter, vref,
               by_cluster, omega):  # fmt: skip
    """Solve the step's frictionless contact problem in place (module docstring).

    On entry ``vx, vy`` are the free (pre-step) velocities and ``C.P[:nc]`` the warm-start
    impulses of the ``nc`` candidates; ``C.near[:nn]`` the open near pairs. On exit ``C.P``
    holds the impulses of the (grown) candidate set and ``vx, vy`` the post-step velocities
    ``v+ = v- + M^-1 H^T P``.

    Returns ``(nc, sweeps, residual, converged, contact_updates, rounds, capped)``: the final
    candidate count, the sweeps of the slowest cluster summed over the near-pair rounds, the
    worst sweep residual of the last sweeps, whether every cluster met ``tol`` within
    ``max_iter`` sweeps, the number of contact updates, the near-pair rounds and whether
    they hit ``ROUND_CAP``.
    """
    apply_impulses(C, nc, vx, vy, inv_m)
    if nc == 0 and nn == 0:
        return 0, 0, 0.0, True, 0, 0, False
    m = _clusters(C, nc, by_cluster, False)
    iters, resid, ok, updates = _solve_listed(C, m, vx, vy, inv_m, tol, max_iter, vref,
                                              by_cluster, omega, CHECK_EVERY)  # fmt: skip
    if not ok:  # a cluster at the sweep cap: count it, do not sweep it again
        for a in range(nc):
            C.mark[a] = 0
    rounds = 0
    capped = False
    pending = False  # clusters left unconverged by a capped round
    while True:
        nc_new = add_violated(C, nc, nn, vx, vy, inv_m, pairP, shear_rate, L, dt)
        grew = nc_new > nc
        nc = nc_new
        if not grew and not pending:
            break
        if rounds == ROUND_CAP:
            capped = True
            if pending:  # the last clusters swept were left short of tol
                ok = False
            break
        left = max_iter - iters
        if left <= 0:  # max_iter caps the step's sweeps, near-pair rounds included
            ok = False
            break
        rounds += 1
        m = _clusters(C, nc, by_cluster, True)
        # while pairs are still joining, a few sweeps spread the pushes one layer further;
        # the set has stopped growing: converge (the sweeps left of max_iter)
        lim = min(ROUND_SWEEPS, left) if grew else left
        it, res, ok2, upd = _solve_listed(C, m, vx, vy, inv_m, tol, lim, vref, by_cluster,
                                          omega, CHECK_EVERY)  # fmt: skip
        iters += it
        resid = res
        updates += upd
        pending = not ok2
        if not ok2 and not grew:  # at the sweep cap
            ok = False
            pending = False
            for a in range(nc):
                C.mark[a] = 0
    return nc, iters, resid, ok, updates, rounds, capped


@njit(cache=True)
def complementarity(C, nc, nn, vx, vy, shear_rate, L, dt, vref):
    """True complementarity residual ``max_a |min(P_a / mu_a, w_a)| / v_ref`` (docstring).

    Over the ``nc`` candidates (``w = u_n+ + b``) and the near pairs still out of the
    problem (``P = 0``, ``w = g / dt + u_n+``), with the post-step velocities ``vx, vy``.
    Dimensionless; 0 at an exact solution.
    """
    gdL = shear_rate * L
    r = 0.0
    for a in range(nc):
        i = C.i[a]
        j = C.j[a]
        w = (vx[j] + C.gimg[a] - vx[i]) * C.nx[a] + (vy[j] - vy[i]) * C.ny[a] + C.b[a]
        pv = C.P[a] / C.mu[a]
        c = abs(pv if pv < w else w)
        if c > r:
            r = c
    for q in range(nn):
        if C.near[q] < 0:
            continue
        i = C.near_i[q]
        j = C.near_j[q]
        unp = (vx[j] + C.near_img[q] * gdL - vx[i]) * C.near_nx[q] + (vy[j] - vy[i]) * C.near_ny[q]
        w = C.near_g[q] / dt + unp
        if -w > r:
            r = -w
    return r / vref

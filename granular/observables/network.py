"""Contact networks of one sampled step: coordination, deflection angles, cluster sizes
(SPEC section 4; paper Eqs. pathone, constraintone, definepc, phipsi).

Input per step: the contacts with P > 0, as grain ids ``i, j`` (ints, 0..N-1), unit normals
``nx, ny`` from i to (the image of) j and the flag ``persistent``. Many steps are passed at
once in CSR form: contacts of step ``t`` are rows ``ptr[t]:ptr[t+1]``.

*Long-lived network* (``persistent == True``):

* ``z`` = mean degree over grains with degree >= 1 (z = 1 for isolated pairs);
* deflection angle x at grain g between two distinct long-lived contacts to a and b:
  ``cos x = -n_ga . n_gb`` with n_ga the unit vector from g to a (x = 0 for a straight chain).
  Ordered pairs (a, b), a != b; angles with ``x > 2 pi / 3`` (impossible for equal disks,
  possible for polydisperse ones) are dropped and counted;
* ``Phi = 2 <cos x>``, ``Psi = 2 <cos x cos 2x>`` (P_C integrates to 2: a contact has two
  ends), and ``<cos x>``;
* contact-weighted constraint: ``S_c`` = sum over the other long-lived contacts at both ends
  of contact c of cos x (paper Eq. constraintone with unit weights). Each kept ordered pair
  is one term of one ``S_c``, so ``<S_c> = sum cos x / n_long_lived``, and the model's
  ``T / <F_bc> = Phi (z - 1)`` reads ``Phi_cw = <S_c> / (z - 1)`` in this form.

*Clusters* (grains joined by any contact with P > 0):

* ``span``: for each contact, the graph diameter in links of its cluster; contact-weighted
  mean. Pair -> 1, chain of k grains -> k - 1.
* ``chem``: for each contact, 1 + the mean line-graph distance to the other contacts of its
  cluster (1 for contacts sharing a grain); contact-weighted mean. Pair -> 1, chain of 3 -> 2,
  chain of 4 -> 7/3. The distance from contact (a, b) to (p, q) is ``1 + min(h(p), h(q))``
  with ``h`` the grain distance from {a, b} (one two-source BFS per source contact).

Cost bound: clusters with at most ``exact_max`` grains (span) or contacts (chem) are done
exactly (BFS from every grain / contact). Larger (percolating) clusters use ``n_sources``
random sources: for span, double sweeps (BFS from a random grain, then from the farthest
grain found), whose largest eccentricity is a lower bound of the diameter, tight in practice
on near-planar contact graphs; for chem, the mean over ``n_sources`` source contacts drawn
uniformly without replacement, an unbiased estimate of the cluster's mean. The random
sources are seeded by the step number, so results are reproducible.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

TWO_PI_3 = 2.0 * math.pi / 3.0
_X_TOL = 1e-9  # equal disks in a triangle give x = 2 pi/3 exactly: keep them

# columns of network_step_stats
NETWORK_STAT_NAMES = (
    "deg_sum",  # sum of long-lived degrees (= 2 x long-lived contacts)
    "n_deg1",  # grains with long-lived degree >= 1
    "n_long",  # long-lived contacts
    "n_pairs",  # ordered pairs of long-lived contacts at a grain, all
    "n_kept",  # ... with x <= 2 pi / 3
    "sum_cos",  # sum over kept pairs of cos x
    "sum_coscos2",  # sum over kept pairs of cos x cos 2x
)
# columns of cluster_step_stats
CLUSTER_STAT_NAMES = ("n_contacts", "sum_span", "sum_chem", "largest", "n_clusters")


@nb.njit(cache=True)
def _deflection_one_step(i, j, nx, ny, use, n_grains, out_cos):
    """Fill ``out_cos`` with cos x over ordered pairs; returns the number written."""
    deg = np.zeros(n_grains, np.int64)
    for k in range(i.size):
        if use[k]:
            deg[i[k]] += 1
            deg[j[k]] += 1
    start = np.zeros(n_grains + 1, np.int64)
    for g in range(n_grains):
        start[g + 1] = start[g] + deg[g]
    fill = start[:-1].copy()
    ox = np.empty(start[n_grains])
    oy = np.empty(start[n_grains])
    for k in range(i.size):
        if use[k]:
            # outward unit vector from the grain to its neighbour
            a = i[k]
            ox[fill[a]] = nx[k]
            oy[fill[a]] = ny[k]
            fill[a] += 1
            b = j[k]
            ox[fill[b]] = -nx[k]
            oy[fill[b]] = -ny[k]
            fill[b] += 1
    w = 0
    for g in range(n_grains):
        for p in range(start[g], start[g + 1]):
            for q in range(start[g], start[g + 1]):
                if p != q:
                    out_cos[w] = -(ox[p] * ox[q] + oy[p] * oy[q])
                    w += 1
    return w, deg


def deflection_cosines(i, j, nx, ny, n_grains, persistent=None) -> np.ndarray:
    """cos x over all ordered pairs of distinct (long-lived) contacts at each grain, one step.

    Returns a 1-D array (before dropping x > 2 pi/3). ``persistent`` selects contacts
    (default: all given contacts).
    """
    i = np.asarray(i, np.int64)
    j = np.asarray(j, np.int64)
    use = np.ones(i.size, np.bool_) if persistent is None else np.asarray(persistent, np.bool_)
    deg = np.bincount(i[use], minlength=n_grains) + np.bincount(j[use], minlength=n_grains)
    out = np.empty(int(np.sum(deg * (deg - 1))))
    w, _ = _deflection_one_step(
        i, j, np.asarray(nx, float), np.asarray(ny, float), use, int(n_grains), out
    )
    return out[:w]


def keep_angles(cos_x) -> tuple[np.ndarray, int]:
    """Drop angles ``x = arccos(cos x) > 2 pi/3`` (1e-9 tolerance). Returns (kept, n_dropped)."""
    cos_x = np.clip(np.asarray(cos_x, dtype=float), -1.0, 1.0)
    keep = np.arccos(cos_x) <= TWO_PI_3 + _X_TOL
    return cos_x[keep], int(np.count_nonzero(~keep))


def phi_psi(cos_x) -> tuple[float, float, float]:
    """``(Phi, Psi, <cos x>)`` of kept deflection angles: ``Phi = 2<cos x>``,
    ``Psi = 2<cos x cos 2x>`` (``cos 2x = 2 cos^2 x - 1``)."""
    c = np.asarray(cos_x, dtype=float)
    if c.size == 0:
        return math.nan, math.nan, math.nan
    m = float(np.mean(c))
    return 2.0 * m, 2.0 * float(np.mean(c * (2.0 * c * c - 1.0))), m


def coordination(i, j, n_grains) -> float:
    """z = mean degree over grains of degree >= 1 of the graph with edges (i, j)."""
    deg = np.bincount(np.asarray(i), minlength=n_grains) + np.bincount(
        np.asarray(j), minlength=n_grains
    )
    has = deg > 0
    return float(deg[has].mean()) if np.any(has) else math.nan


@nb.njit(cache=True)
def _network_stats(ptr, i, j, nx, ny, persistent, n_grains, out):
    n_steps = ptr.size - 1
    buf = np.empty(0)
    for t in range(n_steps):
        a, b = ptr[t], ptr[t + 1]
        ii, jj, use = i[a:b], j[a:b], persistent[a:b]
        deg = np.zeros(n_grains, np.int64)
        for k in range(ii.size):
            if use[k]:
                deg[ii[k]] += 1
                deg[jj[k]] += 1
        npairs = 0
        ndeg1 = 0
        dsum = 0
        for g in range(n_grains):
            npairs += deg[g] * (deg[g] - 1)
            dsum += deg[g]
            if deg[g] > 0:
                ndeg1 += 1
        if buf.size < npairs:
            buf = np.empty(2 * npairs)
        w, _ = _deflection_one_step(ii, jj, nx[a:b], ny[a:b], use, n_grains, buf)
        kept = 0
        sc = 0.0
        scc = 0.0
        for p in range(w):
            c = min(1.0, max(-1.0, buf[p]))
            if math.acos(c) <= TWO_PI_3 + _X_TOL:
                kept += 1
                sc += c
                scc += c * (2.0 * c * c - 1.0)
        out[t, 0] = dsum
        out[t, 1] = ndeg1
        out[t, 2] = dsum // 2
        out[t, 3] = npairs
        out[t, 4] = kept
        out[t, 5] = sc
        out[t, 6] = scc


def network_step_stats(ptr, i, j, nx, ny, persistent, n_grains) -> np.ndarray:
    """Per-step sums of the long-lived network, ``(n_steps, 7)`` (:data:`NETWORK_STAT_NAMES`)."""
    ptr = np.asarray(ptr, np.int64)
    out = np.zeros((ptr.size - 1, len(NETWORK_STAT_NAMES)))
    _network_stats(
        ptr,
        np.asarray(i, np.int64),
        np.asarray(j, np.int64),
        np.asarray(nx, float),
        np.asarray(ny, float),
        np.asarray(persistent, np.bool_),
        int(n_grains),
        out,
    )
    return out


@nb.njit(cache=True)
def _deflection_hist(ptr, i, j, nx, ny, persistent, n_grains, n_bins, counts):
    buf = np.empty(0)
    width = math.pi / n_bins
    for t in range(ptr.size - 1):
        a, b = ptr[t], ptr[t + 1]
        use = persistent[a:b]
        deg = np.zeros(n_grains, np.int64)
        for k in range(a, b):
            if persistent[k]:
                deg[i[k]] += 1
                deg[j[k]] += 1
        npairs = 0
        for g in range(n_grains):
            npairs += deg[g] * (deg[g] - 1)
        if buf.size < npairs:
            buf = np.empty(2 * npairs)
        w, _ = _deflection_one_step(i[a:b], j[a:b], nx[a:b], ny[a:b], use, n_grains, buf)
        for p in range(w):
            x = math.acos(min(1.0, max(-1.0, buf[p])))
            counts[min(int(x / width), n_bins - 1)] += 1.0


def deflection_histogram(ptr, i, j, nx, ny, persistent, n_grains, n_bins: int = 36):
    """Counts of the deflection angle ``x = arccos(cos x)`` in ``[0, pi]`` over the ordered
    pairs of long-lived contacts at a grain, all steps of the CSR input together (the angles
    beyond 2 pi/3 that Phi and Psi drop are counted too). Returns ``(edges, counts)``, shapes
    ``(n_bins + 1,)`` and ``(n_bins,)``. See :func:`pc_density` for P_C(x)."""
    counts = np.zeros(int(n_bins))
    _deflection_hist(
        np.asarray(ptr, np.int64),
        np.asarray(i, np.int64),
        np.asarray(j, np.int64),
        np.asarray(nx, float),
        np.asarray(ny, float),
        np.asarray(persistent, np.bool_),
        int(n_grains),
        int(n_bins),
        counts,
    )
    return np.linspace(0.0, math.pi, int(n_bins) + 1), counts


def pc_density(edges, counts) -> np.ndarray:
    """P_C(x) on ``x in [0, pi]`` from :func:`deflection_histogram` counts, normalised as in
    SPEC 4 (integral 2 over the kept angles, x <= 2 pi/3: a contact has two ends, so that
    Phi = integral of P_C cos x = 2 <cos x>). The uniform-angle reference is ``3 / pi`` on
    [0, 2 pi/3] (x uniform on [-2 pi/3, 2 pi/3], folded), which gives Phi = 3 sqrt(3)/(2 pi)."""
    edges = np.asarray(edges, dtype=float)
    counts = np.asarray(counts, dtype=float)
    centres = 0.5 * (edges[:-1] + edges[1:])
    kept = counts[centres <= TWO_PI_3].sum()
    if kept <= 0:
        return np.full(counts.size, math.nan)
    return 2.0 * counts / (kept * np.diff(edges))


def network_observables(m) -> dict[str, float]:
    """z, Phi, Psi, <cos x>, Phi_cw, Psi_cw, constraint_cw, dropped fraction from (mean) sums."""
    dsum, ndeg1, nlong, npairs, kept, sc, scc = (float(v) for v in m)
    z = dsum / ndeg1 if ndeg1 > 0 else math.nan
    nan = math.nan
    phi = 2.0 * sc / kept if kept > 0 else nan
    psi = 2.0 * scc / kept if kept > 0 else nan
    s_c = sc / nlong if nlong > 0 else nan
    zm1 = z - 1.0
    return {
        "z": z,
        "Phi": phi,
        "Psi": psi,
        "cos_x_mean": phi / 2.0,
        "constraint_cw": s_c,
        "Phi_cw": s_c / zm1 if zm1 > 0 else nan,
        "Psi_cw": (scc / nlong) / zm1 if (nlong > 0 and zm1 > 0) else nan,
        "deflection_dropped": (npairs - kept) / npairs if npairs > 0 else nan,
    }


@nb.njit(cache=True)
def _bfs(indptr, nbr, sources, n_src, dist, queue):
    """Unweighted BFS from several sources; ``dist`` must be -1 outside; returns (visited, far)."""
    head = 0
    tail = 0
    for s in range(n_src):
        v = sources[s]
        if dist[v] < 0:
            dist[v] = 0
            queue[tail] = v
            tail += 1
    far = queue[0]
    while head < tail:
        v = queue[head]
        head += 1
        if dist[v] > dist[far]:
            far = v
        for p in range(indptr[v], indptr[v + 1]):
            u = nbr[p]
            if dist[u] < 0:
                dist[u] = dist[v] + 1
                queue[tail] = u
                tail += 1
    return tail, far


@nb.njit(cache=True)
def _clusters_one_step(i, j, n_grains, exact_max, n_sources, seed, out_row):
    ne = i.size
    deg = np.zeros(n_grains, np.int64)
    for k in range(ne):
        deg[i[k]] += 1
        deg[j[k]] += 1
    indptr = np.zeros(n_grains + 1, np.int64)
    for g in range(n_grains):
        indptr[g + 1] = indptr[g] + deg[g]
    fill = indptr[:-1].copy()
    nbr = np.empty(2 * ne, np.int64)
    for k in range(ne):
        nbr[fill[i[k]]] = j[k]
        fill[i[k]] += 1
        nbr[fill[j[k]]] = i[k]
        fill[j[k]] += 1
    # connected components
    comp = -np.ones(n_grains, np.int64)
    dist = -np.ones(n_grains, np.int64)
    queue = np.empty(n_grains, np.int64)
    src = np.empty(2, np.int64)
    ncomp = 0
    for g in range(n_grains):
        if deg[g] > 0 and comp[g] < 0:
            src[0] = g
            nv, _ = _bfs(indptr, nbr, src, 1, dist, queue)
            for p in range(nv):
                comp[queue[p]] = ncomp
                dist[queue[p]] = -1
            ncomp += 1
    # grains and contacts of each component (CSR by component)
    gcount = np.zeros(ncomp + 1, np.int64)
    ccount = np.zeros(ncomp + 1, np.int64)
    for g in range(n_grains):
        if comp[g] >= 0:
            gcount[comp[g] + 1] += 1
    for k in range(ne):
        ccount[comp[i[k]] + 1] += 1
    for c in range(ncomp):
        gcount[c + 1] += gcount[c]
        ccount[c + 1] += ccount[c]
    gl = np.empty(gcount[ncomp], np.int64)
    cl = np.empty(ne, np.int64)
    gf = gcount[:-1].copy()
    cf = ccount[:-1].copy()
    for g in range(n_grains):
        if comp[g] >= 0:
            gl[gf[comp[g]]] = g
            gf[comp[g]] += 1
    for k in range(ne):
        c = comp[i[k]]
        cl[cf[c]] = k
        cf[c] += 1
    # numba offers the legacy (per-thread) RNG in compiled code
    np.random.seed(seed)  # noqa: NPY002
    sum_span = 0.0
    sum_chem = 0.0
    largest = 0
    for c in range(ncomp):
        g0, g1 = gcount[c], gcount[c + 1]
        c0, c1 = ccount[c], ccount[c + 1]
        nv = g1 - g0
        nc = c1 - c0
        if nc > largest:
            largest = nc
        # --- span: diameter in links
        diam = 0
        if nv <= exact_max:
            for p in range(g0, g1):
                src[0] = gl[p]
                cnt, far = _bfs(indptr, nbr, src, 1, dist, queue)
                if dist[far] > diam:
                    diam = dist[far]
                for q in range(cnt):
                    dist[queue[q]] = -1
        else:
            for _s in range(n_sources):
                src[0] = gl[g0 + np.random.randint(nv)]  # noqa: NPY002
                cnt, far = _bfs(indptr, nbr, src, 1, dist, queue)
                for q in range(cnt):
                    dist[queue[q]] = -1
                src[0] = far
                cnt, far = _bfs(indptr, nbr, src, 1, dist, queue)
                if dist[far] > diam:
                    diam = dist[far]
                for q in range(cnt):
                    dist[queue[q]] = -1
        sum_span += nc * diam
        # --- chem: 1 + mean line-graph distance to the other contacts
        if nc == 1:
            sum_chem += 1.0
            continue
        if nc <= exact_max:
            nsrc = nc
            order = cl[c0:c1]
        else:
            nsrc = n_sources
            order = np.random.permutation(cl[c0:c1])[:nsrc]  # noqa: NPY002
        acc = 0.0
        for s in range(nsrc):
            k = order[s]
            src[0] = i[k]
            src[1] = j[k]
            cnt, _ = _bfs(indptr, nbr, src, 2, dist, queue)
            tot = 0.0
            for p in range(c0, c1):
                k2 = cl[p]
                if k2 != k:
                    tot += 1.0 + min(dist[i[k2]], dist[j[k2]])
            for q in range(cnt):
                dist[queue[q]] = -1
            acc += 1.0 + tot / (nc - 1)
        sum_chem += acc * nc / nsrc
    out_row[0] = ne
    out_row[1] = sum_span
    out_row[2] = sum_chem
    out_row[3] = largest
    out_row[4] = ncomp


@nb.njit(cache=True)
def _cluster_stats(ptr, i, j, steps, n_grains, exact_max, n_sources, out):
    for t in range(ptr.size - 1):
        a, b = ptr[t], ptr[t + 1]
        _clusters_one_step(i[a:b], j[a:b], n_grains, exact_max, n_sources, steps[t], out[t])


def cluster_step_stats(
    ptr, i, j, n_grains, steps=None, exact_max: int = 256, n_sources: int = 32
) -> np.ndarray:
    """Per-step cluster sums, shape ``(n_steps, 5)`` (:data:`CLUSTER_STAT_NAMES`):
    contacts, sum over contacts of span, sum over contacts of chem, contacts in the largest
    cluster, number of clusters. ``steps`` (the step numbers) seed the sampling of large
    clusters. ``xi_ratio_span = sum_span / n_contacts`` (likewise chem).
    """
    ptr = np.asarray(ptr, np.int64)
    n_steps = ptr.size - 1
    steps = np.arange(n_steps) if steps is None else np.asarray(steps)
    out = np.zeros((n_steps, len(CLUSTER_STAT_NAMES)))
    _cluster_stats(
        ptr,
        np.asarray(i, np.int64),
        np.asarray(j, np.int64),
        (np.asarray(steps, np.int64) % (2**31 - 1)).astype(np.int64),
        int(n_grains),
        int(exact_max),
        int(n_sources),
        out,
    )
    return out


def span_chem(i, j, n_grains, exact_max: int = 256, n_sources: int = 32) -> tuple[float, float]:
    """Contact-weighted ``(span, chem)`` of the clusters of one step (see module docstring)."""
    i = np.asarray(i)
    s = cluster_step_stats(np.array([0, i.size]), i, j, n_grains, None, exact_max, n_sources)[0]
    if s[0] == 0:
        return math.nan, math.nan
    return float(s[1] / s[0]), float(s[2] / s[0])

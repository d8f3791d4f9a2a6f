"""The Contact Dynamics time loop: compiled steps over a Lees–Edwards box.

:func:`run_steps` advances the state by ``nsteps`` steps entirely in compiled code (SPEC 2):
Verlet list upkeep, candidate contacts, the impulse solve (``granular.sim.solver``), per-step
observables for the series table and, optionally, the contact rows of the first step.
:class:`Engine` keeps the state between calls and is the Python entry point.

Per-step series (SPEC 3), from the pre-step state and the step's impulses:

- ``T`` from pre-step peculiar velocities ``dv = v - u(y)``;
- ``sigma_kin = (1/V) sum m dv dv``; ``sigma_s = (1/V) sum_{P>0} n n dist P/dt``;
  ``sigma_bc = (1/V) sum_{P>0} n n dist F_bc``, ``F_bc = (1+e) mu max(0, -u_n-)/dt``
  (lab axes, compression positive, so ``sigma_xy < 0`` under positive shear);
- ``dissipated = -sum_a P_a (u_n-_a + u_n+_a) / 2``: the exact kinetic-energy change of the
  step's impulses, measured on relative velocities (so the shear work done through the
  Lees–Edwards images is not counted as dissipation).
- ``complementarity``: ``|min(P/mu, W P + q)|_inf / v_ref`` of the step's answer, and the
  near-pair rounds of the solve (``granular.sim.solver``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# the layout of the per-step series blocks run_steps fills (numba reads these as constants)
from granular.contracts import (
    N_SF,
    N_SI,
    SF_BC,
    SF_COMP,
    SF_DISS,
    SF_KIN,
    SF_OVL,
    SF_RES,
    SF_S,
    SF_T,
    SF_TEMP,
    SI_CAND,
    SI_CAPPED,
    SI_COLL,
    SI_CONT,
    SI_CONV,
    SI_ITER,
    SI_PERS,
    SI_REB,
    SI_ROUNDS,
    SI_UPD,
)
from granular.lees_edwards import (
    offset,
    offset_array,
    streaming_velocity,
    streaming_velocity_array,
    wrap,
)
from granular.sim.neighbours import build_pairs, carry_over
from granular.sim.solver import candidate_arrays, complementarity, find_candidates, solve_step


@njit(cache=True)
def _peculiar(x, y, vx, vy, m, L, shear_rate):
    """Pre-step peculiar velocities ``dv = v - u(y)``: ``(sum m dv^2, kxx, kyy, kxy, max dv^2)``."""
    ekin2 = 0.0
    kxx = 0.0
    kyy = 0.0
    kxy = 0.0
    cmax2 = 0.0
    for i in range(x.shape[0]):
        cx = vx[i] - streaming_velocity(y[i], shear_rate, L)
        cy = vy[i]
        c2 = cx * cx + cy * cy
        ekin2 += m[i] * c2
        kxx += m[i] * cx * cx
        kyy += m[i] * cy * cy
        kxy += m[i] * cx * cy
        if c2 > cmax2:
            cmax2 = c2
    return ekin2, kxx, kyy, kxy, cmax2


@njit(cache=True)
def _contact_reach(cmax2, shear_rate, dt, dmax, dmean):
    """``(vscale, skin_c, eps_c)`` of one step: the largest relative speed a pair can have
    (twice the largest peculiar speed plus the shear across a contact) [d/tau]; the reach
    within which an open pair can be pushed shut during the step (``dt vscale``) [d]; the
    closed-or-touching tolerance of a candidate, far below any physical gap [d]."""
    vscale = 2.0 * np.sqrt(cmax2) + shear_rate * dmax
    return vscale, dt * vscale, 1e-9 * dmean


@njit(cache=True)
def _list_is_stale(disp, since, shear_rate, rc, skin, skin_c):
    """Whether the Verlet list may miss a pair within ``rc - skin`` (or none was built yet).

    Any pair's relative displacement since the build is bounded by twice the largest peculiar
    displacement plus the shear across ``rc``; ``2 skin_c`` more covers this step.
    """
    maxd2 = 0.0
    for i in range(disp.shape[0]):
        d2 = disp[i, 0] * disp[i, 0] + disp[i, 1] * disp[i, 1]
        if d2 > maxd2:
            maxd2 = d2
    bound = 2.0 * np.sqrt(maxd2) + shear_rate * rc * since[0] + 2.0 * skin_c
    return bound > skin or since[0] < 0.0


@njit(cache=True)
def _reference_speed(C, nc, temp, shear_rate, dmean):
    """``(v_ref, max overlap)``: the RMS approach speed of the closing candidates (the speed
    scale of the convergence test and of the complementarity residual; floored at 1e-6 of
    the thermal + shear speed) and the largest overlap ``max(-g)`` among the candidates."""
    s2 = 0.0
    ncl = 0
    maxovl = 0.0
    for a in range(nc):
        if C.un[a] < 0.0:
            s2 += C.un[a] * C.un[a]
            ncl += 1
        if -C.gap[a] > maxovl:
            maxovl = -C.gap[a]
    vfloor = 1e-6 * (np.sqrt(temp) + shear_rate * dmean) + 1e-300
    vref = np.sqrt(s2 / ncl) if ncl > 0 else vfloor
    if vref < vfloor:
        vref = vfloor
    return vref, maxovl


@njit(cache=True)
def _contact_sums(C, nc, vx, vy, dt, e, pairP, pairAge):
    """Static and collisional stress sums, dissipation and contact counts of the step.

    Sets each candidate's ``C.age``: the consecutive steps up to and including this one with
    P > 0 (1 + the pair's previous age if P > 0, else 0), and stores it in ``pairAge``.
    Also stores each candidate's impulse in ``pairP`` (zero elsewhere): the next step's warm
    start and persistence reference. Returns ``(sxx, syy, sxy, bxx, byy, bxy, diss, ncont,
    npers, ncoll)``: ``s, b`` the sums ``sum n n dist F`` of the static and collisional
    stresses (module docstring).
    """
    for a in range(nc):
        C.age[a] = pairAge[C.pair[a]] + 1 if C.P[a] > 0.0 else 0
    for k in range(pairP.shape[0]):
        pairP[k] = 0.0
        pairAge[k] = 0
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    bxx = 0.0
    byy = 0.0
    bxy = 0.0
    diss = 0.0
    ncont = 0
    npers = 0
    ncoll = 0
    for a in range(nc):
        p = C.P[a]
        pairP[C.pair[a]] = p
        pairAge[C.pair[a]] = C.age[a]
        if p > 0.0:
            i = C.i[a]
            j = C.j[a]
            nx = C.nx[a]
            ny = C.ny[a]
            un = C.un[a]
            unp = (vx[j] + C.gimg[a] - vx[i]) * nx + (vy[j] - vy[i]) * ny
            diss -= 0.5 * p * (un + unp)
            f = p / dt * C.dist[a]
            sxx += f * nx * nx
            syy += f * ny * ny
            sxy += f * nx * ny
            approach = -un if un < 0.0 else 0.0
            fb = (1.0 + e) * C.mu[a] * approach / dt * C.dist[a]
            bxx += fb * nx * nx
            byy += fb * ny * ny
            bxy += fb * nx * ny
            ncont += 1
            if C.Pprev[a] > 0.0:
                npers += 1
            if un < 0.0:
                ncoll += 1
    return sxx, syy, sxy, bxx, byy, bxy, diss, ncont, npers, ncoll


@njit(cache=True)
def _sample_contacts(C, nc, ncont, vx, vy, dt, e):
    """The contacts with P > 0 as the tuple of SAMPLE_FIELDS arrays (ncont,) each."""
    s_i = np.empty(ncont, dtype=np.int32)
    s_j = np.empty(ncont, dtype=np.int32)
    s_nx = np.empty(ncont)
    s_ny = np.empty(ncont)
    s_dist = np.empty(ncont)
    s_P = np.empty(ncont)
    s_unpre = np.empty(ncont)
    s_unpost = np.empty(ncont)
    s_fbc = np.empty(ncont)
    s_pers = np.empty(ncont, dtype=np.bool_)
    s_img = np.empty(ncont, dtype=np.int8)
    s_age = np.empty(ncont, dtype=np.int32)
    q = 0
    for a in range(nc):
        p = C.P[a]
        if p > 0.0:
            i = C.i[a]
            j = C.j[a]
            s_i[q] = i
            s_j[q] = j
            s_nx[q] = C.nx[a]
            s_ny[q] = C.ny[a]
            s_dist[q] = C.dist[a]
            s_P[q] = p
            s_unpre[q] = C.un[a]
            s_unpost[q] = (vx[j] + C.gimg[a] - vx[i]) * C.nx[a] + (vy[j] - vy[i]) * C.ny[a]
            approach = -C.un[a] if C.un[a] < 0.0 else 0.0
            s_fbc[q] = (1.0 + e) * C.mu[a] * approach / dt
            s_pers[q] = C.Pprev[a] > 0.0
            s_img[q] = C.img[a]
            s_age[q] = C.age[a]
            q += 1
    return (s_i, s_j, s_nx, s_ny, s_dist, s_P, s_unpre, s_unpost, s_fbc, s_pers, s_img, s_age)


@njit(cache=True)
def _drift(x, y, vx, vy, disp, L, shear_rate, dt, delta_new):
    """``x+ = x + dt v+`` with the Lees–Edwards wrap; accumulates the peculiar displacement."""
    for i in range(x.shape[0]):
        disp[i, 0] += (vx[i] - streaming_velocity(y[i], shear_rate, L)) * dt
        disp[i, 1] += vy[i] * dt
        xi = x[i] + dt * vx[i]
        yi = y[i] + dt * vy[i]
        xi, yi, vxi = wrap(xi, yi, vx[i], L, delta_new, shear_rate)
        x[i] = xi
        y[i] = yi
        vx[i] = vxi


@njit(cache=True)
def run_steps(
    x, y, vx, vy, rad, m, inv_m, L, shear_rate, dt, e, step0, nsteps,
    pi, pj, pairP, pairAge, disp, since, skin, tol, max_iter, by_cluster, warm_start,
    sample_first, ser_f, ser_i, omega,
):  # fmt: skip
    """Advance ``nsteps`` CD steps from step index ``step0`` (time ``step0 * dt``).

    State arrays (N,) are updated in place: positions ``x, y`` (inside the box), lab-frame
    velocities ``vx, vy``. ``pi, pj, pairP, pairAge`` is the Verlet list with the previous
    step's impulse and contact age (int32, see ``age`` below) per pair; ``disp`` (N, 2)
    the peculiar displacement since the last rebuild and ``since`` (1,) the time since it
    (negative: no list built yet). ``ser_f``
    (nsteps, N_SF) and ``ser_i`` (nsteps, N_SI) receive the per-step series. If
    ``sample_first``, the contacts with P > 0 of the first step are returned.

    Returns ``(pi, pj, pairP, pairAge, sample)`` where sample is a tuple of arrays
    ``(i, j, nx, ny, dist, P, un_pre, un_post, f_bc, persistent, image, age)``; ``age`` is
    the number of consecutive steps up to and including this one with P > 0 (counted from
    the start of the run), so ``persistent == (age >= 2)``.
    """
    n = x.shape[0]
    V = L * L
    dmax = 2.0 * rad.max()
    dmean = 2.0 * rad.mean()
    rc = dmax + skin
    mtot = m.sum()
    C = candidate_arrays(pi.shape[0] + 16, n)
    sample = _sample_contacts(C, 0, 0, vx, vy, dt, e)

    for it in range(nsteps):
        step = step0 + it
        t = step * dt
        delta = offset(t, shear_rate, L)

        ekin2, kxx, kyy, kxy, cmax2 = _peculiar(x, y, vx, vy, m, L, shear_rate)
        temp = ekin2 / mtot
        vscale, skin_c, eps_c = _contact_reach(cmax2, shear_rate, dt, dmax, dmean)

        rebuilt = 0
        if _list_is_stale(disp, since, shear_rate, rc, skin, skin_c):
            npi, npj = build_pairs(x, y, L, delta, rc)
            pairP = carry_over(pi, pj, pairP, npi, npj, n)
            pairAge = carry_over(pi, pj, pairAge, npi, npj, n)
            pi = npi
            pj = npj
            disp[:, :] = 0.0
            since[0] = 0.0
            rebuilt = 1
            if pi.shape[0] + 16 > C.pair.shape[0]:
                C = candidate_arrays(2 * pi.shape[0] + 16, n)

        nc, nn = find_candidates(C, x, y, vx, vy, rad, inv_m, pi, pj, pairP, L, delta,
                                 shear_rate, dt, e, eps_c, skin_c, vscale, warm_start)  # fmt: skip
        vref, maxovl = _reference_speed(C, nc, temp, shear_rate, dmean)
        nc, iters, resid, ok, updates, rounds, capped = solve_step(
            C, nc, nn, vx, vy, inv_m, pairP, shear_rate, L, dt, tol, max_iter, vref, by_cluster,
            omega,
        )  # fmt: skip
        comp = complementarity(C, nc, nn, vx, vy, shear_rate, L, dt, vref)
        sxx, syy, sxy, bxx, byy, bxy, diss, ncont, npers, ncoll = _contact_sums(
            C, nc, vx, vy, dt, e, pairP, pairAge
        )
        if sample_first and it == 0:
            sample = _sample_contacts(C, nc, ncont, vx, vy, dt, e)

        ser_f[it, SF_T] = t
        ser_f[it, SF_TEMP] = temp
        ser_f[it, SF_S] = sxx / V
        ser_f[it, SF_S + 1] = syy / V
        ser_f[it, SF_S + 2] = sxy / V
        ser_f[it, SF_BC] = bxx / V
        ser_f[it, SF_BC + 1] = byy / V
        ser_f[it, SF_BC + 2] = bxy / V
        ser_f[it, SF_KIN] = kxx / V
        ser_f[it, SF_KIN + 1] = kyy / V
        ser_f[it, SF_KIN + 2] = kxy / V
        ser_f[it, SF_RES] = resid
        ser_f[it, SF_OVL] = maxovl / dmean
        ser_f[it, SF_DISS] = diss
        ser_f[it, SF_COMP] = comp
        ser_i[it, SI_CAND] = nc
        ser_i[it, SI_CONT] = ncont
        ser_i[it, SI_PERS] = npers
        ser_i[it, SI_COLL] = ncoll
        ser_i[it, SI_ITER] = iters
        ser_i[it, SI_CONV] = 1 if ok else 0
        ser_i[it, SI_UPD] = updates
        ser_i[it, SI_REB] = rebuilt
        ser_i[it, SI_ROUNDS] = rounds
        ser_i[it, SI_CAPPED] = 1 if capped else 0

        _drift(x, y, vx, vy, disp, L, shear_rate, dt, offset((step + 1) * dt, shear_rate, L))
        since[0] += dt

    return pi, pj, pairP, pairAge, sample


SAMPLE_FIELDS = ("i", "j", "nx", "ny", "dist", "impulse", "un_pre", "un_post", "f_bc",
                 "persistent", "image", "age")  # fmt: skip


class Engine:
    """State of one CD run and the Python entry point to the compiled loop.

    Parameters
    ----------
    x, y, vx, vy, d : arrays (N,)
        Positions (inside ``[0, L)^2``), lab-frame velocities, diameters. Masses are ``d^2``.
    L : float
        Box side. ``shear_rate`` gamma_dot (0 = plain periodic box).
    dt, e, tol, max_iter :
        Time step, restitution, solver tolerance and sweep cap (SPEC 2).
    skin : float
        Verlet skin (in d). ``by_cluster`` and ``warm_start`` switch the closed-form/cluster
        solve and the warm start off for benchmarks (the answers stay the same within tol).
    """

    def __init__(self, x, y, vx, vy, d, L, shear_rate, dt, e, tol=1e-4, max_iter=5000,
                 skin=0.2, by_cluster=True, warm_start=True, step=0, omega=1.0):  # fmt: skip
        self.x = np.ascontiguousarray(x, dtype=np.float64).copy()
        self.y = np.ascontiguousarray(y, dtype=np.float64).copy()
        self.vx = np.ascontiguousarray(vx, dtype=np.float64).copy()
        self.vy = np.ascontiguousarray(vy, dtype=np.float64).copy()
        self.d = np.ascontiguousarray(d, dtype=np.float64).copy()
        self.rad = 0.5 * self.d
        self.m = self.d**2
        self.inv_m = 1.0 / self.m
        self.L = float(L)
        self.shear_rate = float(shear_rate)
        self.dt = float(dt)
        self.e = float(e)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.skin = float(skin)
        self.by_cluster = bool(by_cluster)
        self.warm_start = bool(warm_start)
        self.omega = float(omega)
        self.step = int(step)
        n = self.x.shape[0]
        self.pi = np.empty(0, dtype=np.int32)
        self.pj = np.empty(0, dtype=np.int32)
        self.pairP = np.empty(0)
        self.pairAge = np.empty(0, dtype=np.int32)
        self.disp = np.zeros((n, 2))
        self.since = np.full(1, -1.0)  # < 0: no Verlet list built yet

    @property
    def t(self) -> float:
        return self.step * self.dt

    @property
    def delta(self) -> float:
        return float(offset_array(self.t, self.shear_rate, self.L))

    def run(self, nsteps: int, sample_first: bool = False):
        """Advance ``nsteps`` steps. Returns ``(ser_f, ser_i, sample)``; see :func:`run_steps`.

        ``sample`` is a dict of the first step's contact columns if ``sample_first`` else None.
        """
        ser_f = np.empty((nsteps, N_SF))
        ser_i = np.empty((nsteps, N_SI), dtype=np.int64)
        if self.pairAge.shape != self.pairP.shape:  # a pair list set without ages: restart
            self.pairAge = np.zeros(self.pairP.shape, dtype=np.int32)
        self.pi, self.pj, self.pairP, self.pairAge, sample = run_steps(
            self.x, self.y, self.vx, self.vy, self.rad, self.m, self.inv_m, self.L,
            self.shear_rate, self.dt, self.e, self.step, nsteps, self.pi, self.pj, self.pairP,
            np.ascontiguousarray(self.pairAge, dtype=np.int32), self.disp, self.since, self.skin,
            self.tol, self.max_iter, self.by_cluster, self.warm_start, sample_first, ser_f,
            ser_i, self.omega,
        )  # fmt: skip
        self.step += nsteps
        out = dict(zip(SAMPLE_FIELDS, sample, strict=True)) if sample_first else None
        return ser_f, ser_i, out

    def rescale_temperature(self, T: float) -> float:
        """Scale the peculiar velocities so that the granular temperature is exactly ``T``.

        Used by elastic equilibrium runs only: multi-contact events within a step cost an
        O(dt) amount of energy even at e = 1 (see tests/test_conservation.py); hard-disk
        equilibrium structure does not depend on T, so rescaling removes the drift without
        biasing chi or xi_el. Returns the factor applied to the velocities.
        """
        u = streaming_velocity_array(self.y, self.shear_rate, self.L)
        cx = self.vx - u
        t_now = float(np.sum(self.m * (cx**2 + self.vy**2)) / self.m.sum())
        f = float(np.sqrt(T / t_now))
        self.vx = np.ascontiguousarray(u + f * cx)
        self.vy = np.ascontiguousarray(f * self.vy)
        return f

    def kinetic_energy_peculiar(self) -> float:
        """(1/2) sum m |v - u(y)|^2, in m gamma_dot^2 d^2 (or m T0)."""
        cx = self.vx - streaming_velocity_array(self.y, self.shear_rate, self.L)
        return 0.5 * float(np.sum(self.m * (cx**2 + self.vy**2)))

    def momentum_peculiar(self) -> np.ndarray:
        """sum m (v - u(y)), shape (2,). Conserved when sum m v_y = 0 (see tests)."""
        cx = self.vx - streaming_velocity_array(self.y, self.shear_rate, self.L)
        return np.array([np.sum(self.m * cx), np.sum(self.m * self.vy)])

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

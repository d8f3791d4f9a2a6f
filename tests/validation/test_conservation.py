"""Conservation laws and exact symmetries of the CD engine (SPEC 2, issue 2)."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from granular.sim.engine import SF_DISS, Engine
from granular.sim.params import RunParams
from granular.sim.run import initial_state, simulate


def _engine(e, nu, n, shear_rate, tol, seed=3, dt=1e-3):
    p = RunParams(e=e, nu=nu, dt=dt, n_grains=n, shear_rate=shear_rate, seed=seed,
                  time=1.0, transient=0.0)  # fmt: skip
    st = initial_state(p)
    return Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], st["L"], shear_rate, dt, e,
                  tol=tol, max_iter=100000)  # fmt: skip


@pytest.mark.parametrize("shear_rate", [0.0, 1.0])
def test_momentum_conserved_to_roundoff(shear_rate):
    """Impulses are equal and opposite and the wrap leaves v - u(y) unchanged, so the
    peculiar momentum sum m (v - u(y)) is constant whenever sum m v_y = 0 (it is, initially)."""
    eng = _engine(0.3, 0.6, 300, shear_rate, 1e-4)
    p0 = eng.momentum_peculiar()
    scale = np.sum(eng.m * np.hypot(eng.vx - shear_rate * (eng.y - eng.L / 2), eng.vy))
    _, ser_i, _ = eng.run(1500)
    assert ser_i[:, 1].sum() > 1000  # contacts did happen
    p1 = eng.momentum_peculiar()
    assert np.all(np.abs(p1 - p0) < 1e-12 * scale)


def test_energy_conserved_at_e1_binary_collisions_to_roundoff():
    """Elastic gas: every step whose contacts are all isolated binary collisions (solved in
    closed form) conserves kinetic energy to round-off; the dissipation column is the exact
    bookkeeping of the impulses' work."""
    eng = _engine(1.0, 0.3, 300, 0.0, 1e-9, dt=1e-3)
    e0 = eng.kinetic_energy_peculiar()
    ser_f, ser_i, _ = eng.run(1000)
    e1 = eng.kinetic_energy_peculiar()
    binary = ser_i[:, 4] <= 1
    assert ser_i[binary, 3].sum() > 100  # many collisions took place in such steps
    assert np.all(np.abs(ser_f[binary, SF_DISS]) < 1e-12 * e0)
    assert np.isclose(e0 - e1, ser_f[:, SF_DISS].sum(), rtol=1e-6, atol=1e-12 * e0)


def test_energy_error_at_e1_vanishes_with_dt():
    """Multi-contact events within one step cost energy at e = 1: a pair pushed shut by a
    neighbour's impulse obeys the gap law (SPEC 2) and loses its approach speed, an O(dt)
    effect of CD. The error must shrink as dt -> 0 (dense elastic gas, equal physical time)."""
    errs = []
    for dt in (1e-3, 2.5e-4):
        eng = _engine(1.0, 0.65, 300, 0.0, 1e-9, dt=dt)
        e0 = eng.kinetic_energy_peculiar()
        eng.run(int(round(1.0 / dt)))
        errs.append(abs(eng.kinetic_energy_peculiar() - e0) / e0)
    assert errs[1] < 0.5 * errs[0]


def test_dissipation_nonnegative_inelastic():
    eng = _engine(0.5, 0.6, 300, 1.0, 1e-6)
    ser_f, _, _ = eng.run(1000)
    assert ser_f[:, SF_DISS].min() > -1e-9 * np.abs(ser_f[:, SF_DISS]).max()
    assert ser_f[:, SF_DISS].sum() > 0


def _read(run_dir):
    s = pq.read_table(run_dir / "series.parquet").to_pandas()
    g = pq.read_table(run_dir / "grains.parquet").to_pandas()
    c = pq.read_table(run_dir / "contacts.parquet").to_pandas()
    return s, g, c


def test_shear_rate_scale_invariance(tmp_path):
    """Rigid grains have no time scale of their own: gamma_dot = 2 with dt halved is the
    gamma_dot = 1 run at equal strain with velocities x2 and stresses x4 (same seed)."""
    kw = dict(e=0.5, nu=0.7, n_grains=150, strain=1.0, transient=0.2, sample_every=0.05,
              seed=7, tol=1e-6)  # fmt: skip
    a = tmp_path / "a"
    b = tmp_path / "b"
    simulate(RunParams(dt=2e-3, shear_rate=1.0, **kw), a, log=open("/dev/null", "w"))
    simulate(RunParams(dt=1e-3, shear_rate=2.0, sample_every=0.025,
                       **{k: v for k, v in kw.items() if k != "sample_every"}), b,
             log=open("/dev/null", "w"))  # fmt: skip
    sa, ga, ca = _read(a)
    sb, gb, cb = _read(b)
    assert len(sa) == len(sb) and len(ga) == len(gb) and len(ca) == len(cb) > 0
    assert np.allclose(ga.x, gb.x, rtol=0, atol=1e-9) and np.allclose(ga.y, gb.y, atol=1e-9)
    assert np.allclose(2 * ga.vx, gb.vx, rtol=1e-9, atol=1e-9)
    assert np.allclose(2 * ga.vy, gb.vy, rtol=1e-9, atol=1e-9)
    for col in ("sigma_s_xx", "sigma_s_xy", "sigma_bc_yy", "sigma_kin_xx"):
        assert np.allclose(4 * sa[col], sb[col], rtol=1e-9, atol=1e-9 * sa[col].abs().max())
    assert np.allclose(sa["T"] * 4, sb["T"], rtol=1e-9)
    assert np.allclose(sa.strain, sb.strain, rtol=1e-12)

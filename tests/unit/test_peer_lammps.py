"""benchmarks/peer_lammps.py without LAMMPS: the skip path, bad input, and the limit fit.

The peer extra (lammps, mpich) is not installed in CI, so only what runs without it is tested
here: the script exits 0 with one line when lammps cannot be imported, a bad ``--cells``
value is one line and a non-zero exit, and the straight-line extrapolation to infinite
stiffness and the collision time agree with closed forms.
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "peer_lammps.py"
# run the script with lammps made unimportable (None in sys.modules raises ImportError)
HIDE = (
    "import sys, runpy; sys.modules['lammps'] = None; sys.argv = [{path!r}] + sys.argv[1:]; "
    "runpy.run_path({path!r}, run_name='__main__')"
)


def _module():
    spec = importlib.util.spec_from_file_location("peer_lammps", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(*args):
    code = HIDE.format(path=str(SCRIPT))
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)


def test_without_lammps_prints_why_and_exits_0():
    r = _run("--cells", "0.5,0.7", "--seeds", "0", "1", "--k", "1e5", "1e6", "1e7")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("peer_lammps: skipped: lammps is not importable")


def test_bad_cell_is_one_line_and_nonzero():
    r = _run("--cells", "0,0.79", "--k", "1e5", "1e6", "1e7")
    assert r.returncode != 0
    assert "Traceback" not in r.stderr
    assert "0 < e <= 1" in r.stderr and "'0,0.79'" in r.stderr


def test_sweep_needs_three_stiffnesses():
    r = _run("--seeds", "0", "--k", "1e6", "1e7")
    assert r.returncode != 0 and "Traceback" not in r.stderr and ">= 3 stiffnesses" in r.stderr


def test_linear_limit_recovers_an_exact_line_and_its_chi2():
    mod = _module()
    x = np.array([0.03, 0.01, 0.003, 0.001])
    s = np.array([0.1, 0.05, 0.05, 0.2])
    fit = mod.linear_limit(x, 3.0 - 5.0 * x, s)
    assert math.isclose(fit["a"], 3.0, rel_tol=1e-12)
    assert math.isclose(fit["b"], -5.0, rel_tol=1e-10)
    assert fit["chi2"] < 1e-20 and fit["dof"] == 2
    # the intercept is a linear combination of the points: sum w_i = 1, sum w_i x_i = 0
    w = np.array(fit["w"])
    assert math.isclose(w.sum(), 1.0, rel_tol=1e-12) and abs(w @ x) < 1e-14
    # its error is the propagated one, sqrt(sum w_i^2 s_i^2)
    assert math.isclose(fit["a_err"], math.sqrt(np.sum(w**2 * s**2)), rel_tol=1e-10)
    # one point moved by 2 sigma: chi2 follows from the residuals
    y = 3.0 - 5.0 * x
    y[1] += 2 * s[1]
    fit2 = mod.linear_limit(x, y, s)
    res = (y - fit2["a"] - fit2["b"] * x) / s
    assert math.isclose(fit2["chi2"], float(np.sum(res**2)), rel_tol=1e-10)
    assert fit2["scale"] == max(1.0, math.sqrt(fit2["chi2_dof"]))


def test_collision_time_is_the_damped_half_period():
    mod = _module()
    # e -> 1: no damping, pi sqrt(m_eff / k)
    assert math.isclose(mod.collision_time(1.0, 1e6), math.pi * math.sqrt(0.5 / 1e6))
    # the damped oscillator's restitution over that duration is e: exp(-zeta w0 t_c) = e
    e, k = 0.5, 1e6
    w0 = math.sqrt(k / 0.5)
    zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
    assert math.isclose(math.exp(-zeta * w0 * mod.collision_time(e, k)), e, rel_tol=1e-12)

"""Validation runs against independent physics: Haff's law, the hard-disk equation of state,
and the hard case of SPEC 2 (e = 0 near jamming). The long ones are behind ``-m slow``."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from granular.observables.kinetic_theory import haff_tau, haff_temperature, henderson_chi
from granular.sim.params import RunParams
from granular.sim.run import simulate

DEVNULL = open("/dev/null", "w")  # noqa: SIM115 - progress lines are not wanted in tests


def test_homogeneous_cooling_follows_haff(tmp_path):
    """e = 0.9, nu = 0.1: T(t) = T0 / (1 + t/tau)^2 within 5 % over the first two tau, with
    the Enskog tau of SPEC 5 and Henderson's chi (both independent of this code)."""
    e, nu = 0.9, 0.1
    p = RunParams(e=e, nu=nu, dt=5e-3, n_grains=1000, shear_rate=0.0, time=1.0, transient=0.0,
                  T0=1.0, seed=2, sample_every=10.0)  # fmt: skip
    # tau from the actual density of the run (n = N / L^2, sigma = mean diameter = 1)
    run = simulate(p, tmp_path / "probe", log=DEVNULL)
    n = run["n_grains"] / run["box"] ** 2
    tau = float(haff_tau(e, n, 1.0, henderson_chi(run["nu"]), 1.0))
    p.time = 2.0 * tau
    run = simulate(p, tmp_path / "cool", log=DEVNULL)
    s = pq.read_table(tmp_path / "cool" / "series.parquet", columns=["t", "T"]).to_pandas()
    want = haff_temperature(s.t.to_numpy(), 1.0, tau)
    rel = np.abs(s["T"].to_numpy() / want - 1.0)
    assert rel.max() < 0.05, f"max deviation from Haff {rel.max():.3f}"
    assert s["T"].iloc[-1] < 0.2  # it did cool by ~ (1 + 2)^2 = 9


@pytest.mark.slow
@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_equilibrium_chi_three_ways(tmp_path, nu):
    """Elastic equilibrium: chi from the collision frequency, from the pressure identity
    p = p0 (1 + 2 nu chi), and Henderson's (1 - 7 nu/16)/(1 - nu)^2 agree within 3 %.

    Monodisperse disks: the three are statements about equal disks. (With the study's 20 %
    polydispersity the two measured chi differ by ~4 % at nu = 0.3, since both formulas use
    the mean diameter and mass; measured, not asserted.)"""
    from granular.cli import main as cli

    out = tmp_path / "eq"
    args = ["simulate", "--e", "1", "--shear-rate", "0", "--nu", str(nu), "--dt", "5e-4",
            "--time", "25", "--transient", "5", "--n-grains", "500", "--sample-every", "0.5",
            "--polydispersity", "0", "--out", str(out)]  # fmt: skip
    assert cli(args) == 0
    assert cli(["reduce", str(out)]) == 0
    obs = json.loads((out / "observables.json").read_text())
    h = henderson_chi(obs["nu"])
    assert abs(obs["chi"] / h - 1) < 0.03, (obs["chi"], h)
    assert abs(obs["chi_virial"] / h - 1) < 0.03, (obs["chi_virial"], h)
    assert abs(obs["chi"] / obs["chi_virial"] - 1) < 0.03


def _hard_case(tmp_path, n, strain):
    p = RunParams(e=0.0, nu=0.8, dt=1e-3, n_grains=n, strain=strain, transient=0.5 * strain,
                  sample_every=0.5, seed=1)  # fmt: skip
    run = simulate(p, tmp_path / "hard", log=DEVNULL)
    s = pq.read_table(tmp_path / "hard" / "series.parquet").to_pandas()
    assert np.isfinite(s.select_dtypes("number").to_numpy()).all()
    assert s.max_overlap.max() < 1e-3
    assert run["solver"]["unconverged_steps"] == int((~s.converged).sum())  # reported as is
    assert run["solver"]["max_overlap"] < 1e-3
    return run, s


def test_hard_case_small(tmp_path):
    """e = 0 at nu = 0.8 (inelastic collapse territory): no NaN, overlaps below 1e-3 d."""
    _hard_case(tmp_path, 250, 2.0)


@pytest.mark.slow
def test_hard_case_n1000(tmp_path):
    """The SPEC hard case at full size: e = 0, nu = 0.80, N = 1000, 5 strain units."""
    run, s = _hard_case(tmp_path, 1000, 5.0)
    print("unconverged steps:", run["solver"]["unconverged_steps"], "of", run["steps"])

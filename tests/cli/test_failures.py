"""A run that fails stops with a message naming the step, keeps its last checkpoint, and
writes no table (issue 6); a too-large dt is flagged in run.json."""

from __future__ import annotations

import json

import numpy as np
import pytest

from granular.sim import run as simulation
from granular.sim.engine import Engine
from granular.sim.params import RunParams
from granular.sim.run import SimulationError, simulate

DEVNULL = open("/dev/null", "w")  # noqa: SIM115


def _params(**kw):
    base = dict(e=0.5, nu=0.6, dt=2e-3, n_grains=100, strain=4.0, transient=1.0,
                sample_every=0.1, checkpoint_every=1.0)  # fmt: skip
    base.update(kw)
    return RunParams(**base)


def test_nan_stops_the_run_names_the_step_keeps_checkpoint(tmp_path, monkeypatch):
    real_run = Engine.run

    def poisoned(self, nsteps, sample_first=False):
        ser_f, ser_i, smp = real_run(self, nsteps, sample_first)
        if self.step > 1200:  # inject a NaN into the solver's output of this chunk
            ser_f[-1, 2] = np.nan
        return ser_f, ser_i, smp

    monkeypatch.setattr(Engine, "run", poisoned)
    with pytest.raises(SimulationError, match=r"non-finite state at step \d+"):
        simulate(_params(), tmp_path, log=DEVNULL)
    assert (tmp_path / "checkpoint.npz").exists()
    for name in ("series", "contacts", "grains"):
        assert not (tmp_path / f"{name}.parquet").exists()
    assert not (tmp_path / "run.json").exists()
    assert not list((tmp_path / ".parts").glob("*.part"))


def test_stalled_solver_stops_the_run(tmp_path, monkeypatch):
    real_run = Engine.run

    def stalled(self, nsteps, sample_first=False):
        ser_f, ser_i, smp = real_run(self, nsteps, sample_first)
        if self.step > 1000:
            ser_i[:, simulation.SI_CONV] = 0
        return ser_f, ser_i, smp

    monkeypatch.setattr(Engine, "run", stalled)
    with pytest.raises(SimulationError, match="stopped converging: steps"):
        simulate(_params(), tmp_path, log=DEVNULL)
    assert not (tmp_path / "run.json").exists()


def test_large_dt_is_flagged(tmp_path):
    """dt = 0.02 moves grains by more than 5 % of d per step (but stays within the Verlet
    skin, see tests/cli/test_bad_input.py for the refusal beyond it): warned, said in run.json."""
    run = simulate(_params(dt=0.02, strain=2.0, transient=0.5), tmp_path, log=DEVNULL)
    assert any("per step" in w for w in run["warnings"])
    assert json.loads((tmp_path / "run.json").read_text())["warnings"] == run["warnings"]


def test_target_error_stops_early_and_resumes(tmp_path):
    """--target-error ends a run once p_s and s_s are known to the target (after
    min_strain), and says so in run.json; a loose target stops well before --strain."""
    p = _params(strain=30.0, transient=1.0, target_error=0.05, min_strain=2.0)
    run = simulate(p, tmp_path, log=DEVNULL)
    stop = run["stopped_early"]
    assert stop is not None and stop["rel_err_p_s"] < 0.05 and stop["rel_err_s_s"] < 0.05
    assert run["steps"] < p.n_steps()
    import pyarrow.parquet as pq

    s = pq.read_table(tmp_path / "series.parquet", columns=["step"]).to_pandas()
    g = pq.read_table(tmp_path / "grains.parquet", columns=["step"]).to_pandas()
    assert len(s) == run["steps"] and g.step.max() == run["steps"]


def test_target_error_only_for_sheared_runs():
    from granular.errors import UserError

    with pytest.raises(UserError, match="sheared runs only"):
        _params(shear_rate=0.0, e=1.0, time=5.0, target_error=0.01).validate()

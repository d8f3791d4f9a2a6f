"""A run that fails stops with a message naming the step, keeps its last checkpoint, and
writes no table (issue 6)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from granular.atomic import is_temporary, temporary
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
    assert not [f for f in tmp_path.rglob("*") if is_temporary(f)]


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


# the large-dt warning and --target-error stopping a run early are tested through the
# command line: tests/cli/test_cli_study_options.py


def test_target_error_only_for_sheared_runs():
    from granular.errors import UserError

    with pytest.raises(UserError, match="sheared runs only"):
        _params(shear_rate=0.0, e=1.0, time=5.0, target_error=0.01).validate()


def test_a_new_start_removes_temporaries_a_killed_process_left(tmp_path):
    """A kill between writing a temporary and its rename leaves a hidden ``.<name>.<pid>.part``
    (granular.atomic); the next start in the directory removes every such file."""
    tmp_path.mkdir(exist_ok=True)
    left = [temporary(tmp_path / "run.json"), temporary(tmp_path / "checkpoint.npz", True)]
    left = [f.with_name(f.name.replace(f".{os.getpid()}.", ".999999.")) for f in left]
    for f in left:
        f.write_text("half")
    simulate(_params(strain=1.2, transient=0.2), tmp_path, log=DEVNULL)
    assert (tmp_path / "run.json").is_file()
    assert not [f for f in tmp_path.rglob("*") if is_temporary(f)]

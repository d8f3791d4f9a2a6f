"""The study's plan and cost model (granular.study.plan, workflow/scripts/estimate_cost.py):
which runs a config asks for and what they cost, checked against hand-counted plans."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from granular.study.plan import Plan, fmt, load_config, merge

ROOT = Path(__file__).resolve().parents[2]

CFG = {
    "n_grains": 1000,
    "seed": 5,
    "shear": {
        "e": [0.5, 0.0],
        "nu": [0.3, 0.7],
        "dt": [0.004, 0.002, 0.001],
        "dt_rules": [{"nu_min": 0.64, "dt": [0.002, 0.001, 0.0005]}],
        "seeds": {"count": 3, "nu_min": 0.7},
        "target_error": {"error": 0.02, "nu_min": 0.7, "min_strain": 5.0, "max_strain": 30.0},
        "strain": 15.0,
        "transient": 5.0,
    },
    "equilibrium": {"time": 10.0, "dt": 0.002},
    "speed_vs_error": {
        "cells": [{"e": 0.5, "nu": 0.7}],
        "dt": [0.001],
        "tol": [1e-4, 1e-6],
        "strain": 5.0,
        "transient": 2.0,
    },  # fmt: skip
    "resources": {
        "cost_nu": [0.3, 0.7],
        "cost_us_per_grain_step": [1.0, 3.0],
        "job_overhead_s": 6.0,
    },  # fmt: skip
}


def test_grid_seeds_and_run_length():
    p = Plan(CFG)
    assert p.dt_values(0.5, 0.7) == ["0.002", "0.001", "0.0005"]
    assert p.dt_values(0.5, 0.3) == ["0.004", "0.002", "0.001"]
    assert len(p.cells) == 2 * 2 * 3
    # two further seeds (6, 7) of each dense cell, at its finest dt
    assert p.seed_runs == [("0.5", "0.7", "0.0005", "6"), ("0.5", "0.7", "0.0005", "7"),
                           ("0", "0.7", "0.0005", "6"), ("0", "0.7", "0.0005", "7")]  # fmt: skip
    assert p.run_length(0.3) == {"strain": 15.0, "transient": 5.0, "target_error": None,
                                 "min_strain": None}  # fmt: skip
    assert p.run_length(0.7)["strain"] == 30.0 and p.run_length(0.7)["target_error"] == 0.02
    assert fmt(0.70) == "0.7" and fmt(0.0) == "0" and fmt(1e-5) == "1e-05"


def test_cost_model_by_hand():
    p = Plan(CFG)
    assert p.us_per_grain_step(0.5) == pytest.approx(2.0)  # linear between the points
    assert p.us_per_grain_step(0.9) == 3.0 and p.us_per_grain_step(0.1) == 1.0
    # 15 strain at dt 1e-3, N = 1000, 1 us: 15 s = 0.25 min, + 6 s overhead
    lo, hi = p.cell_minutes(0.3, 0.001)
    assert lo == hi == pytest.approx(0.25 + 0.1)
    # target error: first check at 10 strain (5 transient + 5, checkpoints every 5), at
    # most 30; 3 us at nu = 0.7, dt = 5e-4
    lo, hi = p.cell_minutes(0.7, 0.0005)
    assert lo == pytest.approx(10 / 0.0005 * 1000 * 3e-6 / 60 + 0.1)
    assert hi == pytest.approx(30 / 0.0005 * 1000 * 3e-6 / 60 + 0.1)
    est = p.estimate(cores=2)
    assert est["kinds"]["cell"]["jobs"] == 12 and est["kinds"]["seed"]["jobs"] == 4
    assert est["kinds"]["equilibrium"]["jobs"] == 2 and est["kinds"]["sweep"]["jobs"] == 2
    total = sum(j["most"] for j in p.jobs())
    assert est["wall_minutes"][1] == pytest.approx(max(total / 2, est["longest_job_min"]))


def test_equilibrium_time_step_series():
    """config equilibrium_dt (issue 12): every grid nu at every dt, equilibrium's duration;
    none unless enabled. 10 time units at dt 5e-4, N = 1000: 2e7 grain-steps at 1 us
    (nu = 0.3) is 20 s = 1/3 min, + 6 s overhead."""
    assert Plan(CFG).equilibrium_dt_runs == []
    cfg = merge(CFG, {"equilibrium_dt": {"enabled": True, "dt": [0.001, 0.0005, 0.002]}})
    p = Plan(cfg)
    assert p.equilibrium_dt_values == ["0.0005", "0.001", "0.002"]
    # dt = 0.002 is equilibrium.dt: the equilibrium runs are those points, not run twice
    want = [(nu, dt) for nu in ("0.3", "0.7") for dt in ("0.0005", "0.001")]
    assert p.equilibrium_dt_runs == want
    jobs = [j for j in p.jobs() if j["kind"] == "equilibrium_dt"]
    assert len(jobs) == 4 and all(j["e"] == "1" for j in jobs)
    j = next(j for j in jobs if j["nu"] == "0.3" and j["dt"] == "0.0005")
    assert j["most"] == pytest.approx(10 / 0.0005 * 1000 * 1e-6 / 60 + 0.1)
    off = merge(cfg, {"equilibrium_dt": {"enabled": False}})
    assert (
        Plan(off).equilibrium_dt_runs == []
        and "equilibrium_dt" not in Plan(off).estimate()["kinds"]
    )


def test_merge_is_snakemakes():
    base = {"a": {"x": 1, "y": [1, 2]}, "b": 2}
    assert merge(base, {"a": {"y": [3]}}) == {"a": {"x": 1, "y": [3]}, "b": 2}
    assert base == {"a": {"x": 1, "y": [1, 2]}, "b": 2}  # not modified


def test_estimate_script_prints_the_default_and_converged_costs():
    r = subprocess.run([sys.executable, "workflow/scripts/estimate_cost.py"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "total" in r.stdout and "on 2 cores" in r.stdout
    # the default config fits its hour by the model (most: every dense run to its maximum)
    wall_most = Plan(load_config([])).estimate(2)["wall_minutes"][1]
    assert wall_most < 60
    r = subprocess.run([sys.executable, "workflow/scripts/estimate_cost.py",
                        "config/converged.yaml", "--cores", "64"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0 and "on 64 cores" in r.stdout
    r = subprocess.run([sys.executable, "workflow/scripts/estimate_cost.py", "nope.yaml"],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "'nope.yaml' does not exist" in r.stderr
    assert "Traceback" not in r.stderr
